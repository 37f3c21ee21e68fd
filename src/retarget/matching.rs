//! Which model joint drives which rig bone ([`retarget`](super) module docs, "Matching"):
//! explicit pairs, then the humanoid slots, then the spine chains, then equal names, each bone
//! and joint used once; then the checks on the hips.

use crate::error::{Error, Result};
use crate::skeleton::Skeleton;

use super::names::{NameFamily, SLOTS, SPINE_ANCHORS, normalize_name};
use super::rig::Rig;

/// The pairing of rig bones with model joints, both ways.
pub(super) struct Matching {
    /// Per rig bone: the model joint that drives it.
    pub(super) source: Vec<Option<usize>>,
    /// Per model joint: the rig bone it drives.
    pub(super) bone_of: Vec<Option<usize>>,
}

impl Matching {
    /// Runs the four matching phases in order. Errors: an explicit pair naming an unknown or
    /// already matched joint or bone.
    pub(super) fn new(model: &Skeleton, rig: &Rig, pairs: &[(String, String)]) -> Result<Matching> {
        let mut m = Matching {
            source: vec![None; rig.num_bones()],
            bone_of: vec![None; model.num_joints()],
        };
        m.explicit_pairs(model, rig, pairs)?;
        let model_slots = humanoid_slots(model.names.as_slice(), model.num_joints());
        let rig_slots = humanoid_slots(rig.names(), rig.num_bones());
        m.pair_slots(&model_slots, &rig_slots);
        m.pair_spine_chains(model, rig, &model_slots, &rig_slots);
        m.pair_equal_names(model, rig);
        Ok(m)
    }

    /// Pairs joint `j` with bone `k` unless either is paired already.
    fn pair(&mut self, j: usize, k: usize) {
        if self.source[k].is_none() && self.bone_of[j].is_none() {
            self.source[k] = Some(j);
            self.bone_of[j] = Some(k);
        }
    }

    /// Phase 1: the caller's `(model joint name, rig bone name)` pairs, exact names.
    fn explicit_pairs(
        &mut self,
        model: &Skeleton,
        rig: &Rig,
        pairs: &[(String, String)],
    ) -> Result<()> {
        for (mj, rb) in pairs {
            let j = model.index(mj).ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "retarget pair ({mj:?}, {rb:?}): the model has no joint {mj:?} (joints: {})",
                    model.names.join(", ")
                ))
            })?;
            let k = rig.index(rb).ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "retarget pair ({mj:?}, {rb:?}): the rig has no bone {rb:?}"
                ))
            })?;
            if self.bone_of[j].is_some() || self.source[k].is_some() {
                return Err(Error::InvalidArgument(format!(
                    "retarget pair ({mj:?}, {rb:?}): the joint or the bone is already paired"
                )));
            }
            self.pair(j, k);
        }
        Ok(())
    }

    /// Phase 2: the humanoid slots both skeletons' name families know.
    fn pair_slots(&mut self, model_slots: &[Option<usize>], rig_slots: &[Option<usize>]) {
        for s in 0..SLOTS {
            if let (Some(j), Some(k)) = (slot_index(model_slots, s), slot_index(rig_slots, s)) {
                self.pair(j, k);
            }
        }
    }

    /// Phase 3: the unmatched spine joints between the hips and the first anchor slot both
    /// sides have, the shorter chain spread over the longer one, ends on ends.
    fn pair_spine_chains(
        &mut self,
        model: &Skeleton,
        rig: &Rig,
        model_slots: &[Option<usize>],
        rig_slots: &[Option<usize>],
    ) {
        let Some(rh) = self.bone_of[0] else { return };
        let mh = 0;
        let anchor = SPINE_ANCHORS
            .iter()
            .find_map(|&s| Some((slot_index(model_slots, s)?, slot_index(rig_slots, s)?)));
        let Some((ma, ra)) = anchor else { return };
        let mc = chain_below(ma, mh, |j| model.parent(j));
        let rc = chain_below(ra, rh, |k| rig.parent(k));
        let (Some(mut mc), Some(mut rc)) = (mc, rc) else {
            return;
        };
        mc.reverse();
        rc.reverse();
        mc.retain(|&j| self.bone_of[j].is_none());
        rc.retain(|&k| self.source[k].is_none());
        let (n, m) = (mc.len(), rc.len());
        if n > 0 && m > 0 {
            if m <= n {
                for (i, &k) in rc.iter().enumerate() {
                    self.pair(mc[spread(i, m, n)], k);
                }
            } else {
                for (i, &j) in mc.iter().enumerate() {
                    self.pair(j, rc[spread(i, n, m)]);
                }
            }
        }
    }

    /// Phase 4: equal names ([`normalize_name`]).
    fn pair_equal_names(&mut self, model: &Skeleton, rig: &Rig) {
        let rig_norm: Vec<String> = rig.names().iter().map(|n| normalize_name(n)).collect();
        for j in 0..model.num_joints() {
            if self.bone_of[j].is_some() {
                continue;
            }
            let n = normalize_name(&model.names[j]);
            if let Some(k) =
                (0..rig_norm.len()).find(|&k| self.source[k].is_none() && rig_norm[k] == n)
            {
                self.pair(j, k);
            }
        }
    }

    /// The rig bone the model's hips (joint 0) drive. Errors: the hips unmatched, or a matched
    /// bone above the rig's hips.
    pub(super) fn rig_hips(&self, model: &Skeleton, rig: &Rig) -> Result<usize> {
        let rig_hips = self.bone_of[0].ok_or_else(|| {
            Error::InvalidArgument(format!(
                "no rig bone matches the model's hips {:?}: name it after a known rig (Hips, \
                 pelvis, mixamorig:Hips) or pass the pair ({:?}, <your hips bone>)",
                model.names[0], model.names[0]
            ))
        })?;
        let mut above = rig.parent(rig_hips);
        while let Some(a) = above {
            if let Some(j) = self.source[a] {
                return Err(Error::InvalidArgument(format!(
                    "rig bone {} (matched to model joint {}) is above the rig's hips {}: bones \
                     above the hips keep their rest pose",
                    rig.names()[a],
                    model.names[j],
                    rig.names()[rig_hips]
                )));
            }
            above = rig.parent(a);
        }
        Ok(rig_hips)
    }
}

/// The humanoid slot of each of `n` names under their detected name family (all `None` when
/// none is detected).
fn humanoid_slots<S: AsRef<str>>(names: &[S], n: usize) -> Vec<Option<usize>> {
    NameFamily::detect(names)
        .map(|f| f.slots_of(names))
        .unwrap_or_else(|| vec![None; n])
}

/// The joint (or bone) in slot `s`.
fn slot_index(slots: &[Option<usize>], s: usize) -> Option<usize> {
    slots.iter().position(|&x| x == Some(s))
}

/// The ancestors of `start` below `stop`, nearest first; `None` when `stop` is not an ancestor.
fn chain_below(
    start: usize,
    stop: usize,
    parent: impl Fn(usize) -> Option<usize>,
) -> Option<Vec<usize>> {
    let mut chain = Vec::new();
    let mut at = parent(start);
    while let Some(x) = at {
        if x == stop {
            return Some(chain);
        }
        chain.push(x);
        at = parent(x);
    }
    None
}

/// Where the `i`th of `from` chain links lands on a chain of `to >= from` links, ends on ends.
fn spread(i: usize, from: usize, to: usize) -> usize {
    if from == 1 {
        to - 1
    } else {
        (i * (to - 1) + (from - 1) / 2) / (from - 1)
    }
}
