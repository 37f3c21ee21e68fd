"""Turn augmentation of training windows: the data's walks bent into turns. No torch needed.

A game asks for targets in every direction and facing; the data hardly turns (in the Bandai Namco
training takes, 0.1 % of 40-frame windows turn more than 90° between the last context frame and
the target). A turn warp rotates each frame after the context about the vertical through its own
hip by a yaw that eases from 0 to the warp angle, and re-integrates the hip path with each frame's
velocity turned by the same yaw: the local pose (every joint relative to the hip) is the data's,
the path and facing turn. The context frames are untouched, and the yaw's rate is 0 at both ends,
so the warped window leaves the context smoothly and arrives with a steady facing.

Feet: turning a frame about its hip would slide a planted foot r cm away by r·Δφ per frame.
Given the foot joints, each frame's yaw step turns about the frame's planted feet instead (their
contact-weighted centre, as the foot-skate metric weighs contact; the hip when no foot is down):
the hip path gets the translation that keeps that point still.

Arrays are world space, cm, +Y up: positions (B, T, J, 3), global rotations (B, T, J, 4) x y z w.
"""
from __future__ import annotations

import numpy as np

from . import geometry as g
from .metrics import FOOT_HEIGHT_CM

# Fraction of the sampler's training windows that are warped, and the warp's largest yaw rate.
TURN_PROB = 0.3
MAX_TURN_DEG_PER_S = 180.0  # a walking turn; the warp's peak rate is 1.5× this average (smoothstep)
MAX_TURN_DEG = 180.0


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def turn_angles(rng, n: int, frames: int, fps: float, prob: float = TURN_PROB,
                max_rate_deg: float = MAX_TURN_DEG_PER_S, max_deg: float = MAX_TURN_DEG) -> np.ndarray:
    """Per window, a warp angle in radians: 0 with probability 1 - prob, else uniform in
    ±min(max_deg, max_rate_deg · frames / fps)."""
    lim = np.radians(min(max_deg, max_rate_deg * frames / fps))
    a = rng.uniform(-lim, lim, size=n)
    return np.where(rng.random(n) < prob, a, 0.0)


def contact_weights(foot_pos, height: float = FOOT_HEIGHT_CM):
    """(B, T, K) contact weights of foot joints (B, T, K, 3): the foot-skate metric's
    clamp(2 - 2^(h / H), 0, 1) with h the height above the joint's lowest in its window, times
    clamp(1 - v / 2 cm, 0, 1) with v its speed into the frame (a planted foot barely moves)."""
    y = foot_pos[..., 1]
    h = y - y.min(axis=1, keepdims=True)
    w = np.clip(2.0 - np.power(2.0, h / height), 0.0, 1.0)
    v = np.linalg.norm(np.diff(foot_pos, axis=1), axis=-1)
    v = np.concatenate([v[:, :1], v], axis=1)
    return w * np.clip(1.0 - v / 2.0, 0.0, 1.0)


def turn_warp(gpos, grot, angles, context: int = 10, feet=None):
    """Windows (B, T, J, 3) / (B, T, J, 4) turned by `angles` (B,) radians over frames context..T-1
    (frame context - 1, the last context frame, is the pivot: unchanged). `feet`: foot joint
    indices (turn about the planted feet); None turns about the hip. Returns new arrays."""
    gpos = np.asarray(gpos, np.float64)
    grot = np.asarray(grot, np.float64)
    B, T = gpos.shape[:2]
    angles = np.asarray(angles, np.float64).reshape(B)
    c = context - 1
    k = np.arange(T)
    w = smoothstep((k - c) / max(1, T - 1 - c))  # 0 up to the pivot, 1 at the last frame
    phi = angles[:, None] * w[None]  # (B, T)
    q = g.yaw_quat(phi)  # (B, T, 4)
    hip = gpos[:, :, 0]  # (B, T, 3)
    # Frame k -> k+1: the hip moves by its data velocity turned by phi[k+1]; turning frame k's
    # pivot p (relative to the hip) from phi[k] to phi[k+1] would move p by
    # (R(phi[k+1]) - R(phi[k]))·(p - hip), so the hip takes the opposite step and p stays.
    step = g.quat_apply(q[:, 1:], np.diff(hip, axis=1))
    if feet is not None:
        fp = gpos[:, :, list(feet)]
        cw = contact_weights(fp)
        tot = cw.sum(axis=-1, keepdims=True)
        pivot = np.where(tot > 1e-6, np.sum(cw[..., None] * fp, axis=2) / np.maximum(tot, 1e-6), hip)
        arm = (pivot - hip)[:, :-1]
        arm[..., 1] = 0.0
        step -= g.quat_apply(q[:, 1:], arm) - g.quat_apply(q[:, :-1], arm)
    new_hip = hip.copy()
    if c + 1 < T:
        new_hip[:, c + 1:] = hip[:, c:c + 1] + np.cumsum(step[:, c:], axis=1)
        new_hip[:, c + 1:, 1] = hip[:, c + 1:, 1]  # heights are the data's
    qj = np.broadcast_to(q[:, :, None], grot.shape)
    out_pos = new_hip[:, :, None] + g.quat_apply(qj, gpos - hip[:, :, None])
    out_rot = g.quat_mul(qj, grot)
    out_pos[:, :c + 1], out_rot[:, :c + 1] = gpos[:, :c + 1], grot[:, :c + 1]
    return out_pos, out_rot
