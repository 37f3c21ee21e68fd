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


def test_every_stage_lowers_its_loss_and_exports(synthetic_data, tmp_path):
    torch.set_num_threads(1)
    run = tmp_path / "run"
    for stage, steps in (("phase", 200), ("label", 0), ("phase-estimator", 300), ("manifold", 150),
                         ("sampler", 100)):
        log = run_stage(stage, run, synthetic_data, steps)
        if stage == "label":
            assert (run / "labels.npz").exists()
            continue
        first, last = log[0]["loss"], log[-1]["loss"]
        assert last < first, f"{stage}: loss {first:.4g} -> {last:.4g}"
        assert (run / f"{stage.replace('-', '_')}_loss.png").exists()
    # resume: asking for more steps continues from the checkpoint
    log = run_stage("phase-estimator", run, synthetic_data, 350)
    assert log[-1]["step"] == 350 and log[0]["step"] <= 300
    from rsmt_train.check import check
    from rsmt_train.export import main as export_main

    out = tmp_path / "trained.rsmt"
    assert export_main(["--config", "tiny", "--run", str(run), "--out", str(out)]) == 0
    assert check(out, run=run)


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
    from rsmt_train.check import TorchRunner, rollout_poses
    from rsmt_train.config import COMPACT
    from rsmt_train.export import random_bundle

    bundle, model = random_bundle(COMPACT, seed=5)
    info, poses = rollout_poses(TorchRunner(model), bundle)
    hip = poses[:, 0:3]
    step = np.linalg.norm(np.diff(hip, axis=0), axis=-1)
    assert np.isfinite(poses).all()
    assert 0.002 < step.mean() < 0.2, f"hip moves {step.mean():.4f} m per frame"
