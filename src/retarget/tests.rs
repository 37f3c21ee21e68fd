//! The retarget map end to end: identity on the model's own skeleton, rigs in other rest frames,
//! conventions and sizes, name families, explicit pairs and errors, and the shipped model driving
//! upright humanoid and Mixamo rigs.

use std::sync::Arc;

use glam::{Quat, Vec3};

use super::*;
use crate::character::{Character, Start};
use crate::convention::{Convention, pose_size};
use crate::error::Error;
use crate::features::{Layout, pose_to_global};
use crate::geometry::{quat_from_axis_angle, yaw_quat};
use crate::model::Model;
use crate::skeleton::Skeleton;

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
