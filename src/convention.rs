//! Coordinate conventions of the engines, set per character; the conversion lives here, tested
//! once, for every binding.
//!
//! - `Native`: right-handed, +Y up, +Z the character's front, +X its left, metres (as glTF).
//! - `Godot`: the same axes and units as native (Godot's model front is +Z).
//! - `Unity`: left-handed, +Y up, +Z front, +X right, metres:
//!   position `(−x, y, z)`, quaternion `(x, −y, −z, w)`.
//! - `Unreal`: left-handed, +Z up, +X front, +Y right, centimetres, actor space:
//!   position `100·(z, −x, y)`, quaternion `(−z, x, −y, w)`.
//!
//! Each is a constant change of basis `M` (det −1 for Unity and Unreal): a position maps to
//! `s·M x`, a rotation to `M R Mᵀ`, whose quaternion is `(det M · M v, w)`. So converted
//! rotations applied to converted vectors give converted results, for global and local
//! rotations alike. Poses use the `10 + 4·J` layout of bundle.md §6.1: root position (3), root
//! rotation (4), hips offset in the root's frame (3), J local rotations (4 each).

use glam::{Quat, Vec3};

/// An engine's coordinate convention (C API enum, 32-bit).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Convention {
    #[default]
    Native = 0,
    Unity = 1,
    Unreal = 2,
    Godot = 3,
}

/// Error of the pose converters: the slice is not `10 + 4·J` floats (or a whole number of poses).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("pose buffer of {len} floats is not a whole number of {pose_size}-float poses")]
pub struct PoseLengthError {
    pub len: usize,
    pub pose_size: usize,
}

impl From<PoseLengthError> for crate::error::Error {
    fn from(e: PoseLengthError) -> Self {
        crate::error::Error::WrongSize(e.to_string())
    }
}

/// Floats in one pose of `num_joints` joints: `10 + 4·J`.
#[inline]
pub const fn pose_size(num_joints: usize) -> usize {
    10 + 4 * num_joints
}

impl Convention {
    pub const ALL: [Convention; 4] = [
        Convention::Native,
        Convention::Unity,
        Convention::Unreal,
        Convention::Godot,
    ];

    /// From the C enum value.
    pub fn from_u32(v: u32) -> Option<Convention> {
        match v {
            0 => Some(Convention::Native),
            1 => Some(Convention::Unity),
            2 => Some(Convention::Unreal),
            3 => Some(Convention::Godot),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Convention::Native => "native",
            Convention::Unity => "unity",
            Convention::Unreal => "unreal",
            Convention::Godot => "godot",
        }
    }

    /// Parse a lower-case name (`"native"`, `"unity"`, `"unreal"`, `"godot"`).
    pub fn from_name(s: &str) -> Option<Convention> {
        Convention::ALL.into_iter().find(|c| c.name() == s)
    }

    /// Engine length units per metre (100 for Unreal's cm, else 1).
    #[inline]
    pub fn units_per_metre(self) -> f32 {
        if self == Convention::Unreal {
            100.0
        } else {
            1.0
        }
    }

    /// The engine's (front, up, right) axes as engine-space unit vectors, for documentation
    /// and tests: native/godot (+Z, +Y, −X), unity (+Z, +Y, +X), unreal (+X, +Z, +Y).
    pub fn engine_axes(self) -> (Vec3, Vec3, Vec3) {
        match self {
            Convention::Native | Convention::Godot => (Vec3::Z, Vec3::Y, Vec3::NEG_X),
            Convention::Unity => (Vec3::Z, Vec3::Y, Vec3::X),
            Convention::Unreal => (Vec3::X, Vec3::Z, Vec3::Y),
        }
    }

    /// Basis change of a direction, no unit scale (native → engine axes).
    #[inline]
    pub fn dir_to_engine(self, v: Vec3) -> Vec3 {
        match self {
            Convention::Native | Convention::Godot => v,
            Convention::Unity => Vec3::new(-v.x, v.y, v.z),
            Convention::Unreal => Vec3::new(v.z, -v.x, v.y),
        }
    }

    /// Inverse of [`Convention::dir_to_engine`].
    #[inline]
    pub fn dir_from_engine(self, v: Vec3) -> Vec3 {
        match self {
            Convention::Native | Convention::Godot => v,
            Convention::Unity => Vec3::new(-v.x, v.y, v.z),
            Convention::Unreal => Vec3::new(-v.y, v.z, v.x),
        }
    }

    /// Native position or displacement (metres) → engine (engine units).
    #[inline]
    pub fn pos_to_engine(self, p: Vec3) -> Vec3 {
        match self {
            Convention::Unreal => self.dir_to_engine(p) * 100.0,
            _ => self.dir_to_engine(p),
        }
    }

    /// Engine position or displacement (engine units) → native metres.
    #[inline]
    pub fn pos_from_engine(self, p: Vec3) -> Vec3 {
        match self {
            Convention::Unreal => self.dir_from_engine(p) / 100.0,
            _ => self.dir_from_engine(p),
        }
    }

    /// Native rotation → engine.
    #[inline]
    pub fn quat_to_engine(self, q: Quat) -> Quat {
        match self {
            Convention::Native | Convention::Godot => q,
            Convention::Unity => Quat::from_xyzw(q.x, -q.y, -q.z, q.w),
            Convention::Unreal => Quat::from_xyzw(-q.z, q.x, -q.y, q.w),
        }
    }

    /// Engine rotation → native.
    #[inline]
    pub fn quat_from_engine(self, q: Quat) -> Quat {
        match self {
            Convention::Native | Convention::Godot => q,
            Convention::Unity => Quat::from_xyzw(q.x, -q.y, -q.z, q.w),
            Convention::Unreal => Quat::from_xyzw(q.y, -q.z, -q.x, q.w),
        }
    }

    fn convert_pose(self, pose: &mut [f32], to_engine: bool) {
        let get3 = |p: &[f32], i: usize| Vec3::new(p[i], p[i + 1], p[i + 2]);
        let getq = |p: &[f32], i: usize| Quat::from_xyzw(p[i], p[i + 1], p[i + 2], p[i + 3]);
        // root position and hips offset
        for i in [0usize, 7] {
            let v = get3(pose, i);
            let v = if to_engine {
                self.pos_to_engine(v)
            } else {
                self.pos_from_engine(v)
            };
            pose[i..i + 3].copy_from_slice(&v.to_array());
        }
        // root rotation, then the J local rotations
        let mut i = 3;
        while i + 4 <= pose.len() {
            let q = getq(pose, i);
            let q = if to_engine {
                self.quat_to_engine(q)
            } else {
                self.quat_from_engine(q)
            };
            pose[i..i + 4].copy_from_slice(&q.to_array());
            i = if i == 3 { 10 } else { i + 4 };
        }
    }

    fn check_one(pose: &[f32]) -> Result<(), PoseLengthError> {
        let len = pose.len();
        if len < 10 || !(len - 10).is_multiple_of(4) {
            return Err(PoseLengthError {
                len,
                pose_size: len.max(10),
            });
        }
        Ok(())
    }

    fn check_many(poses: &[f32], num_joints: usize) -> Result<(), PoseLengthError> {
        let n = pose_size(num_joints);
        if !poses.len().is_multiple_of(n) {
            return Err(PoseLengthError {
                len: poses.len(),
                pose_size: n,
            });
        }
        Ok(())
    }

    /// Convert one native pose (`10 + 4·J` floats, J from the length) to this convention, in place.
    pub fn pose_to_engine(self, pose: &mut [f32]) -> Result<(), PoseLengthError> {
        Self::check_one(pose)?;
        self.convert_pose(pose, true);
        Ok(())
    }

    /// Convert one engine pose to native, in place.
    pub fn pose_from_engine(self, pose: &mut [f32]) -> Result<(), PoseLengthError> {
        Self::check_one(pose)?;
        self.convert_pose(pose, false);
        Ok(())
    }

    /// Convert consecutive native poses of `num_joints` joints to this convention, in place.
    pub fn poses_to_engine(
        self,
        poses: &mut [f32],
        num_joints: usize,
    ) -> Result<(), PoseLengthError> {
        Self::check_many(poses, num_joints)?;
        for p in poses.chunks_exact_mut(pose_size(num_joints)) {
            self.convert_pose(p, true);
        }
        Ok(())
    }

    /// Convert consecutive engine poses of `num_joints` joints to native, in place.
    pub fn poses_from_engine(
        self,
        poses: &mut [f32],
        num_joints: usize,
    ) -> Result<(), PoseLengthError> {
        Self::check_many(poses, num_joints)?;
        for p in poses.chunks_exact_mut(pose_size(num_joints)) {
            self.convert_pose(p, false);
        }
        Ok(())
    }
}
