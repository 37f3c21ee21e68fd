#!/usr/bin/env bash
# The default model's training, all stages in order; re-running resumes every stage.
# Usage: training/scripts/train_default.sh [RUNDIR] (from the repository root; one torch thread).
set -euo pipefail
RUN=${1:-runs/compact}
PY=${PY:-.venv/bin/python}
COMMON=(--config compact --dataset bandai --run "$RUN" --threads 1 --checkpoint-every 180)
cd "$(dirname "$0")/../.."
$PY -m rsmt_train.train phase "${COMMON[@]}" --steps ${PAE_STEPS:-3000}
[ -f "$RUN/labels.npz" ] || $PY -m rsmt_train.train label "${COMMON[@]}"
$PY -m rsmt_train.train phase-estimator "${COMMON[@]}" --steps ${EST_STEPS:-4000}
$PY -m rsmt_train.train manifold "${COMMON[@]}" --steps ${MANIFOLD_STEPS:-8000}
$PY -m rsmt_train.train sampler "${COMMON[@]}" --steps ${SAMPLER_STEPS:-8000}
