"""Rotation math in numpy, shared by the data pipeline and the reference roll-out.

Conventions (the runtime's `src/geometry.rs` mirrors every function here):
- quaternions are (..., 4) arrays **x, y, z, w**, Hamilton product, right-handed, active rotations;
- `quat_mul(a, b)` applies b first, then a;
- 6D rotation = the first two **rows** of the 3x3 matrix, (R00 R01 R02 R10 R11 R12), as docs/bundle.md §6.1;
- +Y is up.
All functions broadcast over leading axes and work in float64 or float32.
"""
from __future__ import annotations

import numpy as np

from .constants import EPS32 as EPS  # the floor of a norm where the official RSMT code uses one



def normalize(v, axis=-1, eps=1e-12):
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.maximum(n, eps)


def quat_identity(shape=()):
    q = np.zeros(tuple(shape) + (4,))
    q[..., 3] = 1.0
    return q


def quat_mul(a, b):
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conj(q):
    return q * np.array([-1.0, -1.0, -1.0, 1.0], dtype=q.dtype)


def quat_inv(q):
    """Inverse of a unit quaternion (its conjugate)."""
    return quat_conj(q)


def quat_apply(q, v):
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    qv = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(qv, v)
    return v + w * t + np.cross(qv, t)


def quat_from_axis_angle(axis, angle):
    axis = normalize(np.asarray(axis, dtype=np.float64))
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([axis * np.sin(half), np.cos(half)], axis=-1)


def quat_from_euler(angles_deg, order):
    """Euler angles (..., 3) in degrees, composed in channel order: q = q_ch1 * q_ch2 * q_ch3.

    `order` is a string such as "ZXY" naming the axis of each column of `angles_deg`.
    This is how BVH rotation channels compose.
    """
    angles = np.deg2rad(np.asarray(angles_deg, dtype=np.float64))
    axes = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
    q = quat_identity(angles.shape[:-1])
    for i, ax in enumerate(order.upper()):
        q = quat_mul(q, quat_from_axis_angle(axes[ax], angles[..., i]))
    return q


def quat_to_euler(q, order):
    """Inverse of `quat_from_euler` (degrees). Works through the rotation matrix."""
    m = quat_to_matrix(q)
    order = order.upper()
    idx = {"X": 0, "Y": 1, "Z": 2}
    i, j, k = (idx[c] for c in order)
    # R = R_i(a) R_j(b) R_k(c); parity of the permutation decides signs.
    parity = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    sb = np.clip(parity * m[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    a = np.arctan2(-parity * m[..., j, k], m[..., k, k])
    c = np.arctan2(-parity * m[..., i, j], m[..., i, i])
    # gimbal lock: cos(b) ~ 0
    lock = np.abs(sb) > 1.0 - 1e-9
    if np.any(lock):
        a = np.where(lock, np.arctan2(parity * m[..., k, j], m[..., j, j]), a)
        c = np.where(lock, 0.0, c)
    return np.rad2deg(np.stack([a, b, c], axis=-1))


def quat_to_matrix(q):
    x, y, z, w = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack(
        [
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ],
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(m):
    """Rotation matrix (..., 3, 3) to a unit quaternion with w >= 0.

    Uses the largest of the four candidates (|w|, |x|, |y|, |z|), computed branch by branch
    exactly as `src/geometry.rs` does.
    """
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    tw = 1 + m00 + m11 + m22
    tx = 1 + m00 - m11 - m22
    ty = 1 - m00 + m11 - m22
    tz = 1 - m00 - m11 + m22
    cands = np.stack([tx, ty, tz, tw], axis=-1)
    best = np.argmax(cands, axis=-1)
    out = np.empty(m.shape[:-2] + (4,), dtype=m.dtype)
    # candidate w
    s = 0.5 / np.sqrt(np.maximum(tw, 1e-30))
    qw = np.stack([(m21 - m12) * s, (m02 - m20) * s, (m10 - m01) * s, 0.25 / s], axis=-1)
    s = 0.5 / np.sqrt(np.maximum(tx, 1e-30))
    qx = np.stack([0.25 / s, (m01 + m10) * s, (m02 + m20) * s, (m21 - m12) * s], axis=-1)
    s = 0.5 / np.sqrt(np.maximum(ty, 1e-30))
    qy = np.stack([(m01 + m10) * s, 0.25 / s, (m12 + m21) * s, (m02 - m20) * s], axis=-1)
    s = 0.5 / np.sqrt(np.maximum(tz, 1e-30))
    qz = np.stack([(m02 + m20) * s, (m12 + m21) * s, 0.25 / s, (m10 - m01) * s], axis=-1)
    for k, qk in enumerate((qx, qy, qz, qw)):
        sel = best == k
        out[sel] = qk[sel]
    out = normalize(out)
    return np.where(out[..., 3:4] < 0, -out, out)


def matrix_to_6d(m):
    """First two rows of the matrix, flattened: (..., 6)."""
    return m[..., :2, :].reshape(m.shape[:-2] + (6,))


def sixd_to_matrix(r6):
    """Gram-Schmidt on the two rows: rows b1, b2, b3 = b1 x b2."""
    a1 = r6[..., 0:3]
    a2 = r6[..., 3:6]
    b1 = normalize(a1)
    b2 = normalize(a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-2)


def quat_to_6d(q):
    return matrix_to_6d(quat_to_matrix(q))


def sixd_to_quat(r6):
    return matrix_to_quat(sixd_to_matrix(r6))


def sixd_orthonormalize(r6):
    return matrix_to_6d(sixd_to_matrix(r6))


def quat_between(u, v):
    """Shortest-arc unit quaternion rotating direction u onto direction v (both (..., 3)).

    Antiparallel vectors get a half turn about an axis perpendicular to u (the official RSMT code has no
    guard and returns NaN there).
    """
    u = normalize(u)
    v = normalize(v)
    d = np.sum(u * v, axis=-1, keepdims=True)
    axis = np.cross(u, v)
    q = np.concatenate([axis, 1.0 + d], axis=-1)
    anti = (1.0 + d[..., 0]) < 1e-7
    if np.any(anti):
        ortho = np.cross(u, np.array([1.0, 0.0, 0.0]))
        small = np.linalg.norm(ortho, axis=-1, keepdims=True) < 1e-6
        ortho = np.where(small, np.cross(u, np.array([0.0, 1.0, 0.0])), ortho)
        q_anti = np.concatenate([normalize(ortho), np.zeros_like(d)], axis=-1)
        q = np.where(anti[..., None], q_anti, q)
    return normalize(q)


def yaw_quat(angle):
    """Rotation by `angle` radians about +Y."""
    return quat_from_axis_angle((0.0, 1.0, 0.0), angle)


def yaw_to_align(direction, onto):
    """Yaw quaternion rotating the XZ projection of `direction` onto the XZ direction `onto`."""
    d = np.asarray(direction, dtype=np.float64)
    o = np.asarray(onto, dtype=np.float64)
    a = np.arctan2(d[..., 0], d[..., 2])  # angle of d measured from +Z towards +X
    b = np.arctan2(o[..., 0], o[..., 2])
    return yaw_quat(b - a)


def quat_slerp(a, b, t):
    """Spherical interpolation with the shorter path; t broadcasts as (...,)."""
    t = np.asarray(t, dtype=np.float64)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d)
    lin = d > 0.9995
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    wa = np.where(lin, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(lin, 1.0, s))
    wb = np.where(lin, t, np.sin(t * theta) / np.where(lin, 1.0, s))
    return normalize(wa * a + wb * b)


def quat_fix_continuity(q, axis=0):
    """Flip signs along `axis` so consecutive quaternions have a non-negative dot product."""
    q = np.moveaxis(np.array(q, copy=True), axis, 0)
    for t in range(1, q.shape[0]):
        d = np.sum(q[t] * q[t - 1], axis=-1, keepdims=True)
        q[t] = np.where(d < 0, -q[t], q[t])
    return np.moveaxis(q, 0, axis)


def quat_unroll(q, axis=0):
    """Vectorised `quat_fix_continuity`: the same sign flips, via a cumulative product of signs."""
    q = np.moveaxis(np.asarray(q), axis, 0)
    d = np.sum(q[1:] * q[:-1], axis=-1, keepdims=True)
    s = np.concatenate([np.ones_like(d[:1]), np.where(d < 0, -1.0, 1.0)], axis=0)
    return np.moveaxis(q * np.cumprod(s, axis=0), 0, axis)
