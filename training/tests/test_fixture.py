"""The committed fixture bundle against the contract and its golden roll-outs (no torch)."""
import json

import numpy as np
import pytest
from safetensors import safe_open

from rsmt_train.bundle import BundleError, read_bundle, validate
from rsmt_train.rollout import OrtRunner, run_ops

CASES = ("plain", "retarget", "pushed")


def load_golden(path):
    with safe_open(str(path), framework="numpy") as f:
        meta = json.loads(f.metadata()["rsmt.golden"])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    return meta, tensors


def test_fixture_bundle_passes_the_validator(fixtures_dir):
    b = read_bundle(fixtures_dir / "tiny.rsmt")
    assert b.manifest["styles"] == ["neutral"] and b.manifest["starts"] == ["walk"]
    assert set(b.graphs) >= {"style", "target", "step", "phase"}


@pytest.mark.parametrize("case", CASES)
def test_onnxruntime_roll_out_equals_the_golden_file(fixtures_dir, case):
    b = read_bundle(fixtures_dir / "tiny.rsmt")
    meta, tensors = load_golden(fixtures_dir / f"golden_{case}.safetensors")
    assert meta["bundle"] == "tiny.rsmt"
    got = run_ops(OrtRunner(b), b, meta["ops"], tensors, meta["style"])
    for name, poses in got.items():
        exp = tensors[name]
        assert poses.shape == exp.shape
        err = np.abs(poses - exp).max()
        assert err <= 1e-4, f"{case}/{name}: max abs err {err:.2e}"
        assert np.ptp(poses[:, 0:3], axis=0).max() > 0.05, "the golden roll-out moves"


def test_validator_rejects_damaged_bundles(fixtures_dir):
    data = (fixtures_dir / "tiny.rsmt").read_bytes()
    for bad, why in ((data[:100], "truncated"), (b"\x00" * 4, "short"), (data[:8] + b"#" + data[9:], "bad json"), (data + b"garbage", "trailing garbage")):
        with pytest.raises(BundleError):
            validate(bad)
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8:8 + n])
    header["__metadata__"]["rsmt.format"] = "3"
    raw = json.dumps(header).encode()
    raw += b" " * (-len(raw) % 8)
    with pytest.raises(BundleError, match="format"):
        validate(len(raw).to_bytes(8, "little") + raw + data[8 + n:])
