//! The user's rig as the engine stores it ([`retarget`](super) module docs): bone names,
//! parents, rest local rotations and offsets, validated and in the native convention.

use glam::{Quat, Vec3};

use crate::convention::Convention;
use crate::error::{Error, Result};
use crate::geometry::{quat_apply, quat_mul, quat_normalize};
use crate::skeleton::Skeleton;

/// The user's rig, in the native convention (see the [`retarget`](super) module docs for what
/// each field means).
/// Build it with [`Rig::new`]; it is validated there.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    names: Vec<String>,
    parents: Vec<i32>,
    pub(super) rest_rot: Vec<Quat>,
    pub(super) rest_off: Vec<Vec3>,
    /// Bones in an order where every parent comes before its children.
    pub(super) order: Vec<usize>,
}

impl Rig {
    /// Validates and converts a rig described in `convention` (the engine's axes and units, as
    /// the engine stores its bones): `names[k]` unique and non-empty; `parents[k]` another bone
    /// or -1 for a root bone, any order but no cycles; `rest_rotations[k]` the bone's rest local
    /// rotation (x, y, z, w, unit length within 1e-2, normalised here);
    /// `rest_offsets[k]` its rest local position in its parent's frame (a root bone's in the
    /// character root's frame), engine units.
    pub fn new<S: AsRef<str>>(
        names: &[S],
        parents: &[i32],
        rest_rotations: &[[f32; 4]],
        rest_offsets: &[[f32; 3]],
        convention: Convention,
    ) -> Result<Rig> {
        let k = names.len();
        if k == 0 {
            return Err(Error::InvalidArgument(
                "a rig needs at least one bone".into(),
            ));
        }
        if parents.len() != k || rest_rotations.len() != k || rest_offsets.len() != k {
            return Err(Error::WrongSize(format!(
                "rig of {k} bones: {} parents, {} rest rotations, {} rest offsets",
                parents.len(),
                rest_rotations.len(),
                rest_offsets.len()
            )));
        }
        let names: Vec<String> = names.iter().map(|s| s.as_ref().to_owned()).collect();
        for (b, name) in names.iter().enumerate() {
            if name.is_empty() {
                return Err(Error::InvalidArgument(format!(
                    "rig bone {b} has an empty name"
                )));
            }
            if names[..b].contains(name) {
                return Err(Error::InvalidArgument(format!(
                    "rig bone name {name:?} is not unique"
                )));
            }
        }
        for (b, &p) in parents.iter().enumerate() {
            if p < -1 || p >= k as i32 || p == b as i32 {
                return Err(Error::InvalidArgument(format!(
                    "rig bone {} has parent {p}: need -1 or another bone below {k}",
                    names[b]
                )));
            }
        }
        let mut rest_rot = Vec::with_capacity(k);
        for (b, r) in rest_rotations.iter().enumerate() {
            if !r.iter().all(|x| x.is_finite()) {
                return Err(Error::NotFinite(format!(
                    "rest rotation of rig bone {}: {r:?}",
                    names[b]
                )));
            }
            let q = Quat::from_array(*r);
            if (q.length() - 1.0).abs() > 1e-2 {
                return Err(Error::InvalidArgument(format!(
                    "rest rotation of rig bone {} is not a unit quaternion: {r:?}",
                    names[b]
                )));
            }
            rest_rot.push(convention.quat_from_engine(quat_normalize(q)));
        }
        let mut rest_off = Vec::with_capacity(k);
        for (b, o) in rest_offsets.iter().enumerate() {
            if !o.iter().all(|x| x.is_finite()) {
                return Err(Error::NotFinite(format!(
                    "rest offset of rig bone {}: {o:?}",
                    names[b]
                )));
            }
            rest_off.push(convention.pos_from_engine(Vec3::from_array(*o)));
        }
        // Parents before children; a bone left over sits on a cycle.
        let mut order = Vec::with_capacity(k);
        let mut placed = vec![false; k];
        let mut children = vec![Vec::new(); k];
        for (b, &p) in parents.iter().enumerate() {
            if p < 0 {
                order.push(b);
                placed[b] = true;
            } else {
                children[p as usize].push(b);
            }
        }
        let mut at = 0;
        while at < order.len() {
            for &c in &children[order[at]] {
                placed[c] = true;
                order.push(c);
            }
            at += 1;
        }
        if let Some(b) = placed.iter().position(|&p| !p) {
            return Err(Error::InvalidArgument(format!(
                "rig bone {} is on a parent cycle (no chain up to a root bone)",
                names[b]
            )));
        }
        Ok(Rig {
            names,
            parents: parents.to_vec(),
            rest_rot,
            rest_off,
            order,
        })
    }

    /// The model's own skeleton as a rig (identity rest rotations, offsets in metres): its map
    /// is the identity, which tests and tools use as a reference.
    pub fn from_skeleton(skel: &Skeleton) -> Rig {
        let s = skel.model_per_metre;
        let off: Vec<[f32; 3]> = skel.offsets.iter().map(|o| (*o / s).to_array()).collect();
        let rot = vec![[0.0, 0.0, 0.0, 1.0]; skel.num_joints()];
        Rig::new(&skel.names, &skel.parents, &rot, &off, Convention::Native)
            .expect("a validated skeleton is a valid rig")
    }

    /// Bones K.
    pub fn num_bones(&self) -> usize {
        self.names.len()
    }

    /// Bone names, rig order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Parent per bone (-1 for a root bone).
    pub fn parents(&self) -> &[i32] {
        &self.parents
    }

    /// Index of a bone by its exact name.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// The parent of bone `b` (`None` for a root bone).
    pub(super) fn parent(&self, b: usize) -> Option<usize> {
        let p = self.parents[b];
        (p >= 0).then_some(p as usize)
    }

    /// Rest global rotations and positions, in the character root's frame.
    pub(super) fn rest_globals(&self) -> (Vec<Quat>, Vec<Vec3>) {
        let k = self.num_bones();
        let (mut r, mut p) = (vec![Quat::IDENTITY; k], vec![Vec3::ZERO; k]);
        for &b in &self.order {
            match self.parent(b) {
                None => {
                    r[b] = self.rest_rot[b];
                    p[b] = self.rest_off[b];
                }
                Some(q) => {
                    r[b] = quat_mul(r[q], self.rest_rot[b]);
                    p[b] = p[q] + quat_apply(r[q], self.rest_off[b]);
                }
            }
        }
        (r, p)
    }
}
