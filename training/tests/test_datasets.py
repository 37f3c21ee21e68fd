"""Data set configs and loading: the Bandai Namco root fold, 100STYLE re-ordering and 60 -> 30 fps,
name parsing, mirror pairs, and that a corrupt file costs only itself."""
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

from rsmt_train import geometry as g
from rsmt_train.bvh import read_bvh
from rsmt_train.datasets import (BANDAI, STYLE100, XSENS23_ORDER, DatasetConfig, auto_mirror_pairs, dataset_files,
                                 load_dataset, parse_bandai_name, parse_style100_name, resample_fps)


def _data_dir() -> Path:
    env = os.environ.get("RSMT_DATA_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mocap"


# The Bandai Namco hierarchy (names, parent, OFFSET cm) as in the data set's headers.
BANDAI_JOINTS = [
    ("joint_Root", None, (0, 0, 0)), ("Hips", "joint_Root", (0.847027, 93.984, -452.225)),
    ("Spine", "Hips", (15.7357, 0, 0)), ("Chest", "Spine", (8.98455, -0.406207, 0)),
    ("Neck", "Chest", (16.3773, 0, 0)), ("Head", "Neck", (6.45672, 0, 0)),
    ("Shoulder_L", "Chest", (12.9942, -0.242716, 4.98039)), ("UpperArm_L", "Shoulder_L", (5.34809, 0, 0)),
    ("LowerArm_L", "UpperArm_L", (24.3286, 0, 0)), ("Hand_L", "LowerArm_L", (22.2916, 0, 0)),
    ("Shoulder_R", "Chest", (12.9945, -0.242716, -4.98039)), ("UpperArm_R", "Shoulder_R", (-5.34813, 0, 0)),
    ("LowerArm_R", "UpperArm_R", (-24.3289, 0, 0)), ("Hand_R", "LowerArm_R", (-22.2915, 0, 0)),
    ("UpperLeg_L", "Hips", (-2.19248, -6.46944, 0)), ("LowerLeg_L", "UpperLeg_L", (39.0811, 0, 0)),
    ("Foot_L", "LowerLeg_L", (40.9854, 0, 0)), ("Toes_L", "Foot_L", (11.7543, 0, 0)),
    ("UpperLeg_R", "Hips", (-2.19251, 6.46944, 0)), ("LowerLeg_R", "UpperLeg_R", (-39.0811, 0, 0)),
    ("Foot_R", "LowerLeg_R", (-40.9854, 0, 0)), ("Toes_R", "Foot_R", (-11.7543, 0, 0)),
]
CH6 = "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"


def bandai_text(rng, T, root_moves=True):
    """A BVH in the Bandai Namco layout with random motion (joint_Root moving and turning)."""
    names = [n for n, _, _ in BANDAI_JOINTS]
    kids = {n: [c for c, p, _ in BANDAI_JOINTS if p == n] for n in names}
    off = {n: o for n, _, o in BANDAI_JOINTS}
    out = ["HIERARCHY"]

    def emit(n, d):
        ind = "\t" * d
        out.append(ind + ("ROOT " if d == 0 else "JOINT ") + n)
        out.append(ind + "{")
        out.append(ind + "\tOFFSET " + " ".join(str(v) for v in off[n]))
        out.append(ind + "\t" + CH6)
        for c in kids[n]:
            emit(c, d + 1)
        if not kids[n]:
            out.extend([ind + "\tEnd Site", ind + "\t{", ind + "\t\tOFFSET 0 0 0", ind + "\t}"])
        out.append(ind + "}")

    emit("joint_Root", 0)
    out += ["MOTION", f"Frames:\t{T}", "Frame Time:\t0.0333333"]
    for t in range(T):
        row = []
        for n in names:
            if n == "joint_Root":
                p = rng.normal(scale=30, size=3) if root_moves else np.zeros(3)
                p[1] = 0.0
                r = rng.uniform(-30, 30, size=3) if root_moves else np.zeros(3)
            elif n == "Hips":
                p = np.array([t * 3.0, 90.0, -t * 1.0]) + rng.normal(size=3)
                r = rng.uniform(-180, 180, size=3)
            else:
                p = np.array(off[n]) + rng.normal(scale=1e-6, size=3)
                r = rng.uniform(-60, 60, size=3)
            row += list(p) + list(r)
        out.append(" ".join(f"{v:.6f}" for v in row))
    return "\n".join(out) + "\n"


BANDAI_DIR = "Bandai-Namco-Research-Motiondataset/Bandai-Namco-Research-Motiondataset-{}/data"


def _write_bandai(tmp_path, name, text):
    s = name.split("_")[0].split("-")[1]
    p = tmp_path / BANDAI_DIR.format(s) / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


def _world_from_skeleton(m):
    return m.skeleton.fk(m.hip_pos, m.local_rot)


def test_bandai_fold_gives_hips_world_transform_of_the_source(tmp_path):
    rng = np.random.default_rng(0)
    p = _write_bandai(tmp_path, "dataset-1_walk_happy_001.bvh", bandai_text(rng, 12))
    (m,) = load_dataset(BANDAI, tmp_path)
    src = read_bvh(p)
    spos, srot = src.fk()
    h = src.index("Hips")
    assert np.abs(m.hip_pos - spos[:, h]).max() < 1e-9
    pos, rot = _world_from_skeleton(m)
    for j, n in enumerate(m.skeleton.names):
        k = src.index(n)
        assert np.max(1 - np.abs(np.sum(rot[:, j] * srot[:, k], -1))) < 1e-12, n
        assert np.abs(pos[:, j] - spos[:, k]).max() < 1e-4, n  # translations equal the OFFSET to 1e-6


def test_bandai_skeleton_is_21_joints_hips_first_parents_before_children(tmp_path):
    rng = np.random.default_rng(1)
    _write_bandai(tmp_path, "dataset-1_walk_happy_001.bvh", bandai_text(rng, 3))
    (m,) = load_dataset(BANDAI, tmp_path)
    sk = m.skeleton
    assert sk.num_joints == 21 and sk.names[0] == "Hips" and "joint_Root" not in sk.names
    assert all(0 <= p < j for j, p in enumerate(sk.parents) if j)
    assert sk.num_pos_joints == 14
    assert {sk.names[j] for j in sk.rot_joints} == {"Spine", "Chest", "Neck", "Shoulder_L", "Shoulder_R",
                                                     "UpperLeg_L", "UpperLeg_R"}
    assert [sk.names[j] for j in sk.foot_joints] == ["Foot_L", "Toes_L", "Foot_R", "Toes_R"]
    assert [sk.names[j] for j in sk.facing] == ["UpperLeg_L", "UpperLeg_R"]
    assert len(sk.mirror) == 8 and all(sk.names[a].endswith("_L") and sk.names[b] == sk.names[a][:-1] + "R"
                                       for a, b in sk.mirror)
    assert np.allclose(sk.offsets[0], [0, BANDAI.hip_height, 0])
    assert np.allclose(sk.offsets[sk.index("LowerLeg_R")], [-39.0811, 0, 0])
    assert m.fps == 30.0 and m.num_frames == 3
    assert m.style == "happy" and m.content == "walk"
    assert m.meta["take"] == "001" and m.meta["set"] == "dataset-1"
    assert m.meta["source"].endswith("dataset-1_walk_happy_001.bvh")


def test_bandai_names_give_style_content_take_and_set2_styles_get_a_suffix():
    assert parse_bandai_name("x/dataset-1_walk-back_not-confident_003.bvh") == {
        "style": "not-confident", "content": "walk-back", "take": "003", "set": "dataset-1"}
    for s in ("active", "feminine", "normal"):
        assert parse_bandai_name(f"dataset-2_run_{s}_012.bvh")["style"] == f"{s}-2"
        assert parse_bandai_name(f"dataset-1_run_{s}_001.bvh")["style"] == s
    assert parse_bandai_name("dataset-2_walk-turn-left_elderly_001.bvh")["style"] == "elderly"
    assert parse_bandai_name("dataset-2_walk_masculine_001.bvh")["style"] == "masculine"
    with pytest.raises(ValueError):
        parse_bandai_name("dataset-1_walk.bvh")


def test_style100_names_give_folder_style_and_suffix_content():
    assert parse_style100_name("100STYLE/Neutral/Neutral_TR1.bvh") == {
        "style": "neutral", "content": "TR1", "take": "Neutral_TR1", "set": "100STYLE"}


def test_a_corrupt_file_is_skipped_with_a_warning_naming_it(tmp_path):
    rng = np.random.default_rng(2)
    _write_bandai(tmp_path, "dataset-1_walk_happy_001.bvh", bandai_text(rng, 4))
    bad = bandai_text(rng, 4).splitlines()
    bad[-1] = bad[-1] + " 1.0"
    _write_bandai(tmp_path, "dataset-1_walk_sad_001.bvh", "\n".join(bad) + "\n")
    _write_bandai(tmp_path, "dataset-2_run_normal_001.bvh", bandai_text(rng, 5))
    with pytest.warns(UserWarning, match=r"skipping .*dataset-1_walk_sad_001\.bvh.*frame row has 133 values"):
        ms = load_dataset(BANDAI, tmp_path)
    assert [m.name for m in ms] == ["dataset-1_walk_happy_001", "dataset-2_run_normal_001"]
    assert [m.style for m in ms] == ["happy", "normal-2"]
    assert ms[0].skeleton is ms[1].skeleton


def test_mirror_pairs_come_from_left_right_names():
    names = ["Hips", "LeftHip", "RightHip", "Arm_L", "Arm_R", "LHipJoint", "RHipJoint", "Spine", "Hand_L"]
    assert set(auto_mirror_pairs(names)) == {("LeftHip", "RightHip"), ("Arm_L", "Arm_R"),
                                             ("LHipJoint", "RHipJoint")}


# the 100STYLE file order (Xsens MVN export), with 100STYLE-like offsets
XSENS_FILE = [
    ("Hips", None, (0, 0, 0)), ("Chest", "Hips", (0, 12.9, 0)), ("Chest2", "Chest", (0, 10.3, 0)),
    ("Chest3", "Chest2", (0, 9.3, 0)), ("Chest4", "Chest3", (0, 9.3, 0)), ("Neck", "Chest4", (0, 13.3, 0)),
    ("Head", "Neck", (0, 9.0, 0)), ("RightCollar", "Chest4", (-3.2, 7.5, 0)),
    ("RightShoulder", "RightCollar", (-15, 0, 0)), ("RightElbow", "RightShoulder", (-28, 0, 0)),
    ("RightWrist", "RightElbow", (-24, 0, 0)), ("LeftCollar", "Chest4", (3.2, 7.5, 0)),
    ("LeftShoulder", "LeftCollar", (15, 0, 0)), ("LeftElbow", "LeftShoulder", (28, 0, 0)),
    ("LeftWrist", "LeftElbow", (24, 0, 0)), ("RightHip", "Hips", (-10.7, 0, 0)),
    ("RightKnee", "RightHip", (0, -43.7, 0)), ("RightAnkle", "RightKnee", (0, -42, 0)),
    ("RightToe", "RightAnkle", (0, -6, 14)), ("LeftHip", "Hips", (10.7, 0, 0)),
    ("LeftKnee", "LeftHip", (0, -43.7, 0)), ("LeftAnkle", "LeftKnee", (0, -42, 0)),
    ("LeftToe", "LeftAnkle", (0, -6, 14)),
]


def style100_text(values):
    names = [n for n, _, _ in XSENS_FILE]
    kids = {n: [c for c, p, _ in XSENS_FILE if p == n] for n in names}
    off = {n: o for n, _, o in XSENS_FILE}
    out = ["HIERARCHY"]

    def emit(n, d):
        ind = " " * d
        out.append(ind + ("ROOT " if d == 0 else "JOINT ") + n)
        out.extend([ind + "{", ind + " OFFSET " + " ".join(f"{v:.6f}" for v in off[n])])
        pos = "Xposition Yposition Zposition " if d == 0 else ""
        out.append(ind + f" CHANNELS {6 if d == 0 else 3} {pos}Yrotation Xrotation Zrotation")
        for c in kids[n]:
            emit(c, d + 1)
        if not kids[n]:
            out.extend([ind + " End Site", ind + " {", ind + "  OFFSET 0 5 0", ind + " }"])
        out.append(ind + "}")

    emit("Hips", 0)
    out += ["MOTION", f"Frames: {len(values)}", "Frame Time: 0.016667"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in values]
    return "\n".join(out) + "\n"


def _write_style100(tmp_path, rng, T=9, name="Neutral_FW"):
    values = rng.uniform(-40, 40, size=(T, 72))
    p = tmp_path / "100STYLE" / name.split("_")[0] / f"{name}.bvh"
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(style100_text(values))
    return p


def test_style100_keeps_every_second_frame_in_reference_joint_order(tmp_path):
    rng = np.random.default_rng(3)
    p = _write_style100(tmp_path, rng, T=9)
    (m,) = load_dataset(STYLE100, tmp_path)
    src = read_bvh(p)
    assert m.skeleton.names == XSENS23_ORDER
    assert m.skeleton.parents == (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 13, 12, 15, 16, 17, 12, 19, 20, 21)
    assert m.skeleton.pos_joints == (0, 2, 3, 4, 6, 7, 8, 14, 16, 17, 18, 20, 21, 22)
    assert m.skeleton.mirror == ((1, 5), (2, 6), (3, 7), (4, 8), (15, 19), (16, 20), (17, 21), (18, 22))
    assert m.num_frames == 5 and m.fps == 30.0  # frames 0, 2, 4, 6, 8 of 60 fps
    assert m.style == "neutral" and m.content == "FW"
    pos, rot = m.skeleton.fk(m.hip_pos, m.local_rot)
    spos, srot = src.fk()
    for j, n in enumerate(XSENS23_ORDER):
        k = src.index(n)
        assert np.abs(pos[:, j] - spos[::2, k]).max() < 1e-9
        assert np.max(1 - np.abs(np.sum(rot[:, j] * srot[::2, k], -1))) < 1e-12


def test_style100_frame_cuts_apply_before_subsampling_when_present(tmp_path):
    rng = np.random.default_rng(4)
    _write_style100(tmp_path, rng, T=20, name="Neutral_FW")
    _write_style100(tmp_path, rng, T=20, name="Neutral_ID")
    (tmp_path / "100STYLE" / "Frame_Cuts.csv").write_text(
        "STYLE_NAME,FW_START,FW_STOP,ID_START,ID_STOP\nNeutral,4,13,N/A,N/A\n")
    with pytest.warns(UserWarning, match="no Frame_Cuts row"):
        ms = load_dataset(STYLE100, tmp_path)
    fw = next(m for m in ms if m.content == "FW")
    idle = next(m for m in ms if m.content == "ID")
    assert fw.num_frames == 5  # source frames 4, 6, 8, 10, 12 of [4, 13)
    full = read_bvh(tmp_path / "100STYLE/Neutral/Neutral_FW.bvh")
    assert np.allclose(fw.hip_pos, full.positions[4:13:2, 0])
    assert idle.num_frames == 10


def test_resample_keeps_every_kth_frame_or_interpolates():
    rng = np.random.default_rng(5)
    hip = np.cumsum(rng.normal(size=(13, 3)), axis=0)
    rot = g.normalize(rng.normal(size=(13, 2, 4)))
    h, r = resample_fps(hip, rot, 120.0, 30.0)
    assert np.array_equal(h, hip[::4]) and np.array_equal(r, rot[::4])
    h, r = resample_fps(hip, rot, 50.0, 30.0)  # t = 0, 5/3, 10/3, ...
    assert len(h) == 8
    assert np.allclose(h[1], hip[1] + (2 / 3) * (hip[2] - hip[1]))
    assert np.allclose(np.linalg.norm(r, axis=-1), 1.0)


def test_config_describe_names_the_parser():
    d = BANDAI.describe()
    assert d["parse_name"].endswith("parse_bandai_name") and d["name"] == "bandai"
    assert isinstance(DatasetConfig.__dataclass_fields__["licence"].default, str)
    assert "non-commercial" in BANDAI.licence and "CC BY 4.0" in STYLE100.licence


# --- real data (skipped without it) -----------------------------------------------------------------

def _need(path):
    if not path.exists():
        pytest.skip(f"real mocap data not found at {path} (set RSMT_DATA_DIR)")


SAMPLE = ["dataset-1_dash_normal_001", "dataset-1_run_normal_001", "dataset-1_walk-back_normal_001",
          "dataset-1_walk_normal_002", "dataset-1_walk_happy_001", "dataset-2_run_active_001",
          "dataset-2_walk-turn-left_elderly_001", "dataset-2_walk_youthful_002"]


def _bandai_sample():
    d = _data_dir()
    _need(d / "Bandai-Namco-Research-Motiondataset")
    files = [f for f in dataset_files(BANDAI, d) if Path(f).stem in SAMPLE]
    assert len(files) == len(SAMPLE)
    return d, files


def test_real_bandai_fold_matches_the_source_hips_and_world_rotations():
    d, sample = _bandai_sample()  # the sample has the 4 takes whose joint_Root moves
    files = sorted(set(dataset_files(BANDAI, d)[::5]) | set(sample))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ms = load_dataset(BANDAI, d, files)
    assert len(ms) == len(files)
    moved = 0
    for m, f in zip(ms, files):
        src = read_bvh(d / f)
        spos, srot = src.fk()
        moved += np.abs(src.positions[:, 0]).max() > 1.0
        assert np.abs(m.hip_pos - spos[:, src.index("Hips")]).max() < 1e-4, f
        pos, rot = _world_from_skeleton(m)
        idx = [src.index(n) for n in m.skeleton.names]
        assert np.max(1 - np.abs(np.sum(rot * srot[:, idx], -1))) < 1e-10, f
        assert np.abs(pos - spos[:, idx]).max() < 0.1, f  # median offsets: LowerLeg_R differs by 0.04 cm
    assert moved == 4


def test_real_bandai_left_joints_are_on_the_characters_left():
    d, files = _bandai_sample()
    ms = load_dataset(BANDAI, d, [f for f in files if "_walk_" in f])
    for m in ms:
        pos, _ = _world_from_skeleton(m)
        sk = m.skeleton
        lat = pos[:, sk.facing[0]] - pos[:, sk.facing[1]]
        vel = np.gradient(pos[:, 0], axis=0)
        left_of_travel = np.cross([0.0, 1.0, 0.0], vel)  # facing +Z -> left is +X
        assert np.mean(np.sum(lat * left_of_travel, -1) > 0) > 0.95, m.name


def test_real_style100_is_23_joints_at_30_fps():
    d = _data_dir()
    _need(d / "100STYLE")
    ms = load_dataset(STYLE100, d)
    assert sorted(m.content for m in ms) == ["FR", "FW", "ID", "TR1"]
    assert all(m.num_frames == 600 and m.fps == 30.0 and m.style == "neutral" for m in ms)
    assert ms[0].skeleton.names == XSENS23_ORDER
