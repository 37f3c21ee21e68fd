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
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import torch

from .config import STAGE_CONFIGS, StageConfig, get_config
from .constants import FPS
from .datasets import CONFIGS as DATASETS
from .datasets import default_data_dir
from .layout import Layout
from .nets import Model
from .runs import STAGES, Run, init_from_bundle, share_phase
from .stages import stage_label, stage_manifold, stage_phase, stage_phase_estimator, stage_sampler
from .train_data import load_data

STAGE_FUNCTIONS = {"phase": stage_phase, "phase-estimator": stage_phase_estimator, "manifold": stage_manifold,
                   "sampler": stage_sampler}


def stage_config(stage: str, steps: int, batch: int, lr: float, schedule: str, length_ramp: int | None,
                 turn_prob: float = 0.0, manifold_frames: int = 0) -> StageConfig:
    """The stage's hyperparameters with the command line's (0 or None: the stage's own)."""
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
    return hp


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", choices=STAGES)
    ap.add_argument("--config", required=True)
    ap.add_argument("--data", type=Path, default=default_data_dir())
    ap.add_argument("--dataset", default="bandai", choices=sorted(DATASETS))
    ap.add_argument("--run", type=Path, required=True)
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
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    cfg = get_config(args.config)
    cache = args.cache or (args.run.parent / ".cache")
    data = load_data(args.dataset, args.data, cache, [s for s in args.heldout.split(",") if s])
    skel = data.skel
    layout = Layout(skel.num_joints, skel.num_pos_joints)
    run = Run(args.run, cfg, layout)
    run.record_data(args.dataset, args.data, args.heldout, data)
    model = Model(layout, cfg, FPS)
    state, src = run.latest_model_state(args.stage if args.stage != "label" else "phase")
    if state is not None:
        model.load_state_dict(state["model"])
        print(f"{args.stage}: starting from {src} weights")
    if args.init_from:
        n = init_from_bundle(model, args.init_from)
        print(f"{args.stage}: {n} tensors from {args.init_from}")
    if args.phase_from and state is None:
        n = share_phase(model, run, args.phase_from)
        print(f"{args.stage}: {n} phase tensors and the labels from {args.phase_from}")
    if args.stage == "label":
        stage_label(model, data, run)
        return 0
    hp = stage_config(args.stage, args.steps, args.batch, args.lr, args.schedule, args.length_ramp,
                      args.turn_prob, args.manifold_frames)
    extra = {"manifold_from": args.manifold_from} if args.stage == "sampler" else {}
    STAGE_FUNCTIONS[args.stage](model, data, run, hp, args.seed, args.checkpoint_every, **extra)
    return 0


if __name__ == "__main__":
    sys.exit(main())
