import numpy as np

from rsmt_train import geometry as g
from rsmt_train.skeleton import Skeleton, xsens23


def rand_quats(n, seed=0):
    return g.normalize(np.random.default_rng(seed).normal(size=(n, 4)))


def test_matrix_quat_round_trip_keeps_rotation():
    q = rand_quats(500)
    q2 = g.matrix_to_quat(g.quat_to_matrix(q))
    assert np.allclose(np.abs(np.sum(q * q2, -1)), 1.0, atol=1e-12)
    assert np.all(q2[:, 3] >= 0)


def test_sixd_is_first_two_rows():
    q = g.quat_from_axis_angle((0, 0, 1), np.pi / 2)  # +X -> +Y
    m = g.quat_to_matrix(q)
    assert np.allclose(g.quat_to_6d(q), m[:2].reshape(6))
    assert np.allclose(g.quat_apply(q, np.array([1.0, 0, 0])), [0, 1, 0])
    assert np.allclose(g.sixd_to_matrix(g.matrix_to_6d(m)), m)


def test_euler_composes_in_channel_order():
    e = np.array([30.0, 45.0, -60.0])
    q = g.quat_from_euler(e, "ZXY")
    qz = g.quat_from_axis_angle((0, 0, 1), np.deg2rad(30))
    qx = g.quat_from_axis_angle((1, 0, 0), np.deg2rad(45))
    qy = g.quat_from_axis_angle((0, 1, 0), np.deg2rad(-60))
    assert np.allclose(q, g.quat_mul(g.quat_mul(qz, qx), qy))
    assert np.allclose(g.quat_to_euler(q, "ZXY"), e)


def test_quat_between_maps_u_onto_v_and_handles_antiparallel():
    rng = np.random.default_rng(1)
    u, v = rng.normal(size=(100, 3)), rng.normal(size=(100, 3))
    q = g.quat_between(u, v)
    assert np.allclose(g.quat_apply(q, g.normalize(u)), g.normalize(v), atol=1e-9)
    qa = g.quat_between(np.array([0.0, 0, 1]), np.array([0.0, 0, -1]))
    assert np.allclose(g.quat_apply(qa, np.array([0.0, 0, 1])), [0, 0, -1])


def test_fk_matches_hand_computed_chain():
    # three joints in a row along +X; rotate the root 90 degrees about +Z, the middle -90 about +Z
    sk = Skeleton(("a", "b", "c"), (-1, 0, 1), np.array([[0, 1.0, 0], [1.0, 0, 0], [2.0, 0, 0]]), (0, 2), (), (),
                  (0, 0))
    local = g.quat_identity((3,))
    local[0] = g.quat_from_axis_angle((0, 0, 1), np.pi / 2)
    local[1] = g.quat_from_axis_angle((0, 0, 1), -np.pi / 2)
    pos, rot = sk.fk(np.array([0.0, 1.0, 0.0]), local)
    assert np.allclose(pos, [[0, 1, 0], [0, 2, 0], [2, 2, 0]])
    assert np.allclose(sk.global_to_local(rot), local)


def test_xsens_skeleton_left_is_plus_x():
    sk = xsens23()
    assert sk.offsets[sk.facing[0], 0] > 0 > sk.offsets[sk.facing[1], 0]
