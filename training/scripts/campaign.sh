#!/usr/bin/env bash
# The default model's continued training (the long sampler campaign), resumable across sessions.
# On a fresh machine it retrains the phase autoencoder and its labels (a bundle cannot give them
# back, about 10 minutes) and starts the sampler from models/default.rsmt; afterwards every run
# resumes RUNDIR/sampler.pt. A constant learning rate (no decay within a stretch); 30% of the
# windows bent into turns (rsmt_train.augment; TURN_PROB=0 for none); SIGTERM stops
# it after the current step with a checkpoint.
# Usage: training/scripts/campaign.sh [RUNDIR]   (THREADS=2 when the machine is otherwise idle)
set -euo pipefail
RUN=${1:-runs/campaign}
PY=${PY:-.venv/bin/python}
cd "$(dirname "$0")/../.."
COMMON=(--config compact --dataset bandai --run "$RUN" --threads "${THREADS:-1}" --checkpoint-every 180)
INIT=${INIT_FROM:-models/default.rsmt}
[ -f "$RUN/phase.pt" ] || $PY -m rsmt_train.train phase "${COMMON[@]}" --steps "${PAE_STEPS:-3000}"
[ -f "$RUN/labels.npz" ] || $PY -m rsmt_train.train label "${COMMON[@]}"
FROM=()
[ -f "$RUN/sampler.pt" ] || FROM=(--init-from "$INIT")
# MANIFOLD_FROM=OTHER_RUN/manifold.pt: continue against a longer-trained decoder (train --manifold-from)
[ -z "${MANIFOLD_FROM:-}" ] || FROM+=(--manifold-from "$MANIFOLD_FROM")
exec $PY -m rsmt_train.train sampler "${COMMON[@]}" "${FROM[@]}" --steps "${SAMPLER_STEPS:-1000000}" \
  --lr "${LR:-3e-4}" --schedule campaign --length-ramp 1 --turn-prob "${TURN_PROB:-0.3}"
