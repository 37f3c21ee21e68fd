"""BVH reading and writing (numpy only).

Conventions
- Rotations come out as local x, y, z, w quaternions; a joint's Euler channels compose in channel
  order, q = q_ch1 * q_ch2 * q_ch3 (`geometry.quat_from_euler`, degrees).
- A joint's local translation is its position channels where it has them (they *replace* the
  OFFSET, as Blender reads them) and its OFFSET otherwise; an axis without a channel keeps the
  OFFSET's value.
- End Sites are not joints; their offsets are kept in `BvhData.end_offsets` for drawing.
- Units are whatever the file uses (cm for every data set here).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from . import geometry as g

_POS = ("Xposition", "Yposition", "Zposition")
_ROT = ("Xrotation", "Yrotation", "Zrotation")


@dataclass
class BvhData:
    names: list  # J joint names, in file (depth-first) order
    parents: np.ndarray  # (J,) int, -1 for the root; parents[j] < j
    offsets: np.ndarray  # (J, 3) OFFSET of each joint
    channels: list  # per joint, tuple of channel names as in the file
    rotations: np.ndarray  # (T, J, 4) local rotations, x y z w
    positions: np.ndarray  # (T, J, 3) local translations (position channels, else OFFSET)
    frame_time: float  # seconds
    end_offsets: dict = field(default_factory=dict)  # joint -> (K, 3) End Site offsets
    values: np.ndarray | None = None  # (T, C) raw channel values, file order
    source: str = "<text>"

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def num_frames(self) -> int:
        return self.rotations.shape[0]

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def has_position_channels(self, j: int) -> bool:
        return any(c in _POS for c in self.channels[j])

    def fk(self):
        """World positions (T, J, 3) and rotations (T, J, 4) using the per-frame translations."""
        T, J = self.rotations.shape[:2]
        gpos = np.empty((T, J, 3))
        grot = np.empty((T, J, 4))
        for j in range(J):
            p = self.parents[j]
            if p < 0:
                gpos[:, j] = self.positions[:, j]
                grot[:, j] = self.rotations[:, j]
            else:
                grot[:, j] = g.quat_mul(grot[:, p], self.rotations[:, j])
                gpos[:, j] = gpos[:, p] + g.quat_apply(grot[:, p], self.positions[:, j])
        return gpos, grot


class _Tokens:
    """Whitespace tokens with their 1-based line numbers, for error messages."""

    def __init__(self, lines, src):
        self.toks = []
        self.src = src
        for i, line in enumerate(lines):
            for t in line.split():
                self.toks.append((t, i + 1))
        self.i = 0

    def error(self, msg, line=None):
        if line is None:
            line = self.toks[min(self.i, len(self.toks) - 1)][1] if self.toks else 1
        return ValueError(f"{self.src}:{line}: {msg}")

    def peek(self):
        return self.toks[self.i][0] if self.i < len(self.toks) else None

    def next(self, what="token"):
        if self.i >= len(self.toks):
            last = self.toks[-1][1] if self.toks else 1
            raise ValueError(f"{self.src}:{last}: unexpected end of file, expected {what}")
        t = self.toks[self.i]
        self.i += 1
        return t

    def expect(self, word):
        t, ln = self.next(repr(word))
        if t != word:
            raise ValueError(f"{self.src}:{ln}: expected {word!r}, got {t!r}")
        return ln

    def number(self, what):
        t, ln = self.next(what)
        try:
            return float(t)
        except ValueError:
            raise ValueError(f"{self.src}:{ln}: expected a number for {what}, got {t!r}") from None


def read_bvh(path_or_text) -> BvhData:
    """Read a BVH file (a path) or BVH text (a string that contains a newline).

    Raises ValueError("<file>:<line>: ...") on malformed input.
    """
    if isinstance(path_or_text, str) and ("\n" in path_or_text or path_or_text.lstrip().startswith("HIERARCHY")):
        text, src = path_or_text, "<text>"
    else:
        src = os.fspath(path_or_text)
        with open(src, "r", encoding="utf-8", errors="replace") as f:
            text = f.read()
    lines = text.splitlines()

    # the hierarchy ends at the MOTION line; frames are parsed row by row
    motion_line = next((i for i, l in enumerate(lines) if l.strip().split()[:1] == ["MOTION"]), None)
    if motion_line is None:
        raise ValueError(f"{src}:{len(lines)}: no MOTION section")
    tk = _Tokens(lines[:motion_line], src)
    tk.expect("HIERARCHY")

    names, parents, offsets, channels, end_offsets = [], [], [], [], {}

    def parse_joint(parent, end_site=False):
        tk.expect("{")
        tk.expect("OFFSET")
        off = [tk.number("OFFSET x"), tk.number("OFFSET y"), tk.number("OFFSET z")]
        if end_site:
            end_offsets.setdefault(parent, []).append(off)
            tk.expect("}")
            return
        j = len(names) - 1
        offsets.append(off)
        chans = ()
        if tk.peek() == "CHANNELS":
            tk.next()
            t, ln = tk.next("channel count")
            try:
                n = int(t)
            except ValueError:
                raise ValueError(f"{src}:{ln}: bad channel count {t!r}") from None
            chans = []
            for _ in range(n):
                c, cl = tk.next("channel name")
                if c not in _POS + _ROT:
                    raise ValueError(f"{src}:{cl}: bad channel name {c!r} for joint {names[j]!r}")
                if c in chans:
                    raise ValueError(f"{src}:{cl}: channel {c!r} repeated for joint {names[j]!r}")
                chans.append(c)
            chans = tuple(chans)
        channels.append(chans)
        while True:
            t, ln = tk.next("JOINT, End Site or '}'")
            if t == "}":
                return
            if t == "JOINT":
                name, _ = tk.next("joint name")
                if name in names:
                    raise ValueError(f"{src}:{ln}: duplicate joint name {name!r}")
                names.append(name)
                parents.append(j)
                parse_joint(j)
            elif t == "End":
                tk.expect("Site")
                parse_joint(j, end_site=True)
            else:
                raise ValueError(f"{src}:{ln}: expected JOINT, End Site or '}}', got {t!r}")

    tk.expect("ROOT")
    name, _ = tk.next("root name")
    names.append(name)
    parents.append(-1)
    parse_joint(-1)
    if tk.peek() is not None:
        t, ln = tk.next()
        raise ValueError(f"{src}:{ln}: unexpected {t!r} after the hierarchy (only one ROOT is supported)")

    # MOTION header
    i = motion_line + 1

    def header(label):
        nonlocal i
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise ValueError(f"{src}:{i}: missing '{label}'")
        line = lines[i].strip()
        if not line.startswith(label):
            raise ValueError(f"{src}:{i + 1}: expected '{label}', got {line[:40]!r}")
        rest = line[len(label):].strip()
        i += 1
        try:
            return rest, float(rest)
        except ValueError:
            raise ValueError(f"{src}:{i}: bad value {rest!r} for '{label}'") from None

    frames_txt, frames_f = header("Frames:")
    if frames_f != int(frames_f) or frames_f < 0:
        raise ValueError(f"{src}:{i}: bad frame count {frames_txt!r}")
    n_frames = int(frames_f)
    _, frame_time = header("Frame Time:")
    if not frame_time > 0:
        raise ValueError(f"{src}:{i}: Frame Time must be positive, got {frame_time}")

    n_ch = sum(len(c) for c in channels)
    flat, row_lines = [], []
    for k in range(i, len(lines)):
        parts = lines[k].split()
        if not parts:
            continue
        if len(parts) != n_ch:
            raise ValueError(f"{src}:{k + 1}: frame row has {len(parts)} values, expected {n_ch}")
        flat.extend(parts)
        row_lines.append(k + 1)
    if len(row_lines) != n_frames:
        raise ValueError(f"{src}:{len(lines)}: 'Frames: {n_frames}' but the file has {len(row_lines)} frame rows")
    try:
        values = np.array(flat, dtype=np.float64).reshape(n_frames, n_ch)
    except ValueError:
        for r, ln in enumerate(row_lines):
            try:
                [float(v) for v in flat[r * n_ch:(r + 1) * n_ch]]
            except ValueError:
                raise ValueError(f"{src}:{ln}: frame row has a value that is not a number") from None
        raise

    J = len(names)
    offsets = np.asarray(offsets, dtype=np.float64)
    rotations = np.empty((n_frames, J, 4))
    positions = np.broadcast_to(offsets, (n_frames, J, 3)).copy()
    col = 0
    by_order = {}  # Euler order -> ([joints], [[value columns]]), converted together
    rotations[:] = g.quat_identity()
    for j, chans in enumerate(channels):
        cols = {c: col + k for k, c in enumerate(chans)}
        col += len(chans)
        for a, c in enumerate(_POS):
            if c in cols:
                positions[:, j, a] = values[:, cols[c]]
        rot = [c for c in chans if c in _ROT]
        if rot:
            js, cs = by_order.setdefault("".join(c[0] for c in rot), ([], []))
            js.append(j)
            cs.append([cols[c] for c in rot])
    for order, (js, cs) in by_order.items():
        rotations[:, js] = g.quat_from_euler(values[:, np.asarray(cs)], order)
    return BvhData(
        names=list(names),
        parents=np.asarray(parents, dtype=np.int64),
        offsets=offsets,
        channels=list(channels),
        rotations=rotations,
        positions=positions,
        frame_time=float(frame_time),
        end_offsets={k: np.asarray(v, dtype=np.float64) for k, v in end_offsets.items()},
        values=values,
        source=src,
    )


def write_bvh(path, names, parents, offsets, hip_pos, local_rot, fps, order="ZYX", end_sites=None):
    """Write a BVH file: the root has 6 channels (position, then rotation), others 3 rotations.

    names (J,), parents (J,) with parents[0] = -1, offsets (J, 3), hip_pos (T, 3) root world
    position, local_rot (T, J, 4) x y z w, fps frames per second, order the Euler channel order
    (composition q = q_ch1 q_ch2 q_ch3). end_sites: {joint: (3,) or (K, 3) offsets}; by default
    every leaf joint gets one End Site at its own offset direction scaled to half a bone (for
    drawing only), or at (0, 0, 0) without a parent. The root OFFSET is written as 0 0 0 (its
    position channels are absolute). Joints are written depth-first, children in index order;
    rotations are unwrapped over time so that curves are continuous. Readable by Blender.
    """
    order = order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"order must be a permutation of XYZ, got {order!r}")
    parents = [int(p) for p in parents]
    J = len(names)
    offsets = np.asarray(offsets, dtype=np.float64)
    hip_pos = np.asarray(hip_pos, dtype=np.float64)
    local_rot = np.asarray(local_rot, dtype=np.float64)
    T = hip_pos.shape[0]
    if len(parents) != J or offsets.shape != (J, 3) or local_rot.shape != (T, J, 4) or hip_pos.shape != (T, 3):
        raise ValueError("inconsistent shapes: names/parents (J,), offsets (J,3), hip_pos (T,3), local_rot (T,J,4)")
    if parents[0] != -1 or any(p < 0 for p in parents[1:]):
        raise ValueError("joint 0 must be the only root")
    children = [[] for _ in range(J)]
    for j in range(1, J):
        children[parents[j]].append(j)
    if end_sites is None:
        end_sites = {}
        for j in range(J):
            if not children[j]:
                end_sites[j] = offsets[j] * 0.5 if j > 0 else np.zeros(3)

    euler = g.quat_to_euler(local_rot, order)  # (T, J, 3) degrees
    euler = np.unwrap(euler, period=360.0, axis=0)
    rot_names = " ".join(f"{c}rotation" for c in order)

    out = ["HIERARCHY"]
    dfs = []

    def emit(j, depth):
        ind = "  " * depth
        dfs.append(j)
        if j == 0:
            out.append(f"ROOT {names[j]}")
            out.append(ind + "{")
            out.append(ind + "  OFFSET 0.000000 0.000000 0.000000")
            out.append(ind + f"  CHANNELS 6 Xposition Yposition Zposition {rot_names}")
        else:
            out.append(ind + f"JOINT {names[j]}")
            out.append(ind + "{")
            o = offsets[j]
            out.append(ind + f"  OFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}")
            out.append(ind + f"  CHANNELS 3 {rot_names}")
        for c in children[j]:
            emit(c, depth + 1)
        if j in end_sites:
            for e in np.asarray(end_sites[j], dtype=np.float64).reshape(-1, 3):
                out.append(ind + "  End Site")
                out.append(ind + "  {")
                out.append(ind + f"    OFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}")
                out.append(ind + "  }")
        out.append(ind + "}")

    emit(0, 0)
    out.append("MOTION")
    out.append(f"Frames: {T}")
    out.append(f"Frame Time: {1.0 / float(fps):.8f}")
    cols = np.concatenate([hip_pos[:, None, :], euler[:, dfs, :]], axis=1).reshape(T, -1)
    for row in cols:
        out.append(" ".join(f"{v:.6f}" for v in row))
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write("\n".join(out) + "\n")


def write_motion_bvh(path, motion, order="ZYX", end_sites=None):
    """Write a `skeleton.Motion` (hips world position, local rotations) with `write_bvh`."""
    sk = motion.skeleton
    write_bvh(path, sk.names, sk.parents, sk.offsets, motion.hip_pos, motion.local_rot, motion.fps, order=order,
              end_sites=end_sites)
