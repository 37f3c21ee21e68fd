"""Feature vectors of bundle.md §3.1/§6 in numpy. Mirrors `src/features.rs`.

Units: model units (cm) unless a name says `_m`. World = native convention (right-handed, +Y up,
+Z the character's front when the root has no yaw, +X its left).
Canonical frame of a transition (bundle.md §6.3): the character faces -X, its left is +Z.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geometry as g
from .constants import UP
from .skeleton import Skeleton


def pose_size(num_joints: int) -> int:
    return 10 + 4 * num_joints


# --- poses (bundle.md §6.1) ------------------------------------------------------------------

def pose_to_global(pose, skel: Skeleton, model_per_metre: float):
    """Poses (..., 10+4J) in metres -> world global positions (..., J, 3) in cm and rotations (..., J, 4)."""
    pose = np.asarray(pose, dtype=np.float64)
    J = skel.num_joints
    root_pos = pose[..., 0:3]
    root_rot = g.normalize(pose[..., 3:7])
    hips_rel = pose[..., 7:10]
    local = g.normalize(pose[..., 10:10 + 4 * J].reshape(pose.shape[:-1] + (J, 4)))
    hip = (root_pos + g.quat_apply(root_rot, hips_rel)) * model_per_metre
    local = local.copy()
    local[..., 0, :] = g.quat_mul(root_rot, local[..., 0, :])
    gpos, grot = skel.fk(hip, local)
    return gpos, grot


def facing_yaw(gpos, skel: Skeleton):
    """Yaw (..., 4) mapping +Z onto the facing: normalize((l - r) x up) on XZ (bundle.md §6.2)."""
    l = gpos[..., skel.facing[0], :]
    r = gpos[..., skel.facing[1], :]
    fwd = np.cross(l - r, UP)
    return g.yaw_to_align(np.array([0.0, 0.0, 1.0]), fwd)


def global_to_pose(gpos, grot, skel: Skeleton, model_per_metre: float):
    """World global positions (cm) and rotations -> poses (..., 10+4J) in metres.

    Only the hip position and the facing joints' positions are read from `gpos`.
    """
    root_rot = facing_yaw(gpos, skel)
    hip = gpos[..., 0, :] / model_per_metre
    root_pos = hip * np.array([1.0, 0.0, 1.0])
    hips_rel = g.quat_apply(g.quat_inv(root_rot), hip - root_pos)
    local = skel.global_to_local(grot)
    local[..., 0, :] = g.quat_mul(g.quat_inv(root_rot), grot[..., 0, :])
    J = skel.num_joints
    out = np.concatenate([root_pos, root_rot, hips_rel, local.reshape(local.shape[:-2] + (4 * J,))], axis=-1)
    return out


# --- canonical frame (bundle.md §6.3) --------------------------------------------------------

@dataclass
class CanonicalFrame:
    yaw: np.ndarray  # (4,) world -> canonical
    centre: np.ndarray  # (3,) world cm, y = 0

    @staticmethod
    def from_frame(gpos_frame, skel: Skeleton) -> "CanonicalFrame":
        """gpos_frame (J, 3) world cm of the reference frame (the last context frame)."""
        l = gpos_frame[skel.facing[0]]
        r = gpos_frame[skel.facing[1]]
        back = np.cross(r - l, UP)
        yaw = g.yaw_to_align(back, np.array([1.0, 0.0, 0.0]))
        centre = gpos_frame[0] * np.array([1.0, 0.0, 1.0])
        return CanonicalFrame(yaw, centre)

    def pos_in(self, x):
        return g.quat_apply(np.broadcast_to(self.yaw, x.shape[:-1] + (4,)), x - self.centre)

    def rot_in(self, q):
        return g.quat_mul(np.broadcast_to(self.yaw, q.shape), q)

    def pos_out(self, x):
        return g.quat_apply(np.broadcast_to(g.quat_inv(self.yaw), x.shape[:-1] + (4,)), x) + self.centre

    def rot_out(self, q):
        return g.quat_mul(np.broadcast_to(g.quat_inv(self.yaw), q.shape), q)


# --- sampler features (docs/bundle.md §3.1) ---------------------------------------------------

def pos_rot_features(cpos, crot, skel: Skeleton):
    """Canonical global positions (..., J, 3) and rotations -> flat p (..., 3Jp), r6 (..., 6J)."""
    p = cpos[..., list(skel.pos_joints), :]
    r6 = g.quat_to_6d(crot)
    return p.reshape(p.shape[:-2] + (-1,)), r6.reshape(r6.shape[:-2] + (-1,))


def state_features(p, p_prev, r6):
    """s = (p - p_hip, p - p_prev, r6): (..., 6Jp + 6J). `p` flat (..., 3Jp) with the hip first."""
    rel = p - np.tile(p[..., 0:3], p.shape[-1] // 3)
    return np.concatenate([rel, p - p_prev, r6], axis=-1)


# --- per-frame aligned features (style encoder, PAE; bundle.md §6.4) -------------------------

def per_frame_yaw(gpos, skel: Skeleton):
    """Yaw per frame (T, 4) mapping that frame's backward vector onto +X."""
    l = gpos[..., skel.facing[0], :]
    r = gpos[..., skel.facing[1], :]
    back = np.cross(r - l, UP)
    return g.yaw_to_align(back, np.array([1.0, 0.0, 0.0]))


def local_frame_positions(gpos, skel: Skeleton):
    """lp[t] = R_t (X[t] - (hip_x, 0, hip_z)): (T, J, 3)."""
    R = per_frame_yaw(gpos, skel)
    centre = gpos[..., 0:1, :] * np.array([1.0, 0.0, 1.0])
    return g.quat_apply(np.broadcast_to(R[..., None, :], gpos.shape[:-1] + (4,)), gpos - centre), R


def style_features(gpos, grot, skel: Skeleton):
    """Un-normalised style-encoder input (12·(J-1), T-1) for a clip of T frames (world cm)."""
    T, J = gpos.shape[:2]
    assert T >= 2, "a style clip needs at least two frames"
    pos, R = local_frame_positions(gpos, skel)
    Rb = np.broadcast_to(R[:, None, :], (T, J, 4))
    vel = g.quat_apply(Rb[:-1], gpos[1:] - gpos[:-1])  # (T-1, J, 3)
    rot = g.quat_to_6d(g.quat_mul(Rb, grot))  # (T, J, 6)
    cols = np.concatenate([pos[1:, 1:], vel[:, 1:], rot[1:, 1:]], axis=-1)  # (T-1, J-1, 12)
    return np.ascontiguousarray(cols.transpose(2, 1, 0).reshape(12 * (J - 1), T - 1))


def pae_features(gpos, skel: Skeleton):
    """Per-frame joint displacements d[t] = lp[t+1] - lp[t]: (T-1, 3J), channel 3j + axis."""
    lp, _ = local_frame_positions(gpos, skel)
    d = lp[1:] - lp[:-1]
    return d.reshape(d.shape[0], -1)


def style_stats(clips_feats):
    """Normalisation of the style input (docs/bundle.md §6.4): per-channel mean, one std per group.

    clips_feats: list of (12·(J-1), T-1). Returns mean (C,), std (C,) with the std shared by
    the pos, vel and rot channel groups.
    """
    x = np.concatenate([c.T for c in clips_feats], axis=0)  # (N, C)
    C = x.shape[1]
    Jm = C // 12
    mean = x.mean(axis=0)
    std = x.std(axis=0)
    out = np.empty(C)
    for lo, hi in ((0, 3), (3, 6), (6, 12)):
        sl = slice(lo * Jm, hi * Jm)
        out[sl] = max(float(std[sl].mean()), 1e-3)
    return mean, out


# --- time to arrival (bundle.md §6.5) --------------------------------------------------------

def tta_embedding(tau, dim: int, tta_max: int):
    """Sinusoid E_dim(min(tau, tta_max)): (dim,)."""
    t = float(min(tau, tta_max))
    i = np.arange(dim // 2)
    freq = 1.0 / np.power(10000.0, 2.0 * i / dim)
    out = np.empty(dim)
    out[0::2] = np.sin(t * freq)
    out[1::2] = np.cos(t * freq)
    return out


def noise_lambda(tau, t_zero: float, t_period: float) -> float:
    if tau < t_zero:
        return 0.0
    return float(min(1.0, (tau - t_zero) / (t_period - t_zero)))
