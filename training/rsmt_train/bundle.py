"""Write, read and validate `.rsmt` bundles (docs/bundle.md, bundle v1). No torch needed.

`validate(path_or_bytes)` is the Python side of the contract; `src/bundle.rs` is the runtime's.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FORMAT = 1
GRAPHS_REQUIRED = ("style", "target", "step", "phase")
GRAPHS_OPTIONAL = ("pae",)
CACHE_NAMES = tuple(f"film{i}_{n}" for i in (1, 2) for n in ("gamma", "beta", "keys", "values"))
NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_-]*$")

STEP_INPUTS = ("pos", "vel", "rot", "phase", "h", "c", "target_pos", "target_rot", "target_latent", "tta_enc",
               "tta_style", "noise") + CACHE_NAMES
STEP_OUTPUTS = ("pos_next", "vel_next", "rot_next", "phase_next", "h_next", "c_next")
GRAPH_IO = {
    "style": (("clip",), CACHE_NAMES),
    "target": (("target",), ("target_latent",)),
    "step": (STEP_INPUTS, STEP_OUTPUTS),
    "phase": (("context",), ("phase",)),
    "pae": (("window",), ("phase", "amplitude", "frequency")),
}


class BundleError(ValueError):
    pass


@dataclass
class Bundle:
    manifest: dict
    graphs: dict  # name -> ONNX bytes
    stats: dict  # "pos_mean", "pos_std" -> arrays
    styles: dict = field(default_factory=dict)  # name -> {cache name -> array (1, ...)}
    starts: dict = field(default_factory=dict)  # name -> (T, 10+4J)

    @property
    def dims(self) -> dict:
        return self.manifest["dims"]


def expected_sizes(dims: dict) -> dict:
    J, Jp, P = dims["joints"], dims["pos_joints"], dims["phase"]
    return {
        "pose": 10 + 4 * J,
        "state": 6 * Jp + 6 * J,
        "offset": 3 * Jp + 6 * J,
        "style_channels": 12 * (J - 1),
        "phase": 2 * P,
        "pae_channels": 3 * J,
    }


def graph_desc(onnx_bytes: bytes) -> dict:
    """Inputs and outputs of an ONNX model as the manifest lists them."""
    import onnx

    m = onnx.load_from_string(onnx_bytes)
    dt = {1: "f32", 10: "f16", 7: "i64", 6: "i32"}

    def io(vi):
        t = vi.type.tensor_type
        shape = [d.dim_value if d.HasField("dim_value") else d.dim_param for d in t.shape.dim]
        return {"name": vi.name, "dtype": dt.get(t.elem_type, str(t.elem_type)), "shape": shape}

    inits = {i.name for i in m.graph.initializer}
    return {
        "inputs": [io(v) for v in m.graph.input if v.name not in inits],
        "outputs": [io(v) for v in m.graph.output],
    }


def write_bundle(path, b: Bundle) -> bytes:
    from safetensors.numpy import save

    tensors = {}
    for name, data in b.graphs.items():
        tensors[f"graph.{name}"] = np.frombuffer(data, dtype=np.uint8).copy()
    for k, v in b.stats.items():
        tensors[f"stats.{k}"] = np.ascontiguousarray(v, dtype=np.float32)
    for s, caches in b.styles.items():
        for k, v in caches.items():
            tensors[f"style.{s}.{k}"] = np.ascontiguousarray(v, dtype=np.float32)
    for s, v in b.starts.items():
        tensors[f"start.{s}"] = np.ascontiguousarray(v, dtype=np.float32)
    manifest = dict(b.manifest)
    manifest["graphs"] = {name: graph_desc(data) for name, data in b.graphs.items()}
    manifest["styles"] = list(b.styles)
    manifest["starts"] = list(b.starts)
    b.manifest = manifest
    data = save(tensors, metadata={"rsmt.format": str(FORMAT), "rsmt.manifest": json.dumps(manifest)})
    validate(data)
    if path is not None:
        Path(path).write_bytes(data)
    return data


def read_bundle(src) -> Bundle:
    """Read and validate a bundle from a path or bytes."""
    data = Path(src).read_bytes() if isinstance(src, (str, Path)) else bytes(src)
    return validate(data)


def _fail(msg):
    raise BundleError(msg)


def validate(data: bytes) -> Bundle:
    """Check a bundle against docs/bundle.md; returns it parsed. Raises BundleError."""
    from safetensors.numpy import load

    if len(data) < 8:
        _fail("not a bundle: shorter than a safetensors header")
    n = int.from_bytes(data[:8], "little")
    if n > len(data) - 8 or n > 100 * 1024 * 1024:
        _fail(f"not a bundle: header length {n} exceeds the file")
    try:
        header = json.loads(data[8:8 + n])
    except Exception as e:  # noqa: BLE001
        _fail(f"not a bundle: header is not JSON ({e})")
    meta = header.get("__metadata__") or {}
    if meta.get("rsmt.format") != str(FORMAT):
        _fail(f"unsupported bundle format {meta.get('rsmt.format')!r} (this reader knows {FORMAT})")
    try:
        man = json.loads(meta["rsmt.manifest"])
    except KeyError:
        _fail("metadata has no rsmt.manifest")
    except json.JSONDecodeError as e:
        _fail(f"rsmt.manifest is not JSON: {e}")
    try:
        tensors = load(data)
    except Exception as e:  # noqa: BLE001
        _fail(f"safetensors payload is invalid: {e}")

    for key in ("name", "fps", "units", "skeleton", "dims", "durations", "noise", "graphs", "styles", "starts",
                "precision", "provenance", "licence"):
        if key not in man:
            _fail(f"manifest is missing {key!r}")
    sk, dims = man["skeleton"], man["dims"]
    J = len(sk["joints"])
    if dims["joints"] != J or len(sk["parents"]) != J or len(sk["offsets"]) != J:
        _fail("skeleton joint counts disagree")
    if sk["parents"][0] != -1 or any(not (0 <= p < j) for j, p in enumerate(sk["parents"]) if j > 0):
        _fail("parents must satisfy parents[0] = -1 and 0 <= parents[j] < j")
    if len(sk["pos_joints"]) != dims["pos_joints"] or sk["pos_joints"][0] != 0:
        _fail("pos_joints must start with 0 and match dims.pos_joints")
    for key in ("pos_joints", "foot_joints", "ik_joints"):
        if any(not (0 <= j < J) for j in sk.get(key, [])):
            _fail(f"skeleton.{key} has an index out of range")
    children = [sum(1 for p in sk["parents"] if p == j) for j in range(J)]
    if any(children[j] != 1 for j in sk.get("ik_joints", [])):
        _fail("every ik joint must have exactly one child")
    if not (0 < man["fps"] <= 240):
        _fail("fps out of range")
    d = man["durations"]
    if not (1 <= d["min_frames"] <= d["max_frames"] <= 10000):
        _fail("durations out of range")
    sizes = expected_sizes(dims)

    graphs = {}
    for g in GRAPHS_REQUIRED + GRAPHS_OPTIONAL:
        key = f"graph.{g}"
        if key not in tensors:
            if g in GRAPHS_REQUIRED:
                _fail(f"missing tensor {key}")
            continue
        if g not in man["graphs"]:
            _fail(f"manifest.graphs lacks {g}")
        desc = man["graphs"][g]
        ins, outs = GRAPH_IO[g]
        if [i["name"] for i in desc["inputs"]] != list(ins):
            _fail(f"graph {g}: inputs {[i['name'] for i in desc['inputs']]} != {list(ins)}")
        if [o["name"] for o in desc["outputs"]] != list(outs):
            _fail(f"graph {g}: outputs {[o['name'] for o in desc['outputs']]} != {list(outs)}")
        for io in desc["inputs"] + desc["outputs"]:
            if io["dtype"] != "f32":
                _fail(f"graph {g}: {io['name']} must be f32")
            if not io["shape"] or io["shape"][0] != "batch":
                _fail(f"graph {g}: {io['name']} must have a symbolic batch 'batch' first")
        graphs[g] = bytes(tensors[key].tobytes())
    for g in man["graphs"]:
        if f"graph.{g}" not in tensors:
            _fail(f"manifest lists graph {g} but the bundle has no graph.{g}")
    _check_graph_shapes(man, sizes)

    stats = {}
    for k in ("pos_mean", "pos_std"):
        t = tensors.get(f"stats.{k}")
        if t is None or t.shape != (dims["pos_joints"], 3) or t.dtype != np.float32:
            _fail(f"stats.{k} must be F32 ({dims['pos_joints']}, 3)")
        stats[k] = t

    style_shapes = {o["name"]: o["shape"] for o in man["graphs"]["style"]["outputs"]}
    styles = {}
    for s in man["styles"]:
        if not NAME_RE.match(s):
            _fail(f"style name {s!r} must match {NAME_RE.pattern}")
        caches = {}
        for c in CACHE_NAMES:
            t = tensors.get(f"style.{s}.{c}")
            if t is None:
                _fail(f"style {s} lacks style.{s}.{c}")
            want = style_shapes[c]
            if t.ndim != len(want) or t.shape[0] != 1 or any(
                    isinstance(w, int) and w != n for w, n in zip(want[1:], t.shape[1:])):
                _fail(f"style.{s}.{c} has shape {t.shape}, expected {want} at batch 1")
            caches[c] = t
        if caches["film1_keys"].shape[1] < 1:
            _fail(f"style {s} has no attention frames")
        styles[s] = caches
    starts = {}
    for s in man["starts"]:
        if not NAME_RE.match(s):
            _fail(f"start name {s!r} must match {NAME_RE.pattern}")
        t = tensors.get(f"start.{s}")
        if t is None or t.ndim != 2 or t.shape[0] < 10 or t.shape[1] != sizes["pose"]:
            _fail(f"start.{s} must be F32 (T >= 10, {sizes['pose']})")
        if not np.all(np.isfinite(t)):
            _fail(f"start.{s} has non-finite values")
        starts[s] = t
    known = {f"graph.{g}" for g in graphs} | {f"stats.{k}" for k in stats}
    known |= {f"style.{s}.{c}" for s in styles for c in CACHE_NAMES} | {f"start.{s}" for s in starts}
    extra = set(tensors) - known
    if extra:
        _fail(f"tensors not listed in the manifest: {sorted(extra)[:5]}")
    return Bundle(man, graphs, stats, styles, starts)


def _check_graph_shapes(man, sizes):
    dims = man["dims"]
    expect = {
        ("style", "clip"): ["batch", sizes["style_channels"], None],
        ("target", "target"): ["batch", sizes["state"]],
        ("target", "target_latent"): ["batch", dims["enc"]],
        ("step", "pos"): ["batch", 3 * dims["pos_joints"]],
        ("step", "vel"): ["batch", 3 * dims["pos_joints"]],
        ("step", "rot"): ["batch", 6 * dims["joints"]],
        ("step", "phase"): ["batch", sizes["phase"]],
        ("step", "h"): ["batch", dims["hidden"]],
        ("step", "c"): ["batch", dims["hidden"]],
        ("step", "noise"): ["batch", 2 * dims["enc"]],
        ("step", "tta_enc"): ["batch", dims["enc"]],
        ("step", "tta_style"): ["batch", dims["style"]],
        ("phase", "context"): ["batch", 9, sizes["pae_channels"]],
        ("phase", "phase"): ["batch", sizes["phase"]],
    }
    for (g, name), shape in expect.items():
        desc = man["graphs"][g]
        io = {x["name"]: x["shape"] for x in desc["inputs"] + desc["outputs"]}
        got = io[name]
        if len(got) != len(shape) or any(w is not None and w != x for w, x in zip(shape, got)):
            _fail(f"graph {g}: {name} has shape {got}, expected {shape}")
