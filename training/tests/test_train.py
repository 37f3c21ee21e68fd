"""The `train` suite (torch): `.venv/bin/python -m pytest -m train training/tests`.

A tiny run of each stage lowers its loss on a synthetic data set; export plus check pass on tiny
and compact random bundles, f32 and f16.
"""
import json

import numpy as np
import pytest

pytestmark = pytest.mark.train
torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def synthetic_data(tmp_path_factory):
    """Three 'styles' of synthetic walk on the test skeleton, written as BVH in a 100STYLE-like layout."""
    from rsmt_train.bvh import write_motion_bvh
    from rsmt_train.skeleton import xsens23
    from rsmt_train.synthetic import synthetic_walk

    root = tmp_path_factory.mktemp("mocap")
    sk = xsens23()
    for si, (style, speed, cad) in enumerate((("slow", 80.0, 0.7), ("fast", 160.0, 1.2), ("turny", 110.0, 0.9))):
        d = root / "100STYLE" / style.capitalize()
        d.mkdir(parents=True)
        for k, content in enumerate(("FW", "FR", "ID", "TR1")):
            m = synthetic_walk(sk, 420, fps=60.0, speed_cm_s=speed, cadence_hz=cad,
                               turn_deg_s=30.0 * (k - 1.5) if style == "turny" else 5.0 * k, phase0=0.7 * k)
            write_motion_bvh(d / f"{style.capitalize()}_{content}.bvh", m)
    return root


def run_stage(stage, run, data, steps, extra=()):
    from rsmt_train.train import main

    args = [stage, "--config", "tiny", "--dataset", "style100", "--data", str(data), "--run", str(run),
            "--cache", str(run.parent / "cache"), "--steps", str(steps), "--checkpoint-every", "1e9", *extra]
    assert main(args) == 0
    log = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    return [r for r in log if r["stage"] == stage]


@pytest.fixture(scope="module")
def trained_run(synthetic_data, tmp_path_factory):
    """A tiny run through every stage: (run dir, {stage: log records})."""
    torch.set_num_threads(1)
    run = tmp_path_factory.mktemp("train") / "run"
    logs = {}
    for stage, steps in (("phase", 200), ("label", 0), ("phase-estimator", 300), ("manifold", 150),
                         ("sampler", 100)):
        logs[stage] = run_stage(stage, run, synthetic_data, steps)
    return run, logs


@pytest.fixture(scope="module")
def trained_bundle(trained_run, tmp_path_factory):
    from rsmt_train.export import main as export_main

    run, _ = trained_run
    out = tmp_path_factory.mktemp("bundle") / "trained.rsmt"
    assert export_main(["--config", "tiny", "--run", str(run), "--out", str(out)]) == 0
    return out


def test_every_stage_lowers_its_loss_and_exports(trained_run, trained_bundle, synthetic_data):
    run, logs = trained_run
    assert (run / "labels.npz").exists()
    for stage, log in logs.items():
        if stage == "label":
            continue
        first, last = log[0]["loss"], log[-1]["loss"]
        assert last < first, f"{stage}: loss {first:.4g} -> {last:.4g}"
        assert (run / f"{stage.replace('-', '_')}_loss.png").exists()
    from rsmt_train.check import check

    assert check(trained_bundle, run=run)


def test_the_run_directory_keeps_its_format(trained_run):
    """What a run on disk holds, key by key: a run trained before must resume with this code."""
    run, _ = trained_run
    meta = json.loads((run / "config.json").read_text())
    assert set(meta) == {"config", "layout"} and meta["config"]["name"] == "tiny" and len(meta["layout"]) == 2
    assert set(json.loads((run / "data.json").read_text())) == {
        "dataset", "data", "files", "heldout", "fingerprint", "skeleton", "styles"}
    for stage in ("phase", "phase-estimator", "manifold", "sampler"):
        ck = torch.load(run / f"{stage}.pt", map_location="cpu", weights_only=False)
        assert set(ck) == {"model", "opt", "step", "history", "done", "config"}, stage
        assert ck["done"] and ck["config"] == meta["config"] and ck["history"][-1]["step"] == ck["step"]
        assert set(ck["opt"]) == {"state", "param_groups"}
    with np.load(run / "labels.npz") as z:
        assert set(z.files) == {"phase", "amp", "freq"}
    rec = json.loads((run / "log.jsonl").read_text().splitlines()[-1])
    assert rec["stage"] == "sampler" and {"step", "time", "loss", "val_loss"} <= set(rec)


def test_the_command_line_overrides_the_stage_hyperparameters():
    from fractions import Fraction

    from rsmt_train.config import STAGE_CONFIGS
    from rsmt_train.train import stage_config

    hp = stage_config("manifold", 0, 0, 0.0, "campaign", 1)  # --schedule, --length-ramp: the sampler's
    assert hp == STAGE_CONFIGS["manifold"]
    assert hp.lr_at(0) == 1e-3 and hp.lr_at(hp.steps // 15) == 1e-3 and hp.lr_at(hp.steps) == pytest.approx(1e-5)
    hp = stage_config("manifold", 4000, 0, 3e-4, "linear", None, turn_prob=0.3, manifold_frames=42)
    assert (hp.lr, hp.turn_prob, hp.window) == (3e-4, 0.3, 42) and hp.lr_at(4000) == pytest.approx(3e-6)
    assert stage_config("phase", 0, 0, 3e-4, "linear", None, turn_prob=0.3) == STAGE_CONFIGS["phase"]
    hp = stage_config("sampler", 100, 8, 0.0, "linear", None)
    assert (hp.steps, hp.batch, hp.lr, hp.at(hp.length_ramp)) == (100, 8, 1e-3, 10)
    assert hp.lr_at(49) == 1e-3 and hp.lr_at(75) == pytest.approx(5.5e-4) and hp.lr_at(100) == pytest.approx(1e-4)
    hp = stage_config("sampler", 0, 0, 3e-4, "campaign", 1, turn_prob=0.3)  # training/scripts/campaign.sh
    assert hp.steps == 20000 and hp.decay_from is None and hp.lr_at(19999) == 3e-4 and hp.at(hp.length_ramp) == 1
    assert hp.turn_prob == 0.3 and STAGE_CONFIGS["sampler"].turn_prob == 0.0
    assert STAGE_CONFIGS["sampler"].length_ramp == Fraction(1, 10)


def test_a_stage_resumes_from_its_checkpoint(synthetic_data, tmp_path):
    torch.set_num_threads(1)
    run = tmp_path / "run"
    run_stage("phase", run, synthetic_data, 60)
    log = run_stage("phase", run, synthetic_data, 90)
    assert log[-1]["step"] == 90 and log[0]["step"] <= 60


def test_init_from_bundle_restores_the_sampler_but_never_the_phase_autoencoder(trained_run, trained_bundle):
    """The exported PAE convolutions have their batch norms folded in under the same names."""
    from rsmt_train.runs import init_from_bundle, load_run_model

    run, _ = trained_run
    trained = load_run_model(run).state_dict()
    model = load_run_model(run)
    for p in model.sampler.parameters():
        torch.nn.init.normal_(p)
    pae_before = {k: v.clone() for k, v in model.state_dict().items() if k.startswith("pae.")}
    assert init_from_bundle(model, trained_bundle) > 0
    state = model.state_dict()
    for k, v in pae_before.items():
        assert torch.equal(state[k], v), k
    for k, v in trained.items():
        if k.startswith("sampler.") and v.is_floating_point():
            assert torch.allclose(state[k], v, atol=1e-6), k


def test_finetune_fits_only_the_new_style(trained_run, trained_bundle, synthetic_data, tmp_path):
    from rsmt_train.bundle import read_bundle
    from rsmt_train.constants import CACHE_NAMES
    from rsmt_train.finetune import main as finetune_main

    run, _ = trained_run
    clips = sorted((synthetic_data / "100STYLE" / "Turny").glob("*.bvh"))
    out, report = tmp_path / "ft.rsmt", tmp_path / "ft.json"
    assert finetune_main(["--bundle", str(trained_bundle), "--run", str(run), "--dataset", "style100",
                          "--clips", *map(str, clips[:3]), "--val-clips", str(clips[3]), "--style", "turny-ft",
                          "--steps", "40", "--batch", "8", "--out", str(out), "--report", str(report)]) == 0
    a, b = read_bundle(trained_bundle), read_bundle(out)
    assert a.graphs == b.graphs
    for k in a.stats:
        assert np.array_equal(a.stats[k], b.stats[k])
    assert set(b.styles) == set(a.styles) | {"turny-ft"}
    for name, caches in a.styles.items():
        for k, v in caches.items():
            assert np.array_equal(v, b.styles[name][k]), (name, k)
    new = b.styles["turny-ft"]
    assert list(new) == list(CACHE_NAMES)
    rep = json.loads(report.read_text())
    assert rep["train_loss_finetuned"] < rep["train_loss_encoded"]
    assert np.isfinite(rep["val_loss_finetuned"]) and np.isfinite(rep["val_loss_encoded"])
    # a name that exists is refused unless --replace
    with pytest.raises(SystemExit):
        finetune_main(["--bundle", str(out), "--run", str(run), "--dataset", "style100", "--clips", str(clips[0]),
                       "--style", "turny-ft", "--steps", "1", "--out", str(tmp_path / "x.rsmt")])


def test_finetune_needs_only_the_bundle(trained_run, trained_bundle, synthetic_data, tmp_path):
    """Without --run the networks come from the bundle's graphs and the phase labels from its pae
    graph: the same labels as the run's own phase autoencoder, and the same fitted style."""
    from rsmt_train.bundle import read_bundle
    from rsmt_train.finetune import bundle_phase_vector, load_clips, main as finetune_main, model_from_bundle
    from rsmt_train.runs import init_from_bundle, load_run_model
    from rsmt_train.skeleton import Skeleton
    from rsmt_train.stages import compute_labels

    run, _ = trained_run
    bundle = read_bundle(trained_bundle)
    clips = sorted((synthetic_data / "100STYLE" / "Turny").glob("*.bvh"))
    skel = Skeleton.from_manifest(bundle.manifest["skeleton"], 100.0)
    data = load_clips(clips[:2], "style100", skel, "t", 30)
    from_run = load_run_model(run)
    init_from_bundle(from_run, trained_bundle)
    alone = model_from_bundle(bundle, trained_bundle)
    for k, v in alone.state_dict().items():
        if not k.startswith(("pae.", "manifold.encoder.")):
            assert torch.allclose(v, from_run.state_dict()[k], atol=1e-6), k
    a = compute_labels(from_run, data)
    b = compute_labels(alone, data, bundle_phase_vector(bundle))
    for k in a:
        assert np.allclose(a[k], b[k], atol=1e-3), (k, np.abs(a[k] - b[k]).max())
    outs = {}
    for name, extra in (("alone", []), ("run", ["--run", str(run)])):
        out, rep = tmp_path / f"{name}.rsmt", tmp_path / f"{name}.json"
        assert finetune_main(["--bundle", str(trained_bundle), *extra, "--dataset", "style100",
                              "--clips", *map(str, clips[:3]), "--style", "turny-ft", "--steps", "5", "--batch", "4",
                              "--out", str(out), "--report", str(rep)]) == 0
        outs[name] = read_bundle(out).styles["turny-ft"]
    for k in outs["run"]:
        assert np.allclose(outs["alone"][k], outs["run"][k], atol=1e-3), k


@pytest.mark.parametrize("config,f16", [("tiny", False), ("tiny", True), ("compact", False), ("compact", True)])
def test_export_and_check_random_bundles(tmp_path, config, f16):
    from rsmt_train.check import check
    from rsmt_train.export import main as export_main

    torch.set_num_threads(1)
    out = tmp_path / f"{config}.rsmt"
    args = ["--config", config, "--init", "random", "--seed", "3", "--out", str(out)] + (["--f16"] if f16 else [])
    assert export_main(args) == 0
    assert check(out)


def test_compact_stays_within_the_flop_budget():
    from rsmt_train.config import COMPACT, COMPACT_FLOP_LIMIT

    for joints in (21, 23):
        assert COMPACT.step_flops(joints, 14) <= COMPACT_FLOP_LIMIT


def test_random_init_rollout_is_not_degenerate(tmp_path):
    from rsmt_train.check import rollout_poses
    from rsmt_train.config import COMPACT
    from rsmt_train.export import random_bundle
    from rsmt_train.graphs import TorchRunner

    bundle, model = random_bundle(COMPACT, seed=5)
    info, poses = rollout_poses(TorchRunner(model), bundle)
    hip = poses[:, 0:3]
    step = np.linalg.norm(np.diff(hip, axis=0), axis=-1)
    assert np.isfinite(poses).all()
    assert 0.002 < step.mean() < 0.2, f"hip moves {step.mean():.4f} m per frame"


def test_turned_windows_and_a_longer_manifold_window_train(synthetic_data, tmp_path):
    """--turn-prob and --manifold-frames reach the batches: a manifold stage on 34-frame, partly
    turned windows runs and lowers its loss; the sampler continues against its decoder
    (--manifold-from), which replaces the manifold weights once and logs it."""
    torch.set_num_threads(1)
    run = tmp_path / "run"
    for stage, steps in (("phase", 60), ("label", 0), ("phase-estimator", 60)):
        run_stage(stage, run, synthetic_data, steps)
    log = run_stage("manifold", run, synthetic_data, 60, ["--manifold-frames", "34", "--turn-prob", "0.5"])
    assert log[-1]["loss"] < log[0]["loss"]
    other = tmp_path / "manifold.pt"
    st = torch.load(run / "manifold.pt", map_location="cpu", weights_only=False)
    st["model"] = {k: v + 0.01 if k.startswith("manifold.") and v.is_floating_point() else v
                   for k, v in st["model"].items()}
    torch.save(st, other)
    log = run_stage("sampler", run, synthetic_data, 4, ["--turn-prob", "0.5", "--manifold-from", str(other)])
    assert any(r.get("manifold_from") == str(other) for r in log)
    from rsmt_train.runs import load_run_model

    m = load_run_model(run)
    k = next(k for k in st["model"] if k.startswith("manifold.") and st["model"][k].is_floating_point())
    assert torch.equal(m.state_dict()[k], st["model"][k])


def test_drift_measures_local_rotation_error(trained_run, synthetic_data):
    from rsmt_train import geometry as g
    from rsmt_train.drift import angle_between, drift, local_rotations
    from rsmt_train.runs import load_run_model
    from rsmt_train.train_data import load_data, load_labels

    # local rotations: a child turned 30° about Y under a parent turned 50° is 30° from its parent
    R = lambda deg: g.quat_to_matrix(g.yaw_quat(np.radians(deg)))  # noqa: E731
    r6 = np.concatenate([g.matrix_to_6d(R(50.0)), g.matrix_to_6d(R(80.0))])
    L = local_rotations(r6, [-1, 0])
    assert angle_between(L[1], R(30.0)) == pytest.approx(0.0, abs=1e-6)
    assert angle_between(L[0], np.eye(3)) == pytest.approx(50.0, abs=1e-6)
    run, _ = trained_run
    data = load_data("style100", synthetic_data, run.parent / "cache")
    load_labels(data, run)
    r = drift(load_run_model(run), data, data.train_takes, frames=12, windows=4)
    assert r["frames"] == 10 and len(r["median_deg_by_frame"]["Hips"]) == 10
    assert r["median_deg_last"]["Hips"] == pytest.approx(0.0, abs=1e-3)  # the hip rotation is given
    assert all(0.0 <= v <= 180.0 for v in r["median_deg_last"].values())
