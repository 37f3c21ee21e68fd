//! One animated character (docs/ARCHITECTURE.md §9), mirroring
//! `rsmt_train.rollout.ReferenceCharacter`.
//!
//! - History: a ring of the last 10 poses, each marked generated (by the model) or pushed.
//! - Initial phase of a transition: `set_phase` if given, else the carried phase when all 10
//!   context frames were generated, else the `phase` graph over the 10 context frames.
//! - `set_target` validates, draws the noise and records the plan; the canonical frame, target
//!   latent and the 8 warm-up steps run at the next step (batched in `step_batch`), which gives
//!   the same result as running them at once since nothing else can change the history between.
//! - `step` emits the post-processed frame and appends it to the history; after L frames the
//!   character holds the last frame (holding frames are not appended). `push_frame` ends any
//!   transition.
//!
//! Poses in and out are native convention (bundle.md §6.1), metres. A steady-state `step`
//! allocates nothing in rsmt's own code (buffers are pre-sized here; tract may allocate in a run).

use std::sync::{Arc, OnceLock};

use glam::{Quat, Vec3};
use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

use crate::batch::Engine;
use crate::error::{Error, Result, check_finite};
use crate::features::{
    CONTEXT, Layout, canonical_frame, check_pose_values, check_within_limit, pae_features,
    pos_rot_features, pose_to_global, state_features,
};
use crate::geometry::{CanonicalFrame, quat_apply, quat_inv, quat_mul, quat_normalize, yaw_quat};
use crate::model::Model;
use crate::post::Post;
use crate::style::{Style, lerp_pose};

/// Status flags of a step (and of `set_target`: only [`StepFlags::CLAMPED`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct StepFlags(pub u32);

impl StepFlags {
    pub const NONE: StepFlags = StepFlags(0);
    /// The frame is part of a transition that has not reached its last frame.
    pub const IN_TRANSITION: StepFlags = StepFlags(1);
    /// The frame is the transition's last (the network's attempt at the target).
    pub const ARRIVED: StepFlags = StepFlags(2);
    /// The requested duration was outside the model's range and was clamped.
    pub const CLAMPED: StepFlags = StepFlags(4);
    /// No transition: the character holds its last frame.
    pub const HOLDING: StepFlags = StepFlags(8);
    /// Some joint's rotation in the emitted pose is outside the range the model was trained on,
    /// by more than [`crate::pose_range::MARGIN`]: the pose may be broken (only for models
    /// whose bundle has rotation ranges, [`crate::pose_range::PoseRange`]).
    pub const OUT_OF_RANGE: StepFlags = StepFlags(16);
    const ALL: u32 = 31;

    pub fn bits(self) -> u32 {
        self.0
    }
    pub fn contains(self, other: StepFlags) -> bool {
        self.0 & other.0 == other.0
    }
}

impl std::ops::BitOr for StepFlags {
    type Output = StepFlags;
    fn bitor(self, rhs: StepFlags) -> StepFlags {
        StepFlags(self.0 | rhs.0)
    }
}
impl std::ops::BitOrAssign for StepFlags {
    fn bitor_assign(&mut self, rhs: StepFlags) {
        self.0 |= rhs.0
    }
}

/// Where a character's history comes from.
#[derive(Clone, Copy, Debug)]
pub enum Start<'a> {
    /// A built-in start clip of the bundle, by name.
    Builtin(&'a str),
    /// At least 10 poses (`frames × (10 + 4·J)` floats); the last 10 are used.
    History(&'a [f32]),
}

/// The root's motion between the last two poses the character emitted (a step or an advance;
/// a pushed frame counts as emitted and resets it).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RootMotion {
    /// World displacement of the root, metres.
    pub delta_pos: [f32; 3],
    /// The same displacement in the previous root's frame (x left, z front), metres.
    pub delta_pos_local: [f32; 3],
    /// Yaw change of the root about +Y, radians in (−π, π].
    pub delta_yaw: f32,
}

/// How far the pose of a transition's last frame ended from the target it was asked for: what
/// [`StepFlags::ARRIVED`] does not promise. The network aims at the target; it does not snap to
/// it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Arrival {
    /// Distance between the root positions, metres.
    pub root_distance: f32,
    /// Angle between the root headings (about +Y), radians in [0, π].
    pub facing_error: f32,
    /// The largest angle between a joint's local rotation and the target's, radians in [0, π],
    /// and which joint.
    pub max_joint_angle: f32,
    pub joint: u32,
}

/// Average speed a target may ask of the root over its transition, m/s (a sprint). Farther
/// targets are moved toward the character until they fit, and flagged [`StepFlags::CLAMPED`].
pub const MAX_TARGET_SPEED: f32 = 8.0;

/// Transition state (all sizes from the layout), canonical frame, cm.
#[derive(Clone, Debug)]
pub(crate) struct Transition {
    pub active: bool,
    pub frame: CanonicalFrame,
    pub len: u32,
    pub k: u32,
    pub clamped: bool,
    pub target_pos: Vec<f32>,
    pub target_rot: Vec<f32>,
    pub latent: Vec<f32>,
    /// ε before the λ scale, `2·enc`.
    pub eps: Vec<f32>,
    pub pos: Vec<f32>,
    pub vel: Vec<f32>,
    pub rot: Vec<f32>,
    pub phase: Vec<f32>,
    pub h: Vec<f32>,
    pub c: Vec<f32>,
}

impl Transition {
    fn new(l: &Layout) -> Transition {
        Transition {
            active: false,
            frame: CanonicalFrame::default(),
            len: 0,
            k: 0,
            clamped: false,
            target_pos: vec![0.0; l.pos],
            target_rot: vec![0.0; l.rot],
            latent: vec![0.0; l.enc],
            eps: vec![0.0; l.noise],
            pos: vec![0.0; l.pos],
            vel: vec![0.0; l.pos],
            rot: vec![0.0; l.rot],
            phase: vec![0.0; l.phase],
            h: vec![0.0; l.hidden],
            c: vec![0.0; l.hidden],
        }
    }
}

/// A recorded `set_target`, resolved at the next step.
#[derive(Clone, Debug)]
pub(crate) struct Plan {
    pub active: bool,
    pub target: Vec<f32>,
    pub target_prev: Vec<f32>,
    pub len: u32,
    pub clamped: bool,
    pub eps: Vec<f32>,
    /// The `set_phase` override consumed by this plan.
    pub has_phase: bool,
    pub phase: Vec<f32>,
}

#[derive(Clone, Debug)]
struct Advance {
    ready: bool,
    /// Model frames elapsed since `cur`, in [0, 1).
    acc: f64,
    prev: Vec<f32>,
    cur: Vec<f32>,
    tmp: Vec<f32>,
}

/// Everything `save_state` writes.
#[derive(Clone, Debug)]
pub(crate) struct State {
    pub style: Option<Arc<Style>>,
    seed: u64,
    rng: ChaCha8Rng,
    noise_scale: f32,
    /// `CONTEXT` poses by slot; `head` is the slot of the oldest.
    pub hist: Vec<f32>,
    pub head: usize,
    pub generated: [bool; CONTEXT],
    pub has_carried: bool,
    pub carried: Vec<f32>,
    has_override: bool,
    override_phase: Vec<f32>,
    pub tr: Transition,
    pub plan: Plan,
    last_flags: StepFlags,
    emitted_pos: Vec3,
    emitted_rot: Quat,
    motion: RootMotion,
    adv: Advance,
}

/// Per-character work buffers (not state).
#[derive(Debug)]
pub(crate) struct Scratch {
    /// Context world globals, `CONTEXT × J`, cm.
    gpos: Vec<Vec3>,
    grot: Vec<Quat>,
    /// Context canonical features, `CONTEXT × 3·Jp` and `CONTEXT × 6·J`.
    pub p: Vec<f32>,
    pub r6: Vec<f32>,
    /// Target and target_prev globals and features.
    tgpos: Vec<Vec3>,
    tgrot: Vec<Quat>,
    tp: Vec<f32>,
    tr6: Vec<f32>,
    /// Post-processing output, J each.
    x: Vec<Vec3>,
    q: Vec<Quat>,
    /// The transition being prepared from a plan.
    pub next: Transition,
}

/// One animated character. `Send`; step different characters from different threads freely.
pub struct Character {
    pub(crate) model: Arc<Model>,
    pub(crate) lay: Layout,
    post: Post,
    pub(crate) st: State,
    pub(crate) sc: Scratch,
    engine: Option<Box<Engine>>,
    fingerprint: OnceLock<u64>,
    /// The residual of the last arrival since the last target (not part of a saved state).
    arrival: Option<Arrival>,
}

impl std::fmt::Debug for Character {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Character")
            .field("model", &self.model.manifest().name)
            .field("flags", &self.st.last_flags)
            .field("frames_left", &self.frames_left())
            .finish_non_exhaustive()
    }
}

fn check_pose(lay: &Layout, what: &str, pose: &[f32]) -> Result<()> {
    if pose.len() != lay.pose {
        return Err(Error::WrongSize(format!(
            "{what}: {} floats, a pose has {}",
            pose.len(),
            lay.pose
        )));
    }
    check_pose_values(what, pose, lay.pose)
}

/// Normal deviates by Box–Muller from the seeded stream, times `scale`.
fn draw_normals(rng: &mut ChaCha8Rng, scale: f64, out: &mut [f32]) {
    const INV_2_53: f64 = 1.0 / 9_007_199_254_740_992.0;
    let mut i = 0;
    while i < out.len() {
        let u1 = ((rng.next_u64() >> 11) as f64 + 1.0) * INV_2_53; // (0, 1]
        let u2 = (rng.next_u64() >> 11) as f64 * INV_2_53;
        let r = (-2.0 * u1.ln()).sqrt() * scale;
        let a = std::f64::consts::TAU * u2;
        out[i] = (r * a.cos()) as f32;
        if i + 1 < out.len() {
            out[i + 1] = (r * a.sin()) as f32;
        }
        i += 2;
    }
}

/// Heading of a root rotation: the angle about +Y of its front (+Z), radians.
fn heading_of(q: Quat) -> f32 {
    let f = quat_apply(q, Vec3::Z);
    f.x.atan2(f.z)
}

/// Angle of the rotation between two quaternions, radians in [0, π].
fn angle_between(a: Quat, b: Quat) -> f32 {
    let d = quat_normalize(a).dot(quat_normalize(b)).abs().min(1.0);
    2.0 * d.acos()
}

/// The residual between an emitted pose and its target (both native poses).
fn arrival_residual(pose: &[f32], target: &[f32]) -> Arrival {
    let (p, r) = root_of(pose);
    let (tp, tr) = root_of(target);
    let mut facing = (heading_of(r) - heading_of(tr)).abs() % std::f32::consts::TAU;
    if facing > std::f32::consts::PI {
        facing = std::f32::consts::TAU - facing;
    }
    let (mut worst, mut joint) = (0.0f32, 0u32);
    for (j, at) in (10..pose.len()).step_by(4).enumerate() {
        let a = angle_between(
            Quat::from_slice(&pose[at..at + 4]),
            Quat::from_slice(&target[at..at + 4]),
        );
        if a > worst {
            (worst, joint) = (a, j as u32);
        }
    }
    Arrival {
        root_distance: (p - tp).length(),
        facing_error: facing,
        max_joint_angle: worst,
        joint,
    }
}

fn root_of(pose: &[f32]) -> (Vec3, Quat) {
    (
        Vec3::new(pose[0], pose[1], pose[2]),
        quat_normalize(Quat::from_xyzw(pose[3], pose[4], pose[5], pose[6])),
    )
}

impl Character {
    /// A character at rest on its start history, with the model's first built-in style (if any)
    /// and noise from a ChaCha8 stream seeded with `seed`.
    pub fn new(model: Arc<Model>, start: Start<'_>, seed: u64) -> Result<Character> {
        let lay = Layout::new(model.manifest())?;
        let n = lay.pose;
        let history: &[f32] =
            match start {
                Start::Builtin(name) => model
                    .bundle()
                    .start_clip(name)
                    .map(|(_, p)| p)
                    .ok_or_else(|| {
                        Error::InvalidArgument(format!(
                            "no built-in start `{name}`; this model has {:?}",
                            model.manifest().starts
                        ))
                    })?,
                Start::History(h) => h,
            };
        if !history.len().is_multiple_of(n) || history.len() / n < CONTEXT {
            return Err(Error::WrongSize(format!(
                "start history: {} floats is not at least {CONTEXT} whole {n}-float poses",
                history.len()
            )));
        }
        check_pose_values("start history", history, n)?;
        let hist = history[history.len() - CONTEXT * n..].to_vec();
        let style = match model.manifest().styles.first() {
            Some(name) => Some(Style::builtin(&model, name)?),
            None => None,
        };
        let newest = &hist[(CONTEXT - 1) * n..];
        let (emitted_pos, emitted_rot) = root_of(newest);
        let st = State {
            style,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise_scale: 1.0,
            hist,
            head: 0,
            generated: [false; CONTEXT],
            has_carried: false,
            carried: vec![0.0; lay.phase],
            has_override: false,
            override_phase: vec![0.0; lay.phase],
            tr: Transition::new(&lay),
            plan: Plan {
                active: false,
                target: vec![0.0; n],
                target_prev: vec![0.0; n],
                len: 0,
                clamped: false,
                eps: vec![0.0; lay.noise],
                has_phase: false,
                phase: vec![0.0; lay.phase],
            },
            last_flags: StepFlags::HOLDING,
            emitted_pos,
            emitted_rot,
            motion: RootMotion::default(),
            adv: Advance {
                ready: false,
                acc: 0.0,
                prev: vec![0.0; n],
                cur: vec![0.0; n],
                tmp: vec![0.0; n],
            },
        };
        let j = lay.joints;
        let sc = Scratch {
            gpos: vec![Vec3::ZERO; CONTEXT * j],
            grot: vec![Quat::IDENTITY; CONTEXT * j],
            p: vec![0.0; CONTEXT * lay.pos],
            r6: vec![0.0; CONTEXT * lay.rot],
            tgpos: vec![Vec3::ZERO; 2 * j],
            tgrot: vec![Quat::IDENTITY; 2 * j],
            tp: vec![0.0; 2 * lay.pos],
            tr6: vec![0.0; 2 * lay.rot],
            x: vec![Vec3::ZERO; j],
            q: vec![Quat::IDENTITY; j],
            next: Transition::new(&lay),
        };
        let engine = Engine::new(&model, &lay, 1, false)?;
        Ok(Character {
            post: Post::new(&lay.skel),
            model,
            lay,
            st,
            sc,
            engine: Some(Box::new(engine)),
            fingerprint: OnceLock::new(),
            arrival: None,
        })
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }
    /// Floats per pose, `10 + 4·J`.
    pub fn pose_floats(&self) -> usize {
        self.lay.pose
    }
    pub fn seed(&self) -> u64 {
        self.st.seed
    }
    /// Flags of the last step.
    pub fn flags(&self) -> StepFlags {
        self.st.last_flags
    }
    /// Root motion between the last two emitted poses.
    pub fn root_motion(&self) -> RootMotion {
        self.st.motion
    }
    /// The newest pose of the history (the last emitted or pushed frame).
    pub fn current_pose(&self) -> &[f32] {
        self.hist_pose(CONTEXT - 1)
    }
    /// Model frames left in the current (or planned) transition; 0 when holding.
    pub fn frames_left(&self) -> u32 {
        if self.st.plan.active {
            self.st.plan.len
        } else if self.st.tr.active {
            self.st.tr.len - self.st.tr.k
        } else {
            0
        }
    }
    /// Whether a target was set that neither a step nor [`Character::prepare`] has planned yet.
    pub fn has_pending_target(&self) -> bool {
        self.st.plan.active
    }
    pub fn is_in_transition(&self) -> bool {
        self.st.plan.active || self.st.tr.active
    }
    pub fn style(&self) -> Option<&Arc<Style>> {
        self.st.style.as_ref()
    }
    pub fn noise_scale(&self) -> f32 {
        self.st.noise_scale
    }

    /// Scales the noise of the next `set_target`s: ε ~ N(0, (scale · std)²) with the manifest's
    /// std; 0 gives the most likely motion, 1 (the default) the trained distribution.
    pub fn set_noise_scale(&mut self, scale: f32) -> Result<()> {
        if !(scale.is_finite() && scale >= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "noise scale = {scale} must be finite and >= 0"
            )));
        }
        self.st.noise_scale = scale;
        Ok(())
    }

    /// Attaches a style of this model; takes effect at the next step (also mid-transition).
    /// A plan still pending from `set_target` is resolved first, under the previous style.
    pub fn set_style(&mut self, style: Arc<Style>) -> Result<()> {
        if !style.is_for(&self.model) {
            return Err(Error::InvalidArgument(
                "the style was made for another model".into(),
            ));
        }
        let same = self
            .st
            .style
            .as_ref()
            .is_some_and(|s| Arc::ptr_eq(s, &style));
        if self.st.plan.active && !same && self.st.style.is_some() {
            // A pending plan warms up under the style it was set with, as if run at set_target.
            self.with_engine(|e, one| e.resolve_pending(one, &[0]))?;
        }
        self.st.style = Some(style);
        Ok(())
    }

    /// Encodes a clip (see [`Style::encode`]) and attaches it; returns the style for sharing.
    pub fn set_style_clip(&mut self, clip: &[f32], fps: f32) -> Result<Arc<Style>> {
        let s = Style::encode(&self.model, clip, fps)?;
        self.set_style(s.clone())?;
        Ok(s)
    }

    /// Appends a frame the engine animated; ends any transition.
    pub fn push_frame(&mut self, pose: &[f32]) -> Result<()> {
        check_pose(&self.lay, "pushed pose", pose)?;
        self.push_frames(pose)
    }

    /// Appends several frames (`k × (10 + 4·J)` floats, oldest first); all are validated first.
    pub fn push_frames(&mut self, poses: &[f32]) -> Result<()> {
        let n = self.lay.pose;
        if poses.is_empty() || !poses.len().is_multiple_of(n) {
            return Err(Error::WrongSize(format!(
                "push: {} floats is not whole {n}-float poses",
                poses.len()
            )));
        }
        check_pose_values("pushed pose", poses, n)?;
        for p in poses.chunks_exact(n) {
            self.append(p, false);
        }
        self.st.tr.active = false;
        self.st.plan.active = false;
        let (p, r) = root_of(self.current_pose());
        self.st.emitted_pos = p;
        self.st.emitted_rot = r;
        self.st.motion = RootMotion::default();
        self.st.adv.ready = false;
        self.st.last_flags = StepFlags::HOLDING;
        Ok(())
    }

    /// Overrides the initial phase (`2·P` floats) of the next transition.
    pub fn set_phase(&mut self, phase: &[f32]) -> Result<()> {
        if phase.len() != self.lay.phase {
            return Err(Error::WrongSize(format!(
                "phase: {} floats, expected {}",
                phase.len(),
                self.lay.phase
            )));
        }
        check_finite("phase", phase)?;
        self.st.override_phase.copy_from_slice(phase);
        self.st.has_override = true;
        Ok(())
    }

    /// Plans a transition to `target` (a pose) over `seconds`, from the current state (also
    /// mid-transition). The target's motion is `target_prev` (the pose one model frame before
    /// it), or `root_velocity` (world m/s: the previous frame is the target moved back by
    /// `v / fps`), or, with neither, a still target. The duration is rounded to model frames and
    /// clamped to the model's range (flagged [`StepFlags::CLAMPED`]); zero, negative or
    /// non-finite is an error. A target farther from the current root than
    /// [`MAX_TARGET_SPEED`] × duration is moved toward it until it is that far (also flagged
    /// [`StepFlags::CLAMPED`]). Noise is drawn from the character's stream. Every input is
    /// checked before anything changes: on error the character is untouched.
    pub fn set_target(
        &mut self,
        target: &[f32],
        target_prev: Option<&[f32]>,
        root_velocity: Option<[f32; 3]>,
        seconds: f32,
    ) -> Result<StepFlags> {
        let (len, clamped) = self.check_target(target, target_prev, root_velocity, seconds)?;
        let scale = self.st.noise_scale as f64 * self.lay.noise_std as f64;
        draw_normals(&mut self.st.rng, scale, &mut self.st.plan.eps);
        Ok(self.record_plan(target, target_prev, root_velocity, len, clamped))
    }

    /// [`Character::set_target`] with the noise given: `eps` (`2·enc` floats) is ε before the λ
    /// scale, used as is (for the golden tests; the character's stream is not drawn from).
    #[doc(hidden)]
    pub fn set_target_with_noise(
        &mut self,
        target: &[f32],
        target_prev: Option<&[f32]>,
        root_velocity: Option<[f32; 3]>,
        seconds: f32,
        eps: &[f32],
    ) -> Result<StepFlags> {
        let (len, clamped) = self.check_target(target, target_prev, root_velocity, seconds)?;
        if eps.len() != self.lay.noise {
            return Err(Error::WrongSize(format!(
                "noise: {} floats, expected {}",
                eps.len(),
                self.lay.noise
            )));
        }
        check_finite("noise", eps)?;
        self.st.plan.eps.copy_from_slice(eps);
        Ok(self.record_plan(target, target_prev, root_velocity, len, clamped))
    }

    fn check_target(
        &self,
        target: &[f32],
        target_prev: Option<&[f32]>,
        root_velocity: Option<[f32; 3]>,
        seconds: f32,
    ) -> Result<(u32, bool)> {
        check_pose(&self.lay, "target", target)?;
        if let Some(p) = target_prev {
            check_pose(&self.lay, "target_prev", p)?;
            if root_velocity.is_some() {
                return Err(Error::InvalidArgument(
                    "give target_prev or root_velocity, not both".into(),
                ));
            }
        }
        if let Some(v) = root_velocity {
            check_within_limit("root_velocity", &v, "m/s")?;
        }
        self.lay.duration_frames(seconds)
    }

    fn record_plan(
        &mut self,
        target: &[f32],
        target_prev: Option<&[f32]>,
        root_velocity: Option<[f32; 3]>,
        len: u32,
        clamped: bool,
    ) -> StepFlags {
        // A target beyond MAX_TARGET_SPEED × duration is moved (with its previous frame) along
        // the line from the current root until it fits (in f64: the shift nearly cancels the
        // target's position).
        let reach = (MAX_TARGET_SPEED * len as f32 / self.lay.fps) as f64;
        let (here, _) = root_of(self.current_pose());
        let here = here.as_dvec3();
        let away = Vec3::from_slice(&target[0..3]).as_dvec3() - here;
        let shift = if away.length() > reach {
            away.normalize() * reach - away
        } else {
            glam::DVec3::ZERO
        };
        let clamped = clamped || shift != glam::DVec3::ZERO;
        self.arrival = None;
        let st = &mut self.st;
        let plan = &mut st.plan;
        plan.target.copy_from_slice(target);
        plan.target_prev
            .copy_from_slice(target_prev.unwrap_or(target));
        if let Some(v) = root_velocity {
            for (a, vi) in plan.target_prev[0..3].iter_mut().zip(v) {
                *a -= vi / self.lay.fps;
            }
        }
        if shift != glam::DVec3::ZERO {
            for pose in [&mut plan.target, &mut plan.target_prev] {
                for (a, d) in pose[0..3].iter_mut().zip(shift.to_array()) {
                    *a = (*a as f64 + d) as f32;
                }
            }
        }
        plan.len = len;
        plan.clamped = clamped;
        plan.has_phase = st.has_override;
        if st.has_override {
            plan.phase.copy_from_slice(&st.override_phase);
            st.has_override = false;
        }
        plan.active = true;
        if clamped {
            StepFlags::CLAMPED
        } else {
            StepFlags::NONE
        }
    }

    /// Does the work a new target costs now (the `target` and `phase` graphs and the warm-up
    /// steps) instead of at the next step, which then costs a steady step. Returns whether
    /// there was a pending target. The result is the one the next step would have computed.
    /// On error the target stays pending and nothing else changes.
    pub fn prepare(&mut self) -> Result<bool> {
        if !self.st.plan.active {
            return Ok(false);
        }
        self.with_engine(|e, one| e.resolve_pending(one, &[0]).map(|_| true))
    }

    /// The residual of the last arrival since the last `set_target` (`None` before it).
    pub fn arrival(&self) -> Option<Arrival> {
        self.arrival
    }

    /// Moves and turns the whole history rigidly so that the newest root is at `root_pos`
    /// (native, metres) facing `heading` (radians about +Y, 0 facing +Z): a spawn or a teleport.
    /// Joint rotations and the hips' offset are unchanged; root motion restarts. Refused during
    /// a transition or with a target pending ([`Error::InvalidArgument`]): place the character
    /// before `set_target`, or once it holds.
    pub fn place(&mut self, root_pos: [f32; 3], heading: f32) -> Result<()> {
        check_within_limit("root position", &root_pos, "metres")?;
        check_finite("heading", &[heading])?;
        if self.is_in_transition() {
            return Err(Error::InvalidArgument(
                "the character is in a transition (or has a target pending): place it before \
                 set_target or once it holds"
                    .into(),
            ));
        }
        let (p0, r0) = root_of(self.current_pose());
        let turn = yaw_quat(heading - heading_of(r0));
        let to = Vec3::from_array(root_pos);
        let n = self.lay.pose;
        let move_pose = |pose: &mut [f32]| {
            let p = to + quat_apply(turn, Vec3::from_slice(&pose[0..3]) - p0);
            let q = quat_normalize(quat_mul(turn, Quat::from_slice(&pose[3..7])));
            pose[0..3].copy_from_slice(&p.to_array());
            pose[3..7].copy_from_slice(&q.to_array());
        };
        self.st.hist.chunks_exact_mut(n).for_each(move_pose);
        self.st.adv.ready = false;
        let (p, r) = root_of(self.current_pose());
        self.st.emitted_pos = p;
        self.st.emitted_rot = r;
        self.st.motion = RootMotion::default();
        Ok(())
    }

    /// Advances one model frame and writes the pose (`10 + 4·J` floats) into `out`.
    pub fn step(&mut self, out: &mut [f32]) -> Result<StepFlags> {
        if out.len() != self.lay.pose {
            return Err(Error::WrongSize(format!(
                "step output: {} floats, a pose has {}",
                out.len(),
                self.lay.pose
            )));
        }
        self.step_inner(out)
    }

    fn step_inner(&mut self, out: &mut [f32]) -> Result<StepFlags> {
        let mut flags = [StepFlags::NONE];
        let stride = out.len();
        self.with_engine(|e, one| e.step_group(one, &[0], out, stride, &mut flags))?;
        Ok(flags[0])
    }

    /// Runs `f` on this character (as a group of one) with its own engine.
    fn with_engine<R>(
        &mut self,
        f: impl FnOnce(&mut Engine, &mut [&mut Character]) -> Result<R>,
    ) -> Result<R> {
        let mut engine = match self.engine.take() {
            Some(e) => e,
            None => Box::new(Engine::new(&self.model, &self.lay, 1, false)?),
        };
        let r = {
            let mut one = [&mut *self];
            f(&mut engine, &mut one)
        };
        self.engine = Some(engine);
        r
    }

    /// Advances by `dt_seconds` of engine time: steps the model as many frames as have elapsed
    /// (at most one second's worth; longer gaps are dropped) and writes the pose interpolated
    /// between the last two model frames (positions lerp, rotations slerp). The output shows
    /// the model time one frame back: it lags the newest model frame by up to one frame.
    /// Returns the union of the flags of the steps taken, or the current status when none was
    /// due. Root motion is reported between consecutive `advance` outputs. An error in the
    /// first model frame leaves the character as it was; one in a later frame keeps the frames
    /// stepped before it.
    pub fn advance(&mut self, dt_seconds: f32, out: &mut [f32]) -> Result<StepFlags> {
        let n = self.lay.pose;
        if out.len() != n {
            return Err(Error::WrongSize(format!(
                "advance output: {} floats, a pose has {n}",
                out.len()
            )));
        }
        if !(dt_seconds.is_finite() && dt_seconds >= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "dt = {dt_seconds} s must be finite and >= 0"
            )));
        }
        let was_ready = self.st.adv.ready;
        if !was_ready {
            let s = self.slot(CONTEXT - 1);
            let (hist, adv) = (&self.st.hist, &mut self.st.adv);
            adv.prev.copy_from_slice(&hist[s * n..(s + 1) * n]);
            adv.cur.copy_from_slice(&hist[s * n..(s + 1) * n]);
            adv.acc = 0.0;
            adv.ready = true;
        }
        let (emit_pos, emit_rot) = (self.st.emitted_pos, self.st.emitted_rot);
        let max_steps = (self.lay.fps.ceil() as f64).max(1.0);
        let mut acc = self.st.adv.acc + dt_seconds as f64 * self.lay.fps as f64;
        if acc >= max_steps + 1.0 {
            acc = max_steps + acc.fract();
        }
        let mut flags = StepFlags::NONE;
        let mut stepped = false;
        while acc >= 1.0 {
            let mut tmp = std::mem::take(&mut self.st.adv.tmp);
            let r = self.step_inner(&mut tmp);
            let adv = &mut self.st.adv;
            adv.tmp = tmp;
            let f = match r {
                Ok(f) => f,
                Err(e) => {
                    (self.st.emitted_pos, self.st.emitted_rot) = (emit_pos, emit_rot);
                    if !stepped {
                        // Nothing was stepped: undo the set-up too (the state is as before).
                        adv.ready = was_ready;
                    }
                    return Err(e);
                }
            };
            std::mem::swap(&mut adv.prev, &mut adv.cur);
            std::mem::swap(&mut adv.cur, &mut adv.tmp);
            flags |= f;
            stepped = true;
            acc -= 1.0;
            adv.acc = acc;
        }
        self.st.adv.acc = acc;
        lerp_pose(&self.st.adv.prev, &self.st.adv.cur, acc as f32, out);
        if !stepped {
            flags = if self.is_in_transition() {
                let c = if self.st.plan.active {
                    self.st.plan.clamped
                } else {
                    self.st.tr.clamped
                };
                StepFlags::IN_TRANSITION
                    | if c {
                        StepFlags::CLAMPED
                    } else {
                        StepFlags::NONE
                    }
            } else {
                StepFlags::HOLDING
            };
        }
        self.st.emitted_pos = emit_pos;
        self.st.emitted_rot = emit_rot;
        self.emit(out);
        Ok(flags)
    }

    // --- history ---------------------------------------------------------------------------

    #[inline]
    pub(crate) fn slot(&self, i: usize) -> usize {
        (self.st.head + i) % CONTEXT
    }
    /// Pose `i` of the history, 0 the oldest, `CONTEXT − 1` the newest.
    pub(crate) fn hist_pose(&self, i: usize) -> &[f32] {
        let s = self.slot(i);
        &self.st.hist[s * self.lay.pose..(s + 1) * self.lay.pose]
    }
    fn append(&mut self, pose: &[f32], generated: bool) {
        let n = self.lay.pose;
        let s = self.st.head;
        self.st.hist[s * n..(s + 1) * n].copy_from_slice(pose);
        self.st.generated[s] = generated;
        self.st.head = (s + 1) % CONTEXT;
    }

    /// Root motion from the last emitted pose to `pose`, which becomes the last emitted.
    fn emit(&mut self, pose: &[f32]) {
        let (p, r) = root_of(pose);
        let d = p - self.st.emitted_pos;
        let inv = quat_inv(self.st.emitted_rot);
        let dq = quat_mul(inv, r);
        let mut yaw = 2.0 * dq.y.atan2(dq.w);
        if yaw > std::f32::consts::PI {
            yaw -= std::f32::consts::TAU;
        } else if yaw <= -std::f32::consts::PI {
            yaw += std::f32::consts::TAU;
        }
        self.st.motion = RootMotion {
            delta_pos: d.to_array(),
            delta_pos_local: quat_apply(inv, d).to_array(),
            delta_yaw: yaw,
        };
        self.st.emitted_pos = p;
        self.st.emitted_rot = r;
    }

    // --- engine hooks (crate::batch) --------------------------------------------------------

    /// First half of resolving the plan: context and target features into the scratch and
    /// `target_row` (the `target` graph input). Returns whether the initial phase needs the
    /// `phase` graph. Changes no state.
    pub(crate) fn prepare_plan(&mut self, target_row: &mut [f32]) -> bool {
        let Character { lay, st, sc, .. } = self;
        let (skel, j, n) = (&lay.skel, lay.joints, lay.pose);
        for i in 0..CONTEXT {
            let s = (st.head + i) % CONTEXT;
            pose_to_global(
                skel,
                &st.hist[s * n..(s + 1) * n],
                &mut sc.gpos[i * j..(i + 1) * j],
                &mut sc.grot[i * j..(i + 1) * j],
            );
        }
        let frame = canonical_frame(skel, &sc.gpos[(CONTEXT - 1) * j..]);
        for i in 0..CONTEXT {
            pos_rot_features(
                skel,
                &frame,
                &sc.gpos[i * j..(i + 1) * j],
                &sc.grot[i * j..(i + 1) * j],
                &mut sc.p[i * lay.pos..(i + 1) * lay.pos],
                &mut sc.r6[i * lay.rot..(i + 1) * lay.rot],
            );
        }
        let plan = &st.plan;
        for (k, pose) in [&plan.target_prev, &plan.target].into_iter().enumerate() {
            let (gp, gr) = (
                &mut sc.tgpos[k * j..(k + 1) * j],
                &mut sc.tgrot[k * j..(k + 1) * j],
            );
            pose_to_global(skel, pose, gp, gr);
            pos_rot_features(
                skel,
                &frame,
                gp,
                gr,
                &mut sc.tp[k * lay.pos..(k + 1) * lay.pos],
                &mut sc.tr6[k * lay.rot..(k + 1) * lay.rot],
            );
        }
        let (tp0, tp1) = sc.tp.split_at(lay.pos);
        state_features(tp1, tp0, &sc.tr6[lay.rot..], target_row);
        let nx = &mut sc.next;
        nx.frame = frame;
        nx.len = plan.len;
        nx.k = 0;
        nx.clamped = plan.clamped;
        nx.target_pos.copy_from_slice(tp1);
        nx.target_rot.copy_from_slice(&sc.tr6[lay.rot..]);
        nx.eps.copy_from_slice(&plan.eps);
        nx.h.fill(0.0);
        nx.c.fill(0.0);
        if plan.has_phase {
            nx.phase.copy_from_slice(&plan.phase);
            false
        } else if st.has_carried && st.generated.iter().all(|&g| g) {
            nx.phase.copy_from_slice(&st.carried);
            false
        } else {
            true
        }
    }

    /// The `phase` graph input (`9 × 3·J`) from the context globals of `prepare_plan`.
    pub(crate) fn write_phase_context(&self, row: &mut [f32]) {
        pae_features(&self.lay.skel, &self.sc.gpos, row);
    }

    /// Last half of resolving the plan: the prepared transition becomes the current one.
    pub(crate) fn commit_plan(&mut self) {
        let (l, sc) = (&self.lay, &mut self.sc);
        let (p8, p9) = (&sc.p[8 * l.pos..9 * l.pos], &sc.p[9 * l.pos..10 * l.pos]);
        for i in 0..l.pos {
            sc.next.vel[i] = p9[i] - p8[i];
        }
        sc.next.pos.copy_from_slice(p9);
        sc.next.rot.copy_from_slice(&sc.r6[9 * l.rot..10 * l.rot]);
        sc.next.active = true;
        std::mem::swap(&mut self.st.tr, &mut sc.next);
        self.st.plan.active = false;
    }

    /// Undoes [`Character::commit_plan`] when the step it was resolved for fails: the
    /// transition before it comes back (the swap left it in the scratch) and the plan is pending
    /// again, so the character is as it was before the call.
    pub(crate) fn uncommit_plan(&mut self) {
        std::mem::swap(&mut self.st.tr, &mut self.sc.next);
        self.st.plan.active = true;
    }

    /// Takes one step's network outputs (this character's rows), post-processes, appends the
    /// pose to the history and writes it to `out`.
    pub(crate) fn commit_step(&mut self, outs: [&[f32]; 6], out: &mut [f32]) -> StepFlags {
        let tr = &mut self.st.tr;
        tr.pos.copy_from_slice(outs[0]);
        tr.vel.copy_from_slice(outs[1]);
        tr.rot.copy_from_slice(outs[2]);
        tr.phase.copy_from_slice(outs[3]);
        tr.h.copy_from_slice(outs[4]);
        tr.c.copy_from_slice(outs[5]);
        tr.k += 1;
        let skel = &self.lay.skel;
        self.post
            .run(skel, &tr.pos, &tr.rot, &mut self.sc.x, &mut self.sc.q);
        for (x, q) in self.sc.x.iter_mut().zip(self.sc.q.iter_mut()) {
            *x = tr.frame.from_canonical_pos(*x);
            *q = tr.frame.from_canonical_rot(*q);
        }
        let n = self.lay.pose;
        let s = self.st.head;
        crate::features::global_to_pose(
            skel,
            &self.sc.x,
            &self.sc.q,
            &mut self.st.hist[s * n..(s + 1) * n],
        );
        self.st.generated[s] = true;
        self.st.head = (s + 1) % CONTEXT;
        out[..n].copy_from_slice(&self.st.hist[s * n..(s + 1) * n]);
        self.st.carried.copy_from_slice(&tr.phase);
        self.st.has_carried = true;
        let c = if tr.clamped {
            StepFlags::CLAMPED
        } else {
            StepFlags::NONE
        };
        let range = match self.model.pose_range() {
            Some(r) if r.outside(&out[..n]).is_some() => StepFlags::OUT_OF_RANGE,
            _ => StepFlags::NONE,
        };
        if tr.k >= tr.len {
            tr.active = false;
            self.arrival = Some(arrival_residual(&out[..n], &self.st.plan.target));
            StepFlags::ARRIVED | c | range
        } else {
            StepFlags::IN_TRANSITION | c | range
        }
    }

    /// A holding step: the newest pose again.
    pub(crate) fn hold(&mut self, out: &mut [f32]) -> StepFlags {
        let n = self.lay.pose;
        let s = self.slot(CONTEXT - 1);
        out[..n].copy_from_slice(&self.st.hist[s * n..(s + 1) * n]);
        StepFlags::HOLDING
    }

    /// Bookkeeping after any step.
    pub(crate) fn finish_step(&mut self, flags: StepFlags, out: &[f32]) {
        self.st.last_flags = flags;
        self.emit(&out[..self.lay.pose]);
    }

    // --- save / restore ---------------------------------------------------------------------

    /// A fingerprint of the model: manifest, graphs, built-in styles and starts.
    pub fn model_fingerprint(&self) -> u64 {
        *self
            .fingerprint
            .get_or_init(|| model_fingerprint(&self.model))
    }

    /// The whole character state as a versioned blob (magic `RSMT`, version, model fingerprint,
    /// every field, checksum). Restore it with [`Character::restore_state`] on a character of
    /// the same model.
    pub fn save_state(&self) -> Vec<u8> {
        let mut w = Writer(Vec::with_capacity(
            1024 + 4 * (CONTEXT * self.lay.pose + 8 * self.lay.hidden),
        ));
        w.0.extend_from_slice(BLOB_MAGIC);
        w.u32(BLOB_VERSION);
        w.u32(BLOB_KIND_CHARACTER);
        w.u64(self.model_fingerprint());
        for d in self.blob_dims() {
            w.u32(d);
        }
        let st = &self.st;
        w.u64(st.seed);
        w.0.extend_from_slice(&st.rng.get_seed());
        w.u64(st.rng.get_stream());
        w.0.extend_from_slice(&st.rng.get_word_pos().to_le_bytes());
        w.f32(st.noise_scale);
        match &st.style {
            None => w.u8(0),
            Some(s) => match s.name() {
                Some(name) => {
                    w.u8(1);
                    w.u32(name.len() as u32);
                    w.0.extend_from_slice(name.as_bytes());
                }
                None => {
                    w.u8(2);
                    w.u32(s.style_frames() as u32);
                    for c in s.caches() {
                        w.f32s(c);
                    }
                }
            },
        }
        w.u32(st.head as u32);
        for g in st.generated {
            w.u8(g as u8);
        }
        w.f32s(&st.hist);
        w.u8(st.has_carried as u8);
        w.f32s(&st.carried);
        w.u8(st.has_override as u8);
        w.f32s(&st.override_phase);
        let tr = &st.tr;
        w.u8(tr.active as u8);
        w.f32s(&tr.frame.yaw.to_array());
        w.f32s(&tr.frame.centre.to_array());
        w.f32(tr.frame.scale);
        w.u32(tr.len);
        w.u32(tr.k);
        w.u8(tr.clamped as u8);
        for v in [
            &tr.target_pos,
            &tr.target_rot,
            &tr.latent,
            &tr.eps,
            &tr.pos,
            &tr.vel,
            &tr.rot,
            &tr.phase,
            &tr.h,
            &tr.c,
        ] {
            w.f32s(v);
        }
        let pl = &st.plan;
        w.u8(pl.active as u8);
        w.f32s(&pl.target);
        w.f32s(&pl.target_prev);
        w.u32(pl.len);
        w.u8(pl.clamped as u8);
        w.f32s(&pl.eps);
        w.u8(pl.has_phase as u8);
        w.f32s(&pl.phase);
        w.u32(st.last_flags.0);
        w.f32s(&st.emitted_pos.to_array());
        w.f32s(&st.emitted_rot.to_array());
        w.f32s(&st.motion.delta_pos);
        w.f32s(&st.motion.delta_pos_local);
        w.f32(st.motion.delta_yaw);
        // Before the first advance (and after anything that resets it) the interpolation
        // frames are unused: zeros, so that the blob depends only on what the character does.
        w.u8(st.adv.ready as u8);
        if st.adv.ready {
            w.f64(st.adv.acc);
            w.f32s(&st.adv.prev);
            w.f32s(&st.adv.cur);
        } else {
            w.f64(0.0);
            for _ in 0..2 * st.adv.prev.len() {
                w.f32(0.0);
            }
        }
        let sum = checksum(&w.0);
        w.u64(sum);
        w.0
    }

    /// Restores a blob of [`Character::save_state`]. A blob of another model, another version,
    /// or a damaged one is an error and leaves the character untouched.
    pub fn restore_state(&mut self, blob: &[u8]) -> Result<()> {
        let st = self.parse_state(blob)?;
        self.st = st;
        self.arrival = None;
        Ok(())
    }

    fn blob_dims(&self) -> [u32; 7] {
        let l = &self.lay;
        [
            l.joints,
            l.pos_joints,
            l.phase,
            l.enc,
            l.hidden,
            l.style,
            CONTEXT,
        ]
        .map(|d| d as u32)
    }

    fn parse_state(&self, blob: &[u8]) -> Result<State> {
        let bad = |m: &str| Error::InvalidArgument(format!("character state blob: {m}"));
        if blob.len() < 24 || &blob[..4] != BLOB_MAGIC {
            return Err(bad("not a character state (no RSMT magic)"));
        }
        let (body, tail) = blob.split_at(blob.len() - 8);
        let mut r = Reader { b: body, at: 4 };
        let version = r.u32()?;
        if version != BLOB_VERSION {
            return Err(Error::VersionMismatch(format!(
                "character state blob version {version}, this build reads {BLOB_VERSION}"
            )));
        }
        if r.u32()? != BLOB_KIND_CHARACTER {
            return Err(bad("not a character state"));
        }
        if u64::from_le_bytes(tail.try_into().expect("8 bytes")) != checksum(body) {
            return Err(bad("damaged (checksum mismatch)"));
        }
        if r.u64()? != self.model_fingerprint() {
            return Err(bad("saved from another model"));
        }
        for d in self.blob_dims() {
            if r.u32()? != d {
                return Err(bad("sizes do not match this model"));
            }
        }
        let l = &self.lay;
        let n = l.pose;
        let seed = r.u64()?;
        let rng_seed: [u8; 32] = r.bytes(32)?.try_into().expect("32 bytes");
        let stream = r.u64()?;
        let word_pos = u128::from_le_bytes(r.bytes(16)?.try_into().expect("16 bytes"));
        let mut rng = ChaCha8Rng::from_seed(rng_seed);
        rng.set_stream(stream);
        rng.set_word_pos(word_pos);
        let noise_scale = r.f32()?;
        if !(noise_scale.is_finite() && noise_scale >= 0.0) {
            return Err(bad("bad noise scale"));
        }
        let style = match r.u8()? {
            0 => None,
            1 => {
                let len = r.u32()? as usize;
                let name = std::str::from_utf8(r.bytes(len)?).map_err(|_| bad("bad style name"))?;
                match &self.st.style {
                    Some(s) if s.name() == Some(name) => Some(s.clone()),
                    _ => Some(Style::builtin(&self.model, name)?),
                }
            }
            2 => {
                let tp = r.u32()? as usize;
                if tp == 0 || tp > (1 << 20) {
                    return Err(bad("bad style frames"));
                }
                let mut caches: [Vec<f32>; 8] = Default::default();
                for (i, c) in caches.iter_mut().enumerate() {
                    *c = r.f32s(if i % 4 < 2 { l.style } else { tp * l.style })?;
                }
                Some(Style::from_parts(&self.model, None, tp, caches)?)
            }
            _ => return Err(bad("bad style tag")),
        };
        let head = r.u32()? as usize;
        if head >= CONTEXT {
            return Err(bad("bad history head"));
        }
        let mut generated = [false; CONTEXT];
        for g in &mut generated {
            *g = r.flag()?;
        }
        let hist = r.f32s(CONTEXT * n)?;
        let has_carried = r.flag()?;
        let carried = r.f32s(l.phase)?;
        let has_override = r.flag()?;
        let override_phase = r.f32s(l.phase)?;
        let mut tr = Transition::new(l);
        tr.active = r.flag()?;
        let y = r.f32s(4)?;
        let c = r.f32s(3)?;
        tr.frame = CanonicalFrame {
            yaw: Quat::from_xyzw(y[0], y[1], y[2], y[3]),
            centre: Vec3::new(c[0], c[1], c[2]),
            scale: r.f32()?,
        };
        tr.len = r.u32()?;
        tr.k = r.u32()?;
        tr.clamped = r.flag()?;
        if tr.active && !(tr.len >= 1 && tr.k < tr.len && tr.len <= l.max_frames) {
            return Err(bad("bad transition counters"));
        }
        for v in [
            &mut tr.target_pos,
            &mut tr.target_rot,
            &mut tr.latent,
            &mut tr.eps,
            &mut tr.pos,
            &mut tr.vel,
            &mut tr.rot,
            &mut tr.phase,
            &mut tr.h,
            &mut tr.c,
        ] {
            let k = v.len();
            *v = r.f32s(k)?;
        }
        let plan = Plan {
            active: r.flag()?,
            target: r.f32s(n)?,
            target_prev: r.f32s(n)?,
            len: r.u32()?,
            clamped: r.flag()?,
            eps: r.f32s(l.noise)?,
            has_phase: r.flag()?,
            phase: r.f32s(l.phase)?,
        };
        if plan.active && !(plan.len >= l.min_frames && plan.len <= l.max_frames) {
            return Err(bad("bad planned duration"));
        }
        let last_flags = StepFlags(r.u32()?);
        if last_flags.0 & !StepFlags::ALL != 0 {
            return Err(bad("bad flags"));
        }
        let ep = r.f32s(3)?;
        let er = r.f32s(4)?;
        let motion = RootMotion {
            delta_pos: r.f32s(3)?.try_into().expect("3"),
            delta_pos_local: r.f32s(3)?.try_into().expect("3"),
            delta_yaw: r.f32()?,
        };
        let ready = r.flag()?;
        let acc = r.f64()?;
        if !(acc.is_finite() && (0.0..1.0).contains(&acc)) {
            return Err(bad("bad advance time"));
        }
        let adv = Advance {
            ready,
            acc,
            prev: r.f32s(n)?,
            cur: r.f32s(n)?,
            tmp: vec![0.0; n],
        };
        if r.at != body.len() {
            return Err(bad("trailing bytes"));
        }
        Ok(State {
            style,
            seed,
            rng,
            noise_scale,
            hist,
            head,
            generated,
            has_carried,
            carried,
            has_override,
            override_phase,
            tr,
            plan,
            last_flags,
            emitted_pos: Vec3::new(ep[0], ep[1], ep[2]),
            emitted_rot: Quat::from_xyzw(er[0], er[1], er[2], er[3]),
            motion,
            adv,
        })
    }
}

const _: () = {
    const fn send<T: Send>() {}
    const fn send_sync<T: Send + Sync>() {}
    send::<Character>();
    send::<crate::batch::BatchScratch>();
    send_sync::<Style>();
};

// ---------------------------------------------------------------------------------------------
// state blob

const BLOB_MAGIC: &[u8; 4] = b"RSMT";
const BLOB_VERSION: u32 = 1;
const BLOB_KIND_CHARACTER: u32 = 1;

struct Writer(Vec<u8>);
impl Writer {
    fn u8(&mut self, v: u8) {
        self.0.push(v)
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn f32(&mut self, v: f32) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.f32(*x)
        }
    }
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}
impl<'a> Reader<'a> {
    fn bytes(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or_else(|| Error::InvalidArgument("character state blob: truncated".into()))?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8> {
        Ok(self.bytes(1)?[0])
    }
    fn flag(&mut self) -> Result<bool> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(Error::InvalidArgument(
                "character state blob: bad flag byte".into(),
            )),
        }
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.bytes(4)?.try_into().expect("4")))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.bytes(8)?.try_into().expect("8")))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.bytes(8)?.try_into().expect("8")))
    }
    fn f32(&mut self) -> Result<f32> {
        let v = f32::from_le_bytes(self.bytes(4)?.try_into().expect("4"));
        if v.is_finite() {
            Ok(v)
        } else {
            Err(Error::NotFinite("character state blob: a value".into()))
        }
    }
    fn f32s(&mut self, k: usize) -> Result<Vec<f32>> {
        let raw = self.bytes(
            k.checked_mul(4)
                .ok_or_else(|| Error::InvalidArgument("blob size".into()))?,
        )?;
        let v: Vec<f32> = raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        check_finite("character state blob", &v)?;
        Ok(v)
    }
}

/// A fast 64-bit hash (8-byte words, multiply–xorshift), for fingerprints and checksums.
fn hash_bytes(mut h: u64, data: &[u8]) -> u64 {
    const K: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut words = data.chunks_exact(8);
    for w in &mut words {
        h = (h ^ u64::from_le_bytes(w.try_into().expect("8"))).wrapping_mul(K);
        h ^= h >> 29;
    }
    for &b in words.remainder() {
        h = (h ^ b as u64).wrapping_mul(K);
        h ^= h >> 29;
    }
    (h ^ data.len() as u64).wrapping_mul(K)
}

fn checksum(data: &[u8]) -> u64 {
    hash_bytes(0x5253_4D54_0000_0001, data)
}

/// Fingerprint of a model's content: the manifest (as JSON), every graph, built-in style and start.
pub fn model_fingerprint(model: &Model) -> u64 {
    let b = model.bundle();
    let mut h = hash_bytes(
        0x5253_4D54,
        serde_json::to_string(b.manifest())
            .unwrap_or_default()
            .as_bytes(),
    );
    for name in ["style", "target", "step", "phase", "pae"] {
        if let Some(g) = b.graph_bytes(name) {
            h = hash_bytes(h ^ name.len() as u64, g);
        }
    }
    for (_, s) in b.styles() {
        for t in &s.tensors {
            for x in t {
                h = (h ^ x.to_bits() as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            }
        }
    }
    for (_, c) in b.starts() {
        for x in &c.poses {
            h = (h ^ x.to_bits() as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::model::test_fixture as model;

    #[test]
    fn a_new_character_holds_its_start_pose() {
        let m = model();
        let mut c = Character::new(m.clone(), Start::Builtin("walk"), 1).unwrap();
        let mut out = vec![0.0; c.pose_floats()];
        assert_eq!(c.step(&mut out).unwrap(), StepFlags::HOLDING);
        let (frames, poses) = m.bundle().start_clip("walk").unwrap();
        assert_eq!(&out[..], &poses[(frames - 1) * c.pose_floats()..]);
        assert_eq!(c.root_motion(), RootMotion::default());
        assert!(Character::new(m.clone(), Start::Builtin("run"), 1).is_err());
        assert!(Character::new(m.clone(), Start::History(&poses[..9 * 102]), 1).is_err());
    }

    #[test]
    fn a_transition_runs_its_frames_then_holds() {
        let m = model();
        let mut c = Character::new(m.clone(), Start::Builtin("walk"), 1).unwrap();
        let target = c.current_pose().to_vec();
        assert_eq!(
            c.set_target(&target, None, Some([0.0, 0.0, 1.0]), 0.1)
                .unwrap(),
            StepFlags::CLAMPED
        );
        assert_eq!(c.frames_left(), 10);
        let mut out = vec![0.0; c.pose_floats()];
        for k in 0..10 {
            let f = c.step(&mut out).unwrap();
            let want = if k < 9 {
                StepFlags::IN_TRANSITION
            } else {
                StepFlags::ARRIVED
            } | StepFlags::CLAMPED;
            assert_eq!(f, want, "frame {k}");
            assert!(out.iter().all(|v| v.is_finite()));
        }
        let last = out.clone();
        assert_eq!(c.step(&mut out).unwrap(), StepFlags::HOLDING);
        assert_eq!(out, last);
    }

    #[test]
    fn poses_outside_the_trained_rotations_are_flagged() {
        use crate::model::test_fixture_with_range;
        use crate::pose_range::PoseRange;
        let j = model().manifest().joint_count();
        let mean: Vec<f32> = (0..j).flat_map(|_| [0.0, 0.0, 0.0, 1.0]).collect();
        let run = |range: Option<PoseRange>| -> Vec<StepFlags> {
            let mut c = Character::new(test_fixture_with_range(range), Start::Builtin("walk"), 1)
                .unwrap();
            let mut target = c.current_pose().to_vec();
            target[2] += 1.0;
            c.set_target(&target, None, None, 0.5).unwrap();
            let mut out = vec![0.0; c.pose_floats()];
            (0..15).map(|_| c.step(&mut out).unwrap()).collect()
        };
        let none = run(None);
        let wide = run(Some(PoseRange::new(&mean, &vec![std::f32::consts::PI; j]).unwrap()));
        // Ranges of zero: every generated pose of the random model is far outside them.
        let narrow = run(Some(PoseRange::new(&mean, &vec![0.0; j]).unwrap()));
        assert_eq!(none, wide);
        assert!(none.iter().all(|f| !f.contains(StepFlags::OUT_OF_RANGE)));
        for (a, b) in none.iter().zip(&narrow) {
            let generated = !a.contains(StepFlags::HOLDING);
            assert_eq!(b.contains(StepFlags::OUT_OF_RANGE), generated, "{a:?} {b:?}");
            assert_eq!(StepFlags(b.0 & !StepFlags::OUT_OF_RANGE.0), *a);
        }
    }

    #[test]
    fn placing_moves_and_turns_the_history_and_prepare_changes_nothing() {
        let m = model();
        let mut a = Character::new(m.clone(), Start::Builtin("walk"), 4).unwrap();
        let mut b = Character::new(m, Start::Builtin("walk"), 4).unwrap();
        let before = a.current_pose().to_vec();
        a.place([3.0, 0.0, -2.0], 1.0).unwrap();
        let (p, r) = root_of(a.current_pose());
        assert!((p - Vec3::new(3.0, 0.0, -2.0)).length() < 1e-5);
        assert!((heading_of(r) - 1.0).abs() < 1e-5);
        assert_eq!(&a.current_pose()[7..], &before[7..]);
        assert_eq!(a.root_motion(), RootMotion::default());
        b.place([3.0, 0.0, -2.0], 1.0).unwrap();
        let mut target = a.current_pose().to_vec();
        target[0] += 1.0;
        for c in [&mut a, &mut b] {
            c.set_target(&target, None, None, 0.6).unwrap();
        }
        assert!(a.place([0.0; 3], 0.0).is_err(), "a target is pending");
        assert!(b.prepare().unwrap());
        assert!(!b.prepare().unwrap());
        let (mut oa, mut ob) = (vec![0.0; a.pose_floats()], vec![0.0; b.pose_floats()]);
        for k in 0..18 {
            let (fa, fb) = (a.step(&mut oa).unwrap(), b.step(&mut ob).unwrap());
            assert_eq!(fa, fb);
            assert_eq!(oa, ob, "frame {k}: prepared and unprepared twins differ");
        }
        let arr = a.arrival().expect("arrived");
        assert!(arr.root_distance.is_finite() && arr.facing_error <= std::f32::consts::PI);
        assert!((arr.joint as usize) < a.lay.joints);
    }

    #[test]
    fn a_target_beyond_reach_is_moved_within_it() {
        let mut c = Character::new(model(), Start::Builtin("walk"), 1).unwrap();
        let mut target = c.current_pose().to_vec();
        target[2] += 90_000.0;
        let f = c.set_target(&target, None, None, 1.0).unwrap();
        assert_eq!(f, StepFlags::CLAMPED);
        let (here, _) = root_of(c.current_pose());
        let (planned, _) = root_of(&c.st.plan.target);
        let reach = MAX_TARGET_SPEED * c.st.plan.len as f32 / c.lay.fps;
        assert!(((planned - here).length() - reach).abs() < 1e-3);
        target[2] -= 90_000.0 - 1.0;
        assert_eq!(c.set_target(&target, None, None, 1.0).unwrap(), StepFlags::NONE);
    }

    #[test]
    fn bad_inputs_are_errors_that_change_nothing() {
        let m = model();
        let mut c = Character::new(m, Start::Builtin("walk"), 1).unwrap();
        let t = c.current_pose().to_vec();
        let blob = c.save_state();
        assert!(c.set_target(&t, None, None, 0.0).is_err());
        assert!(c.set_target(&t, None, None, -1.0).is_err());
        assert!(c.set_target(&t, None, None, f32::NAN).is_err());
        assert!(c.set_target(&t[1..], None, None, 1.0).is_err());
        assert!(c.set_target(&t, Some(&t), Some([0.0; 3]), 1.0).is_err());
        let mut bad = t.clone();
        bad[5] = f32::INFINITY;
        assert!(c.set_target(&bad, None, None, 1.0).is_err());
        assert!(c.set_target(&t, Some(&bad), None, 1.0).is_err());
        assert!(c.set_phase(&[0.0; 3]).is_err());
        assert!(c.push_frame(&bad).is_err());
        assert!(c.set_noise_scale(-1.0).is_err());
        assert_eq!(c.save_state(), blob);
    }

    #[test]
    fn noise_is_reproducible_from_the_seed_and_scales_to_zero() {
        let m = model();
        let run = |seed: u64, scale: f32| {
            let mut c = Character::new(m.clone(), Start::Builtin("walk"), seed).unwrap();
            c.set_noise_scale(scale).unwrap();
            let t = c.current_pose().to_vec();
            c.set_target(&t, None, None, 0.5).unwrap();
            c.st.plan.eps.clone()
        };
        assert_eq!(run(3, 1.0), run(3, 1.0));
        assert_ne!(run(3, 1.0), run(4, 1.0));
        assert!(run(3, 0.0).iter().all(|&x| x == 0.0));
        let e = run(5, 1.0);
        let var = e.iter().map(|x| x * x).sum::<f32>() / e.len() as f32;
        assert!(var > 0.02 && var < 1.0, "variance {var} for std 0.5");
    }

    #[test]
    fn damaged_or_foreign_blobs_are_rejected() {
        let m = model();
        let mut c = Character::new(m, Start::Builtin("walk"), 1).unwrap();
        let blob = c.save_state();
        let mut bad = blob.clone();
        bad[100] ^= 1;
        assert!(c.restore_state(&bad).is_err());
        assert!(c.restore_state(&blob[..blob.len() - 1]).is_err());
        assert!(c.restore_state(b"RSMT").is_err());
        let mut v2 = blob.clone();
        v2[4] = 2;
        assert!(matches!(
            c.restore_state(&v2),
            Err(Error::VersionMismatch(_))
        ));
        // another fingerprint, valid checksum
        let mut other = blob.clone();
        other[12] ^= 0xff;
        let body = other.len() - 8;
        let sum = checksum(&other[..body]);
        other[body..].copy_from_slice(&sum.to_le_bytes());
        let e = c.restore_state(&other).unwrap_err();
        assert!(e.to_string().contains("another model"), "{e}");
        c.restore_state(&blob).unwrap();
        assert_eq!(c.save_state(), blob);
    }

    #[test]
    fn advance_interpolates_between_model_frames() {
        let m = model();
        let mut a = Character::new(m.clone(), Start::Builtin("walk"), 1).unwrap();
        let mut b = Character::new(m, Start::Builtin("walk"), 1).unwrap();
        let t = a.current_pose().to_vec();
        let mut t2 = t.clone();
        t2[2] += 1.0;
        a.set_target(&t2, None, None, 1.0).unwrap();
        b.set_target(&t2, None, None, 1.0).unwrap();
        let n = a.pose_floats();
        let (mut f0, mut f1, mut out) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        b.step(&mut f0).unwrap();
        b.step(&mut f1).unwrap();
        let close = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f32::max)
        };
        // The output shows the model time one frame back: right after a step, the frame before it.
        a.advance(1.0 / 30.0, &mut out).unwrap();
        assert!(close(&out, &t) < 1e-5, "first advance: {}", close(&out, &t));
        assert_eq!(
            a.advance(0.5 / 30.0, &mut out).unwrap(),
            StepFlags::IN_TRANSITION
        );
        let mut mid = vec![0.0; n];
        lerp_pose(&t, &f0, 0.5, &mut mid);
        assert!(
            close(&out, &mid) < 1e-5,
            "half way to the first frame: {}",
            close(&out, &mid)
        );
        assert_eq!(
            a.advance(0.5 / 30.0, &mut out).unwrap(),
            StepFlags::IN_TRANSITION
        );
        assert!(
            close(&out, &f0) < 1e-5,
            "at the first frame: {}",
            close(&out, &f0)
        );
        a.advance(0.5 / 30.0, &mut out).unwrap();
        lerp_pose(&f0, &f1, 0.5, &mut mid);
        assert!(
            close(&out, &mid) < 1e-5,
            "half way to the second frame: {}",
            close(&out, &mid)
        );
        assert!(a.root_motion().delta_pos[2] != 0.0);
    }

    #[test]
    fn a_style_change_after_set_target_warms_up_under_the_old_style() {
        let m = model();
        let (_, clip) = m.bundle().start_clip("walk").unwrap();
        let other = Style::encode(&m, clip, m.manifest().fps).unwrap();
        let run = |resolve_first: bool, change: bool| {
            let mut c = Character::new(m.clone(), Start::Builtin("walk"), 9).unwrap();
            let mut t = c.current_pose().to_vec();
            t[2] += 1.0;
            c.set_target(&t, None, Some([0.0, 0.0, 1.0]), 0.8).unwrap();
            if resolve_first {
                c.with_engine(|e, one| e.resolve_pending(one, &[0]))
                    .unwrap();
                assert!(!c.st.plan.active && c.st.tr.active);
            }
            if change {
                c.set_style(other.clone()).unwrap();
            }
            let mut out = vec![0.0; c.pose_floats()];
            let mut all = Vec::new();
            for _ in 0..12 {
                c.step(&mut out).unwrap();
                all.extend_from_slice(&out);
            }
            all
        };
        assert_eq!(run(false, true), run(true, true));
        assert_ne!(
            run(false, true),
            run(false, false),
            "the two styles should move differently"
        );
    }
}
