"""Write, read, validate and upgrade `.rsmt` bundles (docs/bundle.md, format 2; format 1 is read).
No torch needed.

`validate(path_or_bytes)` is the Python side of the contract; `src/bundle.rs` is the runtime's.

    python -m rsmt_train.bundle upgrade IN OUT [--data DIR --dataset bandai]  # v1 -> v2
    python -m rsmt_train.bundle check FILE...                                  # validate, print
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from safetensors.numpy import load, save

from .constants import CACHE_NAMES, ROOT
from .rot_stats import rot_stats_from_poses, training_rot_stats
from .train_data import load_data

FORMAT = 2  # the version write_bundle writes
FORMATS = (1, 2)  # the versions validate reads
GRAPHS_REQUIRED = ("style", "target", "step", "phase")
GRAPHS_OPTIONAL = ("pae",)
NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_-]*$")
DIGEST_RE = re.compile(r"^[0-9a-f]{64}$")
ROT_STATS = ("rot_mean", "rot_range")  # optional in format 2, both or neither (docs/bundle.md §5.1)
ROT_UNIT_TOL = 1e-3  # |‖rot_mean[j]‖ - 1| at most this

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
    stats: dict  # "pos_mean", "pos_std", optionally "rot_mean", "rot_range" -> arrays
    styles: dict = field(default_factory=dict)  # name -> {cache name -> array (1, ...)}, f32
    starts: dict = field(default_factory=dict)  # name -> (T, 10+4J)
    format: int = FORMAT  # the version read (write_bundle always writes FORMAT)
    style_f16: bool = False  # the style caches were stored as f16 (write_bundle keeps that by default)

    @property
    def dims(self) -> dict:
        return self.manifest["dims"]

    @property
    def verified(self) -> bool:
        """Every tensor's SHA-256 was checked against rsmt.digests (format 2; format 1 has none)."""
        return self.format >= 2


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
    import onnx  # slow to import, and only writing a bundle needs it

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


def tensor_digest(raw) -> str:
    """The lowercase hex SHA-256 of a tensor's bytes as stored (docs/bundle.md §1.1)."""
    return hashlib.sha256(raw).hexdigest()


def serialize(tensors: dict, manifest: dict) -> bytes:
    """A format-2 file: `tensors` (name -> array, stored as they are, little-endian) with their
    digests, and `manifest`. Validates nothing; `write_bundle` and `upgrade` validate."""
    arrays = {}
    for k, v in tensors.items():
        v = np.ascontiguousarray(v)
        arrays[k] = v.astype(v.dtype.newbyteorder("<"), copy=False)
    digests = {k: tensor_digest(v.tobytes()) for k, v in sorted(arrays.items())}
    return save(arrays, metadata={"rsmt.format": str(FORMAT), "rsmt.manifest": json.dumps(manifest),
                                  "rsmt.digests": json.dumps(digests, sort_keys=True)})


def write_bundle(path, b: Bundle, f16_styles: bool | None = None) -> bytes:
    """Writes `b` as a format-2 bundle (to `path` unless None) and returns the bytes.

    `f16_styles`: store the style caches as f16 (format 2 allows it; the reader widens them to
    f32); None keeps what `b` was read with (`b.style_f16`)."""
    f16_styles = b.style_f16 if f16_styles is None else bool(f16_styles)
    tensors = {}
    for name, data in b.graphs.items():
        tensors[f"graph.{name}"] = np.frombuffer(data, dtype=np.uint8).copy()
    for k, v in b.stats.items():
        tensors[f"stats.{k}"] = np.ascontiguousarray(v, dtype=np.float32)
    style_dtype = np.float16 if f16_styles else np.float32
    for s, caches in b.styles.items():
        for k, v in caches.items():
            with np.errstate(over="ignore"):
                t = np.ascontiguousarray(v, dtype=style_dtype)
            if f16_styles and not np.all(np.isfinite(t)) and np.all(np.isfinite(v)):
                raise BundleError(f"style.{s}.{k} does not fit f16 (|x| > 65504): write it as f32")
            tensors[f"style.{s}.{k}"] = t
    for s, v in b.starts.items():
        tensors[f"start.{s}"] = np.ascontiguousarray(v, dtype=np.float32)
    manifest = dict(b.manifest)
    manifest["graphs"] = {name: graph_desc(data) for name, data in b.graphs.items()}
    manifest["styles"] = list(b.styles)
    manifest["starts"] = list(b.starts)
    b.manifest = manifest
    data = serialize(tensors, manifest)
    validate(data)
    if path is not None:
        _write_atomic(Path(path), data)
    b.format, b.style_f16 = FORMAT, f16_styles
    return data


def _write_atomic(path: Path, data: bytes):
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def read_bundle(src) -> Bundle:
    """Read and validate a bundle from a path or bytes."""
    data = Path(src).read_bytes() if isinstance(src, (str, Path)) else bytes(src)
    return validate(data)


def _fail(msg):
    raise BundleError(msg)


def _header(data: bytes):
    """(header JSON, offset of the tensor data) of a safetensors file."""
    if len(data) < 8:
        _fail("not a bundle: shorter than a safetensors header")
    n = int.from_bytes(data[:8], "little")
    if n > len(data) - 8 or n > 100 * 1024 * 1024:
        _fail(f"not a bundle: header length {n} exceeds the file")
    try:
        header = json.loads(data[8:8 + n])
    except Exception as e:  # noqa: BLE001
        _fail(f"not a bundle: header is not JSON ({e})")
    if not isinstance(header, dict):
        _fail("not a bundle: the header is not a JSON object")
    return header, 8 + n


def raw_tensors(data: bytes) -> dict:
    """name -> the tensor's stored bytes (a memoryview), straight from the header's offsets."""
    header, base = _header(data)
    view = memoryview(data)
    out = {}
    for k, v in header.items():
        if k != "__metadata__":
            a, b = v["data_offsets"]
            out[k] = view[base + a:base + b]
    return out


def _meta_json(meta: dict, key: str, missing: str):
    """The JSON value of metadata entry `key`; `missing` is the error when there is none."""
    try:
        return json.loads(meta[key])
    except KeyError:
        _fail(missing)
    except json.JSONDecodeError as e:
        _fail(f"{key} is not JSON: {e}")


def _check_digests(meta: dict, raw: dict):
    """Format 2: every tensor has a digest, every digest names a tensor, and each one matches."""
    digests = _meta_json(meta, "rsmt.digests",
                         "format 2 needs the metadata entry rsmt.digests (a SHA-256 per tensor); it is missing")
    if not isinstance(digests, dict):
        _fail("rsmt.digests must be a JSON object mapping tensor names to SHA-256 digests")
    for k, v in digests.items():
        if not isinstance(v, str) or not DIGEST_RE.match(v):
            _fail(f"rsmt.digests[{k!r}] is not a lowercase hex SHA-256 (64 characters 0-9a-f)")
    missing = sorted(set(raw) - set(digests))
    if missing:
        _fail(f"tensor `{missing[0]}` has no entry in rsmt.digests (format 2 lists every tensor)")
    absent = sorted(set(digests) - set(raw))
    if absent:
        _fail(f"rsmt.digests names tensor `{absent[0]}`, which the bundle does not have")
    for k in sorted(raw):
        if tensor_digest(raw[k]) != digests[k]:
            _fail(f"tensor `{k}` is corrupt: its SHA-256 does not match rsmt.digests "
                  "(the file was damaged or edited after export)")


def validate(data: bytes) -> Bundle:
    """Check a bundle against docs/bundle.md; returns it parsed. Raises BundleError."""
    data = bytes(data)
    header, _ = _header(data)
    meta = header.get("__metadata__") or {}
    fmt = meta.get("rsmt.format")
    if fmt not in {str(f) for f in FORMATS}:
        _fail(f"unsupported bundle format {fmt!r} (this reader knows {', '.join(map(str, FORMATS))})")
    version = int(fmt)
    allowed = {"rsmt.format", "rsmt.manifest"} | ({"rsmt.digests"} if version >= 2 else set())
    extra = sorted(set(meta) - allowed)
    if extra:
        _fail(f"unexpected metadata entries for format {version}: {extra[:5]}")
    man = _meta_json(meta, "rsmt.manifest", "metadata has no rsmt.manifest")
    try:
        tensors = load(data)
    except Exception as e:  # noqa: BLE001
        _fail(f"safetensors payload is invalid: {e}")
    if version >= 2:
        _check_digests(meta, raw_tensors(data))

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
    stats.update(_check_rot_stats(tensors, version, J))

    style_shapes = {o["name"]: o["shape"] for o in man["graphs"]["style"]["outputs"]}
    styles, style_f16 = {}, False
    for s in man["styles"]:
        if not NAME_RE.match(s):
            _fail(f"style name {s!r} must match {NAME_RE.pattern}")
        caches = {}
        for c in CACHE_NAMES:
            t = tensors.get(f"style.{s}.{c}")
            if t is None:
                _fail(f"style {s} lacks style.{s}.{c}")
            if t.dtype == np.float16 and version >= 2:
                style_f16 = True
                t = t.astype(np.float32)
            elif t.dtype != np.float32:
                _fail(f"style.{s}.{c} is {t.dtype}: style caches are F32" + (" or F16" if version >= 2 else
                      " in format 1 (F16 needs format 2)"))
            want = style_shapes[c]
            if t.ndim != len(want) or t.shape[0] != 1 or any(
                    isinstance(w, int) and w != n for w, n in zip(want[1:], t.shape[1:])):
                _fail(f"style.{s}.{c} has shape {t.shape}, expected {want} at batch 1")
            if not np.all(np.isfinite(t)):
                _fail(f"style.{s}.{c} has non-finite values")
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
    return Bundle(man, graphs, stats, styles, starts, format=version, style_f16=style_f16)


def _check_rot_stats(tensors: dict, version: int, J: int) -> dict:
    """stats.rot_mean (J, 4) unit quaternions and stats.rot_range (J,) in [0, π]: format 2 only,
    both or neither (docs/bundle.md §5.1)."""
    present = [k for k in ROT_STATS if f"stats.{k}" in tensors]
    if not present:
        return {}
    if version < 2:
        _fail(f"stats.{present[0]} needs bundle format 2 (this bundle is format {version})")
    if len(present) != len(ROT_STATS):
        other = next(k for k in ROT_STATS if k not in present)
        _fail(f"stats.{present[0]} comes with stats.{other}: a bundle has both or neither")
    mean, rng = tensors["stats.rot_mean"], tensors["stats.rot_range"]
    if mean.dtype != np.float32 or mean.shape != (J, 4):
        _fail(f"stats.rot_mean must be F32 ({J}, 4), got {mean.dtype} {mean.shape}")
    if rng.dtype != np.float32 or rng.shape != (J,):
        _fail(f"stats.rot_range must be F32 ({J},), got {rng.dtype} {rng.shape}")
    for k, t in (("rot_mean", mean), ("rot_range", rng)):
        if not np.all(np.isfinite(t)):
            _fail(f"stats.{k} has non-finite values")
    norm = np.linalg.norm(mean.astype(np.float64), axis=-1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > ROT_UNIT_TOL)
    if len(bad):
        _fail(f"stats.rot_mean[{bad[0]}] has norm {norm[bad[0]]:.6g}: "
              f"the means are unit quaternions (±{ROT_UNIT_TOL})")
    bad = np.flatnonzero((rng < 0) | (rng > np.float32(np.pi)))
    if len(bad):
        _fail(f"stats.rot_range[{bad[0]}] = {rng[bad[0]]:.6g} is outside [0, π]")
    return {"rot_mean": mean, "rot_range": rng}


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


# --- upgrade ------------------------------------------------------------------------------------

def upgrade(data: bytes, rot_stats: dict | None = None, note: str = "") -> bytes:
    """A bundle (format 1 or 2) rewritten as format 2: every tensor byte-identical, with digests;
    `rot_stats` ({"rot_mean", "rot_range"}) added or replaced. The manifest gains
    `provenance.upgraded` (what was done, `note`). Returns the new file's bytes, validated."""
    data = bytes(data)
    old = validate(data)
    header, _ = _header(data)
    tensors = load(data)  # dtypes and bytes as stored
    raw = raw_tensors(data)
    if rot_stats is not None:
        for k in ROT_STATS:
            tensors[f"stats.{k}"] = np.ascontiguousarray(rot_stats[k], dtype=np.float32)
    manifest = json.loads(header["__metadata__"]["rsmt.manifest"])
    prov = manifest.get("provenance")
    if isinstance(prov, dict):
        entry = {"from_format": old.format, "to_format": FORMAT}
        if rot_stats is not None:
            entry["rot_stats"] = note or "added"
        prov.setdefault("upgraded", []).append(entry)
    out = serialize(tensors, manifest)
    new = validate(out)
    kept = raw_tensors(out)
    for k, v in raw.items():
        if k in kept and (rot_stats is None or k not in {f"stats.{r}" for r in ROT_STATS}):
            if bytes(kept[k]) != bytes(v):
                _fail(f"upgrade changed the bytes of `{k}` (a bug)")
    assert new.format == FORMAT
    return out


def _upgrade_main(args) -> int:
    data = args.input.read_bytes()
    b = validate(data)
    rs, note = None, ""
    if args.rot_from_starts:
        if not b.starts:
            raise SystemExit(f"{args.input}: no start clips to take rotation ranges from")
        rs = rot_stats_from_poses(list(b.starts.values()), b.dims["joints"])
        note = f"the bundle's start clips ({', '.join(b.starts)}, {sum(len(c) for c in b.starts.values())} frames)"
    elif args.data is not None:
        rs, note = _rot_stats_from_data(b, args)
    out = upgrade(data, rs, note)
    _write_atomic(args.output, out)
    extra = f", rotation ranges from {note}" if rs is not None else ""
    print(f"wrote {args.output} ({len(out) / 1e6:.2f} MB): format {b.format} -> {FORMAT}, "
          f"{len(raw_tensors(out))} tensors with SHA-256 digests{extra}")
    return 0


def _rot_stats_from_data(b: Bundle, args):
    """Rotation ranges from the training split of the data the bundle was trained on."""
    prov = b.manifest.get("provenance") or {}
    dataset = args.dataset or prov.get("data")
    heldout = prov.get("heldout", "") if args.heldout is None else args.heldout
    data = load_data(dataset, args.data, args.cache, [s for s in heldout.split(",") if s])
    names = list(data.skel.names)
    if names != b.manifest["skeleton"]["joints"]:
        raise SystemExit(f"the {dataset} skeleton {names} is not the bundle's {b.manifest['skeleton']['joints']}")
    want, got = prov.get("data_fingerprint", ""), data.prep.meta.get("fingerprint", "")
    if want and got != want and not args.any_data:
        raise SystemExit(f"the prepared data's fingerprint {got[:16]} is not the bundle's {want[:16]} (other files "
                         "or preprocessing): pass --any-data to use it anyway")
    n = int(data.prep.take_length[data.train_takes].sum())
    rs = training_rot_stats(data)
    return rs, f"the {dataset} training split ({len(data.train_takes)} takes, {n} frames, fingerprint {got[:16]})"


def _check_main(args) -> int:
    for p in args.files:
        b = read_bundle(p)
        rs = "rotation ranges" if "rot_mean" in b.stats else "no rotation ranges"
        print(f"{p}: format {b.format}, {'SHA-256 verified' if b.verified else 'no digests (format 1)'}, "
              f"{len(b.styles)} styles{' (f16)' if b.style_f16 else ''}, {len(b.starts)} starts, {rs}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rsmt_train.bundle", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    up = sub.add_parser("upgrade", help="rewrite a bundle as format 2 (tensors byte-identical, plus digests)")
    up.add_argument("input", type=Path)
    up.add_argument("output", type=Path, help="may be the input (written atomically)")
    src = up.add_mutually_exclusive_group()
    src.add_argument("--data", type=Path, help="motion capture root: add rotation ranges from the training split "
                     "(RSMT_DATA_DIR, usually ../shared/data/mocap)")
    src.add_argument("--rot-from-starts", action="store_true",
                     help="add rotation ranges from the bundle's own start clips (test fixtures)")
    up.add_argument("--dataset", default=None, help="data set (default: the manifest's provenance.data)")
    up.add_argument("--heldout", default=None, help="held-out styles (default: the manifest's provenance)")
    up.add_argument("--cache", type=Path, default=ROOT / "runs" / ".cache", help="preprocessing cache")
    up.add_argument("--any-data", action="store_true", help="accept data whose fingerprint is not the bundle's")
    ck = sub.add_parser("check", help="validate bundles and print their format")
    ck.add_argument("files", nargs="+", type=Path)
    args = ap.parse_args(argv)
    try:
        return {"upgrade": _upgrade_main, "check": _check_main}[args.cmd](args)
    except BundleError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
