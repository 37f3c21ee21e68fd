#!/usr/bin/env bash
# The size study of training/RESULTS.md: small, compact and large trained on an equal short budget
# (manifold then sampler, same steps, same batches, same seed), sharing the phase autoencoder, its
# labels and the phase estimator of a finished run, then scored on one fixed validation set.
#   training/scripts/size_study.sh PHASE_RUN OUTDIR      # e.g. runs/compact runs/size
set -euo pipefail
PHASE_RUN=${1:?usage: size_study.sh PHASE_RUN OUTDIR}
OUT=${2:?usage: size_study.sh PHASE_RUN OUTDIR}
PY=${PY:-.venv/bin/python}
cd "$(dirname "$0")/../.."
M=${MANIFOLD_STEPS:-800}
S=${SAMPLER_STEPS:-150}
for cfg in ${CONFIGS:-small compact large}; do
  common=(--config "$cfg" --dataset bandai --run "$OUT/$cfg" --cache "$PHASE_RUN/../.cache" --threads 1
          --phase-from "$PHASE_RUN")
  $PY -m rsmt_train.train manifold "${common[@]}" --steps "$M"
  $PY -m rsmt_train.train sampler "${common[@]}" --steps "$S"
done
$PY -m rsmt_train.size_study $(for cfg in ${CONFIGS:-small compact large}; do echo "$OUT/$cfg"; done) \
  --cache "$PHASE_RUN/../.cache" --out "$OUT/study.json"
