"""The evaluator: windows, conditions, baselines, data loading, the report, the classifier file,
and end-to-end runs on the fixture bundle over a synthetic 100STYLE-layout data dir (no torch)."""
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from rsmt_train import features as ft
from rsmt_train import geometry as g
from rsmt_train import metrics as mt
from rsmt_train.bvh import write_motion_bvh
from rsmt_train.evaluation import data as ed
from rsmt_train.evaluation import methods as em
from rsmt_train.evaluation import protocol as ep
from rsmt_train.evaluation import scoring as es
from rsmt_train.evaluation.suite import EvalConfig, evaluate
from rsmt_train.preprocess import prepare_motions
from rsmt_train.skeleton import Motion, xsens23
from rsmt_train.synthetic import synthetic_walk

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "tests" / "fixtures" / "tiny.rsmt"


# --- helpers ----------------------------------------------------------------------------------------

def make_style100_dir(root: Path, styles=(("Neutral", 1.0), ("Angry", 1.6)), contents=("FW", "FR", "BW", "SW"),
                      frames=240, corrupt=None):
    """A 100STYLE-layout data dir of synthetic walks (60 fps BVH) on the xsens23 skeleton; the hips
    sit 4 cm lower than the synthetic walk's so that the toes touch the ground (foot skate counts)."""
    sk = xsens23()
    for k, (st, sp) in enumerate(styles):
        d = root / "100STYLE" / st
        d.mkdir(parents=True, exist_ok=True)
        for i, c in enumerate(contents):
            m = synthetic_walk(sk, frames, fps=60.0, speed_cm_s=100 * sp + 10 * i,
                               cadence_hz=0.8 + 0.15 * k + 0.05 * i, turn_deg_s=10.0 * (i - 1), phase0=0.4 * i)
            m.hip_pos[:, 1] -= 4.0
            write_motion_bvh(d / f"{st}_{c}.bvh", m)
    if corrupt:
        p = root / "100STYLE" / corrupt
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition\nMOTION\nFrames: x\n")
    return root


def linear_take(skel, T, seed, style):
    """Hips moving on a straight line and every local rotation turning at a constant rate about a
    fixed axis: exactly what linear interpolation / slerp reproduces."""
    rng = np.random.default_rng(seed)
    t = np.arange(T, dtype=np.float64)
    hip = np.array([10.0, 90.0, -30.0]) + t[:, None] * np.array([1.2, 0.05, 2.5])
    J = skel.num_joints
    axes = g.normalize(rng.normal(size=(J, 3)))
    a0 = rng.uniform(-0.5, 0.5, J)
    w = rng.uniform(-0.01, 0.01, J)
    local = g.quat_from_axis_angle(axes[None], a0[None] + w[None] * t[:, None])
    return Motion(skel, hip, local, 30.0, name=f"{style}-{seed}", style=style, content="walk",
                  meta={"take": str(seed), "source": f"{style}/{seed}.bvh"})


def eval_data_from_motions(motions, skel):
    prep = prepare_motions(motions, augment=False, val_fraction=0.5)
    return ed.EvalData(prep, skel, 100.0)


def fake_classifier(path: Path, skel, classes=("neutral", "other"), emb=6, seed=0):
    """A hand-built ONNX classifier (mean over time, linear, ReLU, linear, softmax) and its JSON, so
    the style path of the evaluator runs without torch."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    C = 12 * (skel.num_joints - 1)
    from rsmt_train.style_classifier import CLIP_FRAMES

    W = CLIP_FRAMES - 1
    rng = np.random.default_rng(seed)
    w1 = rng.normal(0, 0.3, (C, emb)).astype(np.float32)
    w2 = rng.normal(0, 1.0, (emb, len(classes))).astype(np.float32)
    nodes = [
        helper.make_node("ReduceMean", ["features", "axes"], ["pooled"], keepdims=0),
        helper.make_node("MatMul", ["pooled", "w1"], ["h"]),
        helper.make_node("Relu", ["h"], ["embedding"]),
        helper.make_node("MatMul", ["embedding", "w2"], ["logits"]),
        helper.make_node("Softmax", ["logits"], ["probs"], axis=-1),
    ]
    graph = helper.make_graph(
        nodes, "fake_classifier",
        [helper.make_tensor_value_info("features", TensorProto.FLOAT, ["batch", C, W])],
        [helper.make_tensor_value_info("embedding", TensorProto.FLOAT, ["batch", emb]),
         helper.make_tensor_value_info("probs", TensorProto.FLOAT, ["batch", len(classes)])],
        [numpy_helper.from_array(np.array([2], np.int64), "axes"), numpy_helper.from_array(w1, "w1"),
         numpy_helper.from_array(w2, "w2")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 9
    onnx.save(model, str(path))
    meta = {"format": 1, "classes": list(classes), "joints": list(skel.names), "clip_frames": W + 1,
            "embedding_dim": emb, "normalisation": {"mean": [0.0] * C, "std": [10.0] * C},
            "accuracy": 0.5, "chance_level": 0.5, "chance_uniform": 0.5, "val_clips": 0, "training": {}}
    path.with_suffix(".json").write_text(json.dumps(meta))
    return path


# --- conditions and windows ------------------------------------------------------------------------------

def test_conditions_and_their_frame_counts():
    names = [c.name for c in ep.CONDITIONS]
    assert names == ["gap10", "gap20", "gap40", "gap40_dt0.5", "gap40_dt2", "gap40_d2", "gap40_d-1"]
    by = ep.CONDITION_BY_NAME
    # L generated frames, the last on the target (docs/evaluation.md: target index 10 + L - 1)
    assert by["gap10"].frames() == 10 and by["gap40"].frames() == 40 and by["gap40"].window_frames == 50
    assert by["gap40_dt0.5"].frames(10, 80) == 20
    assert by["gap40_dt2"].frames(10, 80) == 80
    assert not by["gap40_dt2"].has_gt and not by["gap40_d-1"].has_gt and by["gap20"].has_gt
    assert ep.metric_set(by["gap40_d2"], "rsmt") == ("l2p_last", "hip_last_cm", "foot_skate")
    assert ep.metric_set(by["gap40_dt2"], "gt") == ()
    assert "diversity" in ep.metric_set(by["gap10"], "rsmt") and "fmd" not in ep.metric_set(by["gap10"], "rsmt")
    assert {"fmd", "style_acc"} <= set(ep.metric_set(by["gap40"], "interp"))
    assert set(ep.METRICS) >= {m for c in ep.CONDITIONS for meth in ep.METHODS for m in ep.metric_set(c, meth)}


def test_interp_on_linear_motion_has_zero_error():
    skel = xsens23()
    data = eval_data_from_motions([linear_take(skel, 70, s, "neutral") for s in range(4)], skel)
    std = np.full((skel.num_pos_joints, 3), 5.0)
    for cond in (ep.CONDITION_BY_NAME["gap10"], ep.CONDITION_BY_NAME["gap40"]):
        w = ed.make_windows(data, cond.gap, "val")
        assert len(w) >= 1
        clips = ed.assign_style_clips(data, w, ed.style_clip_pool(data), "val")
        cd = ed.build_condition(data, cond, w, clips, cond.frames())
        gp, gr = em.interp_method(cd, skel)
        assert gp.shape == cd.gt_gpos.shape
        t = es.Measure(cd, skel, std)(gp, gr)
        # zero up to the float32 storage of the prepared takes (1e-4 here is 5e-4 cm)
        assert np.max(t["l2p_frames"]) < 1e-4
        assert np.max(t["last"]) < 1e-4 and np.max(t["hip_last"]) < 1e-3
        assert mt.npss_reduce(t["npss_emd"], t["npss_w"]) < 1e-6
        # and hold is not: the motion moves
        hp, hr = em.hold_method(cd, skel)
        assert np.mean(es.Measure(cd, skel, std)(hp, hr)["l2p_frames"]) > 0.5


def test_the_spatial_control_moves_the_target_and_its_previous_frame():
    skel = xsens23()
    data = eval_data_from_motions([linear_take(skel, 70, s, "neutral") for s in range(4)], skel)
    w = ed.make_windows(data, 40, "val")
    clips = ed.assign_style_clips(data, w, ed.style_clip_pool(data), "val")
    base = ed.build_condition(data, ep.CONDITION_BY_NAME["gap40"], w, clips, 40)
    for name, d in (("gap40_d2", 2.0), ("gap40_d-1", -1.0)):
        cd = ed.build_condition(data, ep.CONDITION_BY_NAME[name], w, clips, 41)
        a = data.take(w.take[0])
        s = int(w.start[0])
        h10, hT = a.hip[s + 10], a.hip[s + 49]
        want = h10 + d * (hT - h10)
        assert np.allclose(cd.target_hip[0, [0, 2]], want[[0, 2]], atol=1e-6)
        assert cd.target_hip[0, 1] == pytest.approx(hT[1])
        shift = cd.target_hip[0] - base.target_hip[0]
        for pose, ref in ((cd.target[0], base.target[0]), (cd.target_prev[0], base.target_prev[0])):
            gp, _ = ft.pose_to_global(pose, skel, 100.0)
            gr, _ = ft.pose_to_global(ref, skel, 100.0)
            assert np.allclose(gp - gr, shift, atol=1e-6), "the whole pose moves, and the frame before it"
        assert cd.gt_gpos is None


def test_style_clips_come_from_other_takes_of_the_same_style_and_are_reproducible():
    skel = xsens23()
    motions = [linear_take(skel, 70, s, st) for s, st in enumerate(["neutral"] * 4 + ["angry"] * 4)]
    data = eval_data_from_motions(motions, skel)
    w = ed.make_windows(data, 10, "val")
    pool = ed.style_clip_pool(data)
    a = ed.assign_style_clips(data, w, pool, "val", seed=0)
    assert a == ed.assign_style_clips(data, w, pool, "val", seed=0)
    for (t, s0, n), wt, st in zip(a, w.take, w.style):
        assert data.style_of(t) == st
        assert data.prep.take_origin[t] != data.prep.take_origin[wt]
        assert n == min(120, int(data.prep.take_length[t]))


# --- data loading -------------------------------------------------------------------------------------------

def test_a_corrupt_bvh_is_skipped_with_a_warning_naming_it_and_nothing_else_is_lost(tmp_path):
    d = make_style100_dir(tmp_path / "data", contents=("FW", "FR", "BW"), frames=120,
                          corrupt="Neutral/Neutral_ID.bvh")
    cache = tmp_path / "cache"
    with pytest.warns(UserWarning, match="Neutral_ID.bvh"):
        data = ed.load_eval_data("100style", d, cache)
    orig = data.prep.take_augment == ""
    assert int(orig.sum()) == 6
    assert sorted(set(data.prep.take_source[orig])) == sorted(
        f"100STYLE/{s}/{s}_{c}.bvh" for s in ("Neutral", "Angry") for c in ("FW", "FR", "BW"))
    assert data.skipped == ["100STYLE/Neutral/Neutral_ID.bvh"]
    with pytest.warns(UserWarning, match="Neutral_ID.bvh"):  # also when the cache answers
        again = ed.load_eval_data("100style", d, cache)
    assert again.prep.num_takes == data.prep.num_takes


def test_a_data_skeleton_other_than_the_bundles_is_refused(tmp_path):
    from rsmt_train.skeleton import Skeleton

    d = make_style100_dir(tmp_path / "data", styles=(("Neutral", 1.0),), contents=("FW", "FR"), frames=80)
    sk = xsens23()
    other = Skeleton(tuple(n + "_x" for n in sk.names), sk.parents, sk.offsets, sk.pos_joints, sk.foot_joints,
                     sk.mirror, sk.facing, sk.ik_joints)
    with pytest.raises(SystemExit, match="skeleton"):
        ed.load_eval_data("100style", d, tmp_path / "cache", other)


# --- the shipped classifier ----------------------------------------------------------------------------------

def test_the_shipped_style_classifier_file():
    from rsmt_train.style_classifier import DEFAULT_ONNX, StyleClassifier

    if not DEFAULT_ONNX.exists():
        pytest.skip(f"{DEFAULT_ONNX} is not built yet (python -m rsmt_train.style_classifier)")
    assert DEFAULT_ONNX.stat().st_size < 2_000_000
    meta = json.loads(DEFAULT_ONNX.with_suffix(".json").read_text())
    for k in ("classes", "joints", "normalisation", "accuracy", "chance_level", "training", "clip_frames"):
        assert k in meta
    assert "-m rsmt_train.style_classifier" in meta["training"]["command"]
    assert meta["accuracy"] > meta["chance_level"] >= meta["chance_uniform"]
    clf = StyleClassifier(DEFAULT_ONNX)
    C = len(meta["normalisation"]["mean"])
    emb, probs = clf.run(np.random.default_rng(0).normal(size=(3, C, meta["input"]["shape"][2])))
    assert probs.shape == (3, len(clf.classes)) and np.allclose(probs.sum(-1), 1, atol=1e-5)
    assert emb.shape == (3, meta["embedding_dim"])
    assert not clf.applies_to(xsens23()) or meta["joints"] == list(xsens23().names)


# --- end to end ---------------------------------------------------------------------------------------------

def _check_report(r, out):
    assert set(r) >= {"conditions", "by_group", "windows", "data", "seen_styles", "unseen_styles"}
    assert set(r["conditions"]) == {c.name for c in ep.CONDITIONS}
    assert set(r["by_group"]) == {"seen", "unseen"}
    for tab in (r["conditions"], r["by_group"]["seen"]["conditions"], r["by_group"]["unseen"]["conditions"]):
        for cond, methods in tab.items():
            assert cond in ep.CONDITION_BY_NAME
            assert set(methods) <= set(ep.METHODS)
            for m, vals in methods.items():
                assert set(vals) <= set(ep.metric_set(ep.CONDITION_BY_NAME[cond], m)), (cond, m, vals)
    g40 = r["conditions"]["gap40"]
    assert {"rsmt", "rsmt_gtphase", "interp", "hold", "gt"} == set(g40)
    assert {"l2p", "l2p_last", "hip_last_cm", "npss", "foot_skate", "diversity"} <= set(g40["rsmt"])
    assert "gt" not in r["conditions"]["gap40_dt2"] and "gt" not in r["conditions"]["gap40_d-1"]
    assert set(r["conditions"]["gap40_d2"]["rsmt"]) == {"l2p_last", "hip_last_cm", "foot_skate"}
    assert r["conditions"]["gap40"]["interp"]["l2p_last"] < 1e-4  # interp ends on the target
    assert r["conditions"]["gap40"]["gt"]["foot_skate"] is not None
    assert r["seen_styles"] == ["neutral"] and r["unseen_styles"] == ["angry"]
    assert r["data"]["styles"] == ["angry", "neutral"] and len(r["data"]["fingerprint"]) == 64
    assert all(isinstance(v, int) and v > 0 for v in r["windows"].values())
    assert "gap40" in r["by_group"]["seen"]["conditions"] and "gap40" in r["by_group"]["unseen"]["conditions"]
    text = (out / "report.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in report.json"))
    md = (out / "report.md").read_text()
    assert "Quality targets" in md and "| rsmt |" in md
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return
    assert (out / "l2p_per_frame.png").exists() and (out / "foot_skate.png").exists()


@pytest.fixture(scope="module")
def synthetic_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    return make_style100_dir(root / "data"), root / "cache"


def test_end_to_end_with_the_reference_loop(synthetic_data, tmp_path):
    data_dir, cache = synthetic_data
    clf = fake_classifier(tmp_path / "clf.onnx", xsens23())
    r = evaluate(EvalConfig(TINY, data_dir, "100style", tmp_path / "out", cache, backend="reference",
                            diversity_seeds=2, max_windows=3, classifier=str(clf), progress=False))
    _check_report(r, tmp_path / "out")
    g40 = r["conditions"]["gap40"]
    # the classifier knows neutral, not angry: style_acc over neutral only, fmd for both
    assert "style_acc" in g40["rsmt"] and "fmd" in g40["rsmt"] and "style_acc" in g40["gt"]
    assert "style_acc" not in r["by_group"]["unseen"]["conditions"]["gap40"]["rsmt"]
    assert "fmd" in r["by_group"]["unseen"]["conditions"]["gap40"]["rsmt"]
    assert r["classifier"]["classes"] == ["neutral", "other"]


def test_end_to_end_on_the_rust_runtime(synthetic_data, tmp_path):
    ok, why = em.binding_available()
    if not ok:
        pytest.skip(f"the rsmt Python binding / library is not available yet: {why}")
    data_dir, cache = synthetic_data
    r = evaluate(EvalConfig(TINY, data_dir, "100style", tmp_path / "out", cache, backend="rsmt", diversity_seeds=3,
                            max_windows=3, classifier="none", progress=False))
    _check_report(r, tmp_path / "out")
    assert r["backend"] == "rsmt"
    # noise-free transitions: the runtime equals the Python reference loop
    ref = evaluate(EvalConfig(TINY, data_dir, "100style", tmp_path / "ref", cache, backend="reference",
                              diversity_seeds=0, max_windows=3, classifier="none", conditions=("gap40", "gap40_d2"),
                              progress=False))
    for cond in ("gap40", "gap40_d2"):
        for m in ("rsmt", "rsmt_gtphase"):
            for k, v in ref["conditions"][cond][m].items():
                got = r["conditions"][cond][m][k]
                # foot_skate counts contacts (w > 0): a 1e-5 difference near the threshold changes the count
                rel = 1e-2 if k == "foot_skate" else 1e-3
                assert got == pytest.approx(v, rel=rel, abs=1e-4), (cond, m, k)


def _jobs(b):
    from rsmt_train.goldens import moved

    start = b.starts["walk"]
    P2 = 2 * b.manifest["dims"]["phase"]
    jobs = [em.Job(start[-10:], moved(start[-1], 0.2 * k, 1.5, 10 * k), moved(start[-2], 0.2 * k, 1.5, 10 * k),
                   frames=f, style="walk") for k, f in enumerate((11, 41, 41, 80))]
    jobs.append(em.Job(start[-10:], jobs[1].target, jobs[1].target_prev, 41, "walk", phase=np.linspace(-3, 3, P2)))
    jobs.append(em.Job(start[-10:], jobs[1].target, jobs[1].target_prev, 41, "walk", seed=5, noise_scale=1.0))
    return jobs, {"walk": start}


def test_the_batched_reference_loop_equals_the_reference_character():
    from rsmt_train.bundle import read_bundle
    from rsmt_train.rollout import ModelInfo, OrtRunner, ReferenceCharacter, encode_style

    b = read_bundle(TINY)
    info = ModelInfo(b.manifest)
    runner = OrtRunner(b)
    jobs, clips = _jobs(b)
    got = em.run_rsmt(TINY, jobs, clips, info.fps, batch=2, backend="reference", progress=False)
    style = encode_style(runner, info, clips["walk"])
    for j, a in zip(jobs, got):
        ch = ReferenceCharacter(runner, info, j.history, style)
        if j.phase is not None:
            ch.set_phase(j.phase)
        eps = np.random.default_rng(j.seed).normal(0.0, info.noise["std"] * j.noise_scale, 2 * info.dims["enc"])
        ch.set_target(j.target, j.target_prev, j.frames / info.fps, eps)
        want = np.stack([ch.step()[0] for _ in range(j.frames)])
        assert a.shape == want.shape
        assert np.max(np.abs(a - want)) < 1e-5
        assert np.ptp(want[:, 0:3], axis=0).max() > 0.05


def test_run_rsmt_matches_the_reference_transition_by_transition():
    ok, why = em.binding_available()
    if not ok:
        pytest.skip(f"the rsmt Python binding / library is not available yet: {why}")
    from rsmt_train.bundle import read_bundle

    b = read_bundle(TINY)
    jobs, clips = _jobs(b)
    jobs = jobs[:-1]  # noise-free: the runtime's RNG is its own
    got = em.run_rsmt(TINY, jobs, clips, 30.0, batch=2, backend="rsmt", progress=False)
    want = em.run_rsmt(TINY, jobs, clips, 30.0, backend="reference", progress=False)
    for a, w in zip(got, want):
        assert a.shape == w.shape
        assert np.max(np.abs(a - w)) < 2e-4  # f32 tract against f32 onnxruntime over up to 80 frames


@pytest.mark.train
def test_the_style_classifier_trains_exports_and_runs_in_onnxruntime(tmp_path):
    pytest.importorskip("torch")
    import torch

    from rsmt_train.style_classifier import StyleClassifier, train_classifier

    torch.set_num_threads(1)
    d = make_style100_dir(tmp_path / "data", contents=("FW", "FR", "BW", "SW", "TR1"), frames=200)
    data = ed.load_eval_data("100style", d, tmp_path / "cache")
    out = tmp_path / "clf" / "style_classifier.onnx"
    meta = train_classifier(data, out, steps=150, batch=32, seed=0, command="python -m rsmt_train.style_classifier",
                            log=lambda *a: None, val_stride=10)
    assert out.exists() and out.with_suffix(".json").exists() and out.stat().st_size < 2_000_000
    assert meta["classes"] == ["angry", "neutral"] and meta["chance_uniform"] == 0.5
    assert meta["val_clips"] > 0 and meta["accuracy"] > meta["chance_level"]
    # no validation take is a training take
    assert meta["training"]["train_takes"] > 0 and meta["training"]["val_takes"] > 0
    clf = StyleClassifier(out)
    assert clf.applies_to(xsens23())
    a = data.take(0)
    emb, probs = clf.classify(a.gpos[None, :40], a.grot[None, :40], data.skel)
    assert emb.shape == (1, meta["embedding_dim"]) and np.allclose(probs.sum(), 1, atol=1e-5)


def test_diversity_runs_on_a_fixed_subset_of_windows():
    assert list(es.diversity_subset(5, 200)) == [0, 1, 2, 3, 4]
    assert list(es.diversity_subset(5, 0)) == [0, 1, 2, 3, 4]
    a = es.diversity_subset(1000, 200, seed=0)
    assert len(a) == 200 and len(set(a)) == 200 and list(a) == sorted(a)
    assert list(a) == list(es.diversity_subset(1000, 200, seed=0))
