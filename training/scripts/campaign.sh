#!/usr/bin/env bash
# The default model's continued training (the long sampler campaign), resumable across sessions.
# On a fresh machine it retrains the phase autoencoder and its labels (a bundle cannot give them
# back, about 10 minutes) and starts the sampler from models/default.rsmt; afterwards every run
# resumes RUNDIR/sampler.pt. A constant learning rate (no decay within a stretch); 30% of the
# windows bent into turns (rsmt_train.augment; TURN_PROB=0 for none); the whole transition range
# from the first step; four windows per style clip (the stage's default); SIGTERM stops it after
# the current step with a checkpoint.
# Usage: training/scripts/campaign.sh [RUNDIR]
#   NPROC=2 when the machine is otherwise idle: two one-thread torchrun processes of 16 windows
#   each (the same 32 windows a step); the checkpoint resumes in either form.
set -euo pipefail
RUN=${1:-runs/campaign}
PY=${PY:-.venv/bin/python}
NPROC=${NPROC:-1}
cd "$(dirname "$0")/../.."
RUNFLAG=--run  # torchrun takes --run for its own --run-path: its processes are given --run-dir
[ "$NPROC" -le 1 ] || RUNFLAG=--run-dir
COMMON=(--config compact --dataset bandai "$RUNFLAG" "$RUN" --threads "${THREADS:-1}" --checkpoint-every 180)
INIT=${INIT_FROM:-models/default.rsmt}
[ -f "$RUN/phase.pt" ] || $PY -m rsmt_train.train phase "${COMMON[@]}" --steps "${PAE_STEPS:-3000}"
[ -f "$RUN/labels.npz" ] || $PY -m rsmt_train.train label "${COMMON[@]}"
FROM=()
[ -f "$RUN/sampler.pt" ] || [ -f "$RUN/sampler.pt.parts" ] || FROM=(--init-from "$INIT")
# MANIFOLD_FROM=OTHER_RUN/manifold.pt: continue against a longer-trained decoder (train --manifold-from)
[ -z "${MANIFOLD_FROM:-}" ] || FROM+=(--manifold-from "$MANIFOLD_FROM")
LAUNCH=($PY -m rsmt_train.train)
[ "$NPROC" -le 1 ] || LAUNCH=($PY -m torch.distributed.run --standalone --nproc_per_node "$NPROC" -m rsmt_train.train)
exec "${LAUNCH[@]}" sampler "${COMMON[@]}" "${FROM[@]}" --steps "${SAMPLER_STEPS:-1000000}" --batch $((32 / NPROC)) \
  --lr "${LR:-3e-4}" --schedule campaign --length-ramp 1 --short-frames 0 --turn-prob "${TURN_PROB:-0.3}"
