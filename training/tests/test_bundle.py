"""Bundle format 2 (docs/bundle.md): digests, rotation ranges, f16 style caches, the v1 -> v2
upgrade. No torch; the last test also loads what Python wrote through the Rust library."""
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load, save

from rsmt_train import bundle as B
from rsmt_train.bundle import BundleError, raw_tensors, read_bundle, upgrade, validate, write_bundle
from rsmt_train.rot_stats import mean_rotations, rot_stats_from_local, rot_stats_from_poses, rotation_angle

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def tiny(fixtures_dir):
    return (fixtures_dir / "tiny.rsmt").read_bytes()


def header_of(data):
    n = int.from_bytes(data[:8], "little")
    return json.loads(data[8:8 + n]), 8 + n


def rebuild(data, meta=None, tensors=None):
    """The file's tensors (or `tensors`) under metadata `meta` (default: the file's)."""
    h, _ = header_of(data)
    return save(load(data) if tensors is None else tensors, metadata=h["__metadata__"] if meta is None else meta)


def as_v1(data):
    """A format-1 file of a format-2 one: no digests, no rotation ranges."""
    h, _ = header_of(data)
    t = {k: v for k, v in load(data).items() if not k.startswith("stats.rot_")}
    return save(t, metadata={"rsmt.format": "1", "rsmt.manifest": h["__metadata__"]["rsmt.manifest"]})


def damaged(data, name, at=None, value=None):
    """`data` with byte `at` (default the middle) of tensor `name` changed."""
    h, base = header_of(data)
    a, b = h[name]["data_offsets"]
    i = base + (a + (b - a) // 2 if at is None else a + at)
    out = bytearray(data)
    out[i] = out[i] ^ 0xFF if value is None else value
    return bytes(out)


def test_the_fixture_is_format_2_with_digests_and_rotation_ranges(tiny):
    b = validate(tiny)
    assert (b.format, b.verified, b.style_f16) == (2, True, False)
    h, _ = header_of(tiny)
    digests = json.loads(h["__metadata__"]["rsmt.digests"])
    raw = raw_tensors(tiny)
    assert set(digests) == set(raw) and "stats.rot_mean" in raw
    assert all(hashlib.sha256(raw[k]).hexdigest() == d for k, d in digests.items())
    J = b.dims["joints"]
    assert b.stats["rot_mean"].shape == (J, 4) and b.stats["rot_range"].shape == (J,)
    # The means are the start clip's; the ranges hold the whole clip (the fixture's are π:
    # rsmt_train.fixtures).
    want = rot_stats_from_poses(list(b.starts.values()), J)
    np.testing.assert_array_equal(b.stats["rot_mean"], want["rot_mean"])
    assert np.all(b.stats["rot_range"] >= want["rot_range"])


def test_bundle_digest_round_trip(tiny):
    b = read_bundle(tiny)
    out = write_bundle(None, b)
    again = validate(out)
    h, _ = header_of(out)
    digests = json.loads(h["__metadata__"]["rsmt.digests"])
    raw = raw_tensors(out)
    assert digests == {k: hashlib.sha256(v).hexdigest() for k, v in raw.items()}
    old = raw_tensors(tiny)
    for k in raw:  # written back unchanged, byte for byte
        assert bytes(raw[k]) == bytes(old[k]), k
    assert again.verified and set(again.stats) == set(b.stats)


@pytest.mark.parametrize("name", ["graph.step", "style.neutral.film1_keys", "start.walk", "stats.pos_std",
                                  "stats.rot_range"])
def test_bundle_corruption_names_the_tensor(tiny, name):
    bad = damaged(tiny, name)
    msg = (f"tensor `{name}` is corrupt: its SHA-256 does not match rsmt.digests "
           "(the file was damaged or edited after export)")
    with pytest.raises(BundleError) as e:
        validate(bad)
    assert str(e.value) == msg
    with pytest.raises(BundleError, match="corrupt"):
        read_bundle(bad)


def test_bundle_64_ff_bytes_in_the_step_graph(tiny):
    h, base = header_of(tiny)
    a, _ = h["graph.step"]["data_offsets"]
    bad = bytearray(tiny)
    bad[base + a + 1000:base + a + 1064] = b"\xff" * 64
    with pytest.raises(BundleError, match="tensor `graph.step` is corrupt"):
        validate(bytes(bad))


def test_bundle_digest_rules(tiny):
    h, _ = header_of(tiny)
    meta = dict(h["__metadata__"])
    digests = json.loads(meta["rsmt.digests"])
    with pytest.raises(BundleError, match="needs the metadata entry rsmt.digests"):
        validate(rebuild(tiny, {k: v for k, v in meta.items() if k != "rsmt.digests"}))
    extra = dict(digests, **{"graph.nothing": "0" * 64})
    with pytest.raises(BundleError, match="names tensor `graph.nothing`, which the bundle does not have"):
        validate(rebuild(tiny, dict(meta, **{"rsmt.digests": json.dumps(extra)})))
    missing = {k: v for k, v in digests.items() if k != "start.walk"}
    with pytest.raises(BundleError, match="tensor `start.walk` has no entry in rsmt.digests"):
        validate(rebuild(tiny, dict(meta, **{"rsmt.digests": json.dumps(missing)})))
    for bad in (digests["graph.step"].upper(), "abc", 7):
        d = dict(digests, **{"graph.step": bad})
        with pytest.raises(BundleError, match="lowercase hex"):
            validate(rebuild(tiny, dict(meta, **{"rsmt.digests": json.dumps(d)})))
    with pytest.raises(BundleError, match="rsmt.digests"):
        validate(rebuild(tiny, dict(meta, **{"rsmt.digests": "[1, 2]"})))
    with pytest.raises(BundleError, match="format"):
        validate(rebuild(tiny, dict(meta, **{"rsmt.format": "3"})))


def test_bundle_format_1_still_reads_unverified(tiny):
    v1 = as_v1(tiny)
    b = validate(v1)
    assert (b.format, b.verified) == (1, False) and "rot_mean" not in b.stats
    h, _ = header_of(v1)
    with pytest.raises(BundleError, match="unexpected metadata"):
        validate(rebuild(v1, dict(h["__metadata__"], **{"rsmt.digests": "{}"})))
    t = load(tiny)  # rotation ranges and f16 styles are format 2 only
    with pytest.raises(BundleError, match="needs bundle format 2"):
        validate(rebuild(v1, tensors=t))
    t16 = {k: (v.astype(np.float16) if k.startswith("style.") else v) for k, v in load(v1).items()}
    with pytest.raises(BundleError, match="F16 needs format 2"):
        validate(rebuild(v1, tensors=t16))


def test_bundle_upgrade_keeps_every_tensor_byte_identical(tiny, tmp_path):
    v1 = as_v1(tiny)
    plain = upgrade(v1)
    b = validate(plain)
    assert b.verified and "rot_mean" not in b.stats
    assert {k: bytes(v) for k, v in raw_tensors(plain).items()} == {k: bytes(v) for k, v in raw_tensors(v1).items()}
    assert b.manifest["provenance"]["upgraded"][-1] == {"from_format": 1, "to_format": 2}
    # The command line, in place, with rotation ranges from the start clips: the fixture again
    # (but for its ranges, which rsmt_train.fixtures widens to π).
    p = tmp_path / "x.rsmt"
    p.write_bytes(v1)
    assert B.main(["upgrade", str(p), str(p), "--rot-from-starts"]) == 0
    got = {k: bytes(v) for k, v in raw_tensors(p.read_bytes()).items() if k != "stats.rot_range"}
    assert got == {k: bytes(v) for k, v in raw_tensors(tiny).items() if k != "stats.rot_range"}
    assert B.main(["check", str(p)]) == 0
    p.write_bytes(damaged(tiny, "graph.style"))
    assert B.main(["upgrade", str(p), str(tmp_path / "y.rsmt")]) == 1  # a damaged v2 is not laundered


def test_bundle_f16_style_caches(tiny):
    b = read_bundle(tiny)
    out = write_bundle(None, b, f16_styles=True)
    t = load(out)
    assert all(t[f"style.neutral.{c}"].dtype == np.float16 for c in B.CACHE_NAMES)
    assert t["start.walk"].dtype == np.float32 and t["stats.pos_mean"].dtype == np.float32
    back = validate(out)
    assert back.style_f16
    for c in B.CACHE_NAMES:
        got, want = back.styles["neutral"][c], b.styles["neutral"][c]
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got, want.astype(np.float16).astype(np.float32))
    assert len(out) < len(tiny)
    # Written back with its defaults, it stays f16, bit for bit.
    again = write_bundle(None, back)
    assert bytes(raw_tensors(again)["style.neutral.film1_keys"]) == bytes(raw_tensors(out)["style.neutral.film1_keys"])
    huge = read_bundle(tiny)
    huge.styles["neutral"]["film1_gamma"] = huge.styles["neutral"]["film1_gamma"] * 0 + 1e6
    with pytest.raises(BundleError, match="does not fit f16"):
        write_bundle(None, huge, f16_styles=True)


def with_rot(tiny, mean=None, rng=None, drop=None):
    t = load(tiny)
    if mean is not None:
        t["stats.rot_mean"] = mean
    if rng is not None:
        t["stats.rot_range"] = rng
    if drop:
        del t[drop]
    return save(t, metadata=_meta_for(t, tiny))


def _meta_for(t, tiny):
    h, _ = header_of(tiny)
    digests = {k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest() for k, v in t.items()}
    return dict(h["__metadata__"], **{"rsmt.digests": json.dumps(digests)})


def test_bundle_rotation_range_rules(tiny):
    b = validate(tiny)
    m, r = b.stats["rot_mean"], b.stats["rot_range"]
    validate(with_rot(tiny, mean=m * np.float32(1.0009)))
    for kw, msg in ((dict(drop="stats.rot_range"), "both or neither"), (dict(drop="stats.rot_mean"), "both or neither"),
                    (dict(mean=m[:-1]), r"rot_mean must be F32"),
                    (dict(mean=m.astype(np.float16)), "rot_mean must be F32"),
                    (dict(mean=m * np.float32(1.01)), "unit quaternions"), (dict(rng=r[None]), "rot_range must be F32"),
                    (dict(rng=np.full_like(r, 3.1416)), r"outside \[0, π\]"),
                    (dict(rng=np.full_like(r, -0.1)), r"outside \[0, π\]"),
                    (dict(rng=np.full_like(r, np.nan)), "non-finite")):
        with pytest.raises(BundleError, match=msg):
            validate(with_rot(tiny, **kw))
    validate(with_rot(tiny, rng=np.full_like(r, np.float32(np.pi))))


def test_rot_stats_mean_and_range():
    rng = np.random.default_rng(3)
    # Rotations about y within ±40° of 30°, either quaternion sign: mean 30°, range 40°.
    ang = np.deg2rad(30 + np.concatenate([[-40, 40], rng.uniform(-40, 40, 200)]))
    q = np.stack([0 * ang, np.sin(ang / 2), 0 * ang, np.cos(ang / 2)], -1)
    q[::3] *= -1
    local = np.stack([q, q[::-1]], axis=1)  # (N, 2 joints, 4)
    s = rot_stats_from_local(local)
    assert s["rot_mean"].dtype == np.float32 and s["rot_mean"].shape == (2, 4)
    assert np.all(s["rot_mean"][:, 3] >= 0)
    mean_angle = 2 * np.arctan2(s["rot_mean"][0, 1], s["rot_mean"][0, 3])
    assert abs(np.rad2deg(mean_angle) - 30) < 3
    np.testing.assert_allclose(s["rot_range"], np.max(rotation_angle(local, s["rot_mean"][None]), 0), atol=1e-6)
    assert 38 < np.rad2deg(s["rot_range"][0]) < 45
    # One frame: the mean is that rotation (sign-aligned), the range 0.
    one = rot_stats_from_local(-q[:1, None])
    np.testing.assert_allclose(np.abs(one["rot_mean"][0]), np.abs(q[0]), atol=1e-6)
    assert one["rot_range"][0] < 1e-3
    np.testing.assert_allclose(np.linalg.norm(mean_rotations(local), axis=-1), 1.0)
    with pytest.raises(ValueError):
        rot_stats_from_local(np.zeros((0, 2, 4)))


def test_bundle_written_by_python_loads_in_the_runtime(tiny):
    """Cross-check with the Rust reader (skipped when the library is not built): f16 styles load,
    a corrupt tensor is RSMT_STATUS_BUNDLE_FORMAT naming it, a format-1 file reports unverified."""
    sys.path.insert(0, str(ROOT / "bindings" / "python"))
    rsmt = pytest.importorskip("rsmt")
    try:
        rsmt.library()
    except OSError as e:
        pytest.skip(str(e))
    f16 = write_bundle(None, read_bundle(tiny), f16_styles=True)
    try:
        m = rsmt.Model.from_bytes(f16)
    except rsmt.RsmtError as e:
        if e.name == "VERSION_MISMATCH":
            pytest.skip(f"the library predates bundle format 2 (rebuild it): {e}")
        raise
    assert m.info.joint_count == read_bundle(tiny).dims["joints"]
    with pytest.raises(rsmt.RsmtError) as e:
        rsmt.Model.from_bytes(damaged(tiny, "graph.step"))
    assert e.value.name == "BUNDLE_FORMAT" and "tensor `graph.step` is corrupt" in e.value.message
    rsmt.Model.from_bytes(as_v1(tiny))
