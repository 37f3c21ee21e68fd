"""Compare finished runs of several configs on one fixed validation set (training/RESULTS.md).

    python -m rsmt_train.size_study runs/size-small runs/size-compact runs/size-large --out study.json

Every run is scored on the same windows: `--batches` batches of 32 validation windows drawn with a
fixed seed, the sampler at a 40-frame gap (causal phase estimate, no noise), and the manifold
decoder's 26-frame reconstruction. Training losses of a single logged batch are too noisy to rank
sizes whose budgets are short; this set is the same for every run.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from .batches import SamplerBatches, manifold_batch
from .config import STAGE_CONFIGS
from .datasets import default_data_dir
from .losses import LossGeometry, manifold_rollout, sampler_rollout, tta_tables
from .runs import load_run_model
from .train_data import load_data, load_labels


def score_run(run_dir: Path, data, batches: int) -> dict:
    model = load_run_model(run_dir)
    cfg = model.cfg
    geo = LossGeometry(data.skel)
    tables = tta_tables(cfg, cfg.max_frames + 10)
    val = SamplerBatches(data, data.val_takes, np.random.default_rng(1234), cfg, 32)
    rng = np.random.default_rng(4321)
    acc: dict[str, list] = {}
    with torch.no_grad():
        for _ in range(batches):
            s = sampler_rollout(model, geo, tables, val.sample(40), est_prob=1.0, noise=False)
            for k in ("loss", "pos", "last_pos", "phase", "foot"):
                acc.setdefault(f"sampler_{k}", []).append(float(s[k]))
            m = manifold_rollout(model, geo, *manifold_batch(data, rng, data.val_takes, 32,
                                                             STAGE_CONFIGS["manifold"].window))
            for k in ("pos", "rot"):
                acc.setdefault(f"manifold_{k}", []).append(float(m[k]))
    log = [json.loads(line) for line in (run_dir / "log.jsonl").read_text().splitlines()]
    steps = {st: max((r["step"] for r in log if r["stage"] == st), default=0) for st in ("manifold", "sampler")}
    secs = {st: max((r["time"] for r in log if r["stage"] == st), default=0.0) for st in ("manifold", "sampler")}
    return {
        "run": str(run_dir), "config": cfg.name,
        "mflop_per_step": cfg.step_flops(model.layout.joints, model.layout.pos_joints) / 1e6,
        "params_sampler": sum(p.numel() for p in model.sampler.parameters()),
        "steps": steps, "train_seconds": secs,
        **{k: float(np.mean(v)) for k, v in acc.items()},
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--dataset", default="bandai")
    ap.add_argument("--data", type=Path, default=default_data_dir())
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--batches", type=int, default=8)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    cache = args.cache or (args.runs[0].parent / ".cache")
    data = load_data(args.dataset, args.data, cache)
    rows = []
    for r in args.runs:
        load_labels(data, r)  # all runs share the same labels
        rows.append(score_run(r, data, args.batches))
        print(json.dumps(rows[-1]), flush=True)
    args.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
