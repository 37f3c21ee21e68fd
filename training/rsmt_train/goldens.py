"""The golden roll-outs (docs/bundle.md §7): scenarios run through the reference loop
(rsmt_train.rollout) on a bundle's graphs, the files the runtime's golden tests replay. No torch.

`python -m rsmt_train.fixtures` writes them for the committed fixture bundle, `python -m
rsmt_train.check BUNDLE --golden DIR` for any bundle.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from safetensors.numpy import save_file

from . import geometry as g
from .rollout import ModelInfo, OrtRunner, run_ops


def moved(pose, dx=0.0, dz=0.0, yaw_deg=0.0):
    """A pose moved by (dx, dz) metres in world XZ and turned by yaw about its root."""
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
    """Each case run through the reference loop (`runner`, default the bundle's graphs in
    onnxruntime) into OUT_DIR/golden_<case>.safetensors: its inputs, results and ops."""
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
