#!/usr/bin/env python3
"""The onnxruntime peer of `rsmt bench`: the same `step` graph of a bundle in onnxruntime.

    rsmt bench --bundle X.rsmt --json OUT.json
    python benches/onnxruntime_peer.py --bundle X.rsmt --merge OUT.json

Runs the bundle's `step` graph at the batches of OUT.json's `step` table on one intra-op thread
(the first built-in style's caches; state inputs small random numbers) in two forms, and fills
`ort_us_per_char` with the faster: the caches tiled over the batch, and the caches once at
batch 1, broadcast by the graph (how rsmt feeds rows that share a style; the graph's
value-info is dropped for it, as rsmt does, when the `onnx` package is present). Measures the
machine's practical GEMM peak, numpy/OpenBLAS 1024³ sgemm on one thread, in a subprocess whose
environment has OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE removed (so OpenBLAS picks its kernel for
this CPU; the kernel is checked with threadpoolctl and printed), and fills
`peak.openblas_sgemm_gflops`. Then computes, per batch,
`ratio_vs_ort` = rsmt_us_per_char / ort_us_per_char and `fraction_of_peak` = gflops /
openblas_sgemm_gflops, and writes OUT.json back. Needs numpy, onnxruntime, safetensors and
threadpoolctl.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

SGEMM = r"""
import json, time, sys
import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits
n = int(sys.argv[1]); reps = int(sys.argv[2])
clock = time.thread_time if sys.argv[3] == "thread" else time.perf_counter
with threadpool_limits(limits=1, user_api="blas"):
    blas = [i for i in threadpool_info() if i.get("user_api") == "blas"]
    rng = np.random.default_rng(0)
    a = rng.standard_normal((n, n), dtype=np.float32)
    b = rng.standard_normal((n, n), dtype=np.float32)
    c = a @ b
    best = float("inf")
    for _ in range(reps):
        t = clock(); c = a @ b; best = min(best, clock() - t)
print(json.dumps({"gflops": 2 * n ** 3 / best / 1e9, "blas": blas}))
"""


def sgemm_peak(n: int, reps: int, clock: str) -> float:
    """numpy/OpenBLAS n³ sgemm GFLOP/s on one thread, in a clean-environment subprocess."""
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    env["OPENBLAS_NUM_THREADS"] = "1"
    out = subprocess.run([sys.executable, "-c", SGEMM, str(n), str(reps), clock], env=env, check=True,
                         capture_output=True, text=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    blas = r["blas"]
    if not blas:
        raise SystemExit("error: threadpoolctl finds no BLAS behind numpy; cannot check the sgemm kernel")
    for b in blas:
        print(f"sgemm: {b.get('internal_api')} {b.get('version')}, kernel {b.get('architecture')}, "
              f"{b.get('num_threads')} thread(s)", file=sys.stderr)
        if b.get("num_threads") != 1:
            raise SystemExit(f"error: the BLAS runs {b.get('num_threads')} threads, expected 1")
    return float(r["gflops"])


def read_bundle(path: str):
    from safetensors import safe_open

    with safe_open(path, framework="numpy") as f:
        meta = f.metadata() or {}
        if "rsmt.manifest" not in meta:
            raise SystemExit(f"error: {path}: not an .rsmt bundle (no rsmt.manifest metadata)")
        man = json.loads(meta["rsmt.manifest"])
        step = f.get_tensor("graph.step").tobytes()
        style = man["styles"][0]
        caches = {k: f.get_tensor(f"style.{style}.{k}")
                  for k in [t["name"] for t in man["graphs"]["style"]["outputs"]]}
    return man, step, caches


def step_inputs(man: dict, caches: dict, batch: int, rng, shared: bool = False) -> dict:
    """The step graph's inputs at `batch`: the style caches tiled over the batch, or with
    `shared` once at batch 1 (broadcast by the graph, as rsmt feeds rows that share a style)."""
    feeds = {}
    tp = next(iter(v.shape[1] for k, v in caches.items() if v.ndim == 3))
    for t in man["graphs"]["step"]["inputs"]:
        name = t["name"]
        if name in caches:
            c = caches[name].astype(np.float32)
            feeds[name] = c if shared else np.ascontiguousarray(np.repeat(c, batch, axis=0))
            continue
        shape = [batch if d == "batch" else (tp if d == "style_frames" else int(d)) for d in t["shape"]]
        if name in ("h", "c"):
            feeds[name] = np.zeros(shape, np.float32)
        else:
            feeds[name] = (0.1 * rng.standard_normal(shape)).astype(np.float32)
    return feeds


def time_ort(step_bytes: bytes, man: dict, caches: dict, batch: int, frames: int, clock,
             shared: bool = False) -> float:
    """Median µs per character of one step run at `batch` on one intra-op thread."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3  # the shared form's caches differ from the value-info's batch
    sess = ort.InferenceSession(step_bytes, so, providers=["CPUExecutionProvider"])
    feeds = step_inputs(man, caches, batch, np.random.default_rng(batch), shared)
    for _ in range(2):
        sess.run(None, feeds)
    times = []
    for _ in range(frames):
        t = clock()
        sess.run(None, feeds)
        times.append((clock() - t) * 1e6 / batch)
    return float(np.median(times))


def without_value_info(model: bytes) -> bytes:
    """The ONNX model without its intermediate value-info (which fixes every tensor's batch to
    the symbol `batch`), so that onnxruntime plans its buffers for the shared caches' batch 1;
    as is if the `onnx` package is absent."""
    try:
        import onnx
    except ImportError:
        return model
    m = onnx.load_from_string(model)
    del m.graph.value_info[:]
    return m.SerializeToString()


def merge(out: dict, ort_us: dict, peak: float) -> dict:
    out["peak"]["openblas_sgemm_gflops"] = peak
    for b, row in out["step"].items():
        row["ort_us_per_char"] = ort_us[b]
        row["ratio_vs_ort"] = row["rsmt_us_per_char"] / ort_us[b]
        row["fraction_of_peak"] = row["gflops"] / peak
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bundle", required=True, help="the .rsmt bundle rsmt bench ran")
    ap.add_argument("--merge", required=True, metavar="OUT.json", help="rsmt bench's JSON, updated in place")
    ap.add_argument("--frames", type=int, default=40, help="timed runs per batch size")
    ap.add_argument("--quick", action="store_true", help="3 runs per batch, a 256³ sgemm (for tests)")
    ap.add_argument("--clock", choices=["wall", "thread"], default="wall",
                    help="as rsmt bench's --clock: wall time, or this thread's CPU time (onnxruntime "
                         "runs on the calling thread with one intra-op thread)")
    a = ap.parse_args(argv)
    with open(a.merge) as f:
        out = json.load(f)
    man, step, caches = read_bundle(a.bundle)
    if out.get("bundle", {}).get("name") != man["name"]:
        raise SystemExit(f"error: {a.merge} is for bundle {out.get('bundle', {}).get('name')!r}, "
                         f"{a.bundle} is {man['name']!r}")
    frames = 3 if a.quick else a.frames
    ort_us = {}
    shared_step = without_value_info(step)
    for b in out["step"]:
        clock = time.perf_counter if a.clock == "wall" else time.thread_time
        tiled = time_ort(step, man, caches, int(b), frames, clock)
        shared = time_ort(shared_step, man, caches, int(b), frames, clock, shared=True)
        ort_us[b] = min(tiled, shared)
        print(f"onnxruntime batch {int(b):>3}: {ort_us[b]:9.1f} us per character-step (median; caches "
              f"tiled {tiled:.1f}, shared {shared:.1f})", file=sys.stderr)
    peak = sgemm_peak(256 if a.quick else 1024, 3 if a.quick else 10, a.clock)
    print(f"numpy/OpenBLAS sgemm: {peak:.1f} GFLOP/s on one thread", file=sys.stderr)
    merge(out, ort_us, peak)
    with open(a.merge, "w") as f:
        json.dump(out, f, indent=2, sort_keys=True)
        f.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
