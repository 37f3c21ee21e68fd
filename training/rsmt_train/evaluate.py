"""Evaluation suite: the paper's metrics on what ships, against baselines and ground truth.

    python -m rsmt_train.evaluate --bundle X.rsmt --data DIR [--dataset bandai|100style] --out OUTDIR

Drives the **Rust runtime** through the Python binding (`bindings/python`, package `rsmt`) on
the validation takes of the data given, and writes OUTDIR/report.json, OUTDIR/report.md and
plots. The protocol (windows, conditions, methods, metrics) and its differences from the
reference's `benchmark.py` are in docs/evaluation.md. No torch is needed. This is the command
line; the suite is the `rsmt_train.evaluation` package.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .datasets import default_data_dir
from .evaluation.methods import binding_available
from .evaluation.protocol import CONDITION_BY_NAME, CONDITIONS, DATASETS, DIVERSITY_SEEDS, DIVERSITY_WINDOWS
from .evaluation.suite import EvalConfig, evaluate
from .evaluation.sweep import CASES_PER_START


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rsmt_train.evaluate", description=__doc__.split("\n")[0],
                                 epilog="Protocol and metrics: docs/evaluation.md")
    ap.add_argument("--bundle", type=Path, required=True, help="the .rsmt bundle to evaluate")
    ap.add_argument("--data", type=Path, default=None, help="data directory (default $RSMT_DATA_DIR or "
                                                            "../shared/data/mocap)")
    ap.add_argument("--dataset", default="bandai", choices=sorted(DATASETS))
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--cache", type=Path, default=None, help="preprocessing cache (default training/.cache)")
    ap.add_argument("--backend", choices=("rsmt", "reference"), default="rsmt",
                    help="rsmt: the Rust runtime via the Python binding (what ships); reference: the Python "
                         "reference loop (rsmt_train.rollout, vectorised, graphs in onnxruntime), for cross-checks")
    ap.add_argument("--split", default="val", help="take split to evaluate on (default val)")
    ap.add_argument("--seed", type=int, default=0, help="style-clip choice and window subsampling")
    ap.add_argument("--diversity-seeds", type=int, default=DIVERSITY_SEEDS, help="noisy samples per window (0: off)")
    ap.add_argument("--diversity-windows", type=int, default=DIVERSITY_WINDOWS,
                    help="diversity on a fixed random subset of at most this many windows per gap (0: all)")
    ap.add_argument("--max-windows", type=int, default=None, help="at most this many windows per gap")
    ap.add_argument("--batch", type=int, default=512, help="characters per step_batch")
    ap.add_argument("--classifier", default="default", help="style classifier ONNX, or 'none'")
    ap.add_argument("--originals-only", action="store_true", help="skip the mirrored and re-timed copies")
    ap.add_argument("--sweep-per-start", type=int, default=CASES_PER_START,
                    help="gameplay sweep cases per (style, start) (docs/evaluation.md; 0: no sweep; rsmt backend)")
    ap.add_argument("--conditions", default="", help="comma-separated subset of " +
                    ", ".join(c.name for c in CONDITIONS))
    a = ap.parse_args(argv)
    data = a.data or default_data_dir()
    if a.backend == "rsmt":
        ok, why = binding_available()
        if not ok:
            raise SystemExit(f"the rsmt Python binding is not available ({why}); build the library "
                             "(cargo build --release) or set RSMT_LIB, or use --backend reference")
    conds = [c for c in a.conditions.split(",") if c] or None
    for c in conds or []:
        if c not in CONDITION_BY_NAME:
            raise SystemExit(f"unknown condition {c!r}")
    evaluate(EvalConfig(a.bundle, data, a.dataset, a.out, cache=a.cache, backend=a.backend, split=a.split,
                        seed=a.seed, diversity_seeds=a.diversity_seeds, max_windows=a.max_windows, batch=a.batch,
                        classifier=a.classifier, originals_only=a.originals_only,
                        conditions=tuple(conds) if conds else None, diversity_windows=a.diversity_windows,
                        sweep_per_start=a.sweep_per_start))
    print((a.out / "report.md").read_text())
    print(f"wrote {a.out / 'report.json'}, {a.out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
