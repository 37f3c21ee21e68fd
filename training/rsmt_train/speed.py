"""Training throughput of the sampler stage: seconds per step and windows per second by batch size
and thread count (training/RESULTS.md, "Training speed").

    python -m rsmt_train.speed --run runs/compact --batches 16,32,64 --threads 1,2 --steps 4

Each setting runs `--steps` optimiser steps (after one warm-up step) on 40-frame transitions with
the stage's own loss, so the numbers are what `train sampler` spends per step. The model is a copy
of the run's; nothing is saved.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from .batches import SamplerBatches
from .losses import LossGeometry, sampler_rollout, tta_tables
from .runs import load_run_model
from .train_data import load_data, load_labels


def time_sampler(model, data, B: int, steps: int, L: int = 40) -> float:
    geo = LossGeometry(data.skel)
    tables = tta_tables(model.cfg, model.cfg.max_frames + 10)
    batches = SamplerBatches(data, data.train_takes, np.random.default_rng(0), model.cfg, B)
    params = [p for n, p in model.sampler.named_parameters() if not n.startswith("decoder.")]
    opt = torch.optim.Adam(params, lr=1e-4)
    times = []
    for i in range(steps + 1):
        t0 = time.perf_counter()
        out = sampler_rollout(model, geo, tables, batches.sample(L))
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        opt.step()
        if i:
            times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", type=Path, required=True)
    ap.add_argument("--batches", default="16,32,64")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    meta = json.loads((args.run / "data.json").read_text())
    data = load_data(meta["dataset"], Path(meta["data"]), args.run.parent / ".cache")
    load_labels(data, args.run)
    rows = []
    for th in map(int, args.threads.split(",")):
        torch.set_num_threads(th)
        for B in map(int, args.batches.split(",")):
            model = load_run_model(args.run)
            model.train()
            s = time_sampler(model, data, B, args.steps)
            rows.append({"threads": th, "batch": B, "s_per_step": s, "windows_per_s": B / s,
                         "windows_per_cpu_s": B / (s * th)})
            print(json.dumps(rows[-1]), flush=True)
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
