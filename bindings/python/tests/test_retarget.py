"""Retargeting through the Python binding: a rig that is the model's skeleton in other rest
frames, 1.3 times its size, under an extra root bone, described in the Unity convention, moves
within 1 mm (scale divided out) of the model's own joints through a transition; conversions
round-trip; errors carry the library's message.

Run from the repository root after `cargo build`: `.venv/bin/python -m pytest bindings/python/tests`.
"""
from pathlib import Path

import numpy as np
import pytest

import rsmt

ROOT = Path(__file__).resolve().parents[3]
TINY = ROOT / "tests" / "fixtures" / "tiny.rsmt"
SCALE = 1.3


def qmul(a, b):
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], -1)


def qinv(q):
    return q * np.array([-1, -1, -1, 1])


def qrot(q, v):
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def to_unity_q(q):
    return q * np.array([1, -1, -1, 1])


def to_unity_p(p):
    return p * np.array([-1, 1, 1])


def unity_pose_to_native(p):
    """Unity pose -> native (the conversion is its own inverse)."""
    p = np.array(p, dtype=np.float64)
    p[..., 0:3] = to_unity_p(p[..., 0:3])
    p[..., 7:10] = to_unity_p(p[..., 7:10])
    q = p[..., 10:].reshape(p.shape[:-1] + (-1, 4))
    p[..., 10:] = to_unity_q(q).reshape(p.shape[:-1] + (-1,))
    p[..., 3:7] = to_unity_q(p[..., 3:7])
    return p


def rig_of(model):
    """(names, parents, rot (native), off (native, rig lengths)) of the disguised rig."""
    sk = model.manifest["skeleton"]
    offs = np.asarray(sk["offsets"], dtype=np.float64) * SCALE
    parents = [int(p) for p in model.parents]
    rng = np.random.default_rng(5)
    n = len(parents)
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    ang = rng.uniform(-3, 3, size=(n, 1))
    frames = np.concatenate([axes * np.sin(ang / 2), np.cos(ang / 2)], axis=1)
    root = np.array([0, np.sin(0.2), 0, np.cos(0.2)])
    names, par, rot, off = ["Armature"], [-1], [root], [np.zeros(3)]
    for j in range(n):
        names.append(model.joint_names[j])
        p = parents[j]
        if p < 0:
            par.append(0)
            rot.append(qmul(qinv(root), frames[0]))
            off.append(qrot(qinv(root), offs[0]))
        else:
            par.append(p + 1)
            rot.append(qmul(qinv(frames[p]), frames[j]))
            off.append(qrot(qinv(frames[p]), offs[j]))
    return names, par, np.array(rot), np.array(off)


def world(parents, off, hips, pose):
    """World joint positions of a native pose over these rest offsets (hips' offset from the pose)."""
    k = len(parents)
    g = np.zeros((k, 4))
    x = np.zeros((k, 3))
    for b in range(k):
        q = pose[10 + 4 * b:14 + 4 * b]
        q = q / np.linalg.norm(q)
        o = pose[7:10] if b == hips else off[b]
        if parents[b] < 0:
            g[b], x[b] = q, o
        else:
            g[b] = qmul(g[parents[b]], q)
            x[b] = x[parents[b]] + qrot(g[parents[b]], o)
    return pose[0:3] + qrot(pose[3:7] / np.linalg.norm(pose[3:7]), x)


def test_a_disguised_rig_moves_as_the_model_within_a_millimetre(model):
    names, par, rot, off = rig_of(model)
    with model.retarget(names, par, to_unity_q(rot), to_unity_p(off), convention="unity") as rt:
        assert rt.bone_count == len(names) and rt.pose_floats == 10 + 4 * len(names)
        assert rt.matched_bones == len(names) - 1 and rt.hips_bone == 1
        assert abs(rt.scale - SCALE) < 1e-4
        assert list(rt.bone_joints) == [-1] + list(range(len(names) - 1))
        sk = model.manifest["skeleton"]
        moff = np.asarray(sk["offsets"], dtype=np.float64)
        mpar = [int(p) for p in model.parents]
        plain = model.character(seed=4)
        rigged = model.character(seed=4, convention="unity", retarget=rt)
        assert rigged.pose_floats == rt.pose_floats
        p, _ = plain.step()
        rigged.step()
        target = p.copy()
        target[2] += 1.5
        plain.set_target(target, seconds=1.0)
        target_unity = unity_pose_to_native(target).astype(np.float32)
        rigged.set_target(rt.to_rig(target_unity, convention="unity"), seconds=1.0)
        worst, moved = 0.0, 0.0
        while True:
            (a, fa), (b, fb) = plain.step(), rigged.step()
            assert fa == fb
            wm = world(mpar, moff, 0, a.astype(np.float64))
            wr = world(par, off, 1, unity_pose_to_native(b))[1:] / SCALE
            worst = max(worst, float(np.abs(np.linalg.norm(wm - wr, axis=1)).max()))
            moved = max(moved, abs(float(a[2] - p[2])))
            if fa & rsmt.FLAG_ARRIVED:
                break
        assert worst < 1e-3, worst
        assert moved > 0.1
        dp, _ = plain.root_motion()
        ep, _ = rigged.root_motion()
        assert np.allclose(unity_pose_to_native(np.r_[ep, np.zeros(7)])[:3], dp * SCALE, atol=1e-4)
        # pushed frames and clips in the rig, batch with a plain character
        rig_pose = rt.to_rig(target_unity, convention="unity")
        rigged.push_frame(rig_pose)
        rigged.set_style_clip(np.tile(rig_pose, (12, 1)))
        with model.create_style(np.tile(rig_pose, (12, 1)), convention="unity", retarget=rt):
            pass
        poses, flags = rsmt.step_batch([plain, rigged])
        assert poses.shape == (2, max(plain.pose_floats, rigged.pose_floats))
        back = rt.from_rig(poses[1, :rt.pose_floats], convention="unity")
        assert np.abs(back - target_unity).max() < 1e-4
        plain.close()
        rigged.close()


def test_conversions_round_trip_and_batch(model):
    names, par, rot, off = rig_of(model)
    with model.retarget(names, par, rot, off) as rt:
        with model.character(seed=1) as ch:
            clip = np.stack([ch.step()[0] for _ in range(4)])
        rig = rt.to_rig(clip)
        assert rig.shape == (4, rt.pose_floats)
        back = rt.from_rig(rig)
        assert np.abs(back - clip).max() < 1e-4
        one = rt.to_rig(clip[0])
        assert one.shape == (rt.pose_floats,)


def test_errors_carry_the_library_message(model):
    names, par, rot, off = rig_of(model)
    with pytest.raises(rsmt.RsmtError) as e:
        model.retarget([f"b{i}" for i in range(len(names))], par, rot, off)
    assert e.value.name == "INVALID_ARGUMENT" and "hips" in e.value.message
    with model.retarget([f"b{i}" for i in range(len(names))], par, rot, off,
                        pairs=[(model.joint_names[0], "b1")]) as rt:
        assert rt.matched_bones == 1
    with pytest.raises(rsmt.RsmtError) as e:
        model.retarget(names, par, rot, off, pairs=[("nope", "Armature")])
    assert e.value.name == "INVALID_ARGUMENT" and "nope" in e.value.message
    bad = rot.copy()
    bad[3, 3] = np.nan
    with pytest.raises(rsmt.RsmtError) as e:
        model.retarget(names, par, bad, off)
    assert e.value.name == "NOT_FINITE"
    with pytest.raises(rsmt.RsmtError) as e:
        model.retarget(names, par, rot, off, scale=-1.0)
    assert e.value.name == "INVALID_ARGUMENT"
    with pytest.raises(rsmt.RsmtError) as e:
        model.retarget(names[:-1], par, rot, off)
    assert e.value.name == "WRONG_SIZE"
    with pytest.raises(ValueError):
        model.retarget(names, par, rot, off, reference="sideways")
    for reference in ("upright", "model_rest"):
        with model.retarget(names, par, rot, off, reference=reference) as rt:
            assert rt.reference == reference
    with model.retarget(names, par, rot, off) as rt:
        assert rt.reference in ("upright", "model_rest")
    with model.retarget(names, par, rot, off) as rt:
        with pytest.raises(rsmt.RsmtError) as e:
            rt.to_rig(np.zeros(rt.pose_floats, dtype=np.float32))
        assert e.value.name == "WRONG_SIZE"
        with model.character(retarget=rt) as ch:
            with pytest.raises(rsmt.RsmtError) as e:
                ch.push_frame(np.zeros(model.pose_floats, dtype=np.float32))
            assert e.value.name == "WRONG_SIZE"
        with rsmt.Model.load(TINY) as other:
            with pytest.raises(rsmt.RsmtError) as e:
                other.character(retarget=rt)
            assert "another model" in e.value.message
    with pytest.raises(rsmt.RsmtError) as e:
        rt.to_rig(np.zeros(model.pose_floats))
    assert e.value.name == "NULL_HANDLE"


def test_bake_onto_a_rig_bvh_matches_the_model_bake(tmp_path, model):
    """samples/python/bake.py --rig: a UE-Mannequin-named rig BVH 1.2 times the model's size,
    with a finger the model lacks, gets the model bake's joint positions times 1.2 (1 mm)."""
    import importlib.util
    import subprocess
    import sys

    bvh = pytest.importorskip("rsmt_train.bvh", reason="rsmt_train (training/) is not installed")
    spec = importlib.util.spec_from_file_location("bake", ROOT / "samples/python/bake.py")
    bake = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bake)
    ue = {"Hips": "pelvis", "LeftHip": "thigh_l", "LeftKnee": "calf_l", "LeftAnkle": "foot_l",
          "LeftToe": "ball_l", "RightHip": "thigh_r", "RightKnee": "calf_r", "RightAnkle": "foot_r",
          "RightToe": "ball_r", "Chest": "spine_01", "Chest2": "spine_02", "Chest3": "spine_03",
          "Chest4": "spine_04", "Neck": "neck_01", "Head": "head", "LeftCollar": "clavicle_l",
          "LeftShoulder": "upperarm_l", "LeftElbow": "lowerarm_l", "LeftWrist": "hand_l",
          "RightCollar": "clavicle_r", "RightShoulder": "upperarm_r", "RightElbow": "lowerarm_r",
          "RightWrist": "hand_r"}
    names = [ue[n] for n in model.joint_names] + ["index_01_l"]
    parents = [int(p) for p in model.parents] + [model.joint_names.index("LeftWrist")]
    offsets = np.asarray(model.manifest["skeleton"]["offsets"]) * 120.0
    offsets = np.vstack([offsets, [[8.0, 0.0, 0.0]]])
    rig = tmp_path / "rig.bvh"
    bake.write_bvh_small(rig, names, parents, offsets, np.zeros((1, 3)),
                         np.tile([0.0, 0.0, 0.0, 1.0], (1, len(names), 1)), 30.0)
    rig.write_text(rig.read_text().replace("OFFSET 0 0 0", f"OFFSET 0 {offsets[0][1]:.6f} 0", 1))

    def run(*extra):
        r = subprocess.run([sys.executable, str(ROOT / "samples/python/bake.py"), "--bundle", str(TINY),
                            "--seconds", "2.0", "--seed", "3", *extra], capture_output=True, text=True)
        assert r.returncode == 0, r.stdout + r.stderr
        return r.stdout

    run("--out", str(tmp_path / "model.bvh"))
    msg = run("--out", str(tmp_path / "rig_out.bvh"), "--rig", str(rig), "--distance", "2.4")
    assert f"{len(names) - 1} of {len(names)} bones matched, scale 1.200" in msg, msg
    a, b = bvh.read_bvh(tmp_path / "model.bvh"), bvh.read_bvh(tmp_path / "rig_out.bvh")
    pa, _ = a.fk()
    pb, _ = b.fk()
    assert len(pa) == len(pb) > 30
    ia = [a.index(n) for n in model.joint_names]
    ib = [b.index(ue[n]) for n in model.joint_names]
    err = np.abs(pb[:, ib] / 1.2 - pa[:, ia]).max()
    assert err < 0.1, f"{err} cm"
    assert np.abs(pa[-1, 0] - pa[0, 0]).max() > 20  # it moved (the tiny random model does not walk 2 m)
    # a bad rig file or pair is a clear error
    r = subprocess.run([sys.executable, str(ROOT / "samples/python/bake.py"), "--bundle", str(TINY),
                        "--out", str(tmp_path / "x.bvh"), "--rig", str(rig), "--pair", "Nope=pelvis"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Nope" in r.stderr
