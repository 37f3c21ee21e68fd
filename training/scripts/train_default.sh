#!/usr/bin/env bash
# The default model's training, all stages in order; re-running resumes every stage.
# Usage: training/scripts/train_default.sh [RUNDIR] (from the repository root; one torch thread a
# process). The sampler trains on the stage's fast path (its defaults: four windows per style clip,
# short transitions until the final stretch); NPROC=2 runs it as two one-thread torchrun
# processes of 16 windows each (the same 32 windows a step) on an otherwise idle machine.
set -euo pipefail
RUN=${1:-runs/compact}
PY=${PY:-.venv/bin/python}
NPROC=${NPROC:-1}
COMMON=(--config compact --dataset bandai --threads 1 --checkpoint-every 180)
cd "$(dirname "$0")/../.."
$PY -m rsmt_train.train phase "${COMMON[@]}" --run "$RUN" --steps ${PAE_STEPS:-3000}
[ -f "$RUN/labels.npz" ] || $PY -m rsmt_train.train label "${COMMON[@]}" --run "$RUN"
$PY -m rsmt_train.train phase-estimator "${COMMON[@]}" --run "$RUN" --steps ${EST_STEPS:-4000}
$PY -m rsmt_train.train manifold "${COMMON[@]}" --run "$RUN" --steps ${MANIFOLD_STEPS:-8000}
LAUNCH=($PY -m rsmt_train.train)
[ "$NPROC" -le 1 ] || LAUNCH=($PY -m torch.distributed.run --standalone --nproc_per_node "$NPROC" -m rsmt_train.train)
"${LAUNCH[@]}" sampler "${COMMON[@]}" --run-dir "$RUN" --steps ${SAMPLER_STEPS:-8000} --batch $((32 / NPROC))
