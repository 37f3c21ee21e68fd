"""Training CLI: the five stages, in order, each resumable from its checkpoint in RUNDIR.

    python -m rsmt_train.train phase           --config compact --data DIR --run runs/compact --steps 3000
    python -m rsmt_train.train label           --config compact --data DIR --run runs/compact
    python -m rsmt_train.train phase-estimator --config compact --data DIR --run runs/compact --steps 3000
    python -m rsmt_train.train manifold        --config compact --data DIR --run runs/compact --steps 20000
    python -m rsmt_train.train sampler         --config compact --data DIR --run runs/compact --steps 20000

Each stage starts from the previous stage's final weights (RUNDIR/<stage>.pt), or from a bundle
(`--init-from X.rsmt`, whose ONNX initializers carry every weight the runtime uses). Checkpoints
are written every `--checkpoint-every` seconds and at the end; re-running a stage resumes it.
Loss curves go to RUNDIR/<stage>_loss.png and RUNDIR/log.jsonl.

Under `torchrun --nproc_per_node N -m rsmt_train.train STAGE --run-dir RUNDIR ...` the processes
train one model with DistributedDataParallel (rsmt_train.parallel), `--batch` windows each;
`--device cuda` puts each on its own GPU. `--minutes` stops a stage after that much wall time
(from the command's start), with a checkpoint.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

import torch

from . import parallel
from .config import STAGE_CONFIGS, StageConfig, get_config
from .constants import FPS
from .datasets import CONFIGS as DATASETS
from .datasets import default_data_dir
from .layout import Layout
from .nets import Model
from .runs import STAGES, Loop, Run, init_from_bundle, load_checkpoint, share_phase
from .stages import stage_label, stage_manifold, stage_phase, stage_phase_estimator, stage_sampler
from .train_data import load_data

STAGE_FUNCTIONS = {"phase": stage_phase, "phase-estimator": stage_phase_estimator, "manifold": stage_manifold,
                   "sampler": stage_sampler}


def stage_config(stage: str, steps: int, batch: int, lr: float, schedule: str, length_ramp: int | None,
                 turn_prob: float = 0.0, manifold_frames: int = 0, short_frames: int | None = None,
                 long_from: float | None = None, clip_windows: int = 0) -> StageConfig:
    """The stage's hyperparameters with the command line's (0 or None: the stage's own;
    `long_from` a share of the steps, or a step when > 1)."""
    hp = STAGE_CONFIGS[stage]
    hp = replace(hp, steps=steps or hp.steps, batch=batch or hp.batch)
    if stage in ("manifold", "sampler"):  # --lr and --turn-prob are theirs
        hp = replace(hp, lr=lr or hp.lr, turn_prob=turn_prob)
    if stage == "manifold":
        hp = replace(hp, window=manifold_frames or hp.window)
    if stage == "sampler":  # --schedule and --length-ramp are the sampler's
        if schedule == "campaign":  # a constant rate, for a run continued over many sessions
            hp = replace(hp, decay_from=None)
        if length_ramp is not None:
            hp = replace(hp, length_ramp=length_ramp)
        if short_frames is not None:
            hp = replace(hp, short_frames=short_frames)
        if long_from is not None:
            hp = replace(hp, long_from=int(long_from) if long_from > 1 else Fraction(long_from).limit_denominator(1000))
        if clip_windows:
            hp = replace(hp, clip_windows=clip_windows)
    return hp


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", choices=STAGES)
    ap.add_argument("--config", required=True)
    ap.add_argument("--data", type=Path, default=default_data_dir())
    ap.add_argument("--dataset", default="bandai", choices=sorted(DATASETS))
    ap.add_argument("--run", "--run-dir", dest="run", type=Path, required=True,
                    help="the run directory (under torchrun spell it --run-dir: torchrun reads --run as its --run-path)")
    ap.add_argument("--cache", type=Path, default=None, help="preprocessing cache (default RUNDIR/../.cache)")
    ap.add_argument("--heldout", default="", help="comma-separated styles kept out of training")
    ap.add_argument("--steps", type=int, default=0, help="total steps of this stage (0 = the stage default)")
    ap.add_argument("--batch", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--checkpoint-every", type=float, default=180.0, help="seconds between checkpoints")
    ap.add_argument("--lr", type=float, default=0.0, help="peak learning rate (0 = the stage default)")
    ap.add_argument("--schedule", default="linear", choices=("linear", "campaign"),
                    help="sampler learning-rate schedule: linear decay over the second half, or constant")
    ap.add_argument("--length-ramp", type=int, default=None,
                    help="sampler steps over which the transition-length bound grows to max_frames "
                    "(default a tenth of --steps; 1 = the full range from the start)")
    ap.add_argument("--short-frames", type=int, default=None,
                    help="sampler: transitions of at most this many frames until --long-from (0: none)")
    ap.add_argument("--long-from", type=float, default=None,
                    help="sampler: where the final stretch over the whole transition range starts (a share of "
                    "--steps, or a step number when > 1)")
    ap.add_argument("--clip-windows", type=int, default=0,
                    help="sampler: training windows that read one style clip (0 = the stage default)")
    ap.add_argument("--turn-prob", type=float, default=0.0,
                    help="manifold, sampler: share of training windows bent into turns (rsmt_train.augment; 0: none)")
    ap.add_argument("--manifold-frames", type=int, default=0,
                    help="manifold: frames per training window (0 = the stage default, 26; the first two give "
                    "the start state)")
    ap.add_argument("--manifold-from", type=Path,
                    help="sampler: continue against the manifold weights of this checkpoint (a run's manifold.pt)")
    ap.add_argument("--init-from", type=Path, help="start from the weights of a bundle")
    ap.add_argument("--phase-from", type=Path, help="take the phase autoencoder, its labels and the phase "
                    "estimator from another run on the same data (configs that share them, e.g. a size study)")
    ap.add_argument("--resume-from", type=Path,
                    help="resume this checkpoint (a <stage>.pt or its .parts index) when RUNDIR has none of the stage")
    ap.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    ap.add_argument("--precision", default="auto", choices=parallel.PRECISIONS,
                    help="forward pass: bf16 autocast or fp32; auto: bf16 for the stages whose loss holds in it, "
                    "on devices that compute it natively")
    ap.add_argument("--streams", type=int, default=1,
                    help="window streams per process: --batch splits into this many sub-batches, each drawn as "
                    "one torchrun process would (one process with --streams N steps as N processes do)")
    ap.add_argument("--minutes", type=float, default=0.0, help="stop after this much wall time, with a checkpoint")
    ap.add_argument("--checkpoint-mib", type=float, default=0.0,
                    help="write checkpoints as files of at most this many MiB (0: one file)")
    args = ap.parse_args(argv)
    t0 = time.time()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    procs = parallel.start(args.device)
    cfg = get_config(args.config)
    cache = args.cache or (args.run.parent / ".cache")
    data = load_data(args.dataset, args.data, cache, [s for s in args.heldout.split(",") if s])
    skel = data.skel
    layout = Layout(skel.num_joints, skel.num_pos_joints)
    if procs.main:  # rank 0 writes config.json and data.json, the others read them
        run = Run(args.run, cfg, layout)
        run.record_data(args.dataset, args.data, args.heldout, data, pack=cache if cache.is_file() else None)
    procs.barrier()
    run = run if procs.main else Run(args.run, cfg, layout)
    model = Model(layout, cfg, FPS)
    say = print if procs.main else (lambda *_: None)
    state, src = run.latest_model_state(args.stage if args.stage != "label" else "phase")
    if state is None and args.resume_from:
        state, src = load_checkpoint(args.resume_from), args.resume_from
    if state is not None:
        model.load_state_dict(state["model"])
        say(f"{args.stage}: starting from {src} weights")
    elif data.pae_state:
        model.load_state_dict({k: torch.from_numpy(v) for k, v in data.pae_state.items()}, strict=False)
        say(f"{args.stage}: the phase autoencoder of the data pack {cache}")
    if args.init_from:
        n = init_from_bundle(model, args.init_from)
        say(f"{args.stage}: {n} tensors from {args.init_from}")
    if args.phase_from and state is None:
        n = share_phase(model, run, args.phase_from)
        say(f"{args.stage}: {n} phase tensors and the labels from {args.phase_from}")
    model.to(procs.device)
    if args.stage == "label":
        if procs.main:
            stage_label(model, data, run)
        parallel.stop(procs)
        return 0
    hp = stage_config(args.stage, args.steps, args.batch, args.lr, args.schedule, args.length_ramp,
                      args.turn_prob, args.manifold_frames, args.short_frames, args.long_from,
                      args.clip_windows)
    loop = Loop(checkpoint_every=args.checkpoint_every, procs=procs, streams=args.streams, precision=args.precision,
                deadline=t0 + 60 * args.minutes if args.minutes > 0 else None, part_mib=args.checkpoint_mib,
                resume_from=args.resume_from)
    extra = {"manifold_from": args.manifold_from} if args.stage == "sampler" else {}
    STAGE_FUNCTIONS[args.stage](model, data, run, hp, args.seed, loop, **extra)
    parallel.stop(procs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
