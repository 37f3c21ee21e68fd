"""Regenerate the committed test fixtures: the tiny random bundle and its golden roll-outs.

    .venv/bin/python -m rsmt_train.fixtures            # writes tests/fixtures/

Golden files (docs/bundle.md §7) are written from the reference roll-out (rsmt_train.rollout)
running the bundle's graphs in onnxruntime, so the runtime is held to exactly what ships.

The bundle is format 2 with digests and rotation ranges (docs/bundle.md §5.1). A random model has
no training data: the means are its start clip's (as `python -m rsmt_train.bundle upgrade IN OUT
--rot-from-starts` computes them) and every range is π, since a random model's poses are nowhere
near any real range and the golden and flag tests expect no `OUT_OF_RANGE` (tests of the flag
narrow the ranges themselves). Only new random weights (another torch or exporter) change the
other tensors; then the golden files must be regenerated with it, as this does.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .rollout import ModelInfo, OrtRunner, run_ops

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures"


def moved(pose, dx=0.0, dz=0.0, yaw_deg=0.0):
    """A pose moved by (dx, dz) metres in world XZ and turned by yaw about its root."""
    from . import geometry as g

    p = np.array(pose, dtype=np.float64)
    q = g.yaw_quat(np.deg2rad(yaw_deg))
    p[0] += dx
    p[2] += dz
    p[3:7] = g.quat_mul(q, p[3:7])
    return p


def golden_cases(bundle) -> dict:
    """Three scenarios: a plain transition, a re-target mid-transition, pushed history."""
    info = ModelInfo(bundle.manifest)
    rng = np.random.default_rng(7)
    start = bundle.starts["walk"]
    eps_dim = 2 * info.dims["enc"]
    P2 = 2 * info.dims["phase"]
    eps = lambda: rng.normal(0.0, info.noise["std"], eps_dim)  # noqa: E731
    last, prev = start[-1], start[-2]
    cases = {}
    t = {"target": moved(last, 0.3, 1.8, 20), "target_prev": moved(prev, 0.3, 1.8, 20), "noise": eps(),
         "phase": rng.normal(0, 3.0, P2)}
    cases["plain"] = (t, [
        {"op": "create", "start": "walk"},
        {"op": "set_phase", "phase": "phase"},
        {"op": "set_target", "target": "target", "target_prev": "target_prev", "seconds": 40 / 30, "noise": "noise"},
        {"op": "step", "frames": 42, "expect": "expect"},
    ])
    t = {"target_a": moved(last, 0.0, 2.0, 0), "target_a_prev": moved(prev, 0.0, 2.0, 0), "noise_a": eps(),
         "target_b": moved(last, -1.0, 1.2, -60), "target_b_prev": moved(prev, -1.0, 1.2, -60), "noise_b": eps()}
    cases["retarget"] = (t, [
        {"op": "create", "start": "walk"},
        {"op": "set_target", "target": "target_a", "target_prev": "target_a_prev", "seconds": 1.5, "noise": "noise_a"},
        {"op": "step", "frames": 15, "expect": "expect_a"},
        {"op": "set_target", "target": "target_b", "target_prev": "target_b_prev", "seconds": 1.0, "noise": "noise_b"},
        {"op": "step", "frames": 33, "expect": "expect_b"},
    ])
    pushed = np.stack([moved(p, 0.5, 0.0, 35) for p in start[-12:]])
    t = {"pushed": pushed, "target": moved(last, 1.5, 2.5, 35), "target_prev": moved(prev, 1.5, 2.5, 35),
         "noise": eps()}
    cases["pushed"] = (t, [
        {"op": "create", "start": "walk"},
        {"op": "push", "poses": "pushed"},
        {"op": "set_target", "target": "target", "target_prev": "target_prev", "seconds": 0.9, "noise": "noise"},
        {"op": "step", "frames": 30, "expect": "expect"},
    ])
    return cases


def write_goldens(bundle, bundle_name: str, out_dir: Path, runner=None) -> list:
    from safetensors.numpy import save_file

    runner = runner or OrtRunner(bundle)
    written = []
    for case, (tensors, ops) in golden_cases(bundle).items():
        results = run_ops(runner, bundle, ops, tensors, "neutral")
        all_t = {k: np.asarray(v, dtype=np.float32) for k, v in {**tensors, **results}.items()}
        meta = {"bundle": bundle_name, "case": case, "style": "neutral", "ops": ops}
        path = out_dir / f"golden_{case}.safetensors"
        save_file(all_t, str(path), metadata={"rsmt.golden": json.dumps(meta)})
        written.append(path)
    return written


def write_graph_io(model, out_dir: Path) -> Path:
    """Inputs and PyTorch outputs of every graph at batch 3: `graph_io.safetensors`.

    Tensor names are `<graph>.in.<input>` and `<graph>.out.<output>`; the runtime's tract test
    runs each graph on the inputs and compares (the export check of the Rust side).
    """
    from safetensors.numpy import save_file

    from .check import TorchRunner
    from .export import IO_NAMES, example_inputs

    runner = TorchRunner(model)
    tensors = {}
    for name in IO_NAMES:
        ins, _ = IO_NAMES[name]
        feeds = {n: a.numpy() for n, a in zip(ins, example_inputs(model, batch=3)[name])}
        outs = runner.run(name, feeds)
        tensors.update({f"{name}.in.{k}": v.astype(np.float32) for k, v in feeds.items()})
        tensors.update({f"{name}.out.{k}": v.astype(np.float32) for k, v in outs.items()})
    path = out_dir / "graph_io.safetensors"
    save_file(tensors, str(path))
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=FIXTURES)
    args = ap.parse_args(argv)
    import torch

    from .bundle import read_bundle, write_bundle
    from .config import TINY
    from .export import random_bundle

    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    bundle, model = random_bundle(TINY, seed=0)
    bundle.stats["rot_range"] = np.full_like(bundle.stats["rot_range"], np.pi)  # see the docstring
    write_bundle(args.out / "tiny.rsmt", bundle)
    written = read_bundle(args.out / "tiny.rsmt")
    assert written.verified and "rot_mean" in written.stats, "the fixture is format 2 with rotation ranges"
    print(f"wrote {write_graph_io(model, args.out)}")
    for p in write_goldens(bundle, "tiny.rsmt", args.out):
        print(f"wrote {p.relative_to(ROOT) if p.is_relative_to(ROOT) else p}")
    print(f"wrote {args.out / 'tiny.rsmt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
