"""Regenerate the committed test fixtures: the tiny random bundle and its golden roll-outs.

    .venv/bin/python -m rsmt_train.fixtures            # writes tests/fixtures/

Golden files (docs/bundle.md §7) are written from the reference roll-out (rsmt_train.rollout)
running the bundle's graphs in onnxruntime, so the runtime is held to exactly what ships.

The bundle is format 2 with digests and rotation ranges (docs/bundle.md §5.1). A random model has
no training data: the means are its start clip's (as `python -m rsmt_train.bundle upgrade IN OUT
--rot-from-starts` computes them) and every range is π, since a random model's poses are nowhere
near any real range and the golden and flag tests expect no `OUT_OF_RANGE` (tests of the flag
narrow the ranges themselves). Only new random weights (another torch or exporter) change the
other tensors; then the golden files must be regenerated with it, as this does.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import save_file

from .bundle import GRAPH_IO, read_bundle, write_bundle
from .config import TINY
from .constants import ROOT
from .export import random_bundle
from .goldens import write_goldens
from .graphs import TorchRunner, example_inputs

FIXTURES = ROOT / "tests" / "fixtures"


def write_graph_io(model, out_dir: Path) -> Path:
    """Inputs and PyTorch outputs of every graph at batch 3: `graph_io.safetensors`.

    Tensor names are `<graph>.in.<input>` and `<graph>.out.<output>`; the runtime's tract test
    runs each graph on the inputs and compares (the export check of the Rust side).
    """
    runner = TorchRunner(model)
    tensors = {}
    for name, (ins, _) in GRAPH_IO.items():
        feeds = {n: a.numpy() for n, a in zip(ins, example_inputs(model, batch=3)[name])}
        outs = runner.run(name, feeds)
        tensors.update({f"{name}.in.{k}": v.astype(np.float32) for k, v in feeds.items()})
        tensors.update({f"{name}.out.{k}": v.astype(np.float32) for k, v in outs.items()})
    path = out_dir / "graph_io.safetensors"
    save_file(tensors, str(path))
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=FIXTURES)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    bundle, model = random_bundle(TINY, seed=0)
    bundle.stats["rot_range"] = np.full_like(bundle.stats["rot_range"], np.pi)  # see the docstring
    write_bundle(args.out / "tiny.rsmt", bundle)
    written = read_bundle(args.out / "tiny.rsmt")
    assert written.verified and "rot_mean" in written.stats, "the fixture is format 2 with rotation ranges"
    print(f"wrote {write_graph_io(model, args.out)}")
    for p in write_goldens(bundle, "tiny.rsmt", args.out):
        print(f"wrote {p.relative_to(ROOT) if p.is_relative_to(ROOT) else p}")
    print(f"wrote {args.out / 'tiny.rsmt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
