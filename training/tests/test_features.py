import numpy as np

from rsmt_train import features as ft
from rsmt_train import geometry as g
from rsmt_train.layout import Layout
from rsmt_train.post import postprocess
from rsmt_train.skeleton import xsens23
from rsmt_train.synthetic import synthetic_walk


def test_feature_sizes_match_reference_for_23_joints():
    # the official sizes: state 222, offset 180, decoder condition 231, style 264, DeepPhase 69
    L = Layout(23, 14)
    assert (L.state, L.offset, L.condition, L.style_channels, L.pae_channels) == (222, 180, 231, 264, 69)
    sk = xsens23()
    m = synthetic_walk(sk, 30)
    gpos, grot = m.fk()
    p, r6 = ft.pos_rot_features(gpos, grot, sk)
    assert ft.state_features(p[1], p[0], r6[1]).shape == (222,)
    assert ft.style_features(gpos, grot, sk).shape == (264, 29)
    assert ft.pae_features(gpos, sk).shape == (29, 69)


def test_pose_round_trip_through_global():
    sk = xsens23()
    m = synthetic_walk(sk, 20, turn_deg_s=40)
    gpos, grot = m.fk()
    pose = ft.global_to_pose(gpos, grot, sk, 100.0)
    gpos2, grot2 = ft.pose_to_global(pose, sk, 100.0)
    assert np.allclose(gpos2, gpos, atol=1e-9)
    assert np.allclose(np.abs(np.sum(grot2 * grot, -1)), 1.0)
    assert np.allclose(pose[:, 1], 0.0), "the root is on the ground"


def test_root_faces_the_walking_direction():
    sk = xsens23()
    m = synthetic_walk(sk, 30)  # walks along +Z
    pose = ft.global_to_pose(*m.fk(), sk, 100.0)
    fwd = g.quat_apply(pose[:, 3:7], np.array([0.0, 0.0, 1.0]))
    assert np.all(fwd[:, 2] > 0.99)


def test_canonical_frame_faces_minus_x_with_left_plus_z():
    sk = xsens23()
    gpos, grot = synthetic_walk(sk, 12, turn_deg_s=0).fk()
    yaw = g.yaw_quat(0.7)
    gpos = g.quat_apply(np.broadcast_to(yaw, gpos.shape[:-1] + (4,)), gpos) + np.array([50.0, 0, -20])
    f = ft.CanonicalFrame.from_frame(gpos[-1], sk)
    c = f.pos_in(gpos[-1])
    assert c[sk.facing[0], 2] > c[sk.facing[1], 2], "left hip at +Z"
    toe = c[sk.index("LeftToe")] - c[sk.index("LeftAnkle")]
    assert toe[0] < 0, "toes point to -X"
    assert np.allclose(c[0, [0, 2]], 0.0)
    assert np.allclose(f.pos_out(c), gpos[-1])


def test_tta_embedding_saturates_and_noise_schedule():
    e = ft.tta_embedding(100, 16, 45)
    assert np.allclose(e, ft.tta_embedding(45, 16, 45))
    assert np.isclose(ft.tta_embedding(0, 16, 45)[1], 1.0)
    assert ft.noise_lambda(4, 5, 30) == 0.0 and ft.noise_lambda(30, 5, 30) == 1.0
    assert np.isclose(ft.noise_lambda(17.5, 5, 30), 0.5)


def test_postprocess_of_a_clean_pose_is_the_identity():
    sk = xsens23()
    gpos, grot = synthetic_walk(sk, 5).fk()
    p, r6 = ft.pos_rot_features(gpos, grot, sk)
    X, q = postprocess(p[3], r6[3], sk)
    assert np.allclose(X, gpos[3], atol=1e-6)
    assert np.allclose(np.abs(np.sum(q * grot[3], -1)), 1.0, atol=1e-9)


def test_postprocess_restores_bone_lengths_of_a_noisy_pose():
    sk = xsens23()
    gpos, grot = synthetic_walk(sk, 5).fk()
    p, r6 = ft.pos_rot_features(gpos, grot, sk)
    rng = np.random.default_rng(0)
    X, q = postprocess(p[2] + rng.normal(0, 2.0, p[2].shape), r6[2] + rng.normal(0, 0.05, r6[2].shape), sk)
    lens = np.linalg.norm(X[1:] - X[list(sk.parents[1:])], axis=-1)
    assert np.allclose(lens, sk.bone_lengths()[1:], atol=1e-9)
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0)
