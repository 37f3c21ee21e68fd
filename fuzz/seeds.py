#!/usr/bin/env python3
"""Writes the committed seed corpus of each fuzz target into fuzz/seeds/<target>/ (small files,
made from the fixture bundle and a small BVH). Run from the repository root: python3 fuzz/seeds.py"""
import hashlib
import json
import os
import random
import struct

root = os.path.dirname(os.path.abspath(__file__))
tiny = open(os.path.join(root, "..", "tests", "fixtures", "tiny.rsmt"), "rb").read()
n = struct.unpack("<Q", tiny[:8])[0]
header = json.loads(tiny[8 : 8 + n])
data = tiny[8 + n :]


def write(target, name, b):
    with open(os.path.join(root, "seeds", target, name), "wb") as f:
        f.write(b)


def bundle(hdr, tensors, digests=True):
    """A safetensors file from a header (minus offsets) and tensor bytes by name; format 2 gets
    the tensors' SHA-256 digests (rsmt.digests)."""
    meta = dict(hdr["__metadata__"])
    if digests:
        meta["rsmt.digests"] = json.dumps({k: hashlib.sha256(v).hexdigest() for k, v in sorted(tensors.items())})
    else:
        meta.pop("rsmt.digests", None)
    out, h, at = b"", {"__metadata__": meta}, 0
    for k, v in tensors.items():
        h[k] = dict(hdr[k], data_offsets=[at, at + len(v)])
        out += v
        at += len(v)
    hb = json.dumps(h).encode()
    return struct.pack("<Q", len(hb)) + hb + out


# bundle: the fixture (format 2) with each ONNX graph cut to 8 bytes (the reader does not parse
# ONNX), with its digests recomputed; the same as format 1 (no digests, no rotation ranges, so
# mutations reach the content rules instead of the digest check); with f16 style caches.
tensors = {}
for k, v in header.items():
    if k == "__metadata__":
        continue
    a, b = v["data_offsets"]
    if k.startswith("graph."):
        tensors[k] = data[a : a + 8]
        header[k] = dict(v, shape=[8])
    else:
        tensors[k] = data[a:b]
small = bundle(header, tensors)
write("bundle", "small-valid", small)
write("bundle", "truncated", small[: len(small) // 2])
write("bundle", "trailing", small + b"garbage")
v1 = json.loads(json.dumps(header))
v1["__metadata__"]["rsmt.format"] = "1"
write("bundle", "small-valid-v1", bundle(v1, {k: v for k, v in tensors.items() if not k.startswith("stats.rot_")},
                                         digests=False))
f16 = json.loads(json.dumps(header))
half = {}
for k, v in tensors.items():
    if k.startswith("style."):
        half[k] = struct.pack(f"<{len(v) // 4}e", *struct.unpack(f"<{len(v) // 4}f", v))
        f16[k] = dict(f16[k], dtype="F16")
    else:
        half[k] = v
write("bundle", "f16-styles", bundle(f16, half))
wrong = json.loads(json.dumps(header))
wrong["__metadata__"]["rsmt.format"] = "3"
write("bundle", "format-3", bundle(wrong, tensors))

# manifest: the fixture's manifest, compact and pretty.
manifest = header["__metadata__"]["rsmt.manifest"]
write("manifest", "tiny", manifest.encode())
write("manifest", "tiny-pretty", json.dumps(json.loads(manifest), indent=1).encode())

# bvh: the unit tests' small hierarchy, and a variant with more frames.
simple = open(os.path.join(root, "seeds", "simple.bvh.in")).read()
write("bvh", "simple", simple.encode())
write("bvh", "crlf", simple.replace("\n", "\r\n").encode())

# style_clip / sequence: byte programs (the targets decode any bytes).
rng = random.Random(7)
for i in range(6):
    write("style_clip", f"r{i}", bytes(rng.randrange(256) for _ in range(8 + 24 * i)))
write("style_clip", "valid-shape", bytes([2, 1, 40, 9, 3, 0]))
for i in range(8):
    write("sequence", f"r{i}", bytes(rng.randrange(256) for _ in range(16 + 48 * i)))
# create, set a target ahead, step five times, save, restore, batch.
write("sequence", "walk", bytes([0, 0, 0, 0, 0, 0, 0, 0, 0, 0] + [2, 0, 0, 4, 0, 0, 1, 100, 0, 0, 0, 0, 0, 0] + [6, 0, 0, 4, 2] * 5 + [11, 0, 0, 12, 0, 0, 2, 10, 3, 0, 0, 0]))

# glTF: `rsmt bake` output on the fixture's skeleton, with its generated body and bones only
# (the tool built first: cargo build).
import subprocess  # noqa: E402

tool = os.path.join(root, "..", "target", "debug", "rsmt")
fixture = os.path.join(root, "..", "tests", "fixtures", "tiny.rsmt")
os.makedirs(os.path.join(root, "seeds", "gltf"), exist_ok=True)
for name, extra in (("body.glb", []), ("bones.glb", ["--no-mesh"])):
    out = os.path.join(root, "seeds", "gltf", name)
    subprocess.run([tool, "bake", "--bundle", fixture, "--quiet", "--seconds", "0.5", "--out", out, *extra],
                   check=True)
