"""Turn augmentation (rsmt_train.augment): what the warp keeps and what it turns."""
import math

import numpy as np
import pytest

from rsmt_train import augment as au
from rsmt_train import geometry as g


def walk(B=2, T=50, J=3, speed=4.0):
    """A stiff figure walking along +Z at `speed` cm/frame: hip bobbing, two joints offset."""
    rng = np.random.default_rng(0)
    t = np.arange(T)
    hip = np.stack([np.zeros(T), 90 + 2 * np.sin(t / 3), speed * t], -1)
    off = np.array([[0, 0, 0], [10, -40, 5], [-10, 45, 0]], np.float64)[:J]
    gpos = np.broadcast_to(hip[None, :, None] + off[None, None], (B, T, J, 3)).copy()
    grot = g.normalize(rng.normal(size=(B, T, J, 4)))
    return gpos, grot


def test_no_angle_changes_nothing_and_the_context_never_changes():
    gpos, grot = walk()
    p, r = au.turn_warp(gpos, grot, np.zeros(2))
    assert np.allclose(p, gpos) and np.allclose(r, grot)
    p, r = au.turn_warp(gpos, grot, np.array([1.0, -2.0]))
    assert np.array_equal(p[:, :10], gpos[:, :10]) and np.array_equal(r[:, :10], grot[:, :10])
    assert not np.allclose(p[:, 10:], gpos[:, 10:])


def test_a_straight_walk_turns_by_the_angle_keeping_pose_speed_and_height():
    gpos, grot = walk()
    a = np.array([math.pi / 2, -math.pi])
    p, r = au.turn_warp(gpos, grot, a)
    hip, new_hip = gpos[:, :, 0], p[:, :, 0]
    # every frame's hip speed and height are the data's
    assert np.allclose(np.linalg.norm(np.diff(new_hip, axis=1), axis=-1),
                       np.linalg.norm(np.diff(hip, axis=1), axis=-1))
    assert np.allclose(new_hip[..., 1], hip[..., 1])
    # the last frame travels along +Z turned by the angle (+90° about +Y maps +Z to +X)
    v = new_hip[:, -1] - new_hip[:, -2]
    assert v[0, [0, 2]] == pytest.approx([4.0, 0.0], abs=1e-6)
    assert v[1, [0, 2]] == pytest.approx([0.0, -4.0], abs=1e-6)
    # the local pose: joints relative to the hip, turned back, are the data's; rotations turned by the yaw
    for b in range(2):
        q = g.yaw_quat(a[b])
        rel = g.quat_apply(g.quat_inv(q), p[b, -1] - p[b, -1, :1])
        assert rel == pytest.approx(gpos[b, -1] - gpos[b, -1, :1], abs=1e-9)
        d = np.abs(np.sum(g.quat_mul(q, grot[b, -1]) * r[b, -1], axis=-1))
        assert d == pytest.approx(1.0, abs=1e-9)


def test_the_turn_eases_in_and_out():
    gpos, grot = walk(T=60)
    p, _ = au.turn_warp(gpos, grot, np.array([math.pi, math.pi]))
    v = np.diff(p[0, :, 0], axis=0)
    heading = np.unwrap(np.arctan2(v[:, 0], v[:, 2]))
    rate = np.diff(heading)
    peak = np.max(np.abs(rate))
    assert abs(rate[9]) < 0.15 * peak and abs(rate[-1]) < 0.15 * peak  # eases out of the context and into the target
    assert np.max(np.abs(rate)) == pytest.approx(1.5 * math.pi / 50, rel=0.05)  # smoothstep peak: 1.5× average


def test_turn_angles_respect_probability_and_rate():
    rng = np.random.default_rng(1)
    a = au.turn_angles(rng, 20000, frames=20, fps=30.0, prob=0.25, max_rate_deg=180.0)
    assert np.mean(a != 0) == pytest.approx(0.25, abs=0.02)
    assert np.max(np.abs(a)) <= math.radians(120.0) + 1e-12  # 180°/s over 2/3 s
    b = au.turn_angles(rng, 1000, frames=80, fps=30.0, prob=1.0)
    assert np.max(np.abs(b)) <= math.radians(au.MAX_TURN_DEG) + 1e-12 and np.all(b != 0)


def test_turning_about_the_planted_foot_keeps_it_still():
    T = 40
    hip = np.stack([np.zeros(T), np.full(T, 90.0), 1.0 * np.arange(T)], -1)
    gpos = np.zeros((1, T, 2, 3))
    gpos[0, :, 0] = hip
    gpos[0, :, 1] = [10.0, 0.0, 20.0]  # planted: on the ground, not moving
    grot = np.tile([0.0, 0.0, 0.0, 1.0], (1, T, 2, 1))
    p, _ = au.turn_warp(gpos, grot, np.array([math.pi / 2]), feet=[1])
    assert np.allclose(p[0, :, 1], [10.0, 0.0, 20.0], atol=1e-9)
    assert not np.allclose(p[0, :, 0], hip)  # the hip swings round it
    # about the hip instead, the foot slides
    q, _ = au.turn_warp(gpos, grot, np.array([math.pi / 2]))
    assert np.max(np.linalg.norm(q[0, :, 1] - [10.0, 0.0, 20.0], axis=-1)) > 5.0
