"""BVH reader/writer: round trips, channel orders, End Sites, and clear errors on malformed files."""
import os
from pathlib import Path

import numpy as np
import pytest

from rsmt_train import geometry as g
from rsmt_train.bvh import read_bvh, write_bvh, write_motion_bvh


def _data_dir() -> Path:
    env = os.environ.get("RSMT_DATA_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mocap"


def _random_quats(rng, shape):
    return g.normalize(rng.normal(size=tuple(shape) + (4,)))


def _same_rotation(a, b):
    """1 - |<a, b>|: 0 for the same rotation (sign-free)."""
    return np.max(1.0 - np.abs(np.sum(a * b, axis=-1)))


NAMES = ("Hips", "Spine", "Head", "Arm_L", "Hand_L", "Arm_R", "Hand_R", "Leg_L")
PARENTS = (-1, 0, 1, 1, 3, 1, 5, 0)


@pytest.mark.parametrize("order", ["ZYX", "ZXY", "XYZ", "YXZ"])
def test_round_trip_keeps_rotations_and_positions(tmp_path, order):
    rng = np.random.default_rng(1)
    T, J = 17, len(NAMES)
    offsets = rng.normal(scale=10.0, size=(J, 3))
    hip = rng.normal(scale=50.0, size=(T, 3))
    rot = _random_quats(rng, (T, J))
    path = tmp_path / "rt.bvh"
    write_bvh(path, NAMES, PARENTS, offsets, hip, rot, fps=30.0, order=order)
    b = read_bvh(path)
    assert b.names == list(NAMES)
    assert tuple(b.parents) == PARENTS
    assert np.allclose(b.offsets[1:], offsets[1:], atol=1e-5)
    assert np.allclose(b.positions[:, 0], hip, atol=1e-5)
    assert _same_rotation(b.rotations, rot) < 1e-6
    assert b.fps == pytest.approx(30.0, rel=1e-6)
    assert b.channels[0] == ("Xposition", "Yposition", "Zposition") + tuple(f"{c}rotation" for c in order)
    assert all(len(c) == 3 for c in b.channels[1:])


def test_round_trip_with_joints_out_of_depth_first_order(tmp_path):
    # parents[j] < j but siblings' subtrees interleaved: the writer reorders, names keep the data
    names = ("Hips", "A", "B", "A2", "B2")
    parents = (-1, 0, 0, 1, 2)
    rng = np.random.default_rng(2)
    offsets = rng.normal(size=(5, 3))
    rot = _random_quats(rng, (4, 5))
    write_bvh(tmp_path / "x.bvh", names, parents, offsets, np.zeros((4, 3)), rot, fps=60)
    b = read_bvh(tmp_path / "x.bvh")
    assert b.names == ["Hips", "A", "A2", "B", "B2"]
    for j, n in enumerate(names):
        assert _same_rotation(b.rotations[:, b.index(n)], rot[:, j]) < 1e-6
        assert np.allclose(b.offsets[b.index(n)], offsets[j] if j else 0.0, atol=1e-5)


BVH_ODD = """HIERARCHY
ROOT root
{
  OFFSET 1 2 3
  CHANNELS 6 Zrotation Xposition Yrotation Yposition Xrotation Zposition
  JOINT a
  {
    OFFSET 0 5 0
    CHANNELS 3 Xrotation Zrotation Yrotation
    JOINT b
    {
      OFFSET 0 4 1
      CHANNELS 4 Yposition Yrotation Xrotation Zrotation
      End Site
      {
        OFFSET 0 2 0
      }
    }
  }
  JOINT c
  {
    OFFSET 3 0 0
    CHANNELS 0
    End Site
    {
      OFFSET 1 0 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.02
10 1 20 2 30 3   40 50 60   7 70 80 90
-10 4 -20 5 -30 6   -40 -50 -60   8 -70 -80 -90
"""


def test_any_channel_order_and_partial_position_channels():
    b = read_bvh(BVH_ODD)
    assert b.names == ["root", "a", "b", "c"]
    assert list(b.parents) == [-1, 0, 1, 0]
    assert b.frame_time == pytest.approx(0.02) and b.fps == pytest.approx(50.0)
    # root: channel order Z, Y, X rotation; positions (X, Y, Z) = (1, 2, 3) then (4, 5, 6)
    assert np.allclose(b.positions[:, 0], [[1, 2, 3], [4, 5, 6]])
    q = g.quat_from_euler(np.array([[10, 20, 30], [-10, -20, -30]]), "ZYX")
    assert _same_rotation(b.rotations[:, 0], q) < 1e-12
    q = g.quat_from_euler(np.array([[40, 50, 60], [-40, -50, -60]]), "XZY")
    assert _same_rotation(b.rotations[:, 1], q) < 1e-12
    # b: only a Yposition channel; X and Z keep the OFFSET
    assert np.allclose(b.positions[:, 2], [[0, 7, 1], [0, 8, 1]])
    assert np.allclose(b.positions[:, 1], [0, 5, 0])
    # c: no channels -> identity rotation, OFFSET translation
    assert np.allclose(b.rotations[:, 3], [0, 0, 0, 1])
    assert np.allclose(b.positions[:, 3], [3, 0, 0])


def test_end_sites_are_not_joints_but_keep_their_offsets():
    b = read_bvh(BVH_ODD)
    assert b.num_joints == 4
    assert set(b.end_offsets) == {2, 3}
    assert np.allclose(b.end_offsets[2], [[0, 2, 0]])
    assert np.allclose(b.end_offsets[3], [[1, 0, 0]])


def test_fk_uses_channel_translations():
    b = read_bvh(BVH_ODD)
    pos, rot = b.fk()
    j = 2
    expect = pos[:, 1] + g.quat_apply(rot[:, 1], b.positions[:, j])
    assert np.allclose(pos[:, j], expect)
    assert np.allclose(pos[:, 0], b.positions[:, 0])


def test_write_motion_bvh_round_trips_a_motion(tmp_path):
    from rsmt_train.skeleton import Motion, xsens23

    sk = xsens23()
    rng = np.random.default_rng(3)
    m = Motion(sk, rng.normal(size=(5, 3)), _random_quats(rng, (5, sk.num_joints)), fps=30.0)
    write_motion_bvh(tmp_path / "m.bvh", m)
    b = read_bvh(tmp_path / "m.bvh")
    assert b.names == list(sk.names)
    assert _same_rotation(b.rotations, m.local_rot) < 1e-6
    assert np.allclose(b.offsets[1:], sk.offsets[1:], atol=1e-5)


def _good_lines():
    return BVH_ODD.splitlines()


def _write(tmp_path, lines):
    p = tmp_path / "bad.bvh"
    p.write_text("\n".join(lines) + "\n")
    return p


def _line_of(lines, prefix):
    return next(i for i, l in enumerate(lines) if l.strip().startswith(prefix)) + 1


def test_error_names_file_and_line_for_a_short_frame_row(tmp_path):
    lines = _good_lines()
    n = len(lines)  # the last frame row
    lines[-1] = lines[-1].rsplit(" ", 1)[0]
    p = _write(tmp_path, lines)
    with pytest.raises(ValueError, match=rf"{p.name}:{n}: frame row has 12 values, expected 13"):
        read_bvh(p)


def test_error_for_missing_motion(tmp_path):
    lines = _good_lines()
    k = _line_of(lines, "MOTION")
    p = _write(tmp_path, lines[: k - 1])
    with pytest.raises(ValueError, match=rf"{p.name}:\d+: no MOTION section"):
        read_bvh(p)


def test_error_names_the_bad_channel(tmp_path):
    lines = _good_lines()
    k = _line_of(lines, "CHANNELS 3")
    lines[k - 1] = lines[k - 1].replace("Zrotation", "Zrot")
    p = _write(tmp_path, lines)
    with pytest.raises(ValueError, match=rf"{p.name}:{k}: bad channel name 'Zrot' for joint 'a'"):
        read_bvh(p)


@pytest.mark.parametrize("frames", [1, 3])
def test_error_for_frames_count_mismatch(tmp_path, frames):
    lines = _good_lines()
    k = _line_of(lines, "Frames:")
    lines[k - 1] = f"Frames: {frames}"
    p = _write(tmp_path, lines)
    with pytest.raises(ValueError, match=rf"{p.name}:\d+: 'Frames: {frames}' but the file has 2 frame rows"):
        read_bvh(p)


def test_error_for_a_value_that_is_not_a_number(tmp_path):
    lines = _good_lines()
    lines[-2] = lines[-2].replace("40", "4o", 1)
    p = _write(tmp_path, lines)
    with pytest.raises(ValueError, match=rf"{p.name}:{len(lines) - 1}: frame row has a value that is not a number"):
        read_bvh(p)


def test_error_for_a_truncated_hierarchy(tmp_path):
    lines = _good_lines()
    k = _line_of(lines, "JOINT c")
    p = _write(tmp_path, lines[: k - 1] + lines[_line_of(lines, "MOTION") - 1:])
    with pytest.raises(ValueError, match=rf"{p.name}:\d+: unexpected end of file"):
        read_bvh(p)


def test_reads_the_real_data_headers():
    d = _data_dir()
    bandai = d / "Bandai-Namco-Research-Motiondataset/Bandai-Namco-Research-Motiondataset-1/data/dataset-1_walk_happy_001.bvh"
    style = d / "100STYLE/Neutral/Neutral_FW.bvh"
    if not (bandai.exists() and style.exists()):
        pytest.skip(f"real mocap data not found under {d} (set RSMT_DATA_DIR)")
    b = read_bvh(bandai)
    assert b.num_joints == 22 and all(len(c) == 6 for c in b.channels)
    assert b.channels[1][3:] == ("Zrotation", "Xrotation", "Yrotation")
    assert b.fps == pytest.approx(30.0, rel=1e-5)
    s = read_bvh(style)
    assert s.num_joints == 23 and s.num_frames == 1200 and s.fps == pytest.approx(60.0, rel=1e-4)
    assert len(s.channels[0]) == 6 and all(len(c) == 3 for c in s.channels[1:])
