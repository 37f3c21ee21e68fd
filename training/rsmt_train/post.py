"""Output post-processing (bundle.md §6.6) in numpy. Mirrors `src/post.rs`.

Shapes the emitted pose only; the raw network state is what is fed back.
Inputs and outputs are in the canonical frame, cm.
"""
from __future__ import annotations

import numpy as np

from . import geometry as g
from .constants import EPS32
from .skeleton import Skeleton


def secondary_axis(o):
    """Secondary axis of a bone direction: o x Y if o is closer to X than to Y, else o x X."""
    o = g.normalize(o)
    ref = np.array([0.0, 1.0, 0.0]) if abs(o[0]) > abs(o[1]) else np.array([1.0, 0.0, 0.0])
    return g.normalize(np.cross(o, ref))


def postprocess(p_flat, r6_flat, skel: Skeleton):
    """One frame: predicted pos-joint positions (3Jp,) and 6D rotations (6J,) ->
    global positions (J, 3) and global rotations (J, 4), canonical cm."""
    J = skel.num_joints
    q = g.sixd_to_quat(np.asarray(r6_flat, dtype=np.float64).reshape(J, 6))
    X = np.zeros((J, 3))
    predicted = np.zeros(J, dtype=bool)
    for i, j in enumerate(skel.pos_joints):
        X[j] = p_flat[3 * i:3 * i + 3]
        predicted[j] = True
    # 1. positions of the rotation-only joints by FK from their parents
    for j in range(1, J):
        if not predicted[j]:
            pj = skel.parents[j]
            X[j] = X[pj] + g.quat_apply(q[pj], skel.offsets[j])
    # 2. bone-length projection, root outwards
    lengths = skel.bone_lengths()
    for j in range(1, J):
        pj = skel.parents[j]
        d = X[j] - X[pj]
        n = max(float(np.linalg.norm(d)), EPS32)
        X[j] = X[pj] + d / n * lengths[j]
    # 3. swing/twist for limb joints
    for j in skel.ik_joints:
        k = skel.children(j)[0]
        d = g.normalize(X[k] - X[j])
        o = g.normalize(skel.offsets[k])
        a = secondary_axis(skel.offsets[k])
        swing = g.quat_between(o, d)
        t = g.quat_apply(swing, a)
        s = g.quat_apply(q[j], a)
        s = s - np.dot(s, d) * d
        q[j] = g.normalize(g.quat_mul(g.quat_between(t, s), swing))
    # 4. final FK from the hip
    X = skel.fk_from_global(X[0], q)
    return X, q
