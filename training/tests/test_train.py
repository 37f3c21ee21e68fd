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


def test_transition_lengths_stay_short_until_the_final_stretch():
    """The sampler's default schedule: at most 40 frames (the bound ramping from 20) until 4/5 of
    the steps, then the whole 10..80 range; the campaign's (--length-ramp 1 --short-frames 0) has
    the whole range from the first step. A step's length is the same however often it is drawn."""
    from rsmt_train.config import COMPACT
    from rsmt_train.stages import transition_frames
    from rsmt_train.train import stage_config

    hp = stage_config("sampler", 1000, 0, 0.0, "linear", None)
    lengths = np.array([transition_frames(hp, COMPACT, 3, s) for s in range(1000)])
    assert lengths[:800].max() == 40 and lengths[:800].min() == 10 and lengths[:5].max() <= 22
    assert lengths[800:].max() > 70 and lengths[800:].min() < 15
    assert transition_frames(hp, COMPACT, 3, 123) == lengths[123]
    hp = stage_config("sampler", 1000, 0, 0.0, "campaign", 1, short_frames=0)
    assert max(transition_frames(hp, COMPACT, 3, s) for s in range(200)) > 70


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


# --- processes: torchrun, streams, resume -----------------------------------------------------------

def sampler_run(trained_run, path):
    """A run directory holding `trained_run`'s data records, labels and manifold: the sampler's start."""
    import shutil

    run, _ = trained_run
    path.mkdir(parents=True)
    for f in ("config.json", "data.json", "labels.npz", "phase.pt", "phase-estimator.pt", "manifold.pt"):
        shutil.copyfile(run / f, path / f)
    return path


def train_sampler(trained_run, run, data, steps, batch, procs=1, extra=()):
    """`train sampler` for `steps` steps at `batch` windows per process, in `procs` gloo processes,
    on the preprocessing cache of `trained_run`; returns the checkpoint."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    import rsmt_train

    args = ["-m", "rsmt_train.train", "sampler", "--config", "tiny", "--dataset", "style100", "--data", str(data),
            "--run-dir", str(run), "--cache", str(trained_run[0].parent / "cache"), "--steps", str(steps), "--batch", str(batch),
            "--checkpoint-every", "1e9", *extra]
    if procs > 1:
        args = ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(procs), *args]
    env = dict(os.environ, OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(Path(rsmt_train.__file__).parents[1]), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, *args], env=env, cwd=run.parent, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    from rsmt_train.runs import load_checkpoint

    return load_checkpoint(run / "sampler.pt")


def sampler_weights(ck):
    """The sampler's trained weights (not its decoder, not the style input statistics) as one vector."""
    return torch.cat([v.flatten().float() for k, v in ck["model"].items() if k.startswith("sampler.")
                      and not k.startswith("sampler.decoder.") and not k.endswith((".mean", ".std"))])


def test_two_processes_take_the_steps_of_one_process_with_two_streams(trained_run, synthetic_data, tmp_path):
    """20 steps of 2 gloo processes at batch 4 against one process at batch 8 drawn as two streams
    (the same windows, noise and order). They may differ only by rounding: an all-reduce may sum
    the two gradients in another order than one process accumulating them (on this machine they
    agree to the bit), and Adam's normalisation lets such differences grow over the steps; 1e-3 of
    the distance the weights travelled leaves room for that. Other windows (one stream at batch 8)
    move the weights elsewhere, by about half that distance."""
    from rsmt_train.runs import load_checkpoint

    start = sampler_weights(load_checkpoint(trained_run[0] / "manifold.pt"))
    two = sampler_weights(train_sampler(trained_run, sampler_run(trained_run, tmp_path / "two"), synthetic_data, 20, 4, procs=2))
    one = sampler_weights(train_sampler(trained_run, sampler_run(trained_run, tmp_path / "one"), synthetic_data, 20, 8,
                                        extra=["--streams", "2"]))
    other = sampler_weights(train_sampler(trained_run, sampler_run(trained_run, tmp_path / "other"), synthetic_data, 20, 8))
    travelled = float((one - start).norm())
    assert travelled > 0
    assert float((two - one).norm()) < 1e-3 * travelled, (float((two - one).norm()), travelled)
    assert float((other - one).norm()) > 0.1 * travelled


def test_a_checkpoint_resumes_across_process_counts(trained_run, synthetic_data, tmp_path):
    """The campaign's settings, stopped and resumed at steps 10 and 15: 2 processes, then one (two
    streams), then 2 again, against one process (two streams) throughout. Every resume continues
    where the checkpoint stopped, in the same format, and both end at the same weights (a step
    draws from (seed, stream, step), not from an RNG's state; the tolerance is the test's above)."""
    from rsmt_train.runs import load_checkpoint

    start = sampler_weights(load_checkpoint(trained_run[0] / "manifold.pt"))
    campaign = ("--schedule", "campaign", "--length-ramp", "1", "--turn-prob", "0.3")
    runs = {}
    for name, legs in (("mixed", ((10, 2), (15, 1), (20, 2))), ("one", ((10, 1), (15, 1), (20, 1)))):
        run = sampler_run(trained_run, tmp_path / name)
        for steps, procs in legs:
            streams = () if procs == 2 else ("--streams", "2")
            ck = train_sampler(trained_run, run, synthetic_data, steps, 8 // procs, procs, (*campaign, *streams))
            assert ck["step"] == steps and ck["done"] and ck["history"][-1]["step"] == steps
            assert set(ck) == {"model", "opt", "step", "history", "done", "config"}
        log = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
        assert [r["step"] for r in log if r["stage"] == "sampler"] == [10, 15, 20]
        runs[name] = sampler_weights(ck)
    travelled = float((runs["one"] - start).norm())
    assert float((runs["mixed"] - runs["one"]).norm()) < 1e-3 * travelled


@pytest.mark.parametrize("start", ["checkpoint", "bundle"])
def test_gpu_train_sh_trains_for_its_minutes_and_exports(trained_run, trained_bundle, synthetic_data, tmp_path, start):
    """training/scripts/gpu_train.sh on the CPU with a 30-second budget, from a data pack: it
    resumes the run's sampler checkpoint (or starts from its bundle), stops at the deadline with a
    checkpoint split into parts of at most CHECKPOINT_MIB, and exports a bundle that checks."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    import rsmt_train
    from rsmt_train.check import check
    from rsmt_train.pack import main as pack_main
    from rsmt_train.runs import load_checkpoint

    run, _ = trained_run
    pack = tmp_path / "synthetic.pack.npz"
    assert pack_main(["--dataset", "style100", "--data", str(synthetic_data), "--cache", str(run.parent / "cache"),
                      "--run", str(run), "--out", str(pack)]) == 0
    out, gpu_run = tmp_path / "gpu.rsmt", tmp_path / "gpu"
    script = Path(rsmt_train.__file__).parents[1] / "scripts" / "gpu_train.sh"
    source = run / "sampler.pt" if start == "checkpoint" else trained_bundle
    env = dict(os.environ, PY=sys.executable, OMP_NUM_THREADS="1", CHECKPOINT_MIB="0.25",
               PYTHONPATH=os.pathsep.join([str(Path(rsmt_train.__file__).parents[1]), os.environ.get("PYTHONPATH", "")]))
    res = subprocess.run(["bash", str(script), "--minutes", "0.5", "--from", str(source), "--device", "cpu",
                          "--cache", str(pack), "--run", str(gpu_run), "--out", str(out), "--config", "tiny", "--",
                          "--dataset", "style100", "--batch", "8"],
                         env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "sampler: stopped at step" in res.stdout
    assert not (gpu_run / "sampler.pt").exists()
    index = json.loads((gpu_run / "sampler.pt.parts").read_text())
    assert len(index["parts"]) >= 2
    assert all((gpu_run / p).stat().st_size <= 0.25 * 2**20 for p in index["parts"])
    ck = load_checkpoint(gpu_run / "sampler.pt.parts")
    first = load_checkpoint(run / "sampler.pt")["step"] if start == "checkpoint" else 0
    assert ck["step"] > first and not ck["done"]
    assert json.loads((gpu_run / "data.json").read_text())["pack"] == str(pack.resolve())
    assert check(out, run=gpu_run)


def test_windows_that_share_a_style_clip(trained_run, synthetic_data):
    """--clip-windows 4: a batch of 8 windows draws 2 style clips, and the roll-out reads them as it
    reads the same clips given once per window (window b reads clip b % 2)."""
    from rsmt_train.batches import SamplerBatches
    from rsmt_train.losses import LossGeometry, sampler_rollout, tta_tables
    from rsmt_train.runs import load_run_model
    from rsmt_train.train_data import load_data, load_labels

    run, _ = trained_run
    data = load_data("style100", synthetic_data, run.parent / "cache")
    load_labels(data, run)
    model = load_run_model(run)
    shared = SamplerBatches(data, data.train_takes, np.random.default_rng(4), model.cfg, 8, per_clip=4)
    batch = shared.sample(12)
    p, r6, lab, ctx, clip, L, starts = batch
    assert clip.shape[0] == 2
    with pytest.raises(SystemExit, match="windows per style clip"):
        SamplerBatches(data, data.train_takes, None, model.cfg, 8, per_clip=0)
    geo, tables = LossGeometry(data.skel), tta_tables(model.cfg, model.cfg.max_frames + 10)
    each = (p, r6, lab, ctx, clip[torch.arange(8) % 2], L, starts)
    a = sampler_rollout(model, geo, tables, batch, est_prob=0.0, noise=False)
    b = sampler_rollout(model, geo, tables, each, est_prob=0.0, noise=False)
    assert torch.allclose(a["loss"], b["loss"], rtol=1e-6), (float(a["loss"]), float(b["loss"]))
    one = SamplerBatches(data, data.train_takes, np.random.default_rng(4), model.cfg, 8).sample(12)
    assert one[4].shape[0] == 8


def test_the_attention_tape_gives_the_gradients_of_the_plain_read():
    """attention.AttentionTape over a 6-frame roll-out (each frame's query depends on the last
    read) against nets.attend: the same outputs and, in float64, the same gradients for the
    caches' inputs and the queries' source, to rounding."""
    from rsmt_train.attention import AttentionTape
    from rsmt_train.nets import attend

    g = torch.Generator().manual_seed(0)
    N, T, d = 3, 7, 5
    src = [torch.randn(N, T, d, generator=g, dtype=torch.float64, requires_grad=True) for _ in range(2)]
    q0 = torch.randn(N, d, generator=g, dtype=torch.float64, requires_grad=True)
    mix = torch.randn(d, d, generator=g, dtype=torch.float64)
    w = torch.randn(6, N, d, generator=g, dtype=torch.float64)

    def rollout(tape):
        keys, values = 2.0 * src[0], src[1].tanh()
        read = attend
        if tape is not None:
            keys, values = tape.caches(keys, values)
            read = tape.read
        q, loss = q0, 0.0
        for t in range(6):
            o = read(q, keys, values)
            loss = loss + (w[t] * o).sum()
            q = torch.tanh(o @ mix) + q
        return loss

    grads = []
    for tape in (None, AttentionTape()):
        loss = rollout(tape)
        grads.append((loss.detach(), *torch.autograd.grad(loss, [*src, q0])))
    for a, b in zip(*grads):
        assert torch.allclose(a, b, rtol=1e-12, atol=1e-12), float((a - b).abs().max())
