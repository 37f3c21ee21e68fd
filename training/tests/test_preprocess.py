"""Preprocessing: mirroring, re-timing, splits by take, windows, the cache and the report."""
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rsmt_train import geometry as g
from rsmt_train import preprocess as pp
from rsmt_train.bvh import write_bvh
from rsmt_train.datasets import BANDAI, DatasetConfig, build_skeleton, dataset_files, load_dataset
from rsmt_train.skeleton import Motion, xsens23


def _data_dir() -> Path:
    env = os.environ.get("RSMT_DATA_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mocap"


def _same_rotation(a, b):
    return np.max(1.0 - np.abs(np.sum(a * b, axis=-1)))


# A Bandai-Namco-like rig, made exactly symmetric: bones along local X, the hips' lateral axis is
# local Y, the chest's is local Z, and the right side is behaviour-mirrored (right = -left).
_LEFT = {"Shoulder_L": (12.99, -0.24, 4.98), "UpperArm_L": (5.35, 0, 0), "LowerArm_L": (24.33, 0, 0),
         "Hand_L": (22.29, 0, 0), "UpperLeg_L": (-2.19, -6.47, 0), "LowerLeg_L": (39.08, 0, 0),
         "Foot_L": (40.99, 0, 0), "Toes_L": (11.75, 0, 0)}
_REFL = {"Shoulder_L": (1, 1, -1), "UpperLeg_L": (1, -1, 1)}  # the parent's reflection; -1 -1 -1 elsewhere
_CENTRE = [("Hips", None, (0, 0, 0)), ("Spine", "Hips", (15.74, 0, 0)), ("Chest", "Spine", (8.98, -0.41, 0)),
           ("Neck", "Chest", (16.38, 0, 0)), ("Head", "Neck", (6.46, 0, 0))]
_CHAINS = [("Shoulder", "Chest"), ("UpperArm", "Shoulder"), ("LowerArm", "UpperArm"), ("Hand", "LowerArm"),
           ("UpperLeg", "Hips"), ("LowerLeg", "UpperLeg"), ("Foot", "LowerLeg"), ("Toes", "Foot")]


def bandai_like_skeleton():
    joints = list(_CENTRE)
    for side in "LR":
        for n, p in _CHAINS:
            par = p if p in ("Chest", "Hips") else f"{p}_{side}"
            o = np.array(_LEFT[f"{n}_L"], dtype=float)
            if side == "R":
                o = o * np.array(_REFL.get(f"{n}_L", (-1, -1, -1)))
            joints.append((f"{n}_{side}", par, tuple(o)))
    names = [n for n, _, _ in joints]
    parents = [-1] + [names.index(p) for _, p, _ in joints[1:]]
    return build_skeleton(BANDAI, names, parents, [o for _, _, o in joints], 90.0)


def random_motion(sk, T=40, seed=0):
    rng = np.random.default_rng(seed)
    hip = np.cumsum(rng.normal(scale=2.0, size=(T, 3)), axis=0) + [0, 90, 0]
    rot = g.quat_from_euler(rng.uniform(-70, 70, size=(T, sk.num_joints, 3)), "ZXY")
    return Motion(sk, hip, rot, 30.0, name="m", style="s", content="walk", meta={"source": "m.bvh"})


@pytest.mark.parametrize("make", [bandai_like_skeleton, xsens23])
def test_mirroring_twice_is_the_identity(make):
    m = random_motion(make())
    mm = pp.mirror_motion(pp.mirror_motion(m))
    assert _same_rotation(mm.local_rot, m.local_rot) < 1e-9
    assert np.allclose(mm.hip_pos, m.hip_pos)


@pytest.mark.parametrize("make", [bandai_like_skeleton, xsens23])
def test_mirrored_left_foot_follows_the_reflected_right_foot(make):
    sk = make()
    m = random_motion(sk, seed=1)
    mm = pp.mirror_motion(m)
    pos, _ = m.fk()
    mpos, _ = mm.fk()
    refl = np.array([-1.0, 1.0, 1.0])  # mirror axis x for both rigs
    assert pp.mirror_axis(sk) == 0
    for left, right in sk.mirror:
        assert np.abs(mpos[:, left] - pos[:, right] * refl).max() < 1e-9
        assert np.abs(mpos[:, right] - pos[:, left] * refl).max() < 1e-9
    centre = [j for j in range(sk.num_joints) if j not in {a for p in sk.mirror for a in p}]
    assert np.abs(mpos[:, centre] - pos[:, centre] * refl).max() < 1e-9


def test_the_world_reflection_alone_breaks_a_rig_whose_frames_are_not_world_aligned():
    sk = bandai_like_skeleton()
    m = random_motion(sk, seed=2)
    naive = pp.mirror_motion(m, reflections=np.tile([-1.0, 1.0, 1.0], (sk.num_joints, 1)))
    pos, _ = m.fk()
    npos, _ = naive.fk()
    foot_l, foot_r = sk.index("Foot_L"), sk.index("Foot_R")
    assert np.abs(npos[:, foot_l] - pos[:, foot_r] * [-1, 1, 1]).max() > 1.0


def test_reflections_follow_the_offsets_where_they_decide():
    sk = bandai_like_skeleton()
    D = pp.mirror_reflections(sk)
    assert D[sk.index("Hips")].tolist() == [1, -1, 1]
    assert D[sk.index("Spine")].tolist() == [1, 1, -1] and D[sk.index("Chest")].tolist() == [1, 1, -1]
    assert (pp.mirror_reflections(xsens23()) == [-1, 1, 1]).all()


def _symmetric_take(sk, D, T=30, seed=3):
    """Poses exactly symmetric under (x reflection, D), each turned by a random yaw."""
    rng = np.random.default_rng(seed)
    M = np.diag([-1.0, 1.0, 1.0])
    G = np.zeros((T, sk.num_joints, 3, 3))
    # centre joints: a frame B with M B diag(D) = B, turned about the mirror normal x
    Bs = {(1, -1, 1): np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]]),
          (1, 1, -1): np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0.0]])}
    mm = sk.mirror_map()
    for j in range(sk.num_joints):
        if mm[j] == j:
            rx = g.quat_to_matrix(g.quat_from_axis_angle((1, 0, 0), rng.uniform(-0.5, 0.5, T)))
            G[:, j] = rx @ Bs[tuple(int(v) for v in D[j])]
    for a, b in sk.mirror:
        G[:, a] = g.quat_to_matrix(g.normalize(rng.normal(size=(T, 4))))
        G[:, b] = M @ G[:, a] @ np.diag(D[a])
    yaw = g.quat_to_matrix(g.yaw_quat(rng.uniform(-np.pi, np.pi, T)))
    G = yaw[:, None] @ G
    q = g.matrix_to_quat(G)
    return Motion(sk, np.zeros((T, 3)) + [0, 90, 0], sk.global_to_local(q), 30.0)


def test_reflections_of_bone_twists_are_read_from_symmetric_motion():
    sk = bandai_like_skeleton()
    D = np.tile([-1.0, -1.0, -1.0], (sk.num_joints, 1))  # behaviour-mirrored limbs
    for n, d in (("Hips", (1, -1, 1)), ("Spine", (1, 1, -1)), ("Chest", (1, 1, -1)), ("Neck", (1, 1, -1)),
                 ("Head", (1, 1, -1))):
        D[sk.index(n)] = d
    got = pp.mirror_reflections(sk, [_symmetric_take(sk, D)])
    assert np.array_equal(got, D)
    # the same rig with the other twist convention on one arm
    D2 = D.copy()
    for n in ("Hand_L", "Hand_R"):
        D2[sk.index(n)] = (-1, 1, 1)
    assert np.array_equal(pp.mirror_reflections(sk, [_symmetric_take(sk, D2)]), D2)


def test_retiming_crops_and_changes_speed_as_the_reference():
    sk = xsens23()
    T = 90
    m = random_motion(sk, T=T, seed=4)
    m = replace(m, hip_pos=np.stack([np.arange(T, dtype=float), np.zeros(T), np.zeros(T)], -1))
    for seed in range(40):
        r = pp.retime_motion(m, np.random.default_rng(seed))
        info = r.meta["retime"]
        d, s, gamma = info["crop"], info["start"], info["gamma"]
        assert T // 2 <= d <= T and 0 <= s <= T - d
        assert (1.0 <= gamma <= 2.0) if d < 0.75 * T else (0.5 <= gamma <= 1.0)
        n = int(d * gamma)
        assert r.num_frames == min(n, T)
        # the hips move linearly from the crop start at d / n frames per frame (never past the crop)
        expect = np.minimum(s + np.arange(r.num_frames) * d / n, s + d - 1)
        assert np.allclose(r.hip_pos[:, 0], expect)
        assert _same_rotation(r.local_rot[0], m.local_rot[s]) < 1e-12
        assert np.allclose(np.linalg.norm(r.local_rot, axis=-1), 1.0)
    a = pp.retime_motion(m, np.random.default_rng(7))
    b = pp.retime_motion(m, np.random.default_rng(7))
    assert np.array_equal(a.local_rot, b.local_rot)


def _takes(counts):
    sk = xsens23()
    out = []
    for style, n in counts.items():
        for i in range(n):
            out.append(Motion(sk, np.zeros((30, 3)), g.quat_identity((30, sk.num_joints)), 30.0,
                              name=f"{style}_{i:03d}", style=style, content="walk",
                              meta={"source": f"d/{style}_{i:03d}.bvh", "take": f"{i:03d}"}))
    return out


def test_split_is_by_take_deterministic_and_keeps_one_validation_take_per_style():
    ms = _takes({"a": 30, "b": 2, "c": 1, "d": 7, "e": 12})
    s = pp.split_takes(ms)
    per = {st: [x for m, x in zip(ms, s) if m.style == st] for st in "abcde"}
    assert per["a"].count("val") == 3 and per["b"].count("val") == 1 and per["c"].count("val") == 0
    assert per["d"].count("val") == 1 and per["e"].count("val") == 1
    # the same take gets the same split whatever the order of the list
    order = np.random.default_rng(0).permutation(len(ms))
    s2 = pp.split_takes([ms[i] for i in order])
    assert [s2[list(order).index(i)] for i in range(len(ms))] == s


def test_heldout_styles_never_reach_training_and_copies_keep_their_split():
    ms = _takes({"a": 10, "b": 4, "z": 3})
    prep = pp.prepare_motions(ms, heldout_styles=("z",), augment=True, seed=0)
    z = prep.styles.index("z")
    assert set(prep.take_split[prep.take_style == z]) == {"heldout"}
    assert set(prep.take_augment[prep.take_style == z]) == {""}  # held-out takes are not augmented
    for k in range(prep.num_takes):
        assert prep.take_split[k] == prep.take_split[prep.take_origin[k]]
    assert sorted(set(prep.take_augment)) == ["", "mirror", "retime"]
    for kind in ("manifold", "sampler", "style"):
        w = prep.windows(kind, "train")
        assert not np.isin(prep.take_style[w[:, 0]], [z]).any()
        assert (prep.take_split[w[:, 0]] == "train").all()


def test_manifold_windows_are_61_frames_step_40_plus_one_at_the_end():
    assert pp.manifold_windows(60) == []
    assert pp.manifold_windows(61) == [(0, 61)]
    assert pp.manifold_windows(141) == [(0, 61), (40, 61), (80, 61)]
    assert pp.manifold_windows(150) == [(0, 61), (40, 61), (80, 61), (89, 61)]


@pytest.mark.parametrize("max_transition", [40, 80])
def test_every_take_of_21_frames_or_more_has_a_sampler_window(max_transition):
    W = 10 + max_transition + 1
    for T in range(0, 400):
        w = pp.sampler_windows(T, max_transition)
        if T < 21:
            assert w == []
            continue
        assert w, T
        assert all(0 <= s and s + n <= T and 21 <= n <= W for s, n in w)
        if T < W:
            assert w == [(0, T)]
        else:
            assert all(n == W for _, n in w) and w[-1][0] + W == T


def test_style_clips_are_120_frames_non_overlapping_and_short_takes_give_one():
    assert pp.style_clips(300) == [(0, 120), (120, 120), (240, 60)]
    assert pp.style_clips(260) == [(0, 120), (120, 120)]  # a 20-frame rest is too short
    assert pp.style_clips(50) == [(0, 50)]
    assert pp.style_clips(10) == [(0, 10)]
    assert pp.style_clips(9) == []


# --- the cache, on a tiny BVH data set ------------------------------------------------------------

TINY_NAMES = ("Hips", "Spine", "Head", "Leg_L", "Foot_L", "Leg_R", "Foot_R")
TINY_PARENTS = (-1, 0, 1, 0, 3, 0, 5)
TINY_OFFSETS = np.array([[0, 0, 0], [0, 20, 0], [0, 30, 0], [10, 0, 0], [0, -45, 0], [-10, 0, 0], [0, -45, 0.0]])


def parse_tiny(rel):
    style, content, take = Path(rel).stem.split("_")
    return {"style": style, "content": content, "take": take, "set": "tiny"}


TINY = DatasetConfig(name="tiny", globs=("tiny/*.bvh",), hips="Hips", pos_joints=("Hips", "Head", "Foot_L", "Foot_R"),
                     foot_joints=("Foot_L", "Foot_R"), facing=("Leg_L", "Leg_R"), parse_name=parse_tiny,
                     source_fps=30.0, hip_height=45.0, licence="test data")


def _write_tiny(root, specs, seed=0):
    rng = np.random.default_rng(seed)
    (root / "tiny").mkdir(parents=True, exist_ok=True)
    for name, T in specs:
        rot = g.quat_from_euler(rng.uniform(-40, 40, size=(T, len(TINY_NAMES), 3)), "ZYX")
        hip = np.cumsum(rng.normal(size=(T, 3)), 0) + [0, 45, 0]
        write_bvh(root / "tiny" / f"{name}.bvh", TINY_NAMES, TINY_PARENTS, TINY_OFFSETS, hip, rot, 30.0)


SPECS = [("calm_walk_01", 25), ("calm_walk_02", 130), ("calm_run_01", 70), ("wild_walk_01", 21),
         ("wild_run_01", 20), ("wild_run_02", 200), ("odd_walk_01", 64)]


def test_cache_is_written_once_and_reloaded_when_the_fingerprint_matches(tmp_path, monkeypatch):
    _write_tiny(tmp_path, SPECS)
    cache = tmp_path / "cache"
    p1 = pp.preprocess(TINY, tmp_path, cache, heldout_styles=("odd",))
    files = sorted(cache.glob("*.npz"))
    assert len(files) == 1 and files[0].name.startswith("tiny-")

    def boom(*a, **k):
        raise AssertionError("the cache should have been used")

    monkeypatch.setattr(pp, "load_dataset", boom)
    p2 = pp.preprocess(TINY, tmp_path, cache, heldout_styles=("odd",))
    for k in pp.Prepared._ARRAYS:
        assert np.array_equal(getattr(p1, k), getattr(p2, k)), k
    assert p2.skeleton.names == TINY_NAMES and p2.styles == p1.styles and p2.meta == p1.meta
    assert np.allclose(p2.skeleton.offsets, p1.skeleton.offsets)
    monkeypatch.undo()
    # a changed file or a changed parameter makes a new entry
    _write_tiny(tmp_path, [("calm_walk_01", 26)], seed=1)
    pp.preprocess(TINY, tmp_path, cache, heldout_styles=("odd",))
    pp.preprocess(TINY, tmp_path, cache, heldout_styles=())
    assert len(list(cache.glob("*.npz"))) == 3


def test_prepared_takes_and_windows_index_the_right_frames(tmp_path):
    _write_tiny(tmp_path, SPECS)
    prep = pp.preprocess(TINY, tmp_path, tmp_path / "cache", augment=True, seed=1)
    ms = {m.name: m for m in load_dataset(TINY, tmp_path)}
    for k in np.nonzero(prep.take_augment == "")[0]:
        m = ms[str(prep.take_name[k])]
        hip, rot = prep.take_frames(k)
        assert np.allclose(hip, m.hip_pos, atol=1e-4) and _same_rotation(rot, m.local_rot) < 1e-6
        assert prep.styles[prep.take_style[k]] == m.style and prep.contents[prep.take_content[k]] == m.content
    for k in range(prep.num_takes):
        if prep.take_length[k] >= 21:
            assert k in prep.sampler_windows[:, 0], prep.take_name[k]
    for arr in (prep.manifold_windows, prep.sampler_windows, prep.style_clips):
        assert (arr[:, 1] >= 0).all() and (arr[:, 1] + arr[:, 2] <= prep.take_length[arr[:, 0]]).all()
    mirrored = prep.take(int(np.nonzero(prep.take_augment == "mirror")[0][0]))
    assert mirrored.name.endswith("~mirror") and mirrored.num_frames == prep.take_length[prep.take_origin[0]]


def test_report_counts_windows_per_style_and_content_and_the_cli_prints_it(tmp_path, monkeypatch, capsys):
    _write_tiny(tmp_path, SPECS)
    prep = pp.preprocess(TINY, tmp_path, tmp_path / "cache", augment=False)
    text = pp.report(prep)
    lines = {l.split()[0]: l.split()[1:] for l in text.splitlines() if l.strip() and l.split()[0] in
             ("calm", "wild", "odd", "walk", "run")}
    # calm: takes 3; frames 225; manifold 0 + 3 (130: 0, 40, 69) + 1 (70: 0, 9)... computed below
    expect = {}
    for st in ("calm", "wild", "odd"):
        Ts = [T for n, T in SPECS if n.startswith(st)]
        expect[st] = [len(Ts), sum(Ts), sum(len(pp.manifold_windows(T)) for T in Ts),
                      sum(len(pp.sampler_windows(T)) for T in Ts), sum(len(pp.style_clips(T)) for T in Ts)]
    for st, (n, frames, mw, sw, sc) in expect.items():
        row = [int(v) for v in lines[st]]
        assert row[0] == n and row[4:] == [frames, mw, sw, sc], st
    assert lines["walk"][0] == "4" and lines["run"][0] == "3"
    monkeypatch.setitem(pp.CONFIGS, "tiny", TINY)
    assert pp.main(["--dataset", "tiny", "--data", str(tmp_path), "--cache", str(tmp_path / "c2")]) == 0
    out = capsys.readouterr().out
    assert "calm" in out and "wild" in out and "manifold" in out and "sampler" in out


# --- real data (skipped without it) -----------------------------------------------------------------

def _need_bandai():
    d = _data_dir()
    if not (d / "Bandai-Namco-Research-Motiondataset").exists():
        pytest.skip(f"Bandai Namco data not found under {d} (set RSMT_DATA_DIR)")
    return d


def test_real_bandai_mirror_is_exact_for_feet_and_keeps_mean_joint_rotations():
    d = _need_bandai()
    files = [f for f in dataset_files(BANDAI, d) if "_walk_" in f][::12]
    ms = load_dataset(BANDAI, d, files)
    sk = ms[0].skeleton
    D = pp.mirror_reflections(sk, ms)
    limbs = [j for p in sk.mirror for j in p]
    assert (D[limbs] == -1).all()  # behaviour-mirrored right side
    assert D[0].tolist() == [1, -1, 1] and D[sk.index("Chest")].tolist() == [1, 1, -1]
    for m in ms:
        mm = pp.mirror_motion(m, D)
        pos, _ = m.fk()
        mpos, _ = mm.fk()
        fl, fr = sk.index("Foot_L"), sk.index("Foot_R")
        assert np.abs(mpos[:, fl] - pos[:, fr] * [-1, 1, 1]).max() < 0.1  # source offsets asymmetric by 0.04 cm

    # pooled over the takes, each joint's mean local rotation stays about the same after mirroring;
    # the other twist convention on the limbs (world reflection) is far off
    def mean_angles(refl):
        a = np.concatenate([m.local_rot for m in ms])
        b = np.concatenate([pp.mirror_motion(m, refl).local_rot for m in ms])
        out = []
        for j in range(1, sk.num_joints):
            qa = g.normalize(np.sum(a[:, j] * np.sign(np.sum(a[:, j] * a[:1, j], -1, keepdims=True)), 0))
            qb = g.normalize(np.sum(b[:, j] * np.sign(np.sum(b[:, j] * b[:1, j], -1, keepdims=True)), 0))
            out.append(np.degrees(2 * np.arccos(min(1.0, abs(float(np.sum(qa * qb)))))))
        return np.array(out)

    assert mean_angles(D).max() < 20  # 13.6 degrees at most (LowerArm) on this sample
    wrong = D.copy()
    wrong[limbs] = (-1, 1, 1)
    assert mean_angles(wrong).max() > 90


def test_real_bandai_every_take_of_21_frames_has_a_sampler_window(tmp_path):
    d = _need_bandai()
    prep = pp.preprocess(BANDAI, d, tmp_path, augment=False)
    assert prep.meta["skipped"] == [] and prep.num_takes == len(dataset_files(BANDAI, d))
    long_enough = np.nonzero(prep.take_length >= 21)[0]
    assert np.isin(long_enough, prep.sampler_windows[:, 0]).all()
    assert len(prep.styles) == len(set(prep.styles)) == 20
    assert {"active-2", "feminine-2", "normal-2", "active", "feminine", "normal"} <= set(prep.styles)
    val = prep.take_split == "val"
    for s in range(len(prep.styles)):
        assert val[prep.take_style == s].any(), prep.styles[s]
    text = pp.report(prep)
    assert all(s in text for s in prep.styles)


def test_a_data_pack_remakes_the_cache_s_takes_and_carries_its_labels(tmp_path):
    """The pack keeps originals only (rotations f16); loading it remakes the mirrored and re-timed
    copies: the same take table, windows and splits, frames within f16 rounding, labels aligned."""
    from rsmt_train.pack import load_pack, make_pack
    from rsmt_train.train_data import load_data, load_labels

    _write_tiny(tmp_path, SPECS)
    prep = pp.preprocess(TINY, tmp_path, tmp_path / "cache", heldout_styles=("odd",), seed=1)
    rng = np.random.default_rng(0)
    F = prep.hip_pos.shape[0]
    labels = {"phase": rng.normal(size=(F, 8)).astype(np.float32), "amp": rng.random((F, 4)).astype(np.float32),
              "freq": rng.random((F, 4)).astype(np.float32)}
    pae = {"pae.shift_x": rng.normal(size=(4, 61)).astype(np.float32)}
    path = tmp_path / "tiny.pack.npz"
    with open(path, "wb") as f:
        np.savez_compressed(f, **make_pack(prep, labels, pae))
    back, back_labels, back_pae = load_pack(path)
    for k in pp.Prepared._ARRAYS:
        if k not in ("hip_pos", "local_rot"):
            assert np.array_equal(getattr(back, k), getattr(prep, k)), k
    assert back.styles == prep.styles and back.contents == prep.contents and back.meta == prep.meta
    assert np.allclose(back.hip_pos, prep.hip_pos, atol=1e-4)
    assert _same_rotation(back.local_rot, prep.local_rot) < 4e-7  # within 0.1 degrees
    for k, v in labels.items():
        assert np.allclose(back_labels[k], v, rtol=1e-3, atol=1e-3), k
    assert np.array_equal(back_pae["pae.shift_x"], pae["pae.shift_x"])
    data = load_data("tiny", tmp_path, path, heldout=("odd",))
    load_labels(data, tmp_path / "no-run")  # a run without labels.npz keeps the pack's
    assert data.labels["phase"].shape == (F, 8) and set(data.pae_state) == {"pae.shift_x"}
    with pytest.raises(SystemExit):
        load_data("tiny", tmp_path, path, heldout=())
