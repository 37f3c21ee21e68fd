//! `RsmtCharacter`: a SkeletonModifier3D that poses its Skeleton3D from the runtime.

use std::sync::Arc;

use glam::{Quat, Vec3};
use godot::classes::skeleton_3d::ModifierCallbackModeProcess;
use godot::classes::{Engine, ISkeletonModifier3D, Node3D, Skeleton3D, SkeletonModifier3D};
use godot::prelude::*;
use rsmt::character::{Character, StepFlags};
use rsmt::error::{Error, Result};
use rsmt::model::Model;
use rsmt::pose_io::PoseIo;
use rsmt::retarget::{Reference, RetargetMap};
use rsmt::style::Style;

use super::{RsmtModel, RsmtWorld, affine_in, affine_out, quat_out, rotation_in, vec_in, vec_out};
use crate::rig::{self, BonePose, Placement, RootMode, SkeletonDesc};
use crate::world::{CharacterId, require_main_thread};

/// Moves its parent `Skeleton3D` with real-time stylized motion transitions: give it a target
/// (a place, a facing and a time) and a style, and the model walks the character there. Add
/// it as a child of the `Skeleton3D`; it runs after the skeleton's `AnimationMixer`, and the
/// skeleton blends it in by `influence`.
///
/// The model's joints are matched to the skeleton's bones by the core's retarget map (Mixamo,
/// UE Mannequin, Unity Humanoid / Godot humanoid-profile names and the model's own names are
/// recognised; `bone_map` adds explicit pairs), with the rig's rest pose and size compensated.
/// Bones without a model joint (fingers, twist bones) keep their rest rotation.
///
/// Space: the character starts at the skeleton's origin, facing the skeleton's +Z. With
/// `root_motion_node` empty the root bones carry its motion (the skeleton walks away from its
/// node); with it set, that node (say the CharacterBody3D above the skeleton) is moved by the
/// root's motion each frame and the bones stay relative to it.
///
/// Built with the `api-4-5` feature it implements `_process_modification_with_delta` (Godot
/// 4.5+) and steps by the delta it is given; with `api-4-3` (the default) the deprecated
/// `_process_modification`, which Godot 4.5+ still calls unless built without deprecated
/// features, with the skeleton's process or physics delta. Main thread only: a skeleton in a
/// sub-thread process group gets an error, once, and is left alone.
#[derive(GodotClass)]
#[class(base = SkeletonModifier3D, init)]
pub struct RsmtCharacter {
    /// The motion model; none: the model embedded in the extension.
    #[export]
    #[var(set = set_model)]
    model: Option<Gd<RsmtModel>>,
    /// Built-in style name (`RsmtModel.get_style_names()`); empty: the model's first.
    #[export]
    #[var(set = set_style)]
    style: GString,
    /// Built-in start clip the character begins in; empty: the model's first.
    #[export]
    #[var(set = set_start)]
    start: GString,
    /// Seed of the character's noise stream (same seed and calls, same motion).
    #[export]
    #[var(set = set_seed)]
    seed: i64,
    /// Variety of the motion: 0 the most likely, 1 (default) as trained.
    #[export(range = (0.0, 2.0, 0.05))]
    #[var(set = set_noise_scale)]
    #[init(val = 1.0)]
    noise_scale: f32,
    /// Rig lengths per model metre; 0 (default): the rig's rest hip height over the model's.
    #[export(range = (0.0, 100.0, 0.001, or_greater))]
    #[var(set = set_rig_scale)]
    rig_scale: f32,
    /// Explicit pairs, model joint name → bone name, matched before the automatic matching.
    #[export]
    #[var(set = set_bone_map)]
    bone_map: VarDictionary,
    /// The model posture the skeleton's rest is matched against, which sets each bone's roll
    /// about its own axis: Auto (default) the nearer of the two; Upright for a rest in a T- or
    /// A-pose; Model Rest for a skeleton made from the model's own (its BVH imported).
    #[export(enum = (Auto = 0, Upright = 1, ModelRest = 2))]
    #[var(set = set_rest_reference)]
    rest_reference: i32,
    /// A Node3D moved by the root's motion (the bones then stay relative to it); empty: the
    /// root bones carry the motion.
    #[export]
    root_motion_node: NodePath,
    /// While on, the modifier leaves the bones to whatever animates them (an AnimationPlayer,
    /// say) and records that motion, at the model's frame rate, as the character's history,
    /// so the next target starts from it. Setting a target turns it off.
    #[export]
    follow_animation: bool,

    live: Option<Live>,
    /// Set-up failed; not retried until a property changes.
    failed: bool,
    /// The modifier ran off the main thread and said so (once).
    off_main_thread: bool,
    last_error: GString,
    base: Base<SkeletonModifier3D>,
}

/// A character in the world and what it takes to pose the skeleton.
struct Live {
    id: CharacterId,
    model: Arc<Model>,
    skel: SkeletonDesc,
    map: Arc<RetargetMap>,
    /// The core's conversion of model poses to the skeleton's rig poses and back.
    io: PoseIo,
    /// Model frames of engine time since the last frame recorded while following.
    follow_acc: f64,
    rig_pose: Vec<f32>,
    bones: Vec<BonePose>,
    /// The shown pose (model space), kept for targets and root motion.
    pose: Vec<f32>,
    flags: StepFlags,
    /// The root's motion of the last frame, global space.
    motion_pos: Vec3,
    motion_rot: Quat,
}

impl Live {
    fn root(&self) -> (Vec3, Quat) {
        (
            Vec3::from_slice(&self.pose[0..3]),
            Quat::from_slice(&self.pose[3..7]).normalize(),
        )
    }
}

#[godot_api]
impl ISkeletonModifier3D for RsmtCharacter {
    #[cfg(not(feature = "api-4-5"))]
    fn process_modification(&mut self) {
        let Some(skeleton) = self.base().get_skeleton() else {
            return;
        };
        let delta = if physics_mode(&skeleton) {
            self.base().get_physics_process_delta_time()
        } else {
            self.base().get_process_delta_time()
        };
        self.modify(skeleton, delta);
    }

    #[cfg(feature = "api-4-5")]
    fn process_modification_with_delta(&mut self, delta: f64) {
        if let Some(skeleton) = self.base().get_skeleton() {
            self.modify(skeleton, delta);
        }
    }

    fn exit_tree(&mut self) {
        self.release();
    }
}

#[godot_api]
impl RsmtCharacter {
    /// Emitted on the frame the character reaches its target.
    #[signal]
    fn arrived();

    #[func]
    fn set_model(&mut self, model: Option<Gd<RsmtModel>>) {
        self.model = model;
        self.release();
    }
    #[func]
    fn set_start(&mut self, start: GString) {
        self.start = start;
        self.release();
    }
    #[func]
    fn set_seed(&mut self, seed: i64) {
        self.seed = seed;
        self.release();
    }
    #[func]
    fn set_rig_scale(&mut self, scale: f32) {
        self.rig_scale = scale;
        self.release();
    }
    #[func]
    fn set_bone_map(&mut self, map: VarDictionary) {
        self.bone_map = map;
        self.release();
    }
    #[func]
    fn set_rest_reference(&mut self, reference: i32) {
        self.rest_reference = reference;
        self.release();
    }
    /// Switches the style (a built-in name); takes effect at the next model frame, also in
    /// the middle of a transition. An unknown name is an error and keeps the current style.
    #[func]
    fn set_style(&mut self, style: GString) {
        let old = std::mem::replace(&mut self.style, style);
        if let Some(live) = &self.live {
            let r = style_of(&live.model, &self.style)
                .and_then(|s| self.world()?.bind_mut().core.set_style(live.id, s));
            if let Err(e) = r {
                self.style = old;
                self.report(e);
            }
        }
    }
    #[func]
    fn set_noise_scale(&mut self, scale: f32) {
        let old = std::mem::replace(&mut self.noise_scale, scale);
        if let Some(live) = &self.live {
            let r = self
                .world()
                .and_then(|mut w| w.bind_mut().core.set_noise_scale(live.id, scale));
            if let Err(e) = r {
                self.noise_scale = old;
                self.report(e);
            }
        }
    }

    /// Sends the character to `target` (global space: its origin is where the root ends, its
    /// +Z axis the facing, flattened to the ground) in `seconds`, arriving with `velocity`
    /// (global m/s; zero to arrive standing). +Z is Godot's model front
    /// (`Vector3.MODEL_FRONT`): a marker turned with `look_at(point)` points its -Z at the point
    /// and so faces away from it here; turn it with `look_at(point, Vector3.UP, true)`
    /// (`use_model_front`) instead. The body pose of the target is the character's
    /// current one. Durations outside the model's range are clamped (a warning says so).
    /// Returns false, with the error printed and kept in `get_last_error()`, on bad input.
    #[func]
    fn set_target_transform(
        &mut self,
        target: Transform3D,
        seconds: f32,
        velocity: Vector3,
    ) -> bool {
        let facing = vec_in(target.basis.col_c());
        self.target(
            vec_in(target.origin),
            Some(facing),
            seconds,
            vec_in(velocity),
        )
    }

    /// Walks to `position` (global) in `seconds`, facing the way it goes, and stops there.
    #[func]
    fn walk_to(&mut self, position: Vector3, seconds: f32) -> bool {
        self.target(vec_in(position), None, seconds, Vec3::ZERO)
    }

    /// The character's root (on the ground under the hips, facing its front) in global space.
    #[func]
    fn get_root_transform(&mut self) -> Transform3D {
        match self.placement() {
            Some((place, root)) => {
                let r = glam::Affine3A::from_rotation_translation(root.1, root.0);
                let mut t = affine_out(place.to_global * r);
                t.basis = t.basis.orthonormalized();
                t
            }
            None => Transform3D::IDENTITY,
        }
    }

    /// The root's displacement over the last frame, global space (metres).
    #[func]
    fn get_root_motion_position(&self) -> Vector3 {
        self.live
            .as_ref()
            .map_or(Vector3::ZERO, |l| vec_out(l.motion_pos))
    }
    /// The root's turn over the last frame (about the up axis).
    #[func]
    fn get_root_motion_rotation(&self) -> Quaternion {
        self.live
            .as_ref()
            .map_or(Quaternion::IDENTITY, |l| quat_out(l.motion_rot))
    }
    /// Flags of the last frame: 1 in transition, 2 arrived, 4 duration clamped, 8 holding.
    #[func]
    fn get_flags(&self) -> i64 {
        self.live.as_ref().map_or(0, |l| l.flags.bits() as i64)
    }
    #[func]
    fn is_in_transition(&self) -> bool {
        self.live
            .as_ref()
            .is_some_and(|l| l.flags.contains(StepFlags::IN_TRANSITION))
    }
    /// Model frames left in the current transition; 0 when holding.
    #[func]
    fn get_frames_left(&self) -> i64 {
        self.with_character(|c| c.frames_left() as i64).unwrap_or(0)
    }
    /// Bones driven by a model joint (the others keep their rest pose); 0 before set-up.
    #[func]
    fn get_matched_bone_count(&self) -> i64 {
        self.live
            .as_ref()
            .map_or(0, |l| l.map.matched_bones() as i64)
    }
    /// The message of the last error, empty if none.
    #[func]
    fn get_last_error(&self) -> GString {
        self.last_error.clone()
    }
}

impl RsmtCharacter {
    fn root_mode(&self) -> RootMode {
        if self.root_motion_node.is_empty() {
            RootMode::InBones
        } else {
            RootMode::OnNode
        }
    }

    fn motion_node(&self) -> Option<Gd<Node3D>> {
        if self.root_motion_node.is_empty() {
            return None;
        }
        self.base()
            .get_node_or_null(&self.root_motion_node)
            .and_then(|n| n.try_cast::<Node3D>().ok())
    }

    fn report(&mut self, e: Error) {
        let msg = format!("RsmtCharacter {}: {e}", self.base().get_name());
        godot_error!("{msg}");
        self.last_error = GString::from(msg.as_str());
    }

    /// One modifier pass: ticks the world (once per engine frame) by `delta` and poses the
    /// skeleton.
    fn modify(&mut self, mut skeleton: Gd<Skeleton3D>, delta: f64) {
        let mut world = match self.world() {
            Ok(w) => w,
            Err(e) => {
                if !std::mem::replace(&mut self.off_main_thread, true) {
                    self.report(e);
                }
                return;
            }
        };
        if self.ensure_live(&skeleton).is_err() {
            return;
        }
        let physics = physics_mode(&skeleton);
        let engine = Engine::singleton();
        let frame = if physics {
            engine.get_physics_frames()
        } else {
            engine.get_process_frames()
        };
        let mode = self.root_mode();
        let node = self.motion_node();
        let skel_global = affine_in(skeleton.get_global_transform());
        let follow = self.follow_animation;
        let live = self.live.as_mut().expect("ensure_live");
        let old_root = live.root();
        if follow {
            let r = record(live, &mut world, &skeleton, mode, (physics, frame), delta);
            if let Err(e) = r {
                self.follow_animation = false;
                self.report(e);
            }
            return;
        }
        let in_world = {
            let mut w = world.bind_mut();
            w.tick_frame(physics, frame, delta);
            match (w.core.pose(live.id), w.core.flags(live.id)) {
                (Ok(pose), Ok(flags)) => {
                    live.pose.copy_from_slice(pose);
                    live.flags = flags;
                    true
                }
                _ => false,
            }
        };
        if !in_world {
            // The world no longer has it (a hot reload made a new world): rebuild next frame.
            self.live = None;
            return;
        }
        if live.io.from_model(&live.pose, &mut live.rig_pose).is_err()
            || rig::bone_poses(
                &live.skel,
                live.map.rig_hips(),
                &live.rig_pose,
                mode,
                &mut live.bones,
            )
            .is_err()
        {
            return;
        }
        for b in &live.bones {
            skeleton.set_bone_pose_rotation(b.bone as i32, quat_out(b.rotation));
            if let Some(p) = b.position {
                skeleton.set_bone_pose_position(b.bone as i32, vec_out(p));
            }
        }
        let new_root = live.root();
        let scale = live.map.scale();
        let before = Placement::new(mode, skel_global, scale, old_root);
        live.motion_pos = before.to_global.transform_vector3(new_root.0 - old_root.0);
        live.motion_rot = old_root.1.inverse() * new_root.1;
        if let (RootMode::OnNode, Some(mut node)) = (mode, node) {
            let g = affine_in(node.get_global_transform());
            let moved = rig::carried_node(g, skel_global, old_root, new_root, scale);
            // Deferred: the skeleton is being updated below that node right now.
            node.call_deferred("set_global_transform", &[affine_out(moved).to_variant()]);
        }
        if live.flags.contains(StepFlags::ARRIVED) {
            self.base_mut()
                .call_deferred("emit_signal", &["arrived".to_variant()]);
        }
    }

    /// The world singleton; an error off the main thread.
    fn world(&self) -> Result<Gd<RsmtWorld>> {
        require_main_thread(godot::init::is_main_thread(), || {
            format!("RsmtCharacter {}", self.base().get_name())
        })?;
        Ok(RsmtWorld::singleton())
    }

    fn with_character<R>(&self, f: impl FnOnce(&Character) -> R) -> Option<R> {
        let live = self.live.as_ref()?;
        let world = self.world().ok()?;
        let w = world.bind();
        w.core.character(live.id).ok().map(f)
    }

    /// Removes the character from the world (it is rebuilt at the next frame).
    fn release(&mut self) {
        self.failed = false;
        if self.live.is_none() {
            return;
        }
        match self.world() {
            Ok(mut w) => {
                if let Some(live) = self.live.take() {
                    w.bind_mut().core.remove(live.id);
                }
            }
            Err(e) => self.report(e),
        }
    }

    fn ensure_live(&mut self, skeleton: &Gd<Skeleton3D>) -> Result<(), ()> {
        if self.live.is_some() {
            return Ok(());
        }
        if self.failed {
            return Err(());
        }
        match self.build(skeleton) {
            Ok(live) => {
                self.live = Some(live);
                Ok(())
            }
            Err(e) => {
                self.failed = true;
                self.report(e);
                Err(())
            }
        }
    }

    fn build(&mut self, skeleton: &Gd<Skeleton3D>) -> Result<Live> {
        let mut world = self.world()?;
        let model = match &mut self.model {
            Some(m) => m.bind_mut().model()?,
            // One per world, not one per character.
            None => world.bind_mut().core.default_model(Model::load_default)?,
        };
        let skel = describe(skeleton);
        let pairs = self
            .bone_map
            .iter_shared()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        let scale = (self.rig_scale > 0.0).then_some(self.rig_scale);
        let reference = match self.rest_reference {
            0 => Reference::Auto,
            1 => Reference::Upright,
            2 => Reference::ModelRest,
            r => {
                return Err(Error::InvalidArgument(format!(
                    "rest_reference = {r}: 0 (Auto), 1 (Upright) or 2 (Model Rest)"
                )));
            }
        };
        let map = Arc::new(skel.retarget_map(&model, pairs, scale, reference)?);
        let history = start_history(&model, &self.start.to_string())?;
        let mut ch = Character::new(
            Arc::clone(&model),
            rsmt::character::Start::History(&history),
            self.seed as u64,
        )?;
        if !self.style.is_empty() {
            ch.set_style(style_of(&model, &self.style)?)?;
        }
        ch.set_noise_scale(self.noise_scale)?;
        let pose = ch.current_pose().to_vec();
        let flags = ch.flags();
        let id = world.bind_mut().core.add(ch);
        Ok(Live {
            id,
            io: rig::pose_io(&map),
            rig_pose: vec![0.0; map.rig_pose_floats()],
            bones: Vec::with_capacity(skel.names.len()),
            model,
            skel,
            map,
            follow_acc: 0.0,
            pose,
            flags,
            motion_pos: Vec3::ZERO,
            motion_rot: Quat::IDENTITY,
        })
    }

    /// Where model space lies in the scene now, and the shown root (model space).
    fn placement(&mut self) -> Option<(Placement, (Vec3, Quat))> {
        let skeleton = self.base().get_skeleton()?;
        self.ensure_live(&skeleton).ok()?;
        let mode = self.root_mode();
        let live = self.live.as_ref()?;
        let root = live.root();
        let g = affine_in(skeleton.get_global_transform());
        Some((Placement::new(mode, g, live.map.scale(), root), root))
    }

    fn target(&mut self, position: Vec3, facing: Option<Vec3>, seconds: f32, v: Vec3) -> bool {
        let r = self.try_target(position, facing, seconds, v);
        match r {
            Ok(flags) => {
                if flags.contains(StepFlags::CLAMPED) {
                    godot_warn!(
                        "RsmtCharacter {}: {seconds} s is outside the model's range; clamped",
                        self.base().get_name()
                    );
                }
                true
            }
            Err(e) => {
                self.report(e);
                false
            }
        }
    }

    fn try_target(
        &mut self,
        position: Vec3,
        facing: Option<Vec3>,
        seconds: f32,
        v: Vec3,
    ) -> Result<StepFlags> {
        let Some((place, root)) = self.placement() else {
            return Err(Error::InvalidArgument(
                "not set up: the modifier needs a Skeleton3D parent and a model that loads".into(),
            ));
        };
        let facing = match facing {
            Some(f) => f,
            None => {
                let here = place.to_global_point(root.0);
                let way = position - here;
                if Vec3::new(way.x, 0.0, way.z).length() > 1e-3 {
                    way
                } else {
                    place.to_global.transform_vector3(root.1 * Vec3::Z)
                }
            }
        };
        let target_root = place.root_from_global(position, facing)?;
        let velocity = place.velocity_from_global(v);
        self.follow_animation = false;
        let live = self.live.as_ref().expect("placement set it up");
        let mut target = vec![0.0; live.pose.len()];
        rig::with_root(&live.pose, target_root, &mut target);
        let vel = (velocity != Vec3::ZERO).then_some(velocity.to_array());
        self.world()?
            .bind_mut()
            .core
            .set_target(live.id, &target, None, vel, seconds)
    }
}

/// Follows the animation (see `follow_animation`): ticks the world, then, when a model frame
/// is due, reads the skeleton's bone poses and pushes them as the character's newest frame.
fn record(
    live: &mut Live,
    world: &mut Gd<RsmtWorld>,
    skeleton: &Gd<Skeleton3D>,
    mode: RootMode,
    (physics, frame): (bool, u64),
    delta: f64,
) -> Result<()> {
    let mut w = world.bind_mut();
    w.tick_frame(physics, frame, delta);
    live.follow_acc += delta * live.model.manifest().fps as f64;
    if live.follow_acc < 1.0 {
        return Ok(());
    }
    live.follow_acc = live.follow_acc.fract();
    let local: Vec<(Vec3, Quat)> = (0..live.skel.names.len() as i32)
        .map(|k| {
            let q = skeleton.get_bone_pose_rotation(k);
            let p = vec_in(skeleton.get_bone_pose_position(k));
            (p, Quat::from_xyzw(q.x, q.y, q.z, q.w))
        })
        .collect();
    let root = live.root();
    let mut pose = std::mem::take(&mut live.pose);
    let r = rig::model_pose_from_bones(
        &mut live.io,
        &live.skel,
        live.model.skeleton(),
        &local,
        mode,
        root,
        &mut live.rig_pose,
        &mut pose,
    )
    .and_then(|()| w.core.push_frame(live.id, &pose));
    live.pose = pose;
    live.flags = StepFlags::HOLDING;
    r
}

/// Whether the skeleton runs its modifiers in physics processing.
fn physics_mode(skeleton: &Gd<Skeleton3D>) -> bool {
    skeleton.get_modifier_callback_mode_process() == ModifierCallbackModeProcess::PHYSICS
}

/// The bones of a Skeleton3D.
fn describe(skeleton: &Gd<Skeleton3D>) -> SkeletonDesc {
    let n = skeleton.get_bone_count().max(0);
    let mut d = SkeletonDesc::default();
    for k in 0..n {
        let rest = skeleton.get_bone_rest(k);
        d.names.push(skeleton.get_bone_name(k).to_string());
        d.parents.push(skeleton.get_bone_parent(k));
        d.rest_positions.push(vec_in(rest.origin));
        d.rest_rotations.push(rotation_in(rest.basis));
    }
    d
}

fn style_of(model: &Arc<Model>, name: &GString) -> Result<Arc<Style>> {
    Style::builtin(model, &name.to_string())
}

/// The start clip `name` (empty: the model's first), re-placed so that its newest root is at
/// the origin facing +Z.
fn start_history(model: &Model, name: &str) -> Result<Vec<f32>> {
    let m = model.manifest();
    let name = if name.is_empty() {
        m.starts
            .first()
            .map(String::as_str)
            .ok_or_else(|| Error::InvalidArgument("the model has no built-in start clip".into()))?
    } else {
        name
    };
    let (_, poses) = model.bundle().start_clip(name).ok_or_else(|| {
        Error::InvalidArgument(format!(
            "no built-in start `{name}`; this model has {:?}",
            m.starts
        ))
    })?;
    let mut h = poses.to_vec();
    rig::rebase_history(&mut h, m.pose_floats());
    Ok(h)
}
