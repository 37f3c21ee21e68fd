"""rsmt.bake: the rsmt tool behind a Python call, writing glTF on the model's skeleton and onto
a skinned character (the tool's own output serves as the character)."""
import json
import struct

import pytest

import rsmt
from conftest import TINY


@pytest.fixture(scope="module", autouse=True)
def tool():
    try:
        return rsmt.tool_path()
    except OSError as e:
        pytest.skip(f"the rsmt tool is not built ({e}); run `cargo build` first")


def glb_json(path):
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    n, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    return json.loads(data[20:20 + n])


def test_bake_writes_gltf_and_bakes_onto_a_character(tmp_path):
    native = tmp_path / "native.glb"
    summary = rsmt.bake(native, bundle=TINY, target_move=(0, 2, 0), seed=1)
    assert summary.startswith(f"{native}: 50 frames at 30 fps")
    doc = glb_json(native)
    assert [a["name"] for a in doc["animations"]] == ["rsmt"]
    assert doc["nodes"][0]["name"] == "root" and len(doc["skins"][0]["joints"]) == 24
    assert len(doc["meshes"]) == 1
    rsmt.bake(tmp_path / "bare.glb", bundle=TINY, mesh=False)
    assert "meshes" not in glb_json(tmp_path / "bare.glb")
    # The baked file as the character, and as its style clip.
    before = native.read_bytes()
    out = tmp_path / "onto.glb"
    summary = rsmt.bake(out, rig=native, style_clip=native, bundle=TINY, seconds=1.0, then=[(0.5, 1, 90, 0.8)])
    assert "onto" in summary and "skin rsmt" in summary
    assert native.read_bytes() == before
    after = glb_json(out)
    assert [a["name"] for a in after["animations"]] == ["rsmt", "rsmt"]
    for part in ("nodes", "skins", "meshes", "scenes"):
        assert after[part] == doc[part], part


def test_bake_errors_carry_the_tools_message(tmp_path):
    with pytest.raises(rsmt.BakeError) as e:
        rsmt.bake(tmp_path / "x.glb", rig=tmp_path / "missing.glb", bundle=TINY)
    assert e.value.code == 2
    assert "missing.glb: no such file" in e.value.message
    with pytest.raises(rsmt.BakeError) as e:
        rsmt.bake(tmp_path / "x.bvh", rig=tmp_path / "missing.glb", bundle=TINY)
    assert "--out FILE.glb" in e.value.message
