#!/usr/bin/env bash
# Time-boxed sampler training, made for a rented GPU: resume a checkpoint (a sampler.pt, or the
# .parts index of a split one) or start from a bundle, train for M minutes of wall time (counted
# from the trainer's start), stop with a checkpoint in files of at most 16 MiB
# (CHECKPOINT_MIB) and export a bundle (f16).
#
#   training/scripts/gpu_train.sh --minutes M --from CHECKPOINT_OR_BUNDLE [--device cuda|cpu]
#       [--cache PACK] [--run RUNDIR] [--out BUNDLE] [--config NAME] [-- more train arguments]
#
# --cache: a data pack (python -m rsmt_train.pack; it carries the phase labels and the phase
# autoencoder), else the data of RSMT_DATA_DIR with RUNDIR's labels.npz. The campaign's settings
# (constant LR, the full transition range, TURN_PROB of the windows turned); NPROC > 1 runs that
# many processes under torchrun (one GPU each). RUNDIR (default runs/gpu) keeps the run: calling
# the script again resumes it. Paths are relative to the current directory.
set -euo pipefail
MINUTES= FROM= DEVICE=cuda CACHE= RUN=runs/gpu OUT= CONFIG=compact
while [ $# -gt 0 ]; do
  case "$1" in
    --minutes) MINUTES=$2; shift 2 ;;
    --from) FROM=$2; shift 2 ;;
    --device) DEVICE=$2; shift 2 ;;
    --cache) CACHE=$2; shift 2 ;;
    --run) RUN=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    --config) CONFIG=$2; shift 2 ;;
    --) shift; break ;;
    *) echo "gpu_train.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
[ -n "$MINUTES" ] && [ -n "$FROM" ] || { echo "usage: gpu_train.sh --minutes M --from CHECKPOINT_OR_BUNDLE ..." >&2; exit 2; }
PY=${PY:-$(cd "$(dirname "$0")/../.." && pwd)/.venv/bin/python}
OUT=${OUT:-$RUN/sampler.rsmt}
START=()
if [ ! -e "$RUN/sampler.pt" ] && [ ! -e "$RUN/sampler.pt.parts" ]; then
  case "$FROM" in
    *.rsmt) START=(--init-from "$FROM") ;;
    *) START=(--resume-from "$FROM") ;;
  esac
fi
DATA=()
[ -z "$CACHE" ] || DATA=(--cache "$CACHE")
LAUNCH=($PY -m rsmt_train.train)
[ "${NPROC:-1}" -le 1 ] || LAUNCH=($PY -m torch.distributed.run --standalone --nproc_per_node "$NPROC" -m rsmt_train.train)
"${LAUNCH[@]}" sampler --config "$CONFIG" --run-dir "$RUN" "${DATA[@]}" --device "$DEVICE" --minutes "$MINUTES" \
  --checkpoint-mib "${CHECKPOINT_MIB:-16}" --steps "${SAMPLER_STEPS:-1000000}" --lr "${LR:-3e-4}" \
  --schedule campaign --length-ramp 1 --short-frames 0 --turn-prob "${TURN_PROB:-0.3}" "${START[@]}" "$@"
$PY -m rsmt_train.export --config "$CONFIG" --run "$RUN" --f16 --out "$OUT"
