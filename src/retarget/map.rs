//! The [`RetargetMap`]: matching, rest-pose compensation and scale put together once, then
//! poses converted both ways without allocating ([`retarget`](super) module docs).

use glam::{Quat, Vec3};

use crate::convention::pose_size;
use crate::error::{Error, Result};
use crate::geometry::{quat_apply, quat_inv, quat_mul, quat_normalize};
use crate::skeleton::Skeleton;

use super::matching::Matching;
use super::rest::{Compensation, Reference};
use super::rig::Rig;

/// How to build a [`RetargetMap`] beyond the automatic matching.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RetargetOptions {
    /// Rig lengths per model length (after the convention's unit change: 1 for a rig of the
    /// model's size). `None`: the rig's rest hip height over the model's.
    pub scale: Option<f32>,
    /// Explicit `(model joint name, rig bone name)` pairs, matched first (exact names).
    pub pairs: Vec<(String, String)>,
    /// The model standing upright and facing +Z in its root's frame: a model pose (native;
    /// only its joint rotations are read), usually [`Bundle::upright_pose`](crate::bundle::Bundle::upright_pose).
    /// Rigs that rest upright are matched against it. `None`: the model's rest pose is the only
    /// reference.
    pub upright: Option<Vec<f32>>,
    /// Which model posture the rig's rest pose is matched against.
    pub reference: Reference,
}

impl RetargetOptions {
    /// The defaults, with the bundle's upright pose (if it has one) as `upright`.
    pub fn for_bundle(bundle: &crate::bundle::Bundle) -> RetargetOptions {
        RetargetOptions {
            upright: bundle.upright_pose().map(<[f32]>::to_vec),
            ..Default::default()
        }
    }
}

/// Per-pose working buffers of a [`RetargetMap`], so that converting allocates nothing.
/// Make one per thread or per character with [`RetargetMap::scratch`].
#[derive(Clone, Debug, Default)]
pub struct RetargetScratch {
    model_g: Vec<Quat>,
    rig_g: Vec<Quat>,
    rig_p: Vec<Vec3>,
}

/// A validated map from a model skeleton to a [`Rig`]; immutable, shareable across
/// characters and threads. See the [`retarget`](super) module docs for the layouts and the
/// method.
#[derive(Clone, Debug)]
pub struct RetargetMap {
    rig: Rig,
    model_names: Vec<String>,
    model_parents: Vec<i32>,
    /// Per rig bone: the model joint that drives it.
    source: Vec<Option<usize>>,
    /// Per model joint: the rig bone it drives.
    bone_of: Vec<Option<usize>>,
    /// Per rig bone: `C_k` (identity for unmatched bones).
    pub(super) corr: Vec<Quat>,
    pub(super) corr_inv: Vec<Quat>,
    /// Per rig bone: its rest global rotation and position in the character root's frame.
    pub(super) rest_grot: Vec<Quat>,
    rest_gpos: Vec<Vec3>,
    rig_hips: usize,
    scale: f32,
    /// The reference used (never `Auto`).
    reference: Reference,
}

impl RetargetMap {
    /// Matches `rig` to the model skeleton `model` ([`retarget`](super) module docs) and
    /// precomputes the rest-pose corrections, phase by phase: matching, the hips, the scale,
    /// the compensation. Errors: an explicit pair naming an unknown or already matched joint or
    /// bone; the model's hips unmatched; a matched bone above the rig's hips; a `scale` that is
    /// not finite and positive, or an automatic one from a rig whose hips are not above its
    /// root (give a scale then); a malformed upright pose, or [`Reference::Upright`] without
    /// one.
    pub fn new(model: &Skeleton, rig: Rig, opts: &RetargetOptions) -> Result<RetargetMap> {
        let matching = Matching::new(model, &rig, &opts.pairs)?;
        let rig_hips = matching.rig_hips(model, &rig)?;
        let (rest_grot, rest_gpos) = rig.rest_globals();
        let scale = rig_scale(model, &rig, rig_hips, &rest_gpos, opts.scale)?;
        let comp = Compensation::new(
            model,
            &rig,
            &matching.source,
            &rest_grot,
            &rest_gpos,
            opts.upright.as_deref(),
            opts.reference,
        )?;
        let corr_inv = comp.corr.iter().map(|&c| quat_inv(c)).collect();
        Ok(RetargetMap {
            rig,
            model_names: model.names.clone(),
            model_parents: model.parents.clone(),
            source: matching.source,
            bone_of: matching.bone_of,
            corr: comp.corr,
            corr_inv,
            rest_grot,
            rest_gpos,
            rig_hips,
            scale,
            reference: comp.reference,
        })
    }

    /// The model posture the rig's rest pose was matched against ([`Reference::Upright`] or
    /// [`Reference::ModelRest`]).
    pub fn reference(&self) -> Reference {
        self.reference
    }

    /// The rig.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Floats of a rig pose: `10 + 4·K`.
    pub fn rig_pose_floats(&self) -> usize {
        pose_size(self.rig.num_bones())
    }

    /// Floats of a model pose: `10 + 4·J`.
    pub fn model_pose_floats(&self) -> usize {
        pose_size(self.model_names.len())
    }

    /// Rig lengths per model length.
    pub fn scale(&self) -> f32 {
        self.scale
    }

    /// The rig bone the model's hips drive.
    pub fn rig_hips(&self) -> usize {
        self.rig_hips
    }

    /// The model joint that drives rig bone `bone` (`None`: it keeps its rest pose).
    pub fn source_joint(&self, bone: usize) -> Option<usize> {
        self.source.get(bone).copied().flatten()
    }

    /// The rig bone that model joint `joint` drives, if any.
    pub fn bone_of_joint(&self, joint: usize) -> Option<usize> {
        self.bone_of.get(joint).copied().flatten()
    }

    /// Rig bones that a model joint drives.
    pub fn matched_bones(&self) -> usize {
        self.source.iter().filter(|s| s.is_some()).count()
    }

    /// Buffers for [`RetargetMap::to_rig`] and [`RetargetMap::from_rig`].
    pub fn scratch(&self) -> RetargetScratch {
        let k = self.rig.num_bones();
        RetargetScratch {
            model_g: vec![Quat::IDENTITY; self.model_names.len()],
            rig_g: vec![Quat::IDENTITY; k],
            rig_p: vec![Vec3::ZERO; k],
        }
    }

    fn check(&self, model: usize, rig: usize, s: &RetargetScratch) -> Result<()> {
        if model != self.model_pose_floats() || rig != self.rig_pose_floats() {
            return Err(Error::WrongSize(format!(
                "retarget: model pose of {model} floats (want {}), rig pose of {rig} (want {})",
                self.model_pose_floats(),
                self.rig_pose_floats()
            )));
        }
        if s.model_g.len() != self.model_names.len() || s.rig_g.len() != self.rig.num_bones() {
            return Err(Error::WrongSize(
                "retarget: scratch made for another map".into(),
            ));
        }
        Ok(())
    }

    /// A model pose (native, metres) → a rig pose (native, rig lengths). Allocates nothing.
    /// Errors only on slice sizes ([`Error::WrongSize`]).
    pub fn to_rig(
        &self,
        model_pose: &[f32],
        rig_pose: &mut [f32],
        s: &mut RetargetScratch,
    ) -> Result<()> {
        self.check(model_pose.len(), rig_pose.len(), s)?;
        let q_at = |p: &[f32], i: usize| quat_normalize(Quat::from_slice(&p[10 + 4 * i..]));
        let mg = &mut s.model_g;
        mg[0] = q_at(model_pose, 0);
        for j in 1..mg.len() {
            mg[j] = quat_mul(mg[self.model_parents[j] as usize], q_at(model_pose, j));
        }
        let rg = &mut s.rig_g;
        for &b in &self.rig.order {
            let p = self.rig.parent(b);
            rg[b] = match (self.source[b], p) {
                (Some(j), _) => quat_mul(mg[j], self.corr[b]),
                (None, Some(p)) => quat_mul(rg[p], self.rig.rest_rot[b]),
                (None, None) => self.rig.rest_rot[b],
            };
            let local = match p {
                Some(p) => quat_mul(quat_inv(rg[p]), rg[b]),
                None => rg[b],
            };
            rig_pose[10 + 4 * b..14 + 4 * b].copy_from_slice(&local.to_array());
        }
        for i in 0..3 {
            rig_pose[i] = model_pose[i] * self.scale;
        }
        rig_pose[3..7].copy_from_slice(&model_pose[3..7]);
        let hips = Vec3::from_slice(&model_pose[7..10]) * self.scale;
        let local = match self.rig.parent(self.rig_hips) {
            Some(p) => quat_apply(quat_inv(self.rest_grot[p]), hips - self.rest_gpos[p]),
            None => hips,
        };
        rig_pose[7..10].copy_from_slice(&local.to_array());
        Ok(())
    }

    /// A rig pose (native, rig lengths) → a model pose (native, metres). Rotations are
    /// normalised first. Allocates nothing. Errors only on slice sizes.
    pub fn from_rig(
        &self,
        rig_pose: &[f32],
        model_pose: &mut [f32],
        s: &mut RetargetScratch,
    ) -> Result<()> {
        self.check(model_pose.len(), rig_pose.len(), s)?;
        let (rg, rp) = (&mut s.rig_g, &mut s.rig_p);
        for &b in &self.rig.order {
            let local = quat_normalize(Quat::from_slice(&rig_pose[10 + 4 * b..]));
            let off = if b == self.rig_hips {
                Vec3::from_slice(&rig_pose[7..10])
            } else {
                self.rig.rest_off[b]
            };
            match self.rig.parent(b) {
                Some(p) => {
                    rg[b] = quat_mul(rg[p], local);
                    rp[b] = rp[p] + quat_apply(rg[p], off);
                }
                None => {
                    rg[b] = local;
                    rp[b] = off;
                }
            }
        }
        let mg = &mut s.model_g;
        for j in 0..mg.len() {
            let parent = (j > 0).then(|| mg[self.model_parents[j] as usize]);
            mg[j] = match (self.bone_of[j], parent) {
                (Some(b), _) => quat_mul(rg[b], self.corr_inv[b]),
                (None, Some(p)) => p,
                (None, None) => Quat::IDENTITY,
            };
            let local = match parent {
                Some(p) => quat_normalize(quat_mul(quat_inv(p), mg[j])),
                None => mg[j],
            };
            model_pose[10 + 4 * j..14 + 4 * j].copy_from_slice(&local.to_array());
        }
        for i in 0..3 {
            model_pose[i] = rig_pose[i] / self.scale;
        }
        let root = quat_normalize(Quat::from_slice(&rig_pose[3..7]));
        model_pose[3..7].copy_from_slice(&root.to_array());
        let hips = rp[self.rig_hips] / self.scale;
        model_pose[7..10].copy_from_slice(&hips.to_array());
        Ok(())
    }
}

/// Rig lengths per model length: `scale` when given, else the rig's rest hip height over the
/// model's. Errors: a given scale not finite and positive; hips not above the root (either
/// skeleton's) for the automatic one.
fn rig_scale(
    model: &Skeleton,
    rig: &Rig,
    rig_hips: usize,
    rest_gpos: &[Vec3],
    scale: Option<f32>,
) -> Result<f32> {
    let model_hip_height = model.offsets[0].y / model.model_per_metre;
    match scale {
        Some(s) if s.is_finite() && s > 0.0 => Ok(s),
        Some(s) => Err(Error::InvalidArgument(format!(
            "retarget scale {s} must be finite and > 0"
        ))),
        None => {
            let h = rest_gpos[rig_hips].y;
            if !(h > 1e-6 && model_hip_height > 1e-6) {
                return Err(Error::InvalidArgument(format!(
                    "cannot derive the rig's scale: its hips {} rest {h} above the root \
                     (the model's {model_hip_height} m); give the scale explicitly",
                    rig.names()[rig_hips]
                )));
            }
            Ok(h / model_hip_height)
        }
    }
}
