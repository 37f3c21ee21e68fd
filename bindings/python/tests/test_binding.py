"""The Python binding over the C API: loading, a transition reaching ARRIVED, batch = single,
errors with messages, save/restore, conventions, and a noise-free roll-out of the golden
scenario against the Python reference (rsmt_train.rollout) run here.

Run from the repository root after `cargo build`: `.venv/bin/python -m pytest bindings/python/tests`.
"""
import math
from pathlib import Path

import numpy as np
import pytest

import rsmt

ROOT = Path(__file__).resolve().parents[3]
FIXTURES = ROOT / "tests" / "fixtures"
TINY = FIXTURES / "tiny.rsmt"


def planned_frames(model, seconds):
    raw = math.floor(seconds * model.fps + 0.5)
    return min(max(raw, model.info.min_duration_frames), model.info.max_duration_frames)


def test_model_queries(model):
    i = model.info
    assert i.pose_floats == 10 + 4 * i.joint_count == model.pose_floats
    assert model.fps == 30.0
    names = model.joint_names
    assert len(names) == i.joint_count and names[0] == "Hips"
    assert model.styles == ["neutral"] and model.starts == ["walk"]
    assert model.parents[0] == -1 and all(0 <= p < j for j, p in enumerate(model.parents) if j)
    assert model.licence and model.name == "tiny-random"
    assert model.manifest["skeleton"]["joints"] == names
    assert rsmt.version().startswith("0.")
    with rsmt.Model.from_bytes(TINY.read_bytes()) as m2:
        assert m2.joint_names == names
    with rsmt.Model.default() as d:
        assert d.pose_floats > 10


def test_compact_weights_load_and_stay_near_f32(model):
    assert model.info.weights == "f32"
    with pytest.raises(ValueError, match="weights"):
        rsmt.Model.load(TINY, weights="f8")
    for weights in ("f16", "bf16"):
        with rsmt.Model.from_bytes(TINY.read_bytes(), weights=weights) as m:
            assert m.info.weights == weights
            poses = []
            for mm in (model, m):
                with mm.character(start="walk", seed=5) as ch:
                    pose, _ = ch.step()
                    target = pose.copy()
                    target[2] += 1.0
                    ch.set_target(target, seconds=0.8)
                    poses.append(np.stack([ch.step()[0] for _ in range(20)]))
            d = np.abs(poses[0] - poses[1]).max()
            # Near (the tiny model's random weights amplify rounding), and not the same bits.
            assert 0 < d < 0.1, (weights, d)
    with rsmt.Model.default(weights="f16") as d:
        assert d.info.weights == "f16"


def test_a_transition_reaches_arrived_after_the_planned_frames(model):
    with model.character(start="walk", seed=3) as ch:
        pose, flags = ch.step()
        assert flags == rsmt.FLAG_HOLDING
        target = pose.copy()
        target[2] += 1.5
        ch.set_target(target, seconds=1.2, root_velocity=(0.0, 0.0, 1.0))
        L = planned_frames(model, 1.2)
        assert ch.frames_left == L
        for k in range(L):
            pose, flags = ch.step()
            assert np.isfinite(pose).all()
            assert flags == (rsmt.FLAG_ARRIVED if k == L - 1 else rsmt.FLAG_IN_TRANSITION), k
        assert ch.frames_left == 0
        held, flags = ch.step()
        assert flags == rsmt.FLAG_HOLDING and np.array_equal(held, pose)
        dp, dr = ch.root_motion()
        assert np.all(dp == 0) and np.allclose(dr, [0, 0, 0, 1])
        # Clamped, and advance.
        ch.set_target(pose, seconds=0.01)
        _, flags = ch.advance(1 / 30)
        assert flags & rsmt.FLAG_CLAMPED


def test_batch_equals_single(model):
    convs = ["native", "unity", "unreal", "godot"]
    single = [model.character(seed=s, convention=convs[s]) for s in range(4)]
    batch = [model.character(seed=s, convention=convs[s]) for s in range(4)]
    for s in range(3):
        cur, _ = single[s].step()
        batch[s].step()
        t = cur.copy()
        if convs[s] == "unreal":
            t[0] += 120.0
        else:
            t[2] += 1.2
        single[s].set_target(t, seconds=0.5 + 0.3 * s)
        batch[s].set_target(t, seconds=0.5 + 0.3 * s)
    single[3].step()
    batch[3].step()
    worst = 0.0
    for _ in range(40):
        poses, flags = rsmt.step_batch(batch)
        for s, ch in enumerate(single):
            p, f = ch.step()
            assert f == flags[s]
            d = np.abs(p - poses[s])
            if convs[s] == "unreal":
                d[[0, 1, 2, 7, 8, 9]] /= 100.0
            worst = max(worst, float(d.max()))
    assert worst <= 1e-5, worst
    for c in single + batch:
        c.close()


def test_advance_batch_equals_advance_one_by_one(model):
    single = [model.character(seed=s, convention="unity") for s in range(3)]
    batch = [model.character(seed=s, convention="unity") for s in range(3)]
    for s in range(2):  # the third holds
        t = single[s].pose()
        t[2] += 1.0 + 0.5 * s
        single[s].set_target(t, seconds=0.6 + 0.3 * s)
        batch[s].set_target(t, seconds=0.6 + 0.3 * s)
    dts = [1 / 60, 0.1, 0.0, 1 / 144, 0.05]
    worst, arrived = 0.0, 0
    for frame in range(60):
        dt = dts[frame % len(dts)]
        poses, flags = rsmt.advance_batch(batch, dt)
        for s, ch in enumerate(single):
            p, f = ch.advance(dt)
            assert f == flags[s], (frame, s)
            worst = max(worst, float(np.abs(p - poses[s]).max()))
            arrived += bool(f & rsmt.FLAG_ARRIVED)
    assert worst <= 1e-5, worst
    assert arrived == 2
    with pytest.raises(rsmt.RsmtError) as e:
        rsmt.advance_batch(batch, float("nan"))
    assert e.value.name == "NOT_FINITE"
    with pytest.raises(rsmt.RsmtError) as e:
        rsmt.advance_batch(batch, -1.0)
    assert e.value.name == "INVALID_ARGUMENT"
    for c in single + batch:
        c.close()


def test_errors_raise_with_the_library_message(model):
    with pytest.raises(rsmt.RsmtError) as e:
        model.builtin_style("no-such-style")
    assert e.value.name == "INVALID_ARGUMENT" and e.value.status == 101
    assert "no-such-style" in e.value.message and "neutral" in e.value.message
    with pytest.raises(rsmt.RsmtError) as e:
        rsmt.Model.load(FIXTURES / "missing.rsmt")
    assert e.value.name == "IO" and "missing.rsmt" in e.value.message
    ch = model.character(seed=1)
    pose, _ = ch.step()
    blob = ch.save()
    with pytest.raises(rsmt.RsmtError) as e:
        ch.push_frame(pose[:-1])
    assert e.value.name == "WRONG_SIZE" and "floats" in e.value.message
    bad = pose.copy()
    bad[5] = np.nan
    with pytest.raises(rsmt.RsmtError) as e:
        ch.set_target(bad, seconds=1.0)
    assert e.value.name == "NOT_FINITE"
    with pytest.raises(rsmt.RsmtError) as e:
        ch.set_target(pose, seconds=0.0)
    assert e.value.name == "INVALID_ARGUMENT" and "positive" in e.value.message
    with pytest.raises(rsmt.RsmtError) as e:
        ch.set_target(pose, seconds=1.0, target_prev=pose, root_velocity=(0, 0, 1))
    assert e.value.name == "INVALID_ARGUMENT"
    with pytest.raises(rsmt.RsmtError) as e:
        ch.set_phase(np.zeros(3))
    assert e.value.name == "WRONG_SIZE"
    with pytest.raises(rsmt.RsmtError) as e:
        ch.restore(blob[:-3])
    assert e.value.name == "INVALID_ARGUMENT"
    with pytest.raises(rsmt.RsmtError) as e:
        model.character(start="fly")
    assert "fly" in e.value.message and "walk" in e.value.message
    with pytest.raises(rsmt.RsmtError) as e:
        model.character(history=np.zeros((5, model.pose_floats)))
    assert e.value.name == "WRONG_SIZE"
    with pytest.raises(ValueError):
        model.character(convention="blender")
    assert ch.save() == blob, "failed calls changed the character"
    # A partial batch: the closed character fails alone.
    other = model.character(seed=2)
    gone = model.character(seed=3)
    raw = gone.handle
    gone.close()
    gone._h = raw  # a stale handle, as C would hold it
    with pytest.raises(rsmt.RsmtError) as e:
        rsmt.step_batch([ch, gone, other])
    assert e.value.name == "PARTIAL"
    assert list(e.value.statuses) == [0, rsmt.STATUS["STALE_HANDLE"], 0]
    assert e.value.flags[1] == 0 and e.value.flags[0] == rsmt.FLAG_HOLDING
    gone._h = 0
    with pytest.raises(rsmt.RsmtError) as e:
        gone.step()
    assert e.value.name == "NULL_HANDLE"
    ch.close()
    other.close()


def test_save_restore_and_styles(model):
    a = model.character(seed=5)
    pose, _ = a.step()
    t = pose.copy()
    t[2] += 1.0
    a.set_target(t, seconds=1.0)
    clip = np.stack([a.step()[0] for _ in range(20)])
    blob = a.save()
    rest = [a.step() for _ in range(15)]
    b = model.character(seed=99)
    b.restore(blob)
    for p, f in rest:
        q, g = b.step()
        assert g == f and np.array_equal(p, q)
    style = model.create_style(clip)
    b.set_style(style)
    style.close()
    b.set_style_clip(clip, fps=60.0)
    b.set_style(model.builtin_style("neutral"))
    b.step()
    a.close()
    b.close()


def test_conventions_round_trip(model):
    native = model.character(seed=4)
    pose, _ = native.step()
    for conv in ["unity", "unreal", "godot"]:
        ch = model.character(seed=4, convention=conv)
        p, _ = ch.step()
        ch.push_frame(p)
        q, f = ch.step()
        assert f == rsmt.FLAG_HOLDING
        assert np.allclose(p, q, atol=1e-3 if conv == "unreal" else 1e-6)
        if conv == "unreal":
            assert abs(p[2] - 100 * pose[1]) < 1e-3 and abs(p[0] - 100 * pose[2]) < 1e-3
        if conv == "unity":
            assert abs(p[0] + pose[0]) < 1e-6
        ch.close()
    native.close()


def _compare_poses(got, exp, n):
    """bundle.md section 7: |got - exp| <= 1e-4 + 1e-4 |exp|, quaternions up to sign."""
    got = np.asarray(got, np.float64).reshape(-1, n)
    exp = np.asarray(exp, np.float64).reshape(-1, n)
    assert got.shape == exp.shape
    worst = 0.0
    for g, e in zip(got, exp):
        g = g.copy()
        for o in [3] + list(range(10, n, 4)):
            if np.dot(g[o:o + 4], e[o:o + 4]) < 0:
                g[o:o + 4] *= -1
        err = np.abs(g - e)
        assert np.all(err <= 1e-4 + 1e-4 * np.abs(e)), f"max excess {np.max(err - 1e-4 - 1e-4 * np.abs(e))}"
        worst = max(worst, float(err.max()))
    return worst


def test_golden_plain_noise_free_matches_the_python_reference(model):
    """The C API has no noise override, so the golden scenario runs with noise_scale 0 through the
    binding and against a fresh reference roll-out with eps = 0."""
    rollout = pytest.importorskip("rsmt_train.rollout", reason="rsmt_train (training/) is not installed")
    pytest.importorskip("onnxruntime")
    from safetensors.numpy import load_file
    from safetensors import safe_open
    import json
    from rsmt_train.bundle import read_bundle

    path = FIXTURES / "golden_plain.safetensors"
    with safe_open(str(path), "np") as f:
        g = json.loads(f.metadata()["rsmt.golden"])
    tensors = load_file(str(path))
    bundle = read_bundle(TINY)
    runner = rollout.OrtRunner(bundle)
    # The reference itself reproduces the golden file (with its noise) in this environment.
    ref_noisy = rollout.run_ops(runner, bundle, g["ops"], tensors, g["style"])
    _compare_poses(ref_noisy["expect"], tensors["expect"], model.pose_floats)

    quiet = dict(tensors)
    quiet["noise"] = np.zeros_like(tensors["noise"])
    ref = rollout.run_ops(runner, bundle, g["ops"], quiet, g["style"])

    ops = g["ops"]
    assert ops[0]["op"] == "create"
    got = {}
    with model.character(start=ops[0]["start"], seed=0, noise_scale=0.0,
                         style=model.builtin_style(g["style"])) as ch:
        for op in ops[1:]:
            if op["op"] == "set_phase":
                ch.set_phase(tensors[op["phase"]])
            elif op["op"] == "set_target":
                ch.set_target(tensors[op["target"]], seconds=op["seconds"], target_prev=tensors[op["target_prev"]])
            elif op["op"] == "push":
                ch.push_frame(tensors[op["poses"]])
            elif op["op"] == "step":
                got[op["expect"]] = np.stack([ch.step()[0] for _ in range(op["frames"])])
    worst = _compare_poses(got["expect"], ref["expect"], model.pose_floats)
    moved = np.ptp(got["expect"][:, 2])
    assert moved > 0.05, "the roll-out should move"
    # The noise matters: the noise-free roll-out is not the noisy golden one.
    assert not np.allclose(got["expect"], tensors["expect"], atol=1e-3)
    print(f"binding vs reference, noise-free golden_plain: max |err| {worst:.3e}")


def test_bake_sample_writes_bvh(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "walk.bvh"
    r = subprocess.run([sys.executable, str(ROOT / "samples/python/bake.py"), "--bundle", str(TINY),
                        "--style", "neutral", "--seconds", "1.0", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    text = out.read_text()
    assert text.startswith("HIERARCHY") and "MOTION" in text and "Frames:" in text
    r = subprocess.run([sys.executable, str(ROOT / "samples/python/bake.py"), "--bundle", str(TINY),
                        "--style", "nope", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode != 0 and "neutral" in r.stderr


def test_baked_bvh_reproduces_the_poses_with_either_writer(tmp_path, model):
    """The sample's BVH (rsmt_train's writer and its own fallback) read back with
    rsmt_train.bvh gives the joint positions of the poses' forward kinematics."""
    import importlib.util

    bvh = pytest.importorskip("rsmt_train.bvh", reason="rsmt_train (training/) is not installed")
    from rsmt_train import features as ft
    from rsmt_train.rollout import ModelInfo

    spec = importlib.util.spec_from_file_location("bake", ROOT / "samples/python/bake.py")
    bake = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bake)
    with model.character(seed=2) as ch:
        pose, _ = ch.step()
        t = pose.copy()
        t[0] += 0.5
        t[2] += 1.0
        ch.set_target(t, seconds=0.7)
        poses = np.stack([pose] + [ch.step()[0] for _ in range(25)]).astype(np.float64)
    info = ModelInfo(model.manifest)
    want, _ = ft.pose_to_global(poses, info.skel, 100.0)  # (T, J, 3), cm
    names, parents = model.joint_names, [int(p) for p in model.parents]
    offsets = np.asarray(model.manifest["skeleton"]["offsets"]) * 100.0
    hip, local = bake.poses_to_bvh_channels(poses, len(names))
    for writer, path in [(bvh.write_bvh, tmp_path / "a.bvh"), (bake.write_bvh_small, tmp_path / "b.bvh")]:
        writer(path, names, parents, offsets, hip * 100.0, local, model.fps)
        d = bvh.read_bvh(path)
        gpos, _ = d.fk()
        idx = [d.index(n) for n in names]
        err = np.abs(gpos[:, idx] - want).max()
        assert err < 1e-2, f"{writer.__name__}: joint positions differ by {err} cm"
