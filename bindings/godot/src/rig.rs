//! Between the runtime's poses and a `Skeleton3D` (engine-free; `RsmtCharacter` is the Godot
//! face of it).
//!
//! - [`SkeletonDesc`]: the bones as `Skeleton3D` reports them (names, parents, rest
//!   transforms), turned into the core's [`Rig`] and [`RetargetMap`]: the bone-name matching
//!   (Mixamo, UE Mannequin, Unity Humanoid / Godot `SkeletonProfileHumanoid` names, ...) and the
//!   rest-pose compensation live in the core, shared with every other engine binding.
//! - [`pose_io`]: the core's conversion between model poses and the skeleton's rig poses, the
//!   one C callers' characters use.
//! - [`bone_poses`]: a rig pose (what [`PoseIo::from_model`] writes) to the local bone poses
//!   `Skeleton3D::set_bone_pose_rotation/position` take.
//! - [`Placement`]: where the model's space lies in the scene, to turn a target given as a
//!   global `Transform3D` into a model pose, and to carry a node along with the root motion.
//!
//! Godot's axes are the native convention's (right-handed, +Y up, +Z the character's front),
//! and its unit is the metre; rig poses are in rig lengths (the model's metres times the map's
//! scale).

use std::sync::Arc;

use glam::{Affine3A, Quat, Vec3};
use rsmt::convention::Convention;
use rsmt::error::{Error, Result};
use rsmt::features::{global_to_pose, pose_to_global};
use rsmt::model::Model;
use rsmt::pose_io::PoseIo;
use rsmt::retarget::{Reference, RetargetMap, RetargetOptions, Rig};
use rsmt::skeleton::Skeleton;

/// A `Skeleton3D`'s bones: `get_bone_name`, `get_bone_parent` and `get_bone_rest` per bone.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SkeletonDesc {
    pub names: Vec<String>,
    /// The parent bone, or -1 for a bone whose parent is the `Skeleton3D` node itself.
    pub parents: Vec<i32>,
    /// Rest local position, metres, in the parent bone's frame (a root bone's in the skeleton's).
    pub rest_positions: Vec<Vec3>,
    /// Rest local rotation (the rest basis without its scale).
    pub rest_rotations: Vec<Quat>,
}

impl SkeletonDesc {
    /// The core's rig of these bones (validated there: unique names, no cycles, unit rotations).
    pub fn rig(&self) -> Result<Rig> {
        let rot: Vec<[f32; 4]> = self.rest_rotations.iter().map(|q| q.to_array()).collect();
        let off: Vec<[f32; 3]> = self.rest_positions.iter().map(|p| p.to_array()).collect();
        Rig::new(&self.names, &self.parents, &rot, &off, Convention::Godot)
    }

    /// Matches the bones to the model's skeleton. `pairs` are explicit `(model joint, bone)`
    /// names, matched before the automatic matching; `scale` is rig lengths per model metre,
    /// `None` for the rest hip height ratio; `reference` the model posture the rest pose is
    /// matched against (by default the nearer of its upright pose and its skeleton's rest).
    pub fn retarget_map(
        &self,
        model: &Model,
        pairs: Vec<(String, String)>,
        scale: Option<f32>,
        reference: Reference,
    ) -> Result<RetargetMap> {
        let opts = RetargetOptions {
            scale,
            pairs,
            reference,
            ..RetargetOptions::for_bundle(model.bundle())
        };
        RetargetMap::new(model.skeleton(), self.rig()?, &opts)
    }
}

/// The conversion between model poses and the rig poses of `map`'s skeleton (Godot's
/// convention, rig lengths).
pub fn pose_io(map: &Arc<RetargetMap>) -> PoseIo {
    PoseIo::new(Convention::Godot, Some(Arc::clone(map)))
}

/// Where the root's motion goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RootMode {
    /// Into the bones: the root bones carry the character's root, so the skeleton walks away
    /// from its node (the node stays put).
    #[default]
    InBones,
    /// Out of the bones: they are posed relative to the character's root, and a node (the
    /// character body) is moved by the root's motion instead.
    OnNode,
}

/// One bone's new local pose. `position` is set for the hips and for root bones only; other
/// bones keep the position they have (their rest, or what an animation put there).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BonePose {
    pub bone: usize,
    pub position: Option<Vec3>,
    pub rotation: Quat,
}

/// The local bone poses of `rig_pose` (`10 + 4·K` floats, [`PoseIo::from_model`]'s layout)
/// for the bones of `skel`, one per bone in bone order, into `out` (cleared first).
pub fn bone_poses(
    skel: &SkeletonDesc,
    hips: usize,
    rig_pose: &[f32],
    mode: RootMode,
    out: &mut Vec<BonePose>,
) -> Result<()> {
    let k_n = skel.names.len();
    if rig_pose.len() != 10 + 4 * k_n || hips >= k_n {
        return Err(Error::WrongSize(format!(
            "rig pose of {} floats for {k_n} bones (want {}), hips bone {hips}",
            rig_pose.len(),
            10 + 4 * k_n
        )));
    }
    let root_pos = Vec3::from_slice(&rig_pose[0..3]);
    let root_rot = Quat::from_slice(&rig_pose[3..7]).normalize();
    out.clear();
    for k in 0..k_n {
        let mut rotation = Quat::from_slice(&rig_pose[10 + 4 * k..14 + 4 * k]).normalize();
        let is_root = skel.parents[k] < 0;
        let mut position = if k == hips {
            Some(Vec3::from_slice(&rig_pose[7..10]))
        } else if is_root {
            Some(skel.rest_positions[k])
        } else {
            None
        };
        if is_root && mode == RootMode::InBones {
            rotation = root_rot * rotation;
            position = position.map(|p| root_rot * p + root_pos);
        }
        out.push(BonePose {
            bone: k,
            position,
            rotation,
        });
    }
    Ok(())
}

/// The inverse of [`bone_poses`]: the model pose (model space, native, metres) of a skeleton's
/// local bone poses `local` (position, rotation per bone, as `get_bone_pose_position/rotation`
/// give them, for instance an animation's). `root` is the shown root (model space), needed
/// for [`RootMode::OnNode`], where the bones are relative to it. The root of the result is
/// derived from the body as the runtime does for every pose (the hips on the ground, the
/// facing joints' yaw), so it need not come from the bones. `io` is the skeleton's
/// [`pose_io`]; `rig_pose` is scratch of [`RetargetMap::rig_pose_floats`] floats.
#[allow(clippy::too_many_arguments)]
pub fn model_pose_from_bones(
    io: &mut PoseIo,
    skel: &SkeletonDesc,
    model: &Skeleton,
    local: &[(Vec3, Quat)],
    mode: RootMode,
    root: (Vec3, Quat),
    rig_pose: &mut [f32],
    out: &mut [f32],
) -> Result<()> {
    let map = io
        .map()
        .ok_or_else(|| Error::InvalidArgument("bone poses need a retarget map".into()))?;
    let (s, hips, rig_floats) = (map.scale(), map.rig_hips(), map.rig_pose_floats());
    let k_n = skel.names.len();
    if local.len() != k_n || rig_pose.len() != rig_floats {
        return Err(Error::WrongSize(format!(
            "{} bone poses for {k_n} bones, rig pose of {} floats",
            local.len(),
            rig_pose.len()
        )));
    }
    let mut top = hips;
    while skel.parents[top] >= 0 {
        top = skel.parents[top] as usize;
    }
    for (k, (_, q)) in local.iter().enumerate() {
        rig_pose[10 + 4 * k..14 + 4 * k].copy_from_slice(&q.normalize().to_array());
    }
    // The character root the bones hang from (rig lengths). The hips' top bone carries it
    // when it is not the hips (a `Root` bone keeps its rest under it); otherwise the hips
    // pose is taken relative to the identity and the root is derived below.
    let bone = |k: usize| Affine3A::from_rotation_translation(local[k].1, local[k].0);
    let rest = |k: usize| {
        Affine3A::from_rotation_translation(skel.rest_rotations[k], skel.rest_positions[k])
    };
    let mut x = match mode {
        RootMode::InBones => Affine3A::IDENTITY,
        RootMode::OnNode => root_affine(root, s),
    };
    if top != hips {
        x = x * bone(top) * rest(top).inverse();
        rig_pose[10 + 4 * top..14 + 4 * top].copy_from_slice(&skel.rest_rotations[top].to_array());
    }
    let (_, xr, xt) = x.to_scale_rotation_translation();
    rig_pose[0..3].copy_from_slice(&xt.to_array());
    rig_pose[3..7].copy_from_slice(&xr.to_array());
    rig_pose[7..10].copy_from_slice(&local[hips].0.to_array());
    io.to_model(rig_pose, out)?;
    // Re-derive the root from the body.
    let j = model.num_joints();
    let (mut gp, mut gr) = (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]);
    pose_to_global(model, out, &mut gp, &mut gr);
    global_to_pose(model, &gp, &gr, out);
    Ok(())
}

/// The model's space in the scene: `to_global` maps a point of model space (native axes,
/// model metres) to Godot's global space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    pub to_global: Affine3A,
}

fn root_affine(root: (Vec3, Quat), scale: f32) -> Affine3A {
    Affine3A::from_rotation_translation(root.1, root.0 * scale)
}

impl Placement {
    /// `skeleton_global`: the `Skeleton3D`'s global transform; `scale`: the map's rig lengths
    /// per model metre; `root`: the root (position, rotation) of the pose shown, model space.
    pub fn new(mode: RootMode, skeleton_global: Affine3A, scale: f32, root: (Vec3, Quat)) -> Self {
        let s = Affine3A::from_scale(Vec3::splat(scale));
        let to_global = match mode {
            // Root bones carry the root: the skeleton's space is model space, scaled.
            RootMode::InBones => skeleton_global * s,
            // Bones are posed relative to the root, which sits at the skeleton's origin.
            RootMode::OnNode => skeleton_global * root_affine(root, scale).inverse() * s,
        };
        Placement { to_global }
    }

    /// A target root in model space from a global position and facing: the facing is
    /// projected onto the ground plane (model roots turn about +Y only). Errors when the
    /// facing has no horizontal part, or anything is not finite.
    pub fn root_from_global(&self, position: Vec3, facing: Vec3) -> Result<(Vec3, Quat)> {
        let inv = self.to_global.inverse();
        let p = inv.transform_point3(position);
        let f = inv.transform_vector3(facing);
        let flat = Vec3::new(f.x, 0.0, f.z);
        if !(p.is_finite() && flat.is_finite()) || flat.length() < 1e-6 * f.length().max(1e-30) {
            return Err(Error::InvalidArgument(format!(
                "target at {position} facing {facing}: the facing must be finite and not vertical"
            )));
        }
        let yaw = flat.x.atan2(flat.z);
        Ok((p, Quat::from_rotation_y(yaw)))
    }

    /// A global velocity (m/s) in model space (model metres per second).
    pub fn velocity_from_global(&self, v: Vec3) -> Vec3 {
        self.to_global.inverse().transform_vector3(v)
    }

    /// A global position of model space.
    pub fn to_global_point(&self, p: Vec3) -> Vec3 {
        self.to_global.transform_point3(p)
    }
}

/// `pose` with its root moved to `root` (model space); the body (hips offset from the root and
/// every joint rotation) is the root's, so it moves along.
pub fn with_root(pose: &[f32], root: (Vec3, Quat), out: &mut [f32]) {
    out.copy_from_slice(pose);
    out[0..3].copy_from_slice(&root.0.to_array());
    out[3..7].copy_from_slice(&root.1.to_array());
}

/// Moves and turns a pose history (`k × pose_floats` floats, oldest first) about +Y so that
/// its newest root is at the origin facing +Z; the motion within it is unchanged.
pub fn rebase_history(poses: &mut [f32], pose_floats: usize) {
    let Some(newest) = poses.len().checked_sub(pose_floats) else {
        return;
    };
    let q = Quat::from_slice(&poses[newest + 3..newest + 7]).normalize();
    let f = q * Vec3::Z;
    let turn = Quat::from_rotation_y(-f.x.atan2(f.z));
    let at = Vec3::from_slice(&poses[newest..newest + 3]);
    let shift = Vec3::new(at.x, 0.0, at.z);
    for p in poses.chunks_exact_mut(pose_floats) {
        let pos = turn * (Vec3::from_slice(&p[0..3]) - shift);
        let rot = (turn * Quat::from_slice(&p[3..7])).normalize();
        p[0..3].copy_from_slice(&pos.to_array());
        p[3..7].copy_from_slice(&rot.to_array());
    }
}

/// For [`RootMode::OnNode`]: the global transform that keeps model space where it is in the
/// scene when the root moves from `old` to `new` (model space), for a node whose global
/// transform is `node_global` with the skeleton at `skeleton_global` somewhere below it.
pub fn carried_node(
    node_global: Affine3A,
    skeleton_global: Affine3A,
    old: (Vec3, Quat),
    new: (Vec3, Quat),
    scale: f32,
) -> Affine3A {
    // The skeleton relative to the node stays fixed: node' · o = skeleton'.
    let o = node_global.inverse() * skeleton_global;
    let delta = root_affine(old, scale).inverse() * root_affine(new, scale);
    node_global * o * delta * o.inverse()
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::test_support::{godot_fk, tiny};

    use rsmt::character::{Character, Start};
    use rsmt::model::Model;

    /// Global joint positions of a model pose (native, metres), rest rotations identity.
    fn model_fk(model: &Model, pose: &[f32]) -> Vec<Vec3> {
        let s = &model.manifest().skeleton;
        let (root_p, root_q) = (Vec3::from_slice(&pose[0..3]), Quat::from_slice(&pose[3..7]));
        let mut gp = Vec::new();
        let mut gq: Vec<Quat> = Vec::new();
        for j in 0..s.joints.len() {
            let q = Quat::from_slice(&pose[10 + 4 * j..]).normalize();
            if j == 0 {
                gp.push(root_p + root_q * Vec3::from_slice(&pose[7..10]));
                gq.push(root_q * q);
            } else {
                let p = s.parents[j] as usize;
                gp.push(gp[p] + gq[p] * Vec3::from(s.offsets[j]));
                gq.push(gq[p] * q);
            }
        }
        gp
    }

    /// The model's skeleton as a Godot rig would store it: every bone with its own rest
    /// rotation (so children's rest offsets are expressed in those frames) and `scale` times
    /// the size. The names stay the model's (name matching is the core's, tested there).
    fn rotated_rig(model: &Model, scale: f32) -> SkeletonDesc {
        let s = &model.manifest().skeleton;
        let n = s.joints.len();
        let mut rest_rotations = Vec::new();
        let mut global = Vec::new();
        let mut rest_positions = Vec::new();
        for j in 0..n {
            let a = j as f32;
            let g = Quat::from_euler(glam::EulerRot::YXZ, 0.7 * a, -0.4 + 0.3 * a, 1.1 - 0.2 * a);
            let (local, off) = if j == 0 {
                (g, Vec3::from(s.offsets[0]) * scale)
            } else {
                let p: Quat = global[s.parents[j] as usize];
                (
                    p.inverse() * g,
                    p.inverse() * (Vec3::from(s.offsets[j]) * scale),
                )
            };
            global.push(g);
            rest_rotations.push(local);
            rest_positions.push(off);
        }
        SkeletonDesc {
            names: s.joints.clone(),
            parents: s.parents.clone(),
            rest_positions,
            rest_rotations,
        }
    }

    /// A rig with other rest frames and 1.7 times the size, posed through the retarget map and
    /// `bone_poses`, puts every joint where the model's own skeleton puts it (scaled), within
    /// 1 mm, over a transition, in both root modes.
    #[test]
    fn rotated_scaled_rig_follows_the_model_within_a_millimetre() {
        let model = tiny();
        let scale = 1.7;
        let skel = rotated_rig(&model, scale);
        let map = Arc::new(
            skel.retarget_map(&model, Vec::new(), Some(scale), Reference::Auto)
                .unwrap(),
        );
        assert_eq!(map.matched_bones(), skel.names.len());
        let hips = map.rig_hips();
        let mut io = pose_io(&map);
        let mut ch = Character::new(Arc::clone(&model), Start::Builtin("walk"), 3).unwrap();
        let mut target = ch.current_pose().to_vec();
        target[2] += 1.5;
        ch.set_target(&target, None, None, 1.0).unwrap();
        let mut pose = vec![0.0; ch.pose_floats()];
        let mut rig_pose = vec![0.0; map.rig_pose_floats()];
        let mut poses = Vec::new();
        let mut worst = 0.0f32;
        for _ in 0..35 {
            ch.step(&mut pose).unwrap();
            io.from_model(&pose, &mut rig_pose).unwrap();
            let want: Vec<Vec3> = model_fk(&model, &pose).iter().map(|p| *p * scale).collect();
            bone_poses(&skel, hips, &rig_pose, RootMode::InBones, &mut poses).unwrap();
            for (a, b) in godot_fk(&skel, &poses).iter().zip(&want) {
                worst = worst.max(a.distance(*b));
            }
            // On a node: skeleton space is relative to the root; the placement maps it back.
            bone_poses(&skel, hips, &rig_pose, RootMode::OnNode, &mut poses).unwrap();
            let root = (Vec3::from_slice(&pose[0..3]), Quat::from_slice(&pose[3..7]));
            let place = Placement::new(RootMode::OnNode, Affine3A::IDENTITY, scale, root);
            let to_scene = Affine3A::from_rotation_translation(root.1, root.0 * scale);
            for (a, b) in godot_fk(&skel, &poses).iter().zip(&want) {
                worst = worst.max(to_scene.transform_point3(*a).distance(*b));
            }
            // The placement maps model space onto skeleton space (here the scene's).
            let hips_model = model_fk(&model, &pose)[0];
            let hips_skel = godot_fk(&skel, &poses)[0];
            worst = worst.max(place.to_global_point(hips_model).distance(hips_skel));
        }
        assert!(worst <= 1e-3, "a joint is {worst} m off");
    }

    /// Bone poses read back from a skeleton give the model pose that made them: posing the
    /// rig again from it lands every bone within 1 mm, for a rig with other rest frames and
    /// size and for the demo rig (a `Root` bone above the hips), in both root modes.
    #[test]
    fn bones_read_back_give_the_same_pose() {
        let model = tiny();
        let model_skel = model.skeleton();
        let demo = crate::sample_files::demo_skeleton();
        for (skel, scale) in [(rotated_rig(&model, 1.7), Some(1.7)), (demo, None)] {
            let map = Arc::new(
                skel.retarget_map(&model, Vec::new(), scale, Reference::Auto)
                    .unwrap(),
            );
            let mut io = pose_io(&map);
            let mut ch = Character::new(Arc::clone(&model), Start::Builtin("walk"), 5).unwrap();
            let mut target = ch.current_pose().to_vec();
            target[0] += 1.0;
            ch.set_target(&target, None, None, 1.0).unwrap();
            let n = ch.pose_floats();
            let (mut pose, mut back) = (vec![0.0; n], vec![0.0; n]);
            let mut rig_pose = vec![0.0; map.rig_pose_floats()];
            let (mut poses, mut again) = (Vec::new(), Vec::new());
            let mut worst = 0.0f32;
            for _ in 0..20 {
                ch.step(&mut pose).unwrap();
                let root = (Vec3::from_slice(&pose[0..3]), Quat::from_slice(&pose[3..7]));
                for mode in [RootMode::InBones, RootMode::OnNode] {
                    io.from_model(&pose, &mut rig_pose).unwrap();
                    bone_poses(&skel, map.rig_hips(), &rig_pose, mode, &mut poses).unwrap();
                    let local: Vec<(Vec3, Quat)> = poses
                        .iter()
                        .map(|b| {
                            (
                                b.position.unwrap_or(skel.rest_positions[b.bone]),
                                b.rotation,
                            )
                        })
                        .collect();
                    model_pose_from_bones(
                        &mut io,
                        &skel,
                        model_skel,
                        &local,
                        mode,
                        root,
                        &mut rig_pose,
                        &mut back,
                    )
                    .unwrap();
                    let back_root = (Vec3::from_slice(&back[0..3]), Quat::from_slice(&back[3..7]));
                    io.from_model(&back, &mut rig_pose).unwrap();
                    bone_poses(&skel, map.rig_hips(), &rig_pose, mode, &mut again).unwrap();
                    let (a, b) = (godot_fk(&skel, &poses), godot_fk(&skel, &again));
                    // On a node the bones are relative to each pose's own root.
                    let s = map.scale();
                    let (ra, rb) = match mode {
                        RootMode::InBones => (Affine3A::IDENTITY, Affine3A::IDENTITY),
                        RootMode::OnNode => (root_affine(root, s), root_affine(back_root, s)),
                    };
                    for (p, q) in a.iter().zip(&b) {
                        let d = ra.transform_point3(*p).distance(rb.transform_point3(*q));
                        worst = worst.max(d);
                    }
                }
            }
            assert!(
                worst <= 1e-3,
                "a bone is {worst} m off after the round trip"
            );
        }
    }

    #[test]
    fn targets_from_global_transforms() {
        let skel_global = Affine3A::from_rotation_translation(
            Quat::from_rotation_y(0.5),
            Vec3::new(3.0, 0.2, -1.0),
        );
        let place = Placement::new(
            RootMode::InBones,
            skel_global,
            2.0,
            (Vec3::ZERO, Quat::IDENTITY),
        );
        let goal = Vec3::new(5.0, 0.2, 1.0);
        let (p, q) = place
            .root_from_global(goal, Vec3::new(1.0, 0.3, 0.0))
            .unwrap();
        assert!(place.to_global_point(p).distance(goal) < 1e-5);
        // The facing, carried back to the scene, points along global +X (flattened).
        let f = place.to_global.transform_vector3(q * Vec3::Z).normalize();
        assert!(f.distance(Vec3::X) < 1e-5, "{f}");
        // Model space is the skeleton's, halved: 2 m in the scene is 1 model metre.
        let v = place.velocity_from_global(Vec3::new(0.0, 0.0, 2.0));
        assert!((v.length() - 1.0).abs() < 1e-5, "{v}");
        let err = place
            .root_from_global(goal, Vec3::Y)
            .unwrap_err()
            .to_string();
        assert!(err.contains("not vertical"), "{err}");
        assert!(place.root_from_global(Vec3::NAN, Vec3::Z).is_err());
    }

    /// Carrying the node by the root's motion keeps model space fixed in the scene.
    #[test]
    fn carried_node_keeps_model_space_in_place() {
        let node = Affine3A::from_rotation_translation(
            Quat::from_rotation_y(-1.2),
            Vec3::new(1.0, 0.0, 4.0),
        );
        let skel = node
            * Affine3A::from_rotation_translation(
                Quat::from_rotation_y(0.3),
                Vec3::new(0.0, 0.1, 0.2),
            );
        let scale = 0.8;
        let old = (Vec3::new(0.5, 0.0, 1.0), Quat::from_rotation_y(0.2));
        let new = (Vec3::new(0.7, 0.0, 1.3), Quat::from_rotation_y(0.45));
        let before = Placement::new(RootMode::OnNode, skel, scale, old);
        let node2 = carried_node(node, skel, old, new, scale);
        let skel2 = node2 * (node.inverse() * skel);
        let after = Placement::new(RootMode::OnNode, skel2, scale, new);
        for p in [
            Vec3::ZERO,
            Vec3::new(1.0, 2.0, 3.0),
            Vec3::new(-4.0, 0.5, 0.0),
        ] {
            let (a, b) = (before.to_global_point(p), after.to_global_point(p));
            assert!(a.distance(b) < 1e-5, "{p}: {a} vs {b}");
        }
    }

    #[test]
    fn rebased_history_ends_at_the_origin_facing_front() {
        let model = tiny();
        let n = model.manifest().pose_floats();
        let (_, clip) = model.bundle().start_clip("walk").unwrap();
        let mut h = clip.to_vec();
        // Turn and move the clip somewhere first, so the rebase has work to do.
        let q0 = Quat::from_rotation_y(2.3);
        for p in h.chunks_exact_mut(n) {
            let pos = q0 * Vec3::from_slice(&p[0..3]) + Vec3::new(4.0, 0.0, -7.0);
            p[0..3].copy_from_slice(&pos.to_array());
            let rot = q0 * Quat::from_slice(&p[3..7]);
            p[3..7].copy_from_slice(&rot.to_array());
        }
        let before = h.clone();
        rebase_history(&mut h, n);
        let last = &h[h.len() - n..];
        assert!(Vec3::new(last[0], 0.0, last[2]).length() < 1e-5);
        let f = Quat::from_slice(&last[3..7]) * Vec3::Z;
        assert!(f.distance(Vec3::Z) < 1e-5, "{f}");
        // Distances between roots and every body value are unchanged.
        let root = |p: &[f32]| Vec3::from_slice(&p[0..3]);
        for (a, b) in h.chunks_exact(n).zip(before.chunks_exact(n)) {
            assert!(
                (root(a).distance(root(last))
                    - root(b).distance(root(&before[before.len() - n..])))
                .abs()
                    < 1e-5
            );
            assert_eq!(a[7..], b[7..]);
        }
    }

    #[test]
    fn bone_poses_checks_sizes() {
        let skel = SkeletonDesc {
            names: vec!["Hips".into()],
            parents: vec![-1],
            rest_positions: vec![Vec3::Y],
            rest_rotations: vec![Quat::IDENTITY],
        };
        let mut out = Vec::new();
        assert!(bone_poses(&skel, 0, &[0.0; 13], RootMode::InBones, &mut out).is_err());
        assert!(bone_poses(&skel, 1, &[0.0; 14], RootMode::InBones, &mut out).is_err());
        let mut pose = [0.0; 14];
        pose[6] = 1.0;
        pose[13] = 1.0;
        pose[0] = 2.0;
        pose[8] = 0.9;
        bone_poses(&skel, 0, &pose, RootMode::InBones, &mut out).unwrap();
        assert_eq!(out[0].position, Some(Vec3::new(2.0, 0.9, 0.0)));
        bone_poses(&skel, 0, &pose, RootMode::OnNode, &mut out).unwrap();
        assert_eq!(out[0].position, Some(Vec3::new(0.0, 0.9, 0.0)));
    }
}
