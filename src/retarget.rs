//! Retargeting between the model's skeleton and a user's rig (DESIGN §5).
//!
//! A [`Rig`] describes the user's skeleton as the engine stores it: bone names, parents, and
//! each bone's rest local rotation and offset from its parent (a root bone's offset and
//! rotation are relative to the character's root, the object the engine moves). A
//! [`RetargetMap`] pairs the rig's bones with the model's joints and converts poses both ways:
//! [`RetargetMap::to_rig`] for the poses the runtime produces, [`RetargetMap::from_rig`] for
//! the poses the engine hands in (targets, pushed frames, style clips, start histories).
//!
//! **Rig pose layout**: `10 + 4·K` floats for a rig of K bones, like the model's pose: root
//! position (3), root rotation (4, x y z w), then the *local position of the rig's hips bone*
//! (3, in its parent's frame, or the root's when it has no parent; engine code writes it to the
//! hips' local position as is), then one local rotation per rig bone in rig order (4·K).
//! Both layouts here are in the native convention (right-handed, +Y up, +Z front); the C API
//! converts to and from the character's convention around them.
//!
//! **Matching** (in this order, each bone and joint used once): the caller's explicit
//! `(model joint, rig bone)` pairs; then the humanoid slots (hips, neck, head, clavicles, arms,
//! hands, legs, feet, toes) of the name families that [`NameFamily`] knows (Mixamo
//! `mixamorig:LeftArm`, UE Mannequin `upperarm_l`, Unity Humanoid / Godot `LeftUpperArm`,
//! 100STYLE `LeftShoulder`, Bandai Namco `UpperArm_L`), each skeleton's family detected from
//! its names; then the spine joints between the hips and the neck, spread over each other
//! proportionally when the counts differ; then equal names (case, `_`, `-`, `.`, spaces and a
//! `prefix:` ignored). The model's hips (joint 0) must be matched.
//!
//! **Rest-pose compensation**: for a matched bone k of joint j, the rig's global rotation (in
//! the root's frame) is `G_j · C_k`, where `G_j` is the model joint's global rotation (the
//! model's rest pose has identity rotations) and `C_k = A_k⁻¹ · R_k` with `R_k` the bone's rest
//! global rotation and `A_k` the shortest rotation from the model's rest bone direction (joint
//! j to the next matched joint down the chain) to the rig's. So a rig whose bones have other
//! rest frames, or whose rest posture differs (an A-pose against the model's T-pose), moves its
//! bones along the model's bone directions. Bones with several matched children (hips, upper
//! chest) and leaves take the correction of their nearest matched ancestor (none for the hips).
//! Rig bones without a joint keep their rest local rotation (fingers, twist bones, a `root`
//! bone); model joints without a bone get the identity (their rest) on the way in.
//!
//! **Scale**: positions (root, hips) are multiplied by the rig's `scale` on the way out and
//! divided on the way in, so a rig `s` times the model's size walks `s` times as far per step
//! and its feet stay planted. By default `scale` is the rig's rest hip height over the model's.
//!
//! A rig that is the model's skeleton in other rest frames and another size therefore gets the
//! model's world-space motion, scaled (the tests hold it to 1 mm).

use glam::{Quat, Vec3};

use crate::convention::{Convention, pose_size};
use crate::error::{Error, Result};
use crate::geometry::{quat_apply, quat_between, quat_inv, quat_mul, quat_normalize};
use crate::skeleton::Skeleton;

/// The user's rig, in the native convention (see the module docs for what each field means).
/// Build it with [`Rig::new`]; it is validated there.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    names: Vec<String>,
    parents: Vec<i32>,
    rest_rot: Vec<Quat>,
    rest_off: Vec<Vec3>,
    /// Bones in an order where every parent comes before its children.
    order: Vec<usize>,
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

    fn parent(&self, b: usize) -> Option<usize> {
        let p = self.parents[b];
        (p >= 0).then_some(p as usize)
    }

    /// Rest global rotations and positions, in the character root's frame.
    fn rest_globals(&self) -> (Vec<Quat>, Vec<Vec3>) {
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

/// How to build a [`RetargetMap`] beyond the automatic matching.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RetargetOptions {
    /// Rig lengths per model length (after the convention's unit change: 1 for a rig of the
    /// model's size). `None`: the rig's rest hip height over the model's.
    pub scale: Option<f32>,
    /// Explicit `(model joint name, rig bone name)` pairs, matched first (exact names).
    pub pairs: Vec<(String, String)>,
}

/// The humanoid slots the name families know, in this order.
const SLOTS: usize = 19;
/// Slots whose joint anchors the spine chain (the chain is its ancestors below the hips), by
/// preference: neck, head, left and right clavicle, left and right upper arm.
const SPINE_ANCHORS: [usize; 6] = [1, 2, 3, 7, 4, 8];

/// A family of bone names for the humanoid slots: hips, neck, head, then left clavicle,
/// upper arm, lower arm, hand, the same on the right, then left upper leg, lower leg, foot,
/// toes, the same on the right.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NameFamily {
    /// Unity's `HumanBodyBones` names (also Godot's `SkeletonProfileHumanoid`).
    UnityHumanoid,
    /// Mixamo (`mixamorig:` prefix optional).
    Mixamo,
    /// Unreal Engine Mannequin (UE4 and UE5).
    UeMannequin,
    /// 100STYLE / Xsens BVH.
    Xsens,
    /// Bandai Namco Research Motion Dataset BVH.
    BandaiNamco,
}

impl NameFamily {
    pub const ALL: [NameFamily; 5] = [
        NameFamily::UnityHumanoid,
        NameFamily::Mixamo,
        NameFamily::UeMannequin,
        NameFamily::Xsens,
        NameFamily::BandaiNamco,
    ];

    /// The family's name for each slot.
    pub fn slot_names(self) -> [&'static str; SLOTS] {
        match self {
            NameFamily::UnityHumanoid => [
                "Hips",
                "Neck",
                "Head",
                "LeftShoulder",
                "LeftUpperArm",
                "LeftLowerArm",
                "LeftHand",
                "RightShoulder",
                "RightUpperArm",
                "RightLowerArm",
                "RightHand",
                "LeftUpperLeg",
                "LeftLowerLeg",
                "LeftFoot",
                "LeftToes",
                "RightUpperLeg",
                "RightLowerLeg",
                "RightFoot",
                "RightToes",
            ],
            NameFamily::Mixamo => [
                "Hips",
                "Neck",
                "Head",
                "LeftShoulder",
                "LeftArm",
                "LeftForeArm",
                "LeftHand",
                "RightShoulder",
                "RightArm",
                "RightForeArm",
                "RightHand",
                "LeftUpLeg",
                "LeftLeg",
                "LeftFoot",
                "LeftToeBase",
                "RightUpLeg",
                "RightLeg",
                "RightFoot",
                "RightToeBase",
            ],
            NameFamily::UeMannequin => [
                "pelvis",
                "neck_01",
                "head",
                "clavicle_l",
                "upperarm_l",
                "lowerarm_l",
                "hand_l",
                "clavicle_r",
                "upperarm_r",
                "lowerarm_r",
                "hand_r",
                "thigh_l",
                "calf_l",
                "foot_l",
                "ball_l",
                "thigh_r",
                "calf_r",
                "foot_r",
                "ball_r",
            ],
            NameFamily::Xsens => [
                "Hips",
                "Neck",
                "Head",
                "LeftCollar",
                "LeftShoulder",
                "LeftElbow",
                "LeftWrist",
                "RightCollar",
                "RightShoulder",
                "RightElbow",
                "RightWrist",
                "LeftHip",
                "LeftKnee",
                "LeftAnkle",
                "LeftToe",
                "RightHip",
                "RightKnee",
                "RightAnkle",
                "RightToe",
            ],
            NameFamily::BandaiNamco => [
                "Hips",
                "Neck",
                "Head",
                "Shoulder_L",
                "UpperArm_L",
                "LowerArm_L",
                "Hand_L",
                "Shoulder_R",
                "UpperArm_R",
                "LowerArm_R",
                "Hand_R",
                "UpperLeg_L",
                "LowerLeg_L",
                "Foot_L",
                "Toes_L",
                "UpperLeg_R",
                "LowerLeg_R",
                "Foot_R",
                "Toes_R",
            ],
        }
    }

    /// The family whose names most of `names` match (normalised), if at least 3 match.
    pub fn detect<S: AsRef<str>>(names: &[S]) -> Option<NameFamily> {
        let norm: Vec<String> = names.iter().map(|n| normalize_name(n.as_ref())).collect();
        let mut best = None;
        let mut best_hits = 2;
        for f in NameFamily::ALL {
            let hits = f
                .slot_names()
                .iter()
                .filter(|s| norm.contains(&normalize_name(s)))
                .count();
            if hits > best_hits {
                best_hits = hits;
                best = Some(f);
            }
        }
        best
    }

    /// Slot of each name under this family (`None` for a name it does not know).
    fn slots_of<S: AsRef<str>>(self, names: &[S]) -> Vec<Option<usize>> {
        let table = self.slot_names().map(normalize_name);
        names
            .iter()
            .map(|n| {
                let n = normalize_name(n.as_ref());
                table.iter().position(|t| *t == n)
            })
            .collect()
    }
}

/// A bone name for matching: what follows the last `:` or `|`, a `mixamorig` prefix (with its
/// digits) dropped, lower case, letters and digits only.
pub fn normalize_name(name: &str) -> String {
    let tail = name.rsplit([':', '|']).next().unwrap_or(name);
    let mut s: String = tail
        .chars()
        .filter(|c| c.is_alphanumeric())
        .flat_map(char::to_lowercase)
        .collect();
    if let Some(rest) = s.strip_prefix("mixamorig") {
        let rest = rest.trim_start_matches(|c: char| c.is_ascii_digit());
        if !rest.is_empty() {
            s = rest.to_owned();
        }
    }
    s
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
/// characters and threads. See the module docs for the layouts and the method.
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
    corr: Vec<Quat>,
    corr_inv: Vec<Quat>,
    rest_grot: Vec<Quat>,
    rest_gpos: Vec<Vec3>,
    rig_hips: usize,
    scale: f32,
}

impl RetargetMap {
    /// Matches `rig` to the model skeleton `model` (module docs) and precomputes the rest-pose
    /// corrections. Errors: an explicit pair naming an unknown or already matched joint or
    /// bone; the model's hips unmatched; a matched bone above the rig's hips; a `scale` that is
    /// not finite and positive, or an automatic one from a rig whose hips are not above its
    /// root (give a scale then).
    pub fn new(model: &Skeleton, rig: Rig, opts: &RetargetOptions) -> Result<RetargetMap> {
        let j_n = model.num_joints();
        let k_n = rig.num_bones();
        let mut source: Vec<Option<usize>> = vec![None; k_n];
        let mut bone_of: Vec<Option<usize>> = vec![None; j_n];
        let pair = |j: usize, k: usize, src: &mut [Option<usize>], bo: &mut [Option<usize>]| {
            if src[k].is_none() && bo[j].is_none() {
                src[k] = Some(j);
                bo[j] = Some(k);
            }
        };
        // 1. explicit pairs
        for (mj, rb) in &opts.pairs {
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
            if bone_of[j].is_some() || source[k].is_some() {
                return Err(Error::InvalidArgument(format!(
                    "retarget pair ({mj:?}, {rb:?}): the joint or the bone is already paired"
                )));
            }
            pair(j, k, &mut source, &mut bone_of);
        }
        // 2. humanoid slots
        let model_slots = NameFamily::detect(&model.names)
            .map(|f| f.slots_of(&model.names))
            .unwrap_or_else(|| vec![None; j_n]);
        let rig_slots = NameFamily::detect(&rig.names)
            .map(|f| f.slots_of(&rig.names))
            .unwrap_or_else(|| vec![None; k_n]);
        let slot_joint =
            |slots: &[Option<usize>], s: usize| slots.iter().position(|&x| x == Some(s));
        for s in 0..SLOTS {
            if let (Some(j), Some(k)) = (slot_joint(&model_slots, s), slot_joint(&rig_slots, s)) {
                pair(j, k, &mut source, &mut bone_of);
            }
        }
        // 3. spine chains between the hips and the first anchor both sides have
        if let Some(rh) = bone_of[0] {
            let mh = 0;
            let anchor = SPINE_ANCHORS
                .iter()
                .find_map(|&s| Some((slot_joint(&model_slots, s)?, slot_joint(&rig_slots, s)?)));
            if let Some((ma, ra)) = anchor {
                let up = |start: usize, stop: usize, parent: &dyn Fn(usize) -> Option<usize>| {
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
                };
                let mc = up(ma, mh, &|j| model.parent(j));
                let rc = up(ra, rh, &|k| rig.parent(k));
                if let (Some(mut mc), Some(mut rc)) = (mc, rc) {
                    mc.reverse();
                    rc.reverse();
                    mc.retain(|&j| bone_of[j].is_none());
                    rc.retain(|&k| source[k].is_none());
                    let (n, m) = (mc.len(), rc.len());
                    if n > 0 && m > 0 {
                        // Spread the shorter chain over the longer one, ends on ends.
                        let spread = |i: usize, from: usize, to: usize| {
                            if from == 1 {
                                to - 1
                            } else {
                                (i * (to - 1) + (from - 1) / 2) / (from - 1)
                            }
                        };
                        if m <= n {
                            for (i, &k) in rc.iter().enumerate() {
                                pair(mc[spread(i, m, n)], k, &mut source, &mut bone_of);
                            }
                        } else {
                            for (i, &j) in mc.iter().enumerate() {
                                pair(j, rc[spread(i, n, m)], &mut source, &mut bone_of);
                            }
                        }
                    }
                }
            }
        }
        // 4. equal names
        let rig_norm: Vec<String> = rig.names.iter().map(|n| normalize_name(n)).collect();
        for j in 0..j_n {
            if bone_of[j].is_some() {
                continue;
            }
            let n = normalize_name(&model.names[j]);
            if let Some(k) = (0..k_n).find(|&k| source[k].is_none() && rig_norm[k] == n) {
                pair(j, k, &mut source, &mut bone_of);
            }
        }
        let rig_hips = bone_of[0].ok_or_else(|| {
            Error::InvalidArgument(format!(
                "no rig bone matches the model's hips {:?}: name it after a known rig (Hips, \
                 pelvis, mixamorig:Hips) or pass the pair ({:?}, <your hips bone>)",
                model.names[0], model.names[0]
            ))
        })?;
        let mut above = rig.parent(rig_hips);
        while let Some(a) = above {
            if let Some(j) = source[a] {
                return Err(Error::InvalidArgument(format!(
                    "rig bone {} (matched to model joint {}) is above the rig's hips {}: bones \
                     above the hips keep their rest pose",
                    rig.names[a], model.names[j], rig.names[rig_hips]
                )));
            }
            above = rig.parent(a);
        }
        let (rest_grot, rest_gpos) = rig.rest_globals();
        let model_per_metre = model.model_per_metre;
        let model_hip_height = model.offsets[0].y / model_per_metre;
        let scale = match opts.scale {
            Some(s) if s.is_finite() && s > 0.0 => s,
            Some(s) => {
                return Err(Error::InvalidArgument(format!(
                    "retarget scale {s} must be finite and > 0"
                )));
            }
            None => {
                let h = rest_gpos[rig_hips].y;
                if !(h > 1e-6 && model_hip_height > 1e-6) {
                    return Err(Error::InvalidArgument(format!(
                        "cannot derive the rig's scale: its hips {} rest {h} above the root \
                         (the model's {model_hip_height} m); give the scale explicitly",
                        rig.names[rig_hips]
                    )));
                }
                h / model_hip_height
            }
        };
        // Model rest global positions (rest rotations are the identity), metres.
        let mut mpos = vec![Vec3::ZERO; j_n];
        mpos[0] = model.offsets[0] / model_per_metre;
        for j in 1..j_n {
            mpos[j] = mpos[model.parents[j] as usize] + model.offsets[j] / model_per_metre;
        }
        // Nearest matched rig descendants of each matched bone (through unmatched bones).
        let mut rig_children = vec![Vec::new(); k_n];
        for b in 0..k_n {
            if let Some(p) = rig.parent(b) {
                rig_children[p].push(b);
            }
        }
        let mut corr = vec![Quat::IDENTITY; k_n];
        let mut align = vec![Quat::IDENTITY; k_n];
        for &b in &rig.order {
            let inherited = {
                let mut a = rig.parent(b);
                loop {
                    match a {
                        Some(x) if source[x].is_some() => break align[x],
                        Some(x) => a = rig.parent(x),
                        None => break Quat::IDENTITY,
                    }
                }
            };
            let Some(j) = source[b] else {
                align[b] = inherited;
                continue;
            };
            let mut found = Vec::new();
            let mut stack = rig_children[b].clone();
            while let Some(c) = stack.pop() {
                match source[c] {
                    Some(jc) => found.push((c, jc)),
                    None => stack.extend_from_slice(&rig_children[c]),
                }
            }
            let a = match found.as_slice() {
                [(c, jc)] if b != rig_hips => {
                    let dr = rest_gpos[*c] - rest_gpos[b];
                    let dm = mpos[*jc] - mpos[j];
                    if dr.length() > 1e-6 && dm.length() > 1e-6 {
                        quat_between(dm, dr)
                    } else {
                        inherited
                    }
                }
                _ => inherited,
            };
            align[b] = a;
            corr[b] = quat_normalize(quat_mul(quat_inv(a), rest_grot[b]));
        }
        let corr_inv = corr.iter().map(|&c| quat_inv(c)).collect();
        Ok(RetargetMap {
            rig,
            model_names: model.names.clone(),
            model_parents: model.parents.clone(),
            source,
            bone_of,
            corr,
            corr_inv,
            rest_grot,
            rest_gpos,
            rig_hips,
            scale,
        })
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::pose_to_global;
    use crate::geometry::{quat_from_axis_angle, yaw_quat};

    struct Lcg(u64);
    impl Lcg {
        fn f(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32) / ((1u64 << 24) as f32) * 2.0 - 1.0
        }
        fn quat(&mut self, spread: f32) -> Quat {
            let axis = Vec3::new(self.f(), self.f(), self.f()).normalize_or(Vec3::Y);
            quat_from_axis_angle(axis, self.f() * spread)
        }
    }

    /// A random model pose: root somewhere, turned, joints bent by up to `spread` radians.
    fn random_pose(skel: &Skeleton, rng: &mut Lcg, spread: f32) -> Vec<f32> {
        let mut p = vec![0.0; pose_size(skel.num_joints())];
        p[0..3].copy_from_slice(&[rng.f() * 3.0, 0.0, rng.f() * 3.0]);
        p[3..7].copy_from_slice(&yaw_quat(rng.f() * 3.0).to_array());
        p[7..10].copy_from_slice(&[rng.f() * 0.1, 0.9 + rng.f() * 0.05, rng.f() * 0.1]);
        for j in 0..skel.num_joints() {
            p[10 + 4 * j..14 + 4 * j].copy_from_slice(&rng.quat(spread).to_array());
        }
        p
    }

    /// World positions (metres) of a rig pose, by FK over the rig's rest offsets.
    fn rig_world(rig: &Rig, hips: usize, pose: &[f32]) -> Vec<Vec3> {
        let k = rig.num_bones();
        let (mut g, mut p) = (vec![Quat::IDENTITY; k], vec![Vec3::ZERO; k]);
        for &b in &rig.order {
            let l = Quat::from_slice(&pose[10 + 4 * b..]);
            let off = if b == hips {
                Vec3::from_slice(&pose[7..10])
            } else {
                rig.rest_off[b]
            };
            match rig.parent(b) {
                Some(q) => {
                    g[b] = g[q] * l;
                    p[b] = p[q] + g[q] * off;
                }
                None => {
                    g[b] = l;
                    p[b] = off;
                }
            }
        }
        let root = Quat::from_slice(&pose[3..7]);
        let rp = Vec3::from_slice(&pose[0..3]);
        p.iter().map(|x| rp + root * *x).collect()
    }

    /// The model skeleton as a rig in `conv`, `scale` times its size, each bone in a random
    /// rest frame, in the posture that `posture` (model local rotations) gives.
    fn disguised_rig(skel: &Skeleton, conv: Convention, scale: f32, posture: &[Quat]) -> Rig {
        let mut rng = Lcg(99);
        let n = skel.num_joints();
        let mut pg = vec![Quat::IDENTITY; n];
        skel.local_to_global(posture, &mut pg);
        let frames: Vec<Quat> = (0..n).map(|_| rng.quat(3.0)).collect();
        let rest_g: Vec<Quat> = (0..n).map(|j| pg[j] * frames[j]).collect();
        let mut rot = Vec::new();
        let mut off = Vec::new();
        for j in 0..n {
            let o = skel.offsets[j] / skel.model_per_metre * scale;
            let (r, p) = match skel.parent(j) {
                None => (rest_g[0], o),
                Some(q) => (
                    rest_g[q].inverse() * rest_g[j],
                    rest_g[q].inverse() * (pg[q] * o),
                ),
            };
            rot.push(conv.quat_to_engine(r).to_array());
            off.push(conv.pos_to_engine(p).to_array());
        }
        Rig::new(&skel.names, &skel.parents, &rot, &off, conv).unwrap()
    }

    fn max_world_error(skel: &Skeleton, map: &RetargetMap, seed: u64) -> f32 {
        let mut rng = Lcg(seed);
        let mut s = map.scratch();
        let mut rig_pose = vec![0.0; map.rig_pose_floats()];
        let n = skel.num_joints();
        let (mut gp, mut gr) = (vec![Vec3::ZERO; n], vec![Quat::IDENTITY; n]);
        let mut worst = 0.0f32;
        for _ in 0..20 {
            let pose = random_pose(skel, &mut rng, 1.2);
            map.to_rig(&pose, &mut rig_pose, &mut s).unwrap();
            pose_to_global(skel, &pose, &mut gp, &mut gr);
            let w = rig_world(map.rig(), map.rig_hips(), &rig_pose);
            for j in 0..n {
                let b = map.bone_of_joint(j).unwrap();
                let e = (w[b] / map.scale() - gp[j] / skel.model_per_metre).length();
                worst = worst.max(e);
            }
        }
        worst
    }

    #[test]
    fn own_skeleton_is_the_identity() {
        let skel = Skeleton::xsens23();
        let map = RetargetMap::new(&skel, Rig::from_skeleton(&skel), &Default::default()).unwrap();
        assert_eq!(map.matched_bones(), 23);
        assert!((map.scale() - 1.0).abs() < 1e-6);
        let mut rng = Lcg(3);
        let mut s = map.scratch();
        let pose = random_pose(&skel, &mut rng, 1.0);
        let mut rig = vec![0.0; pose.len()];
        let mut back = vec![0.0; pose.len()];
        map.to_rig(&pose, &mut rig, &mut s).unwrap();
        map.from_rig(&rig, &mut back, &mut s).unwrap();
        for i in 0..pose.len() {
            assert!(
                (rig[i] - pose[i]).abs() < 1e-5,
                "{i}: {} {}",
                rig[i],
                pose[i]
            );
            assert!((back[i] - pose[i]).abs() < 1e-5);
        }
    }

    #[test]
    fn other_rest_frames_and_scale_give_the_same_world_motion() {
        let skel = Skeleton::xsens23();
        let ident = vec![Quat::IDENTITY; 23];
        for conv in Convention::ALL {
            let rig = disguised_rig(&skel, conv, 1.3, &ident);
            let map = RetargetMap::new(&skel, rig, &Default::default()).unwrap();
            assert!((map.scale() - 1.3).abs() < 1e-4, "{}", map.scale());
            let e = max_world_error(&skel, &map, 5);
            assert!(e < 1e-3, "{conv:?}: {e} m");
        }
    }

    #[test]
    fn an_a_pose_rig_follows_the_model_bone_directions() {
        let skel = Skeleton::xsens23();
        let mut posture = vec![Quat::IDENTITY; 23];
        // upper arms 40° down (left arm along +X, right along -X), knees slightly bent
        posture[16] = Quat::from_rotation_z(-0.7);
        posture[20] = Quat::from_rotation_z(0.7);
        posture[2] = Quat::from_rotation_x(0.2);
        let rig = disguised_rig(&skel, Convention::Unity, 0.9, &posture);
        let map = RetargetMap::new(&skel, rig, &Default::default()).unwrap();
        let e = max_world_error(&skel, &map, 8);
        assert!(e < 1e-3, "{e} m");
        // and without the correction the arms would be 40° off: the test can fail
        let mut broken = map.clone();
        broken.corr = broken.rest_grot.clone();
        assert!(max_world_error(&skel, &broken, 8) > 0.05);
    }

    #[test]
    fn round_trip_through_a_rig() {
        let skel = Skeleton::xsens23();
        let rig = disguised_rig(&skel, Convention::Unreal, 100.0, &[Quat::IDENTITY; 23]);
        let map = RetargetMap::new(&skel, rig, &Default::default()).unwrap();
        let mut rng = Lcg(11);
        let mut s = map.scratch();
        let mut rp = vec![0.0; map.rig_pose_floats()];
        let mut back = vec![0.0; map.model_pose_floats()];
        for _ in 0..10 {
            let pose = random_pose(&skel, &mut rng, 1.5);
            map.to_rig(&pose, &mut rp, &mut s).unwrap();
            map.from_rig(&rp, &mut back, &mut s).unwrap();
            for i in 0..10 {
                assert!((back[i] - pose[i]).abs() < 1e-4, "{i}");
            }
            for j in 0..23 {
                let a = Quat::from_slice(&pose[10 + 4 * j..]);
                let b = Quat::from_slice(&back[10 + 4 * j..]);
                assert!(a.dot(b).abs() > 1.0 - 1e-5, "joint {j}");
            }
        }
    }

    /// A Mixamo-named rig: three spine bones for the model's four, fingers, a root bone above
    /// the hips.
    fn mixamo_rig() -> Rig {
        let bones: [(&str, i32, [f32; 3]); 26] = [
            ("Armature", -1, [0.0, 0.0, 0.0]),
            ("mixamorig:Hips", 0, [0.0, 1.0, 0.0]),
            ("mixamorig:Spine", 1, [0.0, 0.1, 0.0]),
            ("mixamorig:Spine1", 2, [0.0, 0.12, 0.0]),
            ("mixamorig:Spine2", 3, [0.0, 0.14, 0.0]),
            ("mixamorig:Neck", 4, [0.0, 0.15, 0.0]),
            ("mixamorig:Head", 5, [0.0, 0.1, 0.0]),
            ("mixamorig:LeftShoulder", 4, [0.05, 0.1, 0.0]),
            ("mixamorig:LeftArm", 7, [0.12, 0.0, 0.0]),
            ("mixamorig:LeftForeArm", 8, [0.27, 0.0, 0.0]),
            ("mixamorig:LeftHand", 9, [0.26, 0.0, 0.0]),
            ("mixamorig:LeftHandIndex1", 10, [0.08, 0.0, 0.0]),
            ("mixamorig:RightShoulder", 4, [-0.05, 0.1, 0.0]),
            ("mixamorig:RightArm", 12, [-0.12, 0.0, 0.0]),
            ("mixamorig:RightForeArm", 13, [-0.27, 0.0, 0.0]),
            ("mixamorig:RightHand", 14, [-0.26, 0.0, 0.0]),
            ("mixamorig:RightHandIndex1", 15, [-0.08, 0.0, 0.0]),
            ("mixamorig:LeftUpLeg", 1, [0.09, -0.05, 0.0]),
            ("mixamorig:LeftLeg", 17, [0.0, -0.45, 0.0]),
            ("mixamorig:LeftFoot", 18, [0.0, -0.42, 0.0]),
            ("mixamorig:LeftToeBase", 19, [0.0, -0.05, 0.14]),
            ("mixamorig:RightUpLeg", 1, [-0.09, -0.05, 0.0]),
            ("mixamorig:RightLeg", 21, [0.0, -0.45, 0.0]),
            ("mixamorig:RightFoot", 22, [0.0, -0.42, 0.0]),
            ("mixamorig:RightToeBase", 23, [0.0, -0.05, 0.14]),
            ("mixamorig:HeadTop_End", 6, [0.0, 0.2, 0.0]),
        ];
        let names: Vec<&str> = bones.iter().map(|b| b.0).collect();
        let parents: Vec<i32> = bones.iter().map(|b| b.1).collect();
        let off: Vec<[f32; 3]> = bones.iter().map(|b| b.2).collect();
        let rot = vec![[0.0, 0.0, 0.0, 1.0]; bones.len()];
        Rig::new(&names, &parents, &rot, &off, Convention::Native).unwrap()
    }

    #[test]
    fn names_match_across_families() {
        let skel = Skeleton::xsens23();
        let rig = mixamo_rig();
        assert_eq!(NameFamily::detect(rig.names()), Some(NameFamily::Mixamo));
        assert_eq!(NameFamily::detect(&skel.names), Some(NameFamily::Xsens));
        let map = RetargetMap::new(&skel, rig.clone(), &Default::default()).unwrap();
        let src = |bone: &str| {
            map.source_joint(rig.index(bone).unwrap())
                .map(|j| skel.names[j].as_str())
        };
        assert_eq!(src("mixamorig:Hips"), Some("Hips"));
        assert_eq!(src("mixamorig:LeftShoulder"), Some("LeftCollar"));
        assert_eq!(src("mixamorig:LeftArm"), Some("LeftShoulder"));
        assert_eq!(src("mixamorig:RightForeArm"), Some("RightElbow"));
        assert_eq!(src("mixamorig:LeftToeBase"), Some("LeftToe"));
        // three spine bones over Chest..Chest4: ends on ends
        assert_eq!(src("mixamorig:Spine"), Some("Chest"));
        assert_eq!(src("mixamorig:Spine2"), Some("Chest4"));
        assert!(matches!(src("mixamorig:Spine1"), Some("Chest2" | "Chest3")));
        assert_eq!(src("Armature"), None);
        assert_eq!(src("mixamorig:LeftHandIndex1"), None);
        assert_eq!(map.matched_bones(), 22);
        // unmatched bones keep their rest local rotation, whatever the model does
        let mut rng = Lcg(1);
        let pose = random_pose(&skel, &mut rng, 1.0);
        let mut rp = vec![0.0; map.rig_pose_floats()];
        map.to_rig(&pose, &mut rp, &mut map.scratch()).unwrap();
        for b in [0usize, 11, 16, 25] {
            let q = Quat::from_slice(&rp[10 + 4 * b..]);
            assert!(q.abs_diff_eq(Quat::IDENTITY, 1e-6), "bone {b}: {q}");
        }
        // UE and Unity names map to the same slots
        for (hips, arm) in [("pelvis", "upperarm_l"), ("Hips", "LeftUpperArm")] {
            let fam = if hips == "pelvis" {
                NameFamily::UeMannequin
            } else {
                NameFamily::UnityHumanoid
            };
            let names: Vec<&str> = fam.slot_names().to_vec();
            assert!(names.contains(&arm));
            let parents: Vec<i32> = (0..names.len() as i32).map(|i| i - 1).collect();
            let rot = vec![[0.0, 0.0, 0.0, 1.0]; names.len()];
            let off = vec![[0.0, 0.1, 0.0]; names.len()];
            let r = Rig::new(&names, &parents, &rot, &off, Convention::Native).unwrap();
            let m = RetargetMap::new(&skel, r.clone(), &Default::default()).unwrap();
            assert_eq!(m.source_joint(r.index(arm).unwrap()), Some(16));
            assert_eq!(m.source_joint(r.index(hips).unwrap()), Some(0));
        }
    }

    #[test]
    fn explicit_pairs_and_errors() {
        let skel = Skeleton::xsens23();
        let one = |names: &[&str], parents: &[i32]| {
            let rot = vec![[0.0, 0.0, 0.0, 1.0]; names.len()];
            let off = vec![[0.0, 1.0, 0.0]; names.len()];
            Rig::new(names, parents, &rot, &off, Convention::Native)
        };
        let rig = one(&["root", "pelvis_bone"], &[-1, 0]).unwrap();
        let e = RetargetMap::new(&skel, rig.clone(), &Default::default()).unwrap_err();
        assert!(e.to_string().contains("hips"), "{e}");
        let opts = RetargetOptions {
            pairs: vec![("Hips".into(), "pelvis_bone".into())],
            ..Default::default()
        };
        let m = RetargetMap::new(&skel, rig.clone(), &opts).unwrap();
        assert_eq!(m.rig_hips(), 1);
        assert!((m.scale() - 2.0 / 0.95).abs() < 1e-4);
        let bad = |pairs: Vec<(&str, &str)>, scale| RetargetOptions {
            pairs: pairs
                .into_iter()
                .map(|(a, b)| (a.into(), b.into()))
                .collect(),
            scale,
        };
        for o in [
            bad(vec![("Nope", "root")], None),
            bad(vec![("Hips", "nope")], None),
            bad(
                vec![("Hips", "pelvis_bone"), ("Chest", "pelvis_bone")],
                None,
            ),
            bad(vec![("Hips", "pelvis_bone"), ("Chest", "root")], None), // above the hips
            bad(vec![("Hips", "pelvis_bone")], Some(0.0)),
            bad(vec![("Hips", "pelvis_bone")], Some(f32::NAN)),
        ] {
            assert!(RetargetMap::new(&skel, rig.clone(), &o).is_err(), "{o:?}");
        }
        // hips at the root's height: no automatic scale
        let flat = Rig::new(
            &["Hips"],
            &[-1],
            &[[0.0, 0.0, 0.0, 1.0]],
            &[[0.0; 3]],
            Convention::Native,
        )
        .unwrap();
        assert!(RetargetMap::new(&skel, flat.clone(), &Default::default()).is_err());
        let o = bad(vec![], Some(1.0));
        assert!(RetargetMap::new(&skel, flat, &o).is_ok());
        // rig validation
        assert!(one(&[], &[]).is_err());
        assert!(one(&["a", "a"], &[-1, 0]).is_err());
        assert!(one(&["a", ""], &[-1, 0]).is_err());
        assert!(one(&["a", "b"], &[-1, 2]).is_err());
        assert!(one(&["a", "b"], &[-1, 1]).is_err());
        assert!(one(&["a", "b", "c"], &[-1, 2, 1]).is_err()); // a cycle
        assert!(one(&["a", "b"], &[1, -1]).is_ok()); // children may come first
        let nan = Rig::new(
            &["a"],
            &[-1],
            &[[0.0, 0.0, 0.0, f32::NAN]],
            &[[0.0; 3]],
            Convention::Native,
        );
        assert!(matches!(nan, Err(Error::NotFinite(_))));
        let long = Rig::new(
            &["a"],
            &[-1],
            &[[0.0, 0.0, 0.0, 2.0]],
            &[[0.0; 3]],
            Convention::Native,
        );
        assert!(matches!(long, Err(Error::InvalidArgument(_))));
        // sizes
        let m = RetargetMap::new(&skel, Rig::from_skeleton(&skel), &Default::default()).unwrap();
        let mut s = m.scratch();
        let mut out = vec![0.0; 10];
        assert!(m.to_rig(&[0.0; 102], &mut out, &mut s).is_err());
    }

    #[test]
    fn name_normalisation() {
        assert_eq!(normalize_name("mixamorig:LeftArm"), "leftarm");
        assert_eq!(normalize_name("mixamorig1:LeftArm"), "leftarm");
        assert_eq!(normalize_name("mixamorig_LeftArm"), "leftarm");
        assert_eq!(normalize_name("Armature|upperarm_l"), "upperarml");
        assert_eq!(normalize_name("Left Upper-Arm"), "leftupperarm");
    }
}
