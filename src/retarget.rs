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
//! **Rest-pose compensation**: the rig's rest pose is taken to be the model in a *reference
//! posture* P with global rotations `P_j` (root frame), its bones swung onto the rig's
//! directions. For a matched bone k of joint j, the rig's global rotation (in the root's frame)
//! is `G_j · C_k`, where `G_j` is the model joint's global rotation and
//! `C_k = P_j⁻¹ · A_k⁻¹ · R_k`, with `R_k` the bone's rest global rotation and `A_k` the swing
//! that turns the model's bone direction in P (joint j to the next matched joint down the
//! chain) onto the rig's rest one: the swing of its nearest matched ancestor, then the shortest
//! rotation for what remains, so a bone swings only by what differs from its parent (an arm
//! raised to a T-pose takes its forearm along). So when the model is in P, the rig is in its
//! rest pose but for those swings, roll included; and in any pose every bone points along the
//! model's. A bone with several matched children (hips, upper chest) has its remaining swing
//! fixed by all their directions at once: the rotation that best turns the model's directions
//! to them onto the rig's (least squares, exact when the rig's are the model's turned). Leaves
//! take the swing of their nearest matched ancestor (none for a hips bone without one).
//!
//! The reference ([`Reference`]) is the model's rest pose (all `P_j` identity: right for a rig
//! made from the model's own skeleton) or its upright pose ([`RetargetOptions::upright`], the
//! last frame of its `stand` start: right for a rig resting in a T- or A-pose). By default the
//! nearer of the two to the rig's rest pose is used. The roll matters because joint positions
//! can't show it but a skinned mesh does: the Bandai Namco skeleton's rest pose has every bone
//! along ±X (spine and left limbs +X, right limbs −X), so swinging its rest onto an upright
//! rig's leaves forearms and legs twisted by up to 180°.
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

/// The model posture that a rig's rest pose is taken to be in (module docs, "rest-pose
/// compensation"). It fixes each bone's roll about its own axis, which joint positions alone
/// cannot tell.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Reference {
    /// Whichever of the two below is nearer the rig's rest pose: the smaller mean angle between
    /// the model's and the rig's directions of the matched bones.
    #[default]
    Auto,
    /// [`RetargetOptions::upright`]: for rigs that rest standing in a T- or A-pose, as engines
    /// import humanoids.
    Upright,
    /// The model skeleton's rest pose (identity rotations): for rigs built from the model's own
    /// skeleton, such as its BVH imported into an engine.
    ModelRest,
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

    /// The family whose names most of `names` match (normalised), if at least 2 match (the
    /// first of equals in [`NameFamily::ALL`] order).
    pub fn detect<S: AsRef<str>>(names: &[S]) -> Option<NameFamily> {
        let norm: Vec<String> = names.iter().map(|n| normalize_name(n.as_ref())).collect();
        let mut best = None;
        let mut best_hits = 1;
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

/// Whether the model's directions in `dirs` (model, rig) are not all on one line, so that they
/// fix a whole rotation.
fn spans_a_plane(dirs: &[(Vec3, Vec3)]) -> bool {
    let first = dirs[0].0.normalize();
    dirs[1..]
        .iter()
        .any(|(dm, _)| first.cross(dm.normalize()).length() > 1e-3)
}

/// The rotation that best turns each model direction onto its rig direction (`dirs`: (model,
/// rig) pairs, compared as unit vectors): the least-squares rotation of Horn's quaternion
/// method, the dominant eigenvector of his 4×4 matrix (found by repeated squaring, in f64).
/// Exact when the rig's directions are the model's rotated; directions on one line leave the
/// turn about that line undetermined (callers check [`spans_a_plane`]).
fn best_rotation(dirs: &[(Vec3, Vec3)]) -> Quat {
    let mut s = glam::DMat3::ZERO;
    for (dm, dr) in dirs {
        let (m, r) = (dm.normalize().as_dvec3(), dr.normalize().as_dvec3());
        // s[a][b] = Σ m_a r_b (column b, row a)
        s += glam::DMat3::from_cols(m * r.x, m * r.y, m * r.z);
    }
    let e = |a: usize, b: usize| s.col(b)[a];
    let (xx, xy, xz) = (e(0, 0), e(0, 1), e(0, 2));
    let (yx, yy, yz) = (e(1, 0), e(1, 1), e(1, 2));
    let (zx, zy, zz) = (e(2, 0), e(2, 1), e(2, 2));
    // Horn's symmetric N over (w, x, y, z); its eigenvalues lie in [-n, n] for n unit pairs,
    // so N + n·I is positive semi-definite and its powers tend to the top eigenvector's.
    let n = glam::DMat4::from_cols_array_2d(&[
        [xx + yy + zz, yz - zy, zx - xz, xy - yx],
        [yz - zy, xx - yy - zz, xy + yx, zx + xz],
        [zx - xz, xy + yx, -xx + yy - zz, yz + zy],
        [xy - yx, zx + xz, yz + zy, -xx - yy + zz],
    ]);
    let mut p = n + glam::DMat4::IDENTITY * dirs.len() as f64;
    for _ in 0..48 {
        p = p * p;
        let top = (0..4)
            .map(|c| p.col(c).abs().max_element())
            .fold(0.0, f64::max);
        if top > 0.0 {
            p *= 1.0 / top;
        }
    }
    let v = (0..4)
        .map(|c| p.col(c))
        .max_by(|a, b| a.length_squared().total_cmp(&b.length_squared()))
        .unwrap()
        .normalize();
    quat_normalize(Quat::from_xyzw(
        v.y as f32, v.z as f32, v.w as f32, v.x as f32,
    ))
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
    /// The reference used (never `Auto`).
    reference: Reference,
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
        // Nearest matched rig descendants of each matched bone (through unmatched bones).
        let mut rig_children = vec![Vec::new(); k_n];
        for b in 0..k_n {
            if let Some(p) = rig.parent(b) {
                rig_children[p].push(b);
            }
        }
        let below: Vec<Vec<(usize, usize)>> = (0..k_n)
            .map(|b| {
                let mut found = Vec::new();
                if source[b].is_some() {
                    let mut stack = rig_children[b].clone();
                    while let Some(c) = stack.pop() {
                        match source[c] {
                            Some(jc) => found.push((c, jc)),
                            None => stack.extend_from_slice(&rig_children[c]),
                        }
                    }
                }
                found
            })
            .collect();
        // Candidate reference postures: global rotations and positions (metres) of the model.
        let posture = |rot: &dyn Fn(usize) -> Quat| {
            let mut g = vec![Quat::IDENTITY; j_n];
            let mut p = vec![Vec3::ZERO; j_n];
            g[0] = rot(0);
            p[0] = model.offsets[0] / model_per_metre;
            for j in 1..j_n {
                let q = model.parents[j] as usize;
                g[j] = quat_mul(g[q], rot(j));
                p[j] = p[q] + quat_apply(g[q], model.offsets[j] / model_per_metre);
            }
            (g, p)
        };
        // Rest directions to a matched bone's matched children: (model's in `mpos`, rig's).
        let dirs_of = |b: usize, mpos: &[Vec3]| -> Vec<(Vec3, Vec3)> {
            let Some(j) = source[b] else {
                return Vec::new();
            };
            below[b]
                .iter()
                .map(|&(c, jc)| (mpos[jc] - mpos[j], rest_gpos[c] - rest_gpos[b]))
                .filter(|(dm, dr)| dm.length() > 1e-6 && dr.length() > 1e-6)
                .collect()
        };
        let mean_angle = |mpos: &[Vec3]| {
            let (mut sum, mut n) = (0.0f64, 0usize);
            for b in 0..k_n {
                for (dm, dr) in dirs_of(b, mpos) {
                    let c = dm.normalize().dot(dr.normalize()).clamp(-1.0, 1.0);
                    sum += f64::from(c.acos());
                    n += 1;
                }
            }
            if n == 0 { 0.0 } else { sum / n as f64 }
        };
        let rest = posture(&|_| Quat::IDENTITY);
        let upright = match &opts.upright {
            None => None,
            Some(u) => {
                if u.len() != pose_size(j_n) {
                    return Err(Error::WrongSize(format!(
                        "retarget upright pose of {} floats, want {} (10 + 4 × {j_n} joints)",
                        u.len(),
                        pose_size(j_n)
                    )));
                }
                if let Some(i) = u.iter().position(|x| !x.is_finite()) {
                    return Err(Error::NotFinite(format!(
                        "retarget upright pose float {i} = {}",
                        u[i]
                    )));
                }
                let raw = |j: usize| Quat::from_slice(&u[10 + 4 * j..14 + 4 * j]);
                let q = |j: usize| quat_normalize(raw(j));
                if (0..j_n).any(|j| raw(j).length() < 1e-6) {
                    return Err(Error::InvalidArgument(
                        "retarget upright pose has a zero-length rotation".into(),
                    ));
                }
                Some(posture(&q))
            }
        };
        let reference = match (opts.reference, &upright) {
            (Reference::ModelRest, _) => Reference::ModelRest,
            (Reference::Upright, Some(_)) => Reference::Upright,
            (Reference::Upright, None) => {
                return Err(Error::InvalidArgument(
                    "retarget reference Upright needs the model's upright pose (its bundle has \
                     no start clip)"
                        .into(),
                ));
            }
            (Reference::Auto, None) => Reference::ModelRest,
            (Reference::Auto, Some((_, up))) => {
                if mean_angle(up) < mean_angle(&rest.1) {
                    Reference::Upright
                } else {
                    Reference::ModelRest
                }
            }
        };
        let (pg, mpos) = match (reference, upright) {
            (Reference::Upright, Some(up)) => up,
            _ => rest,
        };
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
            // The model's directions carried by the ancestor's swing first, so that a bone
            // swings only by what differs from its parent (an arm raised to a T-pose takes its
            // forearm along, which then only straightens).
            let dirs: Vec<(Vec3, Vec3)> = dirs_of(b, &mpos)
                .into_iter()
                .map(|(dm, dr)| (quat_apply(inherited, dm), dr))
                .collect();
            let swing = match dirs.as_slice() {
                [] => Quat::IDENTITY,
                [(dm, dr)] => quat_between(*dm, *dr),
                _ if spans_a_plane(&dirs) => best_rotation(&dirs),
                [(dm, dr), ..] => quat_between(*dm, *dr),
            };
            let a = quat_normalize(quat_mul(swing, inherited));
            align[b] = a;
            corr[b] = quat_normalize(quat_mul(quat_inv(quat_mul(a, pg[j])), rest_grot[b]));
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
            reference,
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    use crate::character::{Character, Start};
    use crate::features::{Layout, pose_to_global};
    use crate::geometry::{quat_from_axis_angle, yaw_quat};
    use crate::model::Model;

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
        let (_, p) = rig_frames(rig, hips, pose);
        let root = Quat::from_slice(&pose[3..7]);
        let rp = Vec3::from_slice(&pose[0..3]);
        p.iter().map(|x| rp + root * *x).collect()
    }

    /// Global rotations and positions of a rig pose's bones in the character root's frame.
    fn rig_frames(rig: &Rig, hips: usize, pose: &[f32]) -> (Vec<Quat>, Vec<Vec3>) {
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
        (g, p)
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
            for (j, g) in gp.iter().enumerate() {
                let b = map.bone_of_joint(j).unwrap();
                let e = (w[b] / map.scale() - *g / skel.model_per_metre).length();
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
            ..Default::default()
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

    /// The Bandai Namco skeleton of the shipped models (21 joints, two spine joints).
    fn bandai() -> Skeleton {
        let names = [
            "Hips",
            "Spine",
            "Chest",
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
        ];
        let parents = [
            -1, 0, 1, 2, 3, 2, 5, 6, 7, 2, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19,
        ];
        let off = [[0.0, 0.1, 0.0]; 21];
        Skeleton::new(&names, &parents, &off, 100.0, &[0], &[], &[], [13, 17]).unwrap()
    }

    #[test]
    fn the_shipped_skeleton_matches_mixamo_ue_and_unity_rigs() {
        let skel = bandai();
        assert_eq!(
            NameFamily::detect(&skel.names),
            Some(NameFamily::BandaiNamco)
        );
        let chain = |names: &[&str]| {
            let parents: Vec<i32> = (0..names.len() as i32).map(|i| i - 1).collect();
            let rot = vec![[0.0, 0.0, 0.0, 1.0]; names.len()];
            let off = vec![[0.0, 0.1, 0.0]; names.len()];
            Rig::new(names, &parents, &rot, &off, Convention::Native).unwrap()
        };
        // Spine chains of three (Mixamo, Unity) and five (UE5) bones over the model's two.
        for (names, want) in [
            (
                &[
                    "mixamorig:Hips",
                    "mixamorig:Spine",
                    "mixamorig:Spine1",
                    "mixamorig:Spine2",
                    "mixamorig:Neck",
                ][..],
                [Some(0), Some(1), None, Some(2), Some(3)].as_slice(),
            ),
            (
                &["Hips", "Spine", "Chest", "UpperChest", "Neck"][..],
                [Some(0), Some(1), None, Some(2), Some(3)].as_slice(),
            ),
            (
                &[
                    "pelvis", "spine_01", "spine_02", "spine_03", "spine_04", "spine_05", "neck_01",
                ][..],
                [Some(0), Some(1), None, None, None, Some(2), Some(3)].as_slice(),
            ),
        ] {
            let m = RetargetMap::new(&skel, chain(names), &Default::default()).unwrap();
            let got: Vec<Option<usize>> = (0..names.len()).map(|b| m.source_joint(b)).collect();
            assert_eq!(got, want, "{names:?}");
        }
        // limbs by slot
        let rig = chain(&[
            "mixamorig:Hips",
            "mixamorig:LeftShoulder",
            "mixamorig:LeftArm",
            "mixamorig:LeftForeArm",
        ]);
        let m = RetargetMap::new(&skel, rig, &Default::default()).unwrap();
        assert_eq!(
            (m.source_joint(1), m.source_joint(2), m.source_joint(3)),
            (Some(5), Some(6), Some(7))
        );
    }

    #[test]
    fn best_rotation_recovers_a_turn() {
        let turn = Quat::from_euler(glam::EulerRot::YXZ, 0.7, -1.2, 2.9);
        // Two legs and a spine (coplanar), and the same with a non-coplanar third direction.
        for dirs in [
            [
                Vec3::X,
                Vec3::new(-0.3, -0.9, 0.0),
                Vec3::new(-0.3, 0.9, 0.0),
            ],
            [
                Vec3::Y,
                Vec3::new(0.1, -0.2, 0.8),
                Vec3::new(-0.5, 0.0, -0.1),
            ],
        ] {
            let pairs: Vec<(Vec3, Vec3)> = dirs.iter().map(|&d| (d, turn * d * 1.7)).collect();
            assert!(spans_a_plane(&pairs));
            let q = best_rotation(&pairs);
            assert!(q.dot(turn).abs() > 1.0 - 1e-6, "{q} for {turn}");
        }
        // Not an exact match: the least-squares turn lies between the two it would need.
        let a = Quat::from_rotation_y(0.2);
        let b = Quat::from_rotation_y(-0.2);
        let pairs = [(Vec3::X, a * Vec3::X), (Vec3::Z, b * Vec3::Z)];
        assert!(best_rotation(&pairs).abs_diff_eq(Quat::IDENTITY, 1e-5));
        assert!(!spans_a_plane(&[
            (Vec3::X, Vec3::Y),
            (Vec3::X * 2.0, Vec3::Y)
        ]));
    }

    /// A test rig bone: name, parent, where it sits ([`posed_rig`]).
    type Bone = (&'static str, i32, Option<(usize, usize, f32)>);

    /// Rest global frames of a [`posed_rig`]'s bones.
    #[derive(Clone, Copy, PartialEq)]
    enum Frames {
        /// The identity, as Godot's and Unity's imported humanoids.
        Identity,
        /// Random.
        Random,
        /// A bone on joint j: the joint's frame in the rig's posture turned by a random `Q_k`,
        /// so the rig's bone frame is known to be the model joint's turned by `Q_k`; others
        /// random.
        Posture,
    }

    /// The shipped default model (models/default.rsmt).
    fn default_model() -> Arc<Model> {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.rsmt");
        Arc::new(Model::from_file(path).unwrap())
    }

    /// Model poses of the default model: its "stand" start clip's last pose and every 5th
    /// pose of its "walk" clip (recorded motion, the count of these is returned too), then
    /// every 4th frame of a generated transition from standing to the walk's last pose 1.5 m
    /// away.
    fn default_model_poses(model: &Arc<Model>) -> (Vec<Vec<f32>>, usize) {
        let mut ch = Character::new(Arc::clone(model), Start::Builtin("stand"), 5).unwrap();
        let n = ch.pose_floats();
        let mut poses = vec![ch.current_pose().to_vec()];
        let (_, walk) = model.bundle().start_clip("walk").unwrap();
        poses.extend(walk.chunks(n).step_by(5).map(<[f32]>::to_vec));
        let recorded = poses.len();
        let mut target = walk[walk.len() - n..].to_vec();
        let (start, end) = (Vec3::from_slice(&poses[0][0..3]), Vec3::from_slice(&target));
        let ahead = Vec3::new(1.0, 0.0, 1.1) - end + start;
        for (i, x) in ahead.to_array().iter().enumerate() {
            target[i] += if i == 1 { 0.0 } else { *x };
        }
        ch.set_target(&target, None, None, 1.2).unwrap();
        let mut out = vec![0.0; n];
        let mut frame = 0;
        while ch.is_in_transition() {
            ch.step(&mut out).unwrap();
            frame += 1;
            if frame % 4 == 0 {
                poses.push(out.clone());
            }
        }
        assert!(poses.len() > recorded + 5, "{} poses", poses.len());
        (poses, recorded)
    }

    /// A rig built on the model skeleton in `posture` (model local rotations, which should
    /// stand it upright): `bones` are (name, parent, where) with `where` `Some((a, b, t))` the
    /// point `t` of the way from joint a to joint b (a == b: the bone sits on that joint; else
    /// an unmatched bone: an extra spine bone, a finger) or `None` for the character root's
    /// origin (a root bone). Rest global frames per `frames`. `scale` rig lengths per model
    /// metre, axes and units of `conv`.
    fn posed_rig(
        skel: &Skeleton,
        posture: &[Quat],
        bones: &[Bone],
        frames: Frames,
        scale: f32,
        conv: Convention,
    ) -> Rig {
        let n = skel.num_joints();
        let mut pg = vec![Quat::IDENTITY; n];
        skel.local_to_global(posture, &mut pg);
        let mut pos = vec![Vec3::ZERO; n];
        pos[0] = skel.offsets[0] / skel.model_per_metre;
        for j in 1..n {
            let p = skel.parents[j] as usize;
            pos[j] = pos[p] + pg[p] * (skel.offsets[j] / skel.model_per_metre);
        }
        let mut rng = Lcg(7);
        let at: Vec<Vec3> = bones
            .iter()
            .map(|&(_, _, w)| w.map_or(Vec3::ZERO, |(a, b, t)| pos[a] + (pos[b] - pos[a]) * t))
            .map(|x| x * scale)
            .collect();
        let rest_g: Vec<Quat> = bones
            .iter()
            .map(|&(_, _, w)| match (frames, w) {
                (Frames::Identity, _) => Quat::IDENTITY,
                (Frames::Posture, Some((a, b, _))) if a == b => pg[a] * rng.quat(3.0),
                _ => rng.quat(3.0),
            })
            .collect();
        let (mut rot, mut off) = (Vec::new(), Vec::new());
        for (k, &(_, p, _)) in bones.iter().enumerate() {
            let (r, o) = if p < 0 {
                (rest_g[k], at[k])
            } else {
                let q = rest_g[p as usize].inverse();
                (q * rest_g[k], q * (at[k] - at[p as usize]))
            };
            rot.push(conv.quat_to_engine(r).to_array());
            off.push(conv.pos_to_engine(o).to_array());
        }
        let names: Vec<&str> = bones.iter().map(|b| b.0).collect();
        let parents: Vec<i32> = bones.iter().map(|b| b.1).collect();
        Rig::new(&names, &parents, &rot, &off, conv).unwrap()
    }

    /// The rig's world positions (divided by the map's scale) against the model's: the worst
    /// joint's distance over `poses`, metres; and the lowest "up" of the rig's hips over
    /// `poses[..upright]`: their rest up axis (+Y, the rig standing in its rest pose) turned
    /// by their rotation from rest, dotted with +Y.
    fn world_error_and_hips_up(
        skel: &Skeleton,
        map: &RetargetMap,
        poses: &[Vec<f32>],
        upright: usize,
    ) -> (f32, f32) {
        let n = skel.num_joints();
        let (mut gp, mut gr) = (vec![Vec3::ZERO; n], vec![Quat::IDENTITY; n]);
        let mut s = map.scratch();
        let mut rig_pose = vec![0.0; map.rig_pose_floats()];
        let (mut worst, mut lowest_up) = (0.0f32, 1.0f32);
        let hips = map.rig_hips();
        for (i, pose) in poses.iter().enumerate() {
            map.to_rig(pose, &mut rig_pose, &mut s).unwrap();
            pose_to_global(skel, pose, &mut gp, &mut gr);
            let w = rig_world(map.rig(), hips, &rig_pose);
            for (j, g) in gp.iter().enumerate() {
                let b = map.bone_of_joint(j).unwrap();
                let e = (w[b] / map.scale() - *g / skel.model_per_metre).length();
                worst = worst.max(e);
            }
            if i < upright {
                let mut g = Quat::from_slice(&rig_pose[3..7]);
                let mut chain = vec![hips];
                while let Some(p) = map.rig().parent(*chain.last().unwrap()) {
                    chain.push(p);
                }
                for &b in chain.iter().rev() {
                    g = g * Quat::from_slice(&rig_pose[10 + 4 * b..]);
                }
                let up = g * map.rest_grot[hips].inverse() * Vec3::Y;
                lowest_up = lowest_up.min(up.y);
            }
        }
        (worst, lowest_up)
    }

    /// The "stand" pose of the default model as a rig posture (local rotations), its upper
    /// arms lowered or raised by `arms` radians about the forward axis (an A-pose).
    fn standing_posture(model: &Model, skel: &Skeleton, arms: f32) -> Vec<Quat> {
        let n = skel.num_joints();
        let (_, stand) = model.bundle().start_clip("stand").unwrap();
        let last = &stand[stand.len() - pose_size(n)..];
        let mut local: Vec<Quat> = (0..n)
            .map(|j| Quat::from_slice(&last[10 + 4 * j..]).normalize())
            .collect();
        let mut g = vec![Quat::IDENTITY; n];
        skel.local_to_global(&local, &mut g);
        for (arm, angle) in [("UpperArm_L", arms), ("UpperArm_R", -arms)] {
            let j = skel.index(arm).unwrap();
            let p = skel.parents[j] as usize;
            local[j] = g[p].inverse() * Quat::from_rotation_z(angle) * g[j];
        }
        local
    }

    /// Bone list of a Godot/Unity-humanoid rig on the Bandai Namco skeleton: a Root bone, an
    /// UpperChest between Chest and Neck (the model's Chest drives it), index fingers.
    fn humanoid_bones(skel: &Skeleton) -> Vec<Bone> {
        let j = |n: &str| skel.index(n).unwrap();
        let on = |n: &str| Some((j(n), j(n), 0.0));
        vec![
            ("Root", -1, None),
            ("Hips", 0, on("Hips")),
            ("Spine", 1, on("Spine")),
            ("Chest", 2, Some((j("Spine"), j("Chest"), 0.5))),
            ("UpperChest", 3, on("Chest")),
            ("Neck", 4, on("Neck")),
            ("Head", 5, on("Head")),
            ("LeftShoulder", 4, on("Shoulder_L")),
            ("LeftUpperArm", 7, on("UpperArm_L")),
            ("LeftLowerArm", 8, on("LowerArm_L")),
            ("LeftHand", 9, on("Hand_L")),
            (
                "LeftIndexProximal",
                10,
                Some((j("LowerArm_L"), j("Hand_L"), 1.3)),
            ),
            ("RightShoulder", 4, on("Shoulder_R")),
            ("RightUpperArm", 12, on("UpperArm_R")),
            ("RightLowerArm", 13, on("LowerArm_R")),
            ("RightHand", 14, on("Hand_R")),
            (
                "RightIndexProximal",
                15,
                Some((j("LowerArm_R"), j("Hand_R"), 1.3)),
            ),
            ("LeftUpperLeg", 1, on("UpperLeg_L")),
            ("LeftLowerLeg", 17, on("LowerLeg_L")),
            ("LeftFoot", 18, on("Foot_L")),
            ("LeftToes", 19, on("Toes_L")),
            ("RightUpperLeg", 1, on("UpperLeg_R")),
            ("RightLowerLeg", 21, on("LowerLeg_R")),
            ("RightFoot", 22, on("Foot_R")),
            ("RightToes", 23, on("Toes_R")),
        ]
    }

    /// Bone list of a Mixamo rig on the Bandai Namco skeleton: an Armature root, Spine1
    /// between Spine and Spine2 (the model's Chest drives Spine2), end bones, index fingers.
    fn mixamo_bones(skel: &Skeleton) -> Vec<Bone> {
        let j = |n: &str| skel.index(n).unwrap();
        let on = |n: &str| Some((j(n), j(n), 0.0));
        let past = |a: &str, b: &str| Some((j(a), j(b), 1.4));
        vec![
            ("Armature", -1, None),
            ("mixamorig:Hips", 0, on("Hips")),
            ("mixamorig:Spine", 1, on("Spine")),
            ("mixamorig:Spine1", 2, Some((j("Spine"), j("Chest"), 0.4))),
            ("mixamorig:Spine2", 3, on("Chest")),
            ("mixamorig:Neck", 4, on("Neck")),
            ("mixamorig:Head", 5, on("Head")),
            ("mixamorig:HeadTop_End", 6, past("Neck", "Head")),
            ("mixamorig:LeftShoulder", 4, on("Shoulder_L")),
            ("mixamorig:LeftArm", 8, on("UpperArm_L")),
            ("mixamorig:LeftForeArm", 9, on("LowerArm_L")),
            ("mixamorig:LeftHand", 10, on("Hand_L")),
            ("mixamorig:LeftHandIndex1", 11, past("LowerArm_L", "Hand_L")),
            ("mixamorig:RightShoulder", 4, on("Shoulder_R")),
            ("mixamorig:RightArm", 13, on("UpperArm_R")),
            ("mixamorig:RightForeArm", 14, on("LowerArm_R")),
            ("mixamorig:RightHand", 15, on("Hand_R")),
            (
                "mixamorig:RightHandIndex1",
                16,
                past("LowerArm_R", "Hand_R"),
            ),
            ("mixamorig:LeftUpLeg", 1, on("UpperLeg_L")),
            ("mixamorig:LeftLeg", 18, on("LowerLeg_L")),
            ("mixamorig:LeftFoot", 19, on("Foot_L")),
            ("mixamorig:LeftToeBase", 20, on("Toes_L")),
            ("mixamorig:LeftToe_End", 21, past("Foot_L", "Toes_L")),
            ("mixamorig:RightUpLeg", 1, on("UpperLeg_R")),
            ("mixamorig:RightLeg", 23, on("LowerLeg_R")),
            ("mixamorig:RightFoot", 24, on("Foot_R")),
            ("mixamorig:RightToeBase", 25, on("Toes_R")),
            ("mixamorig:RightToe_End", 26, past("Foot_R", "Toes_R")),
        ]
    }

    /// The Bandai Namco skeleton of models/default.rsmt has identity rest rotations with its
    /// spine (and left leg) along +X; a Godot/Unity-humanoid rig in an A-pose with identity
    /// rest frames (Godot's demo rig) and a Mixamo rig in random rest frames, both upright,
    /// follow its world-space motion within 1 mm (recorded clips, a generated transition,
    /// random poses), their hips up in the recorded motion. (The generated transition's own
    /// hips pitch by up to 57°, so "up" is held to the recorded clips.)
    #[test]
    fn the_shipped_bandai_model_drives_upright_humanoid_and_mixamo_rigs() {
        let model = default_model();
        let skel = Layout::new(model.manifest()).unwrap().skel;
        assert_eq!(
            NameFamily::detect(&skel.names),
            Some(NameFamily::BandaiNamco)
        );
        assert!(skel.offsets[1].normalize().x > 0.99, "{}", skel.offsets[1]);
        let (mut all, upright) = default_model_poses(&model);
        let mut rng = Lcg(21);
        all.extend((0..10).map(|_| random_pose(&skel, &mut rng, 1.2)));
        let humanoid = posed_rig(
            &skel,
            &standing_posture(&model, &skel, 0.6),
            &humanoid_bones(&skel),
            Frames::Identity,
            0.9,
            Convention::Godot,
        );
        let mixamo = posed_rig(
            &skel,
            &standing_posture(&model, &skel, 0.0),
            &mixamo_bones(&skel),
            Frames::Random,
            1.1,
            Convention::Unreal,
        );
        let undriven_humanoid = ["Root", "Chest", "LeftIndexProximal", "RightIndexProximal"];
        let undriven_mixamo = ["Armature", "mixamorig:Spine1", "mixamorig:LeftToe_End"];
        for (what, rig, scale, undriven) in [
            ("humanoid", humanoid, 0.9, &undriven_humanoid[..]),
            ("mixamo", mixamo, 1.1, &undriven_mixamo[..]),
        ] {
            // The automatic scale (rest hip heights) is near the rig's size; the exact one
            // makes the comparison exact.
            let opts = RetargetOptions::for_bundle(model.bundle());
            let auto = RetargetMap::new(&skel, rig.clone(), &opts).unwrap();
            assert!(
                (auto.scale() / scale - 1.0).abs() < 0.1,
                "{what}: {}",
                auto.scale()
            );
            let opts = RetargetOptions {
                scale: Some(scale),
                ..opts
            };
            let map = RetargetMap::new(&skel, rig, &opts).unwrap();
            assert_eq!(map.matched_bones(), 21, "{what}");
            assert_eq!(map.reference(), Reference::Upright, "{what}");
            for b in undriven {
                assert_eq!(map.source_joint(map.rig().index(b).unwrap()), None, "{b}");
            }
            let (e, up) = world_error_and_hips_up(&skel, &map, &all, upright);
            assert!(e < 1e-3, "{what}: {e} m");
            assert!(up > 0.9, "{what}: hips up {up}");
            // Poses read back from the rig are the model's.
            let mut s = map.scratch();
            let mut rp = vec![0.0; map.rig_pose_floats()];
            let mut back = vec![0.0; map.model_pose_floats()];
            for pose in &all {
                map.to_rig(pose, &mut rp, &mut s).unwrap();
                map.from_rig(&rp, &mut back, &mut s).unwrap();
                for i in 0..10 {
                    assert!((back[i] - pose[i]).abs() < 1e-4, "{what}: float {i}");
                }
                for j in 0..skel.num_joints() {
                    let a = Quat::from_slice(&pose[10 + 4 * j..]).normalize();
                    let b = Quat::from_slice(&back[10 + 4 * j..]);
                    assert!(a.dot(b).abs() > 1.0 - 1e-5, "{what}: joint {j}");
                }
            }
            // The hips taking the rig's rest frame as the model's (no rest correction) turn
            // the body 90° about the forward axis: the test can fail.
            let mut broken = map.clone();
            let h = map.rig_hips();
            broken.corr[h] = broken.rest_grot[h];
            broken.corr_inv[h] = broken.rest_grot[h].inverse();
            let (e, up) = world_error_and_hips_up(&skel, &broken, &all, upright);
            assert!(e > 0.1 && up < 0.5, "{what}: {e} m, up {up}");
        }
    }

    /// Worst angle (degrees) over `poses` and the matched bones between each rig bone's global
    /// rotation (root frame) and `G_j · P_j⁻¹ · R_k`: the model joint's rotation carrying the
    /// rig bone's rest frame `R_k` as it sits on the joint in `posture` (`P_j`, the posture's
    /// global rotations). That is each bone's whole frame, roll about its own axis included.
    fn worst_frame_angle(
        skel: &Skeleton,
        map: &RetargetMap,
        posture: &[Quat],
        poses: &[Vec<f32>],
    ) -> f32 {
        let n = skel.num_joints();
        let mut pg = vec![Quat::IDENTITY; n];
        skel.local_to_global(posture, &mut pg);
        let (rest_r, _) = map.rig().rest_globals();
        let rig = map.rig();
        let mut s = map.scratch();
        let mut rp = vec![0.0; map.rig_pose_floats()];
        let mut mg = vec![Quat::IDENTITY; n];
        let mut worst = 0.0f32;
        for pose in poses {
            map.to_rig(pose, &mut rp, &mut s).unwrap();
            let local: Vec<Quat> = (0..n)
                .map(|j| Quat::from_slice(&pose[10 + 4 * j..]).normalize())
                .collect();
            skel.local_to_global(&local, &mut mg);
            let (rg, _) = rig_frames(rig, map.rig_hips(), &rp);
            for b in 0..rig.num_bones() {
                let Some(j) = map.source_joint(b) else {
                    continue;
                };
                let want = mg[j] * pg[j].inverse() * rest_r[b];
                let a = 2.0 * want.dot(rg[b]).abs().min(1.0).acos();
                worst = worst.max(a.to_degrees());
            }
        }
        worst
    }

    /// Bone frames, not only joint positions. A rig resting in the shipped model's upright
    /// pose, each bone in a random frame on its joint, gets exactly the model's bone frames in
    /// every pose (roll included). The same rig in an A-pose (upper arms raised 0.6 rad about
    /// the forward axis) is off by 12° in its arms: the map swings each arm the shortest way,
    /// which is not quite about the forward axis for an arm that hangs a little forward.
    /// Matched against the model's rest pose instead (Bandai Namco: every bone along ±X),
    /// bones roll by up to 180°: the test can fail. The model's own skeleton picks the rest
    /// pose by itself and stays the identity.
    #[test]
    fn rigs_resting_upright_get_the_models_bone_frames() {
        let model = default_model();
        let skel = Layout::new(model.manifest()).unwrap().skel;
        let (mut poses, _) = default_model_poses(&model);
        let mut rng = Lcg(31);
        poses.extend((0..10).map(|_| random_pose(&skel, &mut rng, 1.2)));
        let opts = RetargetOptions::for_bundle(model.bundle());
        let upright = opts.upright.as_ref().unwrap();
        let n = skel.num_joints();
        let stand: Vec<Quat> = (0..n)
            .map(|j| Quat::from_slice(&upright[10 + 4 * j..]).normalize())
            .collect();
        for (a, b) in stand.iter().zip(standing_posture(&model, &skel, 0.0)) {
            assert!(a.dot(b).abs() > 1.0 - 1e-6, "{a} {b}");
        }
        for (what, bones, conv) in [
            ("humanoid", humanoid_bones(&skel), Convention::Godot),
            ("mixamo", mixamo_bones(&skel), Convention::Unreal),
        ] {
            for (arms, bound) in [(0.0, 0.2), (0.6, 15.0)] {
                let posture = standing_posture(&model, &skel, arms);
                let rig = posed_rig(&skel, &posture, &bones, Frames::Posture, 1.2, conv);
                let map = RetargetMap::new(&skel, rig.clone(), &opts).unwrap();
                assert_eq!(map.reference(), Reference::Upright, "{what}");
                let worst = worst_frame_angle(&skel, &map, &posture, &poses);
                eprintln!("{what}, arms {arms}: worst bone frame {worst}°");
                assert!(worst < bound, "{what}, arms {arms}: a bone {worst}° off");
                let (e, _) = world_error_and_hips_up(&skel, &map, &poses, 0);
                assert!(e < 1e-3, "{what}: {e} m");
                let rest = RetargetOptions {
                    reference: Reference::ModelRest,
                    ..opts.clone()
                };
                let rest = RetargetMap::new(&skel, rig, &rest).unwrap();
                assert_eq!(rest.reference(), Reference::ModelRest);
                let worst = worst_frame_angle(&skel, &rest, &posture, &poses);
                eprintln!("{what}, arms {arms}, against the rest pose: {worst}°");
                assert!(worst > 90.0, "{what}, arms {arms}: {worst}°");
            }
        }
        let own = RetargetMap::new(&skel, Rig::from_skeleton(&skel), &opts).unwrap();
        assert_eq!(own.reference(), Reference::ModelRest);
        let ident = vec![Quat::IDENTITY; n];
        assert!(worst_frame_angle(&skel, &own, &ident, &poses) < 0.2);
        // Upright asked of a rig made from the model's skeleton twists it (positions still hold).
        let forced = RetargetOptions {
            reference: Reference::Upright,
            ..opts.clone()
        };
        let forced = RetargetMap::new(&skel, Rig::from_skeleton(&skel), &forced).unwrap();
        assert!(worst_frame_angle(&skel, &forced, &ident, &poses) > 30.0);
        assert!(world_error_and_hips_up(&skel, &forced, &poses, 0).0 < 1e-3);
    }

    #[test]
    fn upright_pose_errors() {
        let skel = Skeleton::xsens23();
        let rig = Rig::from_skeleton(&skel);
        let need = RetargetOptions {
            reference: Reference::Upright,
            ..Default::default()
        };
        let e = RetargetMap::new(&skel, rig.clone(), &need).unwrap_err();
        assert!(e.to_string().contains("upright"), "{e}");
        let mut pose = vec![0.0; pose_size(23)];
        for j in 0..23 {
            pose[13 + 4 * j] = 1.0;
        }
        let with = |p: &[f32]| RetargetOptions {
            upright: Some(p.to_vec()),
            ..Default::default()
        };
        let m = RetargetMap::new(&skel, rig.clone(), &with(&pose)).unwrap();
        // The identity upright pose is the rest pose: nothing to choose between.
        assert_eq!(m.reference(), Reference::ModelRest);
        assert!(matches!(
            RetargetMap::new(&skel, rig.clone(), &with(&pose[1..])),
            Err(Error::WrongSize(_))
        ));
        let mut bad = pose.clone();
        bad[20] = f32::NAN;
        assert!(matches!(
            RetargetMap::new(&skel, rig.clone(), &with(&bad)),
            Err(Error::NotFinite(_))
        ));
        let mut zero = pose.clone();
        zero[10..14].fill(0.0);
        assert!(matches!(
            RetargetMap::new(&skel, rig, &with(&zero)),
            Err(Error::InvalidArgument(_))
        ));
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
