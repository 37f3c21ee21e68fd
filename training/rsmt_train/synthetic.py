"""A procedural walk on any biped skeleton: the start clip and style clip of random bundles.

It only has to look like locomotion (legs swing, hips bob, the root moves forward along +Z);
no motion capture goes into the committed fixtures.
"""
from __future__ import annotations

import numpy as np

from . import geometry as g
from .skeleton import Motion, Skeleton


def synthetic_walk(skel: Skeleton, frames: int, fps: float = 30.0, speed_cm_s: float = 120.0,
                   cadence_hz: float = 0.9, turn_deg_s: float = 0.0, phase0: float = 0.0) -> Motion:
    t = np.arange(frames) / fps
    w = 2 * np.pi * cadence_hz * t + phase0
    J = skel.num_joints
    local = g.quat_identity((frames, J))
    yaw = np.deg2rad(turn_deg_s) * t
    heading = g.yaw_quat(yaw)
    # hips: bob and sway
    local[:, 0] = g.quat_mul(heading, g.quat_from_axis_angle((0, 0, 1), 0.05 * np.sin(w)))
    left, right = skel.facing
    names = [n.lower() for n in skel.names]

    def side_swing(j, amp, phase):
        local[:, j] = g.quat_from_axis_angle((1, 0, 0), amp * np.sin(w + phase))

    for j, n in enumerate(names):
        is_left = "left" in n or n.endswith("_l")
        ph = 0.0 if is_left else np.pi
        if j in (left, right):
            side_swing(j, 0.45, ph)
        elif skel.parents[j] in (left, right):  # knees
            local[:, j] = g.quat_from_axis_angle((1, 0, 0), -0.35 * (1 + np.sin(w + ph + 0.8)))
        elif "arm" in n or "shoulder" in n:
            side_swing(j, 0.3, ph + np.pi)
    fwd = np.stack([np.sin(yaw), np.zeros_like(yaw), np.cos(yaw)], axis=-1)
    dist = np.cumsum(np.full(frames, speed_cm_s / fps))[:, None]
    hip = dist * fwd
    hip[:, 1] = skel.offsets[0, 1] - 2.0 + 1.5 * np.cos(2 * w)
    return Motion(skel, hip, g.normalize(local), fps, name="synthetic-walk", style="neutral", content="walk")
