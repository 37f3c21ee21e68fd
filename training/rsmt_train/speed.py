"""Training throughput of the sampler stage (training/RESULTS.md, "Training speed"): seconds per
step and windows per second and per CPU-second by batch size, thread count and precision, or a
profile of one step by component.

    python -m rsmt_train.speed --run runs/compact --batches 16,32,64 --threads 1,2 --precision fp32,bf16
    python -m rsmt_train.speed --run runs/compact --profile --precision bf16
    python -m rsmt_train.speed --run runs/compact --learn 50 --precision fp32,bf16 --lengths ramp,short

Each setting runs `--steps` optimiser steps (after one warm-up step) on 40-frame transitions with
the stage's own loss, backward, gradient clipping and Adam, so the numbers are what `train sampler`
spends per step in one process. CPU seconds are the process's (`time.process_time`). The model is
a copy of the run's; nothing is saved. `--profile` runs torch.profiler over `--steps` steps and
charges every operator, forward and backward (autograd's backward nodes by their forward
operator's sequence number), to the network part whose forward ran it.

`--learn STEPS` measures what a setting learns for its cost: the run's sampler is replaced by a
fresh one (`--learn-seed`; the run's decoder, phase networks and style statistics kept), trained
STEPS steps with the stage's losses and learning-rate schedule for a STEPS-step run, windows,
noise and transition lengths drawn from (seed, step) as `train sampler` draws them
(`--lengths ramp`: the bound ramping to the whole range over the first tenth; `short`, the
stage's: at most `short_frames` frames until `long_from` of the steps, then the whole range),
and scored on fixed validation batches (the validation split, fp32, no noise, the estimated start
phase) of 40 and of `max_frames` frames. Windows per CPU-second there is over the whole run, its
transition lengths included.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile, record_function

from . import parallel
from .batches import SamplerBatches
from .config import ADAM_BETAS, GRAD_CLIP, STAGE_CONFIGS
from .constants import FPS
from .losses import LossGeometry, sampler_rollout, tta_tables
from .nets import Model
from .runs import load_run_model
from .stages import transition_frames
from .train_data import load_data, load_labels

HP = STAGE_CONFIGS["sampler"]
GLUE = "roll-out glue (pose and phase update, concatenation, style-cache gradients)"
# network parts by module path prefix (the first match names the part; a shared module has its
# first path); the outermost part around an operator wins
PARTS = (("manifold.decoder", "frozen manifold decoder (the sampler's)"), ("sampler.film", "FiLM blocks (AdaIN, attention)"),
         ("sampler.lstm", "LSTM"), ("sampler.head", "head"), ("sampler.", "state, offset and target encoders"),
         ("phase_estimator", "phase estimator (no grad)"))


def sampler_step(model, geo, tables, batches, params, opt, L: int, precision: str):
    """One training step of the sampler stage, as runs.Trainer takes it (one stream)."""
    with parallel.autocast(torch.device("cpu"), precision):
        out = sampler_rollout(model, geo, tables, batches.sample(L), est_prob=HP.est_prob, weights=HP.losses)
    opt.zero_grad(set_to_none=True)
    out["loss"].backward()
    torch.nn.utils.clip_grad_norm_(params, GRAD_CLIP)
    opt.step()


def setup(model, data, B: int, per_clip: int = 1):
    model.train()
    for p in model.manifold.parameters():
        p.requires_grad_(False)
    geo = LossGeometry(data.skel)
    tables = tta_tables(model.cfg, model.cfg.max_frames + 10)
    batches = SamplerBatches(data, data.train_takes, np.random.default_rng(0), model.cfg, B, per_clip=per_clip)
    params = [p for p in model.sampler.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=1e-4, betas=ADAM_BETAS, amsgrad=True)
    return geo, tables, batches, params, opt


def time_sampler(model, data, B: int, steps: int, precision: str = "fp32", L: int = 40, per_clip: int = 1) -> dict:
    """Median wall and CPU seconds per step."""
    geo, tables, batches, params, opt = setup(model, data, B, per_clip)
    wall, cpu = [], []
    for i in range(steps + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        sampler_step(model, geo, tables, batches, params, opt, L, precision)
        if i:
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    return {"s_per_step": float(np.median(wall)), "cpu_s_per_step": float(np.median(cpu))}


def profile_sampler(model, data, B: int, steps: int, precision: str = "fp32", L: int = 40, per_clip: int = 1) -> dict:
    """Milliseconds per step by part (`charge`), over `steps` profiled steps after a warm-up. The
    profiler times operators by the wall clock, so "python" is the step's wall time outside every
    operator; on a busy machine, compare shares of the step, not milliseconds."""
    geo, tables, batches, params, opt = setup(model, data, B, per_clip)
    names = {m: n for n, m in model.named_modules()}
    ranges = []

    def enter(mod, _):
        part = next((p for pre, p in PARTS if names[mod].startswith(pre)), None)
        ranges.append(record_function(f"part: {part}") if part else None)
        if ranges[-1] is not None:
            ranges[-1].__enter__()

    def leave(mod, *_):
        r = ranges.pop()
        if r is not None:
            r.__exit__(None, None, None)

    def labelled(fn, part):
        def run(*a, **k):
            with record_function(f"part: {part}"):
                return fn(*a, **k)
        return run

    hooks = [h for m in model.modules() if m is not model and m is not model.sampler
             for h in (m.register_forward_pre_hook(enter), m.register_forward_hook(leave))]
    S = model.sampler
    S.encode_style = labelled(S.encode_style, "style encoding (convolutions, FiLM caches), once per window")
    geo.positions = labelled(geo.positions, "losses (forward kinematics, 6D)")
    batches.sample = labelled(batches.sample, "batch making (numpy)")
    sampler_step(model, geo, tables, batches, params, opt, L, precision)  # warm-up

    def step():
        with parallel.autocast(torch.device("cpu"), precision):
            out = sampler_rollout(model, geo, tables, batches.sample(L), est_prob=HP.est_prob, weights=HP.losses)
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        with record_function("part: optimiser (clipping, Adam)"):
            torch.nn.utils.clip_grad_norm_(params, GRAD_CLIP)
            opt.step()

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            step()
        wall, cpu = (time.perf_counter() - t0) / steps, (time.process_time() - c0) / steps
    for h in hooks:
        h.remove()
    parts = charge(prof.events(), steps)
    return {"wall_ms_per_step_profiled": 1000 * wall, "cpu_ms_per_step_profiled": 1000 * cpu, "parts_ms": parts,
            "python_ms": 1000 * wall - sum(parts.values())}


def fresh_sampler(model: Model, seed: int = 0) -> Model:
    """`model` with its sampler's trained weights re-initialised (torch's default init, `seed`);
    the decoder (the manifold's), the style input statistics and everything else kept."""
    torch.manual_seed(seed)
    new = Model(model.layout, model.cfg, FPS)
    state, fresh = model.state_dict(), new.state_dict()
    for k, v in state.items():
        trained = k.startswith("sampler.") and not k.startswith("sampler.decoder.") and not k.endswith((".mean", ".std"))
        if not trained:
            fresh[k] = v
    new.load_state_dict(fresh)
    return new


def learn_sampler(model, data, B: int, steps: int, precision: str = "fp32", lengths: str = "short",
                  per_clip: int = 1, val_batches: int = 4, seed: int = 0) -> dict:
    """Train a fresh sampler for `steps` steps (module docstring); its CPU seconds, windows and
    validation losses."""
    model = fresh_sampler(model, seed)
    geo, tables, batches, params, opt = setup(model, data, B, per_clip)
    if lengths not in ("ramp", "short"):
        raise SystemExit(f"--lengths {lengths!r}: ramp or short")
    hp = replace(HP, steps=steps, short_frames=HP.short_frames if lengths == "short" else 0)
    val = SamplerBatches(data, data.val_takes, np.random.default_rng(HP.val_seed), model.cfg, B)
    val = {L: [val.sample(L) for _ in range(val_batches)] for L in (HP.val_frames, model.cfg.max_frames)}
    frames = 0
    c0 = time.process_time()
    for step in range(steps):
        rng = np.random.default_rng([seed, step])
        torch.manual_seed(seed * 100003 + step)
        L = transition_frames(hp, model.cfg, seed + HP.seed, step)
        for g in opt.param_groups:
            g["lr"] = hp.lr_at(step)
        with parallel.autocast(torch.device("cpu"), precision):
            out = sampler_rollout(model, geo, tables, batches.sample(L, rng=rng), est_prob=HP.est_prob, weights=HP.losses)
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        torch.nn.utils.clip_grad_norm_(params, GRAD_CLIP)
        opt.step()
        frames += L
    cpu = time.process_time() - c0
    model.eval()
    scores = {}
    with torch.no_grad():
        for L, bs in val.items():
            outs = [sampler_rollout(model, geo, tables, b, est_prob=1.0, noise=False, weights=HP.losses) for b in bs]
            for k in ("loss", "pos", "last_pos"):
                scores[f"val{L}_{k}"] = float(np.mean([float(o[k]) for o in outs]))
    return {"seed": seed, "steps": steps, "windows": steps * B, "mean_frames": frames / steps, "cpu_s": cpu,
            "windows_per_cpu_s": steps * B / cpu, **scores}


def charge(events, steps: int) -> dict:
    """Self time (ms per step) of every operator, by "part | forward/backward": an operator counts
    to the outermost `part:` range around it; a backward node and the operators it runs, to the
    part of the forward operator that made the node (the last one with its sequence number). A
    range's own time (Python between its operators) is "part | python"."""
    def part_of(e):
        part = None
        while e is not None:
            if e.name.startswith("part: "):
                part = e.name[len("part: "):]
            e = e.cpu_parent
        return part

    def backward_node(e):
        while e is not None and not e.name.startswith("autograd::engine::evaluate_function"):
            e = e.cpu_parent
        return e

    fwd = {}
    for e in events:
        if e.sequence_nr >= 0 and backward_node(e) is None:
            fwd[e.sequence_nr] = part_of(e) or GLUE
    ms = defaultdict(float)
    for e in events:
        if e.name.startswith("part: "):  # its own time: Python (numpy for the batches) between operators
            part = part_of(e)
            ms[part if part.startswith(("batch", "optimiser")) else f"{part} | python"] += e.self_cpu_time_total / 1e3 / steps
            continue
        node = backward_node(e)
        if node is not None:
            key = f"{fwd.get(node.sequence_nr, GLUE)} | backward"
        else:
            part = part_of(e) or GLUE
            key = part if part.startswith(("batch", "optimiser")) else f"{part} | forward"
        ms[key] += e.self_cpu_time_total / 1e3 / steps
    return dict(sorted(ms.items(), key=lambda kv: -kv[1]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", type=Path, required=True)
    ap.add_argument("--batches", default="16,32,64")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--precision", default="fp32", help="comma-separated: fp32, bf16")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--clip-windows", default=str(HP.clip_windows), help="comma-separated: training windows per style clip")
    ap.add_argument("--profile", action="store_true", help="profile --steps steps by part (first batch, thread, precision)")
    ap.add_argument("--learn", type=int, default=0, metavar="STEPS",
                    help="train a fresh sampler this many steps per setting and score it (first thread count)")
    ap.add_argument("--learn-seed", type=int, default=0, help="--learn: the fresh sampler's and its windows' seed")
    ap.add_argument("--lengths", default="short", help="--learn: comma-separated transition-length schedules, "
                    "ramp or short")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    meta = json.loads((args.run / "data.json").read_text())
    data = load_data(meta["dataset"], Path(meta["data"]), Path(meta.get("pack", args.run.parent / ".cache")))
    load_labels(data, args.run)
    rows = []
    for th in map(int, args.threads.split(",")):
        torch.set_num_threads(th)
        for prec in args.precision.split(","):
            for per_clip in map(int, args.clip_windows.split(",")):
                for B in map(int, args.batches.split(",")):
                    model = load_run_model(args.run)
                    row = {"threads": th, "batch": B, "precision": prec, "clip_windows": per_clip}
                    if args.learn:
                        for lengths in args.lengths.split(","):
                            rows.append({**row, "lengths": lengths,
                                         **learn_sampler(model, data, B, args.learn, prec, lengths, per_clip,
                                                        seed=args.learn_seed)})
                            print(json.dumps(rows[-1]), flush=True)
                        continue
                    if args.profile:
                        rows.append({**row, **profile_sampler(model, data, B, args.steps, prec, per_clip=per_clip)})
                        print(json.dumps(rows[-1], indent=1), flush=True)
                        break
                    t = time_sampler(model, data, B, args.steps, prec, per_clip=per_clip)
                    rows.append({**row, **t, "windows_per_s": B / t["s_per_step"],
                                 "windows_per_cpu_s": B / t["cpu_s_per_step"]})
                    print(json.dumps(rows[-1]), flush=True)
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
