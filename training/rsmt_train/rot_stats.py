"""Joint rotation ranges of a bundle (docs/bundle.md §5.1, format 2). No torch needed.

`stats.rot_mean` (J, 4): each joint's mean local rotation, the principal eigenvector of
sum(q qᵀ) over the frames (the rotation closest to all of them in the chordal sense, blind to the
sign of q), sign-aligned so that w >= 0. `stats.rot_range` (J,): the largest angle, radians,
between any of those frames' local rotation of the joint and its (stored, f32) mean:
angle(q, m) = 2·acos(min(1, |q·m|)), in [0, π].

Local rotations are those of the pose layout (docs/bundle.md §6.1): joint 0 relative to the
root, every other joint relative to its parent, native convention.
"""
from __future__ import annotations

import numpy as np

from .constants import MODEL_PER_METRE
from .features import global_to_pose


def rotation_angle(q, m):
    """Angle in radians between unit quaternions q (..., 4) and m (..., 4): 2·acos(|q·m|)."""
    d = np.abs(np.sum(np.asarray(q, np.float64) * np.asarray(m, np.float64), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def mean_rotations(local) -> np.ndarray:
    """(N, J, 4) unit quaternions -> (J, 4) float64 mean per joint (w >= 0)."""
    q = np.asarray(local, np.float64)
    q = q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)
    m = np.einsum("nji,njk->jik", q, q)
    _, vecs = np.linalg.eigh(m)  # ascending eigenvalues, per joint
    mean = vecs[..., :, -1]
    # Sign: w >= 0; a mean with w == 0 takes the sign that makes its first non-zero component positive.
    key = np.where(np.abs(mean[:, 3]) > 1e-12, mean[:, 3],
                   mean[np.arange(len(mean)), np.argmax(np.abs(mean) > 1e-12, axis=1)])
    return mean * np.where(key < 0, -1.0, 1.0)[:, None]


def rot_stats_from_local(local) -> dict:
    """{"rot_mean": (J, 4) f32, "rot_range": (J,) f32} of local rotations (N, J, 4), N >= 1."""
    local = np.asarray(local, np.float64)
    if local.ndim != 3 or local.shape[-1] != 4 or len(local) == 0:
        raise ValueError(f"need local rotations (N >= 1, J, 4), got {local.shape}")
    local = local / np.maximum(np.linalg.norm(local, axis=-1, keepdims=True), 1e-12)
    mean = mean_rotations(local).astype(np.float32)
    # The range is measured against the mean as stored (f32), so the two tensors agree exactly.
    rng = rotation_angle(local, mean[None]).max(axis=0)
    return {"rot_mean": mean, "rot_range": np.minimum(rng, np.pi).astype(np.float32)}


def pose_local_rotations(poses, num_joints: int) -> np.ndarray:
    """Poses (T, 10 + 4J) -> their local rotations (T, J, 4) (docs/bundle.md §6.1)."""
    poses = np.asarray(poses)
    if poses.ndim != 2 or poses.shape[1] != 10 + 4 * num_joints:
        raise ValueError(f"poses of shape {poses.shape} are not (T, 10 + 4·{num_joints})")
    return poses[:, 10:].reshape(len(poses), num_joints, 4)


def rot_stats_from_poses(clips, num_joints: int) -> dict:
    """Rotation ranges over every frame of some pose clips (each (T, 10 + 4J)), e.g. a bundle's
    start clips."""
    return rot_stats_from_local(np.concatenate([pose_local_rotations(c, num_joints) for c in clips]))


def training_rot_stats(data) -> dict:
    """Rotation ranges over every frame of the training split of a `train_data.TrainData` (or a
    `preprocess.Prepared`): all its training takes, the augmented copies included (the networks
    were trained on them)."""
    prep = getattr(data, "prep", data)
    skel = prep.skeleton
    split = prep.take_split
    takes = np.flatnonzero(split == "train")
    if len(takes) == 0:
        raise ValueError("the data has no training takes")
    local = []
    for t in takes:
        a, n = int(prep.take_start[t]), int(prep.take_length[t])
        if hasattr(data, "gpos"):
            p, q = data.gpos[a:a + n].astype(np.float64), data.grot[a:a + n].astype(np.float64)
        else:
            hip, rot = prep.take_frames(int(t))
            p, q = skel.fk(hip.astype(np.float64), rot.astype(np.float64))
        poses = global_to_pose(p, q, skel, MODEL_PER_METRE)
        local.append(pose_local_rotations(poses, skel.num_joints).astype(np.float32))
    return rot_stats_from_local(np.concatenate(local))
