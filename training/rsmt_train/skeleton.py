"""Skeletons and forward kinematics (numpy). Mirrors `src/skeleton.rs`.

A `Skeleton` is the model's joint hierarchy: joint 0 is the hips, `parents[j] < j`.
Offsets are in **model units (cm)** here; the bundle manifest stores metres.
A `Motion` is a take on a skeleton: world hip positions (T, 3) in cm and local joint
rotations (T, J, 4) as x, y, z, w quaternions, +Y up, right-handed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import geometry as g


@dataclass(frozen=True)
class Skeleton:
    names: tuple
    parents: tuple  # parent per joint, -1 for the hips
    offsets: np.ndarray  # (J, 3) rest offsets from the parent, cm; offsets[0] = hips rest height
    pos_joints: tuple  # joints whose positions the networks predict, starting with 0
    foot_joints: tuple  # ankles and toes
    mirror: tuple  # ((left, right), ...)
    facing: tuple  # (left, right) joints that define the facing direction
    ik_joints: tuple = ()  # limb joints re-derived by swing/twist from their only child (bundle.md §6.6)

    def __post_init__(self):
        J = len(self.names)
        assert len(self.parents) == J and self.parents[0] == -1, "joint 0 must be the root"
        assert all(0 <= p < j for j, p in enumerate(self.parents) if j > 0), "parents[j] < j"
        assert self.offsets.shape == (J, 3)
        assert self.pos_joints[0] == 0, "pos_joints starts with the hips"
        assert len(set(self.names)) == J, "joint names are unique"
        for j in self.ik_joints:
            assert len(self.children(j)) == 1, f"ik joint {self.names[j]} must have exactly one child"

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def num_pos_joints(self) -> int:
        return len(self.pos_joints)

    @property
    def rot_joints(self) -> tuple:
        """Joints whose positions are rebuilt by FK: every joint not in `pos_joints`."""
        s = set(self.pos_joints)
        return tuple(j for j in range(self.num_joints) if j not in s)

    def children(self, j: int) -> list:
        return [k for k, p in enumerate(self.parents) if p == j]

    @property
    def one_child_joints(self) -> tuple:
        """Joints with exactly one child, except the hips: their rotation is fixed by swing/twist (§6.5)."""
        return tuple(j for j in range(1, self.num_joints) if len(self.children(j)) == 1)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def mirror_map(self) -> np.ndarray:
        m = np.arange(self.num_joints)
        for a, b in self.mirror:
            m[a], m[b] = b, a
        return m

    def fk(self, hip_pos, local_rot):
        """Forward kinematics.

        hip_pos (..., 3) world hips position; local_rot (..., J, 4).
        Returns global positions (..., J, 3) and global rotations (..., J, 4).
        """
        J = self.num_joints
        gpos = [None] * J
        grot = [None] * J
        gpos[0] = np.asarray(hip_pos)
        grot[0] = local_rot[..., 0, :]
        for j in range(1, J):
            p = self.parents[j]
            grot[j] = g.quat_mul(grot[p], local_rot[..., j, :])
            gpos[j] = gpos[p] + g.quat_apply(grot[p], np.broadcast_to(self.offsets[j], gpos[p].shape))
        return np.stack(gpos, axis=-2), np.stack(grot, axis=-2)

    def fk_from_global(self, hip_pos, global_rot):
        """Positions from global rotations and the hip position."""
        J = self.num_joints
        gpos = [None] * J
        gpos[0] = np.asarray(hip_pos)
        for j in range(1, J):
            p = self.parents[j]
            gpos[j] = gpos[p] + g.quat_apply(global_rot[..., p, :], np.broadcast_to(self.offsets[j], gpos[p].shape))
        return np.stack(gpos, axis=-2)

    def global_to_local(self, global_rot):
        local = np.array(global_rot, copy=True)
        for j in range(1, self.num_joints):
            local[..., j, :] = g.quat_mul(g.quat_inv(global_rot[..., self.parents[j], :]), global_rot[..., j, :])
        return local

    def bone_lengths(self) -> np.ndarray:
        return np.linalg.norm(self.offsets, axis=-1)

    # --- manifest (metres) ------------------------------------------------------------------
    def to_manifest(self, model_per_metre: float) -> dict:
        return {
            "joints": list(self.names),
            "parents": [int(p) for p in self.parents],
            "offsets": [[float(x) / model_per_metre for x in o] for o in self.offsets],
            "pos_joints": [int(j) for j in self.pos_joints],
            "foot_joints": [int(j) for j in self.foot_joints],
            "mirror": [[int(a), int(b)] for a, b in self.mirror],
            "facing": [int(self.facing[0]), int(self.facing[1])],
            "ik_joints": [int(j) for j in self.ik_joints],
        }

    @staticmethod
    def from_manifest(m: dict, model_per_metre: float) -> "Skeleton":
        return Skeleton(
            names=tuple(m["joints"]),
            parents=tuple(int(p) for p in m["parents"]),
            offsets=np.asarray(m["offsets"], dtype=np.float64) * model_per_metre,
            pos_joints=tuple(m["pos_joints"]),
            foot_joints=tuple(m["foot_joints"]),
            mirror=tuple(tuple(p) for p in m["mirror"]),
            facing=tuple(m["facing"]),
            ik_joints=tuple(m.get("ik_joints", ())),
        )


@dataclass
class Motion:
    """One take: hip world positions (T, 3) cm and local rotations (T, J, 4) on `skeleton`."""

    skeleton: Skeleton
    hip_pos: np.ndarray
    local_rot: np.ndarray
    fps: float
    name: str = ""
    style: str = ""
    content: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return self.hip_pos.shape[0]

    def fk(self):
        return self.skeleton.fk(self.hip_pos, self.local_rot)


def xsens23() -> Skeleton:
    """The 23-joint 100STYLE skeleton with unit-ish offsets, for tests."""
    names = ("Hips", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe", "RightHip", "RightKnee", "RightAnkle",
             "RightToe", "Chest", "Chest2", "Chest3", "Chest4", "Neck", "Head", "LeftCollar", "LeftShoulder",
             "LeftElbow", "LeftWrist", "RightCollar", "RightShoulder", "RightElbow", "RightWrist")
    parents = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 13, 12, 15, 16, 17, 12, 19, 20, 21)
    offsets = np.array([
        [0, 95, 0], [10, 0, 0], [0, -45, 0], [0, -42, 0], [0, -5, 14],
        [-10, 0, 0], [0, -45, 0], [0, -42, 0], [0, -5, 14],
        [0, 10, 0], [0, 10, 0], [0, 10, 0], [0, 10, 0], [0, 12, 0], [0, 10, 0],
        [4, 8, 0], [14, 0, 0], [28, 0, 0], [25, 0, 0],
        [-4, 8, 0], [-14, 0, 0], [-28, 0, 0], [-25, 0, 0],
    ], dtype=np.float64)
    pos = (0, 2, 3, 4, 6, 7, 8, 14, 16, 17, 18, 20, 21, 22)
    mirror = ((1, 5), (2, 6), (3, 7), (4, 8), (15, 19), (16, 20), (17, 21), (18, 22))
    return Skeleton(names, parents, offsets, pos, (3, 4, 7, 8), mirror, (1, 5), (1, 2, 3, 5, 6, 7, 16, 17, 20, 21))
