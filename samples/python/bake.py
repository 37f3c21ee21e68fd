#!/usr/bin/env python3
"""Bake one stylized transition offline and write it as BVH, through the rsmt Python binding.

    python samples/python/bake.py --bundle tests/fixtures/tiny.rsmt --style neutral \
        --seconds 1.5 --out walk.bvh

The character starts on a built-in start clip (``--start``, default the first), then walks
``--distance`` metres forward to a target over ``--seconds`` and holds for ``--hold`` frames.
The BVH is written at the model's frame rate in ``--scale`` length units per metre (100: cm).
The bundle is read for the skeleton's rest offsets (the C API does not expose them); the
library is found as the binding documents (``$RSMT_LIB`` or the repository's target/).

With ``--out X.glb`` (or ``.gltf``) the bake is glTF 2.0, written by :func:`rsmt.bake` (the
``rsmt bake`` tool behind one call): on the model's skeleton, or with ``--rig CHARACTER.glb``
onto your skinned character, which comes back with one animation added (bones matched by name
as below; ``--hold`` does not apply)::

    python samples/python/bake.py --style old --rig hero.glb --out hero_old.glb

With ``--rig CHARACTER.bvh`` the motion is baked onto that BVH's skeleton instead (its
hierarchy and rest offsets; the rest pose is the BVH's zero rotations), through the library's
retargeting: bones are matched by name (Mixamo, UE Mannequin, Unity humanoid, 100STYLE and
Bandai Namco names, or ``--pair MODEL_JOINT=BONE``), unmatched bones keep their rest pose, and
positions scale with the rig's hip height. The output then uses the rig's names, offsets and
units (``--rig-scale`` units per metre, default 100).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bindings" / "python"))
import rsmt  # noqa: E402


def default_bundle() -> Path:
    for rel in ("models/default.rsmt", "tests/fixtures/tiny.rsmt"):
        if (ROOT / rel).is_file():
            return ROOT / rel
    return ROOT / "models/default.rsmt"


def quat_mul(a, b):
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def quat_apply(q, v):
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def poses_to_bvh_channels(poses: np.ndarray, joints: int):
    """(T, 10+4J) poses -> hips world positions (T, 3) and local rotations (T, J, 4), where the
    hips' rotation is its world rotation (root rotation times its root-relative one)."""
    root_pos, root_rot, hip_off = poses[:, 0:3], poses[:, 3:7], poses[:, 7:10]
    local = poses[:, 10:].reshape(len(poses), joints, 4).astype(np.float64).copy()
    local /= np.linalg.norm(local, axis=-1, keepdims=True)
    rr = root_rot / np.linalg.norm(root_rot, axis=-1, keepdims=True)
    hip_pos = root_pos + quat_apply(rr, hip_off)
    local[:, 0] = quat_mul(rr, local[:, 0])
    return hip_pos, local


def _euler_zyx_degrees(q):
    """Quaternions (..., 4) -> Z, Y, X angles (degrees) with R = Rz Ry Rx."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    r00 = 1 - 2 * (y * y + z * z)
    r10 = 2 * (x * y + w * z)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    ay = np.arcsin(np.clip(-r20, -1.0, 1.0))
    az = np.arctan2(r10, r00)
    ax = np.arctan2(r21, r22)
    return np.degrees(np.stack([az, ay, ax], axis=-1))


def write_bvh_small(path, names, parents, offsets, hip_pos, local_rot, fps):
    """A minimal BVH writer (ZYX channels), used when rsmt_train is not importable."""
    J = len(names)
    children = [[] for _ in range(J)]
    for j in range(1, J):
        children[parents[j]].append(j)
    lines = ["HIERARCHY"]
    order = []

    def emit(j, depth):
        pad = "  " * depth
        order.append(j)
        if j == 0:
            lines.append(f"ROOT {names[j]}")
            lines.append("{")
            lines.append("  OFFSET 0 0 0")
            lines.append("  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
        else:
            lines.append(f"{pad}JOINT {names[j]}")
            lines.append(pad + "{")
            o = offsets[j]
            lines.append(f"{pad}  OFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}")
            lines.append(f"{pad}  CHANNELS 3 Zrotation Yrotation Xrotation")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            e = offsets[j] * 0.5
            lines.append(f"{pad}  End Site")
            lines.append(pad + "  {")
            lines.append(f"{pad}    OFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}")
            lines.append(pad + "  }")
        lines.append(pad + "}")

    emit(0, 0)
    euler = np.unwrap(_euler_zyx_degrees(local_rot), period=360.0, axis=0)
    lines += ["MOTION", f"Frames: {len(hip_pos)}", f"Frame Time: {1.0 / fps:.8f}"]
    for t in range(len(hip_pos)):
        vals = list(hip_pos[t]) + [v for j in order for v in euler[t, j]]
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    Path(path).write_text("\n".join(lines) + "\n")


def read_bvh_rig(path: Path):
    """(names, parents, offsets (file units), hips rest height (file units)) of a BVH hierarchy.
    The hips height is the ROOT's OFFSET y, or the first frame's Y position when that is 0."""
    tokens = Path(path).read_text().split()
    names, parents, offsets, stack = [], [], [], []
    i, in_end, root_channels = 0, 0, []
    while i < len(tokens) and tokens[i] != "MOTION":
        t = tokens[i]
        if t in ("ROOT", "JOINT"):
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            offsets.append([0.0, 0.0, 0.0])
            i += 2
        elif t == "End":
            in_end += 1
            i += 2
        elif t == "{":
            if not in_end:
                stack.append(len(names) - 1)
            i += 1
        elif t == "}":
            if in_end:
                in_end -= 1
            else:
                stack.pop()
            i += 1
        elif t == "OFFSET":
            if not in_end:
                offsets[-1] = [float(x) for x in tokens[i + 1:i + 4]]
            i += 4
        elif t == "CHANNELS":
            n = int(tokens[i + 1])
            if len(names) == 1:
                root_channels = tokens[i + 2:i + 2 + n]
            i += 2 + n
        else:
            i += 1
    if not names:
        raise ValueError(f"{path}: no ROOT in the hierarchy")
    height = offsets[0][1]
    if abs(height) < 1e-9 and "Yposition" in root_channels:
        # MOTION Frames: n Frame Time: t <values of frame 0>
        try:
            at = tokens.index("MOTION")
            first = tokens[at + 6:at + 6 + len(root_channels)]
            height = float(first[root_channels.index("Yposition")])
        except (ValueError, IndexError):
            pass
    return names, parents, np.asarray(offsets, dtype=np.float64), height


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bundle", type=Path, default=default_bundle(), help="the .rsmt model (default: %(default)s)")
    ap.add_argument("--style", default=None, help="built-in style name (default: the model's first)")
    ap.add_argument("--seconds", type=float, default=1.5, help="transition duration, seconds (default %(default)s)")
    ap.add_argument("--out", type=Path, required=True, help="the BVH (or .glb / .gltf) file to write")
    ap.add_argument("--start", default=None, help="built-in start clip (default: the model's first)")
    ap.add_argument("--distance", type=float, default=2.0, help="metres forward to the target (default %(default)s)")
    ap.add_argument("--hold", type=int, default=10, help="frames held after arriving (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scale", type=float, default=100.0, help="BVH length units per metre (default %(default)s: cm)")
    ap.add_argument("--rig", type=Path, default=None,
                    help="bake onto this BVH's skeleton, or with a glTF --out this skinned .glb (see above)")
    ap.add_argument("--rig-scale", type=float, default=100.0, help="the rig BVH's units per metre (default %(default)s)")
    ap.add_argument("--pair", action="append", default=[], metavar="JOINT=BONE",
                    help="match model joint JOINT to rig bone BONE (repeatable)")
    a = ap.parse_args(argv)
    if not (a.seconds > 0 and np.isfinite(a.seconds)):
        ap.error(f"--seconds {a.seconds}: a transition must last a positive time")
    if a.out.parent and not a.out.parent.exists():
        ap.error(f"--out {a.out}: the folder {a.out.parent} does not exist")
    if a.out.suffix.lower() in (".glb", ".gltf"):
        try:
            print(rsmt.bake(a.out, rig=a.rig, bundle=a.bundle, start=a.start, style=a.style,
                            seconds=a.seconds, target_move=(0.0, a.distance, 0.0), seed=a.seed))
        except (rsmt.BakeError, OSError) as e:
            print(f"bake.py: {e}", file=sys.stderr)
            return 2
        return 0
    try:
        model = rsmt.Model.load(a.bundle)
    except rsmt.RsmtError as e:
        print(f"bake.py: cannot load {a.bundle}: {e.message}", file=sys.stderr)
        return 2
    with model:
        if model.manifest is None:
            print(f"bake.py: {a.bundle}: no manifest found for the rest offsets", file=sys.stderr)
            return 2
        try:
            style = model.builtin_style(a.style or model.styles[0])
        except rsmt.RsmtError as e:
            print(f"bake.py: --style {a.style}: {e.message}", file=sys.stderr)
            return 2
        retarget = None
        if a.rig is not None:
            try:
                rig_names, rig_parents, rig_off, height = read_bvh_rig(a.rig)
            except (OSError, ValueError) as e:
                print(f"bake.py: --rig {a.rig}: {e}", file=sys.stderr)
                return 2
            pairs = []
            for p in a.pair:
                if "=" not in p:
                    ap.error(f"--pair {p}: expected MODEL_JOINT=BONE")
                pairs.append(tuple(p.split("=", 1)))
            rest_off = rig_off / a.rig_scale
            # The root bone stands above the character's root at its rest height.
            rest_off[0] = [0.0, height / a.rig_scale, 0.0]
            rest_rot = np.tile([0.0, 0.0, 0.0, 1.0], (len(rig_names), 1))
            try:
                retarget = model.retarget(rig_names, rig_parents, rest_rot, rest_off, pairs=pairs)
            except rsmt.RsmtError as e:
                print(f"bake.py: --rig {a.rig}: {e.message}", file=sys.stderr)
                return 2
            print(f"rig {a.rig}: {retarget.matched_bones} of {retarget.bone_count} bones matched, "
                  f"scale {retarget.scale:.3f}")
        try:
            ch = model.character(start=a.start, seed=a.seed, style=style, retarget=retarget)
        except rsmt.RsmtError as e:
            print(f"bake.py: --start {a.start}: {e.message}", file=sys.stderr)
            return 2
        with ch, style:
            pose, flags = ch.step()
            frames = [pose.copy()]
            target = pose.copy()
            speed = a.distance / a.seconds
            # Forward is the root's facing: rotate +Z by the root rotation.
            fwd = quat_apply(pose[3:7].astype(np.float64) / np.linalg.norm(pose[3:7]), np.array([0.0, 0.0, 1.0]))
            target[0:3] += (fwd * a.distance).astype(np.float32)
            ch.set_target(target, seconds=a.seconds, root_velocity=tuple(fwd * min(speed, 1.5)))
            if ch.frames_left != round(a.seconds * model.fps):
                print(f"bake.py: note: {a.seconds} s is outside the model's range; "
                      f"clamped to {ch.frames_left} frames", file=sys.stderr)
            while not flags & rsmt.FLAG_ARRIVED:
                pose, flags = ch.step()
                frames.append(pose.copy())
            for _ in range(a.hold):
                frames.append(ch.step()[0].copy())
        poses = np.stack(frames).astype(np.float64)
        if retarget is None:
            sk = model.manifest["skeleton"]
            names, parents = model.joint_names, [int(p) for p in model.parents]
            offsets = np.asarray(sk["offsets"], dtype=np.float64) * a.scale
            units = a.scale
        else:
            names, parents, offsets, units = rig_names, rig_parents, rig_off, a.rig_scale
            retarget.close()
        hip_pos, local = poses_to_bvh_channels(poses, len(names))
        hip_pos *= units
        try:
            from rsmt_train.bvh import write_bvh
        except ImportError:
            write_bvh = None
        if write_bvh is not None:
            write_bvh(a.out, names, parents, offsets, hip_pos, local, model.fps)
        else:
            write_bvh_small(a.out, names, parents, offsets, hip_pos, local, model.fps)
        print(f"wrote {a.out}: {len(poses)} frames at {model.fps:g} fps ({len(frames) - 1 - a.hold} in the transition)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
