"""Export check: PyTorch against onnxruntime on every graph of a bundle and over a roll-out.

    python -m rsmt_train.check X.rsmt [--run RUNDIR] [--golden DIR]

The PyTorch reference is rebuilt from the manifest's provenance (config and seed of a random
init) or from the run's checkpoint. Tolerances are relative plus absolute: f32 1e-5 per graph and
1e-4 over the 40-frame roll-out (style encoding and warm-up included). For f16 bundles the
reference runs the f16-rounded weights, and the drift against the f32 model is reported in cm.
Exits non-zero on any failure.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from . import features as ft
from .bundle import GRAPH_IO, read_bundle
from .config import ModelConfig
from .export import random_model
from .goldens import write_goldens
from .graphs import TorchRunner, example_inputs
from .rollout import ModelInfo, OrtRunner, ReferenceCharacter, encode_style
from .runs import load_run_model

GRAPH_TOL = (1e-5, 1e-5)  # (rtol, atol)
# The optional, offline `pae` graph normalises the phase-shift pair, which amplifies rounding where
# the pair is short; it is held to 1e-4.
GRAPH_TOL_OVERRIDE = {"pae": (1e-4, 1e-4)}
ROLLOUT_TOL = (1e-4, 1e-4)


def close(a, b, tol):
    """|a - b| <= atol·max(1, rms(b)) + rtol·|b| elementwise: the absolute part scales with the
    tensor's typical magnitude, since float32 sums of large terms round at that scale."""
    rtol, atol = tol
    b = np.asarray(b, np.float64)
    err = np.abs(np.asarray(a, np.float64) - b)
    scale = max(1.0, float(np.sqrt(np.mean(b * b)))) if b.size else 1.0
    bound = atol * scale + rtol * np.abs(b)
    return bool(np.all(err <= bound)), float(err.max(initial=0.0))


def rebuild_model(bundle, run: Path | None):
    prov = bundle.manifest["provenance"]
    f16 = bundle.manifest["precision"] == "f16"
    if run is not None:
        return load_run_model(run, f16=f16), (load_run_model(run, f16=False) if f16 else None)
    if prov.get("init") != "random":
        raise SystemExit("this bundle comes from a training run: pass --run RUNDIR")
    cfg = ModelConfig.from_dict(prov["config_values"])
    model = random_model(cfg, int(prov["seed"]), f16)[0]
    ref32 = random_model(cfg, int(prov["seed"]), False)[0] if f16 else None
    return model, ref32


def rollout_poses(runner, bundle, frames=40, seed=3):
    """A 40-frame transition from the first start clip, the style encoded from that clip."""
    info = ModelInfo(bundle.manifest)
    start = bundle.starts[next(iter(bundle.starts))]
    style = encode_style(runner, info, start)
    ch = ReferenceCharacter(runner, info, start, style)
    last, prev = start[-1].copy(), start[-2].copy()
    for p in (last, prev):
        p[2] += 1.6
        p[0] += 0.4
    eps = np.random.default_rng(seed).normal(0.0, info.noise["std"], 2 * info.dims["enc"])
    ch.set_target(last, prev, frames / info.fps, eps)
    return info, np.stack([ch.step()[0] for _ in range(frames)])


def joint_positions_cm(info, poses):
    gpos, _ = ft.pose_to_global(poses, info.skel, info.scale)
    return gpos


def check(path: Path, run: Path | None = None, golden: Path | None = None, verbose=True) -> bool:
    bundle = read_bundle(path)
    model, ref32 = rebuild_model(bundle, run)
    ort_runner, torch_runner = OrtRunner(bundle), TorchRunner(model)
    ok = True

    def report(what, good, err):
        nonlocal ok
        ok &= good
        if verbose:
            print(f"{'ok  ' if good else 'FAIL'} {what:<34} max abs err {err:.3e}")

    for name in bundle.graphs:
        for batch in (1, 3):
            args = example_inputs(model, batch=batch)[name]
            ins, outs = GRAPH_IO[name]
            feeds = {n: a.numpy() for n, a in zip(ins, args)}
            a = ort_runner.run(name, feeds)
            b = torch_runner.run(name, feeds)
            good, err = True, 0.0
            for o in outs:
                g, e = close(a[o], b[o], GRAPH_TOL_OVERRIDE.get(name, GRAPH_TOL))
                good &= g
                err = max(err, e)
            report(f"graph {name} (batch {batch})", good, err)

    info, p_ort = rollout_poses(ort_runner, bundle)
    _, p_torch = rollout_poses(torch_runner, bundle)
    good, err = close(p_ort, p_torch, ROLLOUT_TOL)
    report("roll-out 40 frames (poses)", good, err)
    span = np.ptp(joint_positions_cm(info, p_ort)[:, 0], axis=0).max()
    moving = bool(np.isfinite(p_ort).all() and 1.0 < span < 2000.0)
    report(f"roll-out moves (hip span {span:.1f} cm)", moving, 0.0)
    if ref32 is not None:
        _, p32 = rollout_poses(TorchRunner(ref32), bundle)
        drift = np.linalg.norm(joint_positions_cm(info, p_ort) - joint_positions_cm(info, p32), axis=-1).max()
        print(f"f16 drift against f32 over 40 frames: {drift:.3f} cm of joint position (max)")
        report("f16 drift < 1 cm", bool(drift < 1.0), float(drift))
    if golden is not None:
        for p in write_goldens(bundle, path.name, golden, ort_runner):
            print(f"wrote {p}")
    print("check passed" if ok else "check FAILED")
    return ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bundle", type=Path)
    ap.add_argument("--run", type=Path)
    ap.add_argument("--golden", type=Path, help="also write golden roll-outs into this folder")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    return 0 if check(args.bundle, args.run, args.golden) else 1


if __name__ == "__main__":
    sys.exit(main())
