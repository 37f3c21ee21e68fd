//! One animated character, mirroring `rsmt_train.rollout.ReferenceCharacter`.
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
//! The step path runs one way: [`Character`] (this file, the public API) hands its
//! [`state::CharacterState`] to the batch engine ([`crate::batch`]), which runs the networks and
//! calls the state's hooks; [`snapshot`] saves and restores the state.
//!
//! Poses in and out are native convention (bundle.md §6.1), metres. A steady-state `step`
//! allocates nothing in rsmt's own code (buffers are pre-sized here; tract may allocate in a run).

mod snapshot;
pub(crate) mod state;

use std::sync::{Arc, OnceLock};

use glam::{Quat, Vec3};
use rand_chacha::ChaCha8Rng;
use rand_core::RngCore;

use crate::batch::{Engine, sealed};
use crate::clock::{self, Clock, Tick, check_dt};
use crate::error::{Error, Result, check_finite};
use crate::features::{CONTEXT, Layout, check_pose_values, check_within_limit};
use crate::geometry::{quat_apply, quat_mul, quat_normalize, yaw_quat};
use crate::model::Model;
use crate::style::Style;

pub use snapshot::model_fingerprint;
pub use state::{Arrival, RootMotion, StepFlags};
use state::{CharacterState, heading_of, root_of};

/// Where a character's history comes from.
#[derive(Clone, Copy, Debug)]
pub enum Start<'a> {
    /// A built-in start clip of the bundle, by name.
    Builtin(&'a str),
    /// At least 10 poses (`frames × (10 + 4·J)` floats); the last 10 are used.
    History(&'a [f32]),
}

/// Average speed a target may ask of the root over its transition, m/s (a sprint). Farther
/// targets are moved toward the character until they fit, and flagged [`StepFlags::CLAMPED`].
pub const MAX_TARGET_SPEED: f32 = 8.0;

/// One animated character. `Send`; step different characters from different threads freely.
pub struct Character {
    /// What a step reads and writes: the batch engine steps it.
    state: CharacterState,
    /// The clock of [`Character::advance`] and [`crate::clock::advance_batch`].
    adv: Clock,
    /// The engine of this character's own steps (a batch of one), made at the first.
    engine: Option<Box<Engine>>,
    fingerprint: OnceLock<u64>,
}

impl std::fmt::Debug for Character {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Character")
            .field("model", &self.state.model.manifest().name)
            .field("flags", &self.state.last_flags)
            .field("frames_left", &self.frames_left())
            .finish_non_exhaustive()
    }
}

fn check_pose(layout: &Layout, what: &str, pose: &[f32]) -> Result<()> {
    if pose.len() != layout.pose {
        return Err(Error::WrongSize(format!(
            "{what}: {} floats, a pose has {}",
            pose.len(),
            layout.pose
        )));
    }
    check_pose_values(what, pose, layout.pose)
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

impl Character {
    /// A character at rest on its start history, with the model's first built-in style (if any)
    /// and noise from a ChaCha8 stream seeded with `seed`.
    pub fn new(model: Arc<Model>, start: Start<'_>, seed: u64) -> Result<Character> {
        let n = model.layout().pose;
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
        let context = history[history.len() - CONTEXT * n..].to_vec();
        let style = match model.manifest().styles.first() {
            Some(name) => Some(Style::builtin(&model, name)?),
            None => None,
        };
        Ok(Character {
            state: CharacterState::new(model, context, seed, style),
            adv: Clock::new(n),
            engine: None,
            fingerprint: OnceLock::new(),
        })
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.state.model
    }
    /// Floats per pose, `10 + 4·J`.
    pub fn pose_floats(&self) -> usize {
        self.state.layout().pose
    }
    pub fn seed(&self) -> u64 {
        self.state.seed
    }
    /// Flags of the last step.
    pub fn flags(&self) -> StepFlags {
        self.state.last_flags
    }
    /// Root motion between the last two emitted poses.
    pub fn root_motion(&self) -> RootMotion {
        self.state.motion
    }
    /// The newest pose of the history (the last emitted or pushed frame).
    pub fn current_pose(&self) -> &[f32] {
        self.state.history_pose(CONTEXT - 1)
    }
    /// Model frames left in the current (or planned) transition; 0 when holding.
    pub fn frames_left(&self) -> u32 {
        if self.state.plan.active {
            self.state.plan.len
        } else if self.state.transition.active {
            self.state.transition.len - self.state.transition.k
        } else {
            0
        }
    }
    /// Whether a target was set that neither a step nor [`Character::prepare`] has planned yet.
    pub fn has_pending_target(&self) -> bool {
        self.state.plan.active
    }
    pub fn is_in_transition(&self) -> bool {
        self.state.is_in_transition()
    }
    pub fn style(&self) -> Option<&Arc<Style>> {
        self.state.style.as_ref()
    }
    pub fn noise_scale(&self) -> f32 {
        self.state.noise_scale
    }

    /// Scales the noise of the next `set_target`s: ε ~ N(0, (scale · std)²) with the manifest's
    /// std; 0 gives the most likely motion, 1 (the default) the trained distribution.
    pub fn set_noise_scale(&mut self, scale: f32) -> Result<()> {
        if !(scale.is_finite() && scale >= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "noise scale = {scale} must be finite and >= 0"
            )));
        }
        self.state.noise_scale = scale;
        Ok(())
    }

    /// Attaches a style of this model; takes effect at the next step (also mid-transition).
    /// A plan still pending from `set_target` is resolved first, under the previous style.
    pub fn set_style(&mut self, style: Arc<Style>) -> Result<()> {
        if !style.is_for(&self.state.model) {
            return Err(Error::InvalidArgument(
                "the style was made for another model".into(),
            ));
        }
        let same = self
            .state
            .style
            .as_ref()
            .is_some_and(|s| Arc::ptr_eq(s, &style));
        if self.state.plan.active && !same && self.state.style.is_some() {
            // A pending plan warms up under the style it was set with, as if run at set_target.
            self.with_engine(|e, one| e.resolve_pending(one, &[0]))?;
        }
        self.state.style = Some(style);
        Ok(())
    }

    /// Encodes a clip (see [`Style::encode`]) and attaches it; returns the style for sharing.
    pub fn set_style_clip(&mut self, clip: &[f32], fps: f32) -> Result<Arc<Style>> {
        let s = Style::encode(&self.state.model, clip, fps)?;
        self.set_style(s.clone())?;
        Ok(s)
    }

    /// Appends a frame the engine animated; ends any transition.
    pub fn push_frame(&mut self, pose: &[f32]) -> Result<()> {
        check_pose(self.state.layout(), "pushed pose", pose)?;
        self.push_frames(pose)
    }

    /// Appends several frames (`k × (10 + 4·J)` floats, oldest first); all are validated first.
    pub fn push_frames(&mut self, poses: &[f32]) -> Result<()> {
        let n = self.state.layout().pose;
        if poses.is_empty() || !poses.len().is_multiple_of(n) {
            return Err(Error::WrongSize(format!(
                "push: {} floats is not whole {n}-float poses",
                poses.len()
            )));
        }
        check_pose_values("pushed pose", poses, n)?;
        for p in poses.chunks_exact(n) {
            self.state.append(p, false);
        }
        self.state.transition.active = false;
        self.state.plan.active = false;
        let (p, r) = root_of(self.current_pose());
        self.state.emitted_pos = p;
        self.state.emitted_rot = r;
        self.state.motion = RootMotion::default();
        self.adv.ready = false;
        self.state.last_flags = StepFlags::HOLDING;
        Ok(())
    }

    /// Overrides the initial phase (`2·P` floats) of the next transition.
    pub fn set_phase(&mut self, phase: &[f32]) -> Result<()> {
        if phase.len() != self.state.layout().phase {
            return Err(Error::WrongSize(format!(
                "phase: {} floats, expected {}",
                phase.len(),
                self.state.layout().phase
            )));
        }
        check_finite("phase", phase)?;
        self.state.override_phase.copy_from_slice(phase);
        self.state.has_override = true;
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
        let scale = self.state.noise_scale as f64 * self.state.layout().noise_std as f64;
        draw_normals(&mut self.state.rng, scale, &mut self.state.plan.eps);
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
        if eps.len() != self.state.layout().noise {
            return Err(Error::WrongSize(format!(
                "noise: {} floats, expected {}",
                eps.len(),
                self.state.layout().noise
            )));
        }
        check_finite("noise", eps)?;
        self.state.plan.eps.copy_from_slice(eps);
        Ok(self.record_plan(target, target_prev, root_velocity, len, clamped))
    }

    fn check_target(
        &self,
        target: &[f32],
        target_prev: Option<&[f32]>,
        root_velocity: Option<[f32; 3]>,
        seconds: f32,
    ) -> Result<(u32, bool)> {
        check_pose(self.state.layout(), "target", target)?;
        if let Some(p) = target_prev {
            check_pose(self.state.layout(), "target_prev", p)?;
            if root_velocity.is_some() {
                return Err(Error::InvalidArgument(
                    "give target_prev or root_velocity, not both".into(),
                ));
            }
        }
        if let Some(v) = root_velocity {
            check_within_limit("root_velocity", &v, "m/s")?;
        }
        self.state.layout().duration_frames(seconds)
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
        let fps = self.state.layout().fps;
        let reach = (MAX_TARGET_SPEED * len as f32 / fps) as f64;
        let (here, _) = root_of(self.current_pose());
        let here = here.as_dvec3();
        let away = Vec3::from_slice(&target[0..3]).as_dvec3() - here;
        let shift = if away.length() > reach {
            away.normalize() * reach - away
        } else {
            glam::DVec3::ZERO
        };
        let clamped = clamped || shift != glam::DVec3::ZERO;
        let state = &mut self.state;
        state.arrival = None;
        let plan = &mut state.plan;
        plan.target.copy_from_slice(target);
        plan.target_prev
            .copy_from_slice(target_prev.unwrap_or(target));
        if let Some(v) = root_velocity {
            for (a, vi) in plan.target_prev[0..3].iter_mut().zip(v) {
                *a -= vi / fps;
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
        plan.has_phase = state.has_override;
        if state.has_override {
            plan.phase.copy_from_slice(&state.override_phase);
            state.has_override = false;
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
        if !self.state.plan.active {
            return Ok(false);
        }
        self.with_engine(|e, one| e.resolve_pending(one, &[0]).map(|_| true))
    }

    /// The residual of the last arrival since the last `set_target` (`None` before it).
    pub fn arrival(&self) -> Option<Arrival> {
        self.state.arrival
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
        let n = self.state.layout().pose;
        let move_pose = |pose: &mut [f32]| {
            let p = to + quat_apply(turn, Vec3::from_slice(&pose[0..3]) - p0);
            let q = quat_normalize(quat_mul(turn, Quat::from_slice(&pose[3..7])));
            pose[0..3].copy_from_slice(&p.to_array());
            pose[3..7].copy_from_slice(&q.to_array());
        };
        self.state.history.chunks_exact_mut(n).for_each(move_pose);
        self.adv.ready = false;
        let (p, r) = root_of(self.current_pose());
        self.state.emitted_pos = p;
        self.state.emitted_rot = r;
        self.state.motion = RootMotion::default();
        Ok(())
    }

    /// Advances one model frame and writes the pose (`10 + 4·J` floats) into `out`.
    pub fn step(&mut self, out: &mut [f32]) -> Result<StepFlags> {
        if out.len() != self.state.layout().pose {
            return Err(Error::WrongSize(format!(
                "step output: {} floats, a pose has {}",
                out.len(),
                self.state.layout().pose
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
            None => Box::new(Engine::new(&self.state.model, 1, false)?),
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
    /// stepped before it. The clock is [`crate::clock`]'s; `advance_batch` there does this for
    /// many characters at once.
    pub fn advance(&mut self, dt_seconds: f32, out: &mut [f32]) -> Result<StepFlags> {
        let n = self.state.layout().pose;
        if out.len() != n {
            return Err(Error::WrongSize(format!(
                "advance output: {} floats, a pose has {n}",
                out.len()
            )));
        }
        check_dt(dt_seconds)?;
        let mut tick = Tick::begin(&mut self.adv, &self.state, dt_seconds);
        while tick.due() {
            let mut frame = std::mem::take(&mut self.adv.tmp);
            let r = self.step_inner(&mut frame);
            self.adv.tmp = frame;
            match r {
                Ok(f) => tick.stepped(&mut self.adv, f),
                Err(e) => {
                    tick.fail(&mut self.adv, &mut self.state);
                    return Err(e);
                }
            }
        }
        Ok(tick.finish(&mut self.adv, &mut self.state, out))
    }
}

#[allow(private_interfaces)] // see `batch::sealed`
impl sealed::HasState for Character {
    fn state(&self) -> &CharacterState {
        &self.state
    }
    fn state_mut(&mut self) -> &mut CharacterState {
        &mut self.state
    }
}

#[allow(private_interfaces)] // see `clock::sealed`
impl clock::sealed::HasClock for Character {
    fn clock_and_state(&mut self) -> (&mut Clock, &mut CharacterState) {
        (&mut self.adv, &mut self.state)
    }
}

const _: () = {
    const fn send<T: Send>() {}
    const fn send_sync<T: Send + Sync>() {}
    send::<Character>();
    send::<crate::batch::BatchScratch>();
    send_sync::<Style>();
};

#[cfg(test)]
mod tests {
    use super::*;

    use crate::batch::{BatchScratch, step_batch};
    use crate::clock::{ClockScratch, advance_batch};
    use crate::model::test_fixture as model;
    use crate::style::lerp_pose;

    /// The largest difference between two poses of one length.
    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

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
            let mut c =
                Character::new(test_fixture_with_range(range), Start::Builtin("walk"), 1).unwrap();
            let mut target = c.current_pose().to_vec();
            target[2] += 1.0;
            c.set_target(&target, None, None, 0.5).unwrap();
            let mut out = vec![0.0; c.pose_floats()];
            (0..15).map(|_| c.step(&mut out).unwrap()).collect()
        };
        let none = run(None);
        let wide = run(Some(
            PoseRange::new(&mean, &vec![std::f32::consts::PI; j]).unwrap(),
        ));
        // Ranges of zero: every generated pose of the random model is far outside them.
        let narrow = run(Some(PoseRange::new(&mean, &vec![0.0; j]).unwrap()));
        assert_eq!(none, wide);
        assert!(none.iter().all(|f| !f.contains(StepFlags::OUT_OF_RANGE)));
        for (a, b) in none.iter().zip(&narrow) {
            let generated = !a.contains(StepFlags::HOLDING);
            assert_eq!(
                b.contains(StepFlags::OUT_OF_RANGE),
                generated,
                "{a:?} {b:?}"
            );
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
        assert!((arr.joint as usize) < a.state.layout().joints);
    }

    #[test]
    fn a_target_beyond_reach_is_moved_within_it() {
        let mut c = Character::new(model(), Start::Builtin("walk"), 1).unwrap();
        let mut target = c.current_pose().to_vec();
        target[2] += 90_000.0;
        let f = c.set_target(&target, None, None, 1.0).unwrap();
        assert_eq!(f, StepFlags::CLAMPED);
        let (here, _) = root_of(c.current_pose());
        let (planned, _) = root_of(&c.state.plan.target);
        let reach = MAX_TARGET_SPEED * c.state.plan.len as f32 / c.state.layout().fps;
        assert!(((planned - here).length() - reach).abs() < 1e-3);
        target[2] -= 90_000.0 - 1.0;
        assert_eq!(
            c.set_target(&target, None, None, 1.0).unwrap(),
            StepFlags::NONE
        );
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
            c.state.plan.eps.clone()
        };
        assert_eq!(run(3, 1.0), run(3, 1.0));
        assert_ne!(run(3, 1.0), run(4, 1.0));
        assert!(run(3, 0.0).iter().all(|&x| x == 0.0));
        let e = run(5, 1.0);
        let var = e.iter().map(|x| x * x).sum::<f32>() / e.len() as f32;
        assert!(var > 0.02 && var < 1.0, "variance {var} for std 0.5");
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
        // The output shows the model time one frame back: right after a step, the frame before it.
        a.advance(1.0 / 30.0, &mut out).unwrap();
        assert!(
            max_diff(&out, &t) < 1e-5,
            "first advance: {}",
            max_diff(&out, &t)
        );
        assert_eq!(
            a.advance(0.5 / 30.0, &mut out).unwrap(),
            StepFlags::IN_TRANSITION
        );
        let mut mid = vec![0.0; n];
        lerp_pose(&t, &f0, 0.5, &mut mid);
        assert!(
            max_diff(&out, &mid) < 1e-5,
            "half way to the first frame: {}",
            max_diff(&out, &mid)
        );
        assert_eq!(
            a.advance(0.5 / 30.0, &mut out).unwrap(),
            StepFlags::IN_TRANSITION
        );
        assert!(
            max_diff(&out, &f0) < 1e-5,
            "at the first frame: {}",
            max_diff(&out, &f0)
        );
        a.advance(0.5 / 30.0, &mut out).unwrap();
        lerp_pose(&f0, &f1, 0.5, &mut mid);
        assert!(
            max_diff(&out, &mid) < 1e-5,
            "half way to the second frame: {}",
            max_diff(&out, &mid)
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
                assert!(!c.state.plan.active && c.state.transition.active);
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

    /// One frame: `batch` through [`step_batch`], `single` one by one (same flags asserted);
    /// returns the largest pose difference between the two.
    fn step_both(
        scratch: &mut BatchScratch,
        single: &mut [Character],
        batch: &mut [Character],
        frame: usize,
    ) -> f32 {
        let (count, n) = (batch.len(), batch[0].pose_floats());
        let mut outs = vec![0.0; count * n];
        let mut flags = vec![StepFlags::NONE; count];
        let mut refs: Vec<&mut Character> = batch.iter_mut().collect();
        step_batch(scratch, &mut refs, &mut outs, n, &mut flags).unwrap();
        let mut one = vec![0.0; n];
        let mut worst = 0.0f32;
        for (k, a) in single.iter_mut().enumerate() {
            let f = a.step(&mut one).unwrap();
            assert_eq!(f, flags[k], "frame {frame} character {k}");
            worst = worst.max(max_diff(&one, &outs[k * n..(k + 1) * n]));
        }
        worst
    }

    /// Four styles of one T': 14, 12, 3 and 2 characters. In a batch the first two get a
    /// shared-style run each, the others the per-row run, and warm-ups split the same way
    /// (`batch::tests`); mid-way the first 14 change style. One by one, every character runs the
    /// shared plan at batch 1.
    #[test]
    fn a_batch_of_mixed_styles_equals_one_by_one() {
        let m = model();
        let (_, walk) = m.bundle().start_clip("walk").unwrap();
        let n = m.manifest().skeleton.joints.len() * 4 + 10;
        let frames = walk.len() / n;
        let len = frames.min(40);
        // Four distinct styles of one T': the start clip with its root travel scaled.
        let styles: Vec<Arc<Style>> = (0..4)
            .map(|k| {
                let mut clip = walk[..len * n].to_vec();
                for f in clip.chunks_mut(n) {
                    for x in &mut f[..3] {
                        *x *= 1.0 + 0.5 * k as f32;
                    }
                }
                Style::encode(&m, &clip, m.manifest().fps).unwrap()
            })
            .collect();
        assert_eq!(styles[0].style_frames(), styles[3].style_frames());
        let apart = |a: &Style, b: &Style| {
            a.caches()
                .iter()
                .zip(b.caches())
                .flat_map(|(x, y)| x.iter().zip(y.iter()).map(|(p, q)| (p - q).abs()))
                .fold(0.0f32, f32::max)
        };
        assert!(
            apart(&styles[0], &styles[3]) > 1e-2,
            "the styles must differ"
        );
        let which = |c: usize| match c {
            0..14 => 0,
            14..26 => 1,
            26..29 => 2,
            _ => 3,
        };
        let make = |c: usize| {
            let mut ch = Character::new(m.clone(), Start::Builtin("walk"), c as u64).unwrap();
            ch.set_style(styles[which(c)].clone()).unwrap();
            ch
        };
        let count = 31;
        let mut single: Vec<Character> = (0..count).map(make).collect();
        let mut batch: Vec<Character> = (0..count).map(make).collect();

        let mut scratch = BatchScratch::new();
        let mut worst = 0.0f32;
        for frame in 0..36 {
            if frame == 18 {
                // The first 14 change style: the first group's run now holds style 3 (16
                // rows), so its caches must be rewritten; style 0 is gone.
                for c in 0..14 {
                    single[c].set_style(styles[3].clone()).unwrap();
                    batch[c].set_style(styles[3].clone()).unwrap();
                }
            }
            if frame % 12 == 0 {
                // Re-targets mid-way, so warm-ups of both kinds run again.
                for (k, (a, b)) in single.iter_mut().zip(batch.iter_mut()).enumerate() {
                    let mut t = a.current_pose().to_vec();
                    t[0] += 0.3 * (k % 4) as f32;
                    t[2] += 1.0 + 0.1 * frame as f32;
                    let secs = 0.5 + 0.05 * k as f32;
                    a.set_target(&t, None, Some([0.0, 0.0, 1.0]), secs).unwrap();
                    b.set_target(&t, None, Some([0.0, 0.0, 1.0]), secs).unwrap();
                }
            }
            worst = worst.max(step_both(&mut scratch, &mut single, &mut batch, frame));
        }
        assert!(
            worst <= 1e-5,
            "batch vs one-by-one: max abs difference {worst:e}"
        );
    }

    #[test]
    fn a_batch_with_holding_and_planning_characters_equals_one_by_one() {
        let m = model();
        let make = |seed: u64| Character::new(m.clone(), Start::Builtin("walk"), seed).unwrap();
        let mut single: Vec<Character> = (0..4).map(make).collect();
        let mut batch: Vec<Character> = (0..4).map(make).collect();
        for (k, (a, b)) in single.iter_mut().zip(batch.iter_mut()).enumerate() {
            if k == 3 {
                continue; // holds
            }
            let mut t = a.current_pose().to_vec();
            t[0] += 0.4 * k as f32;
            t[2] += 1.5;
            a.set_target(&t, None, Some([0.0, 0.0, 1.2]), 0.6 + 0.2 * k as f32)
                .unwrap();
            b.set_target(&t, None, Some([0.0, 0.0, 1.2]), 0.6 + 0.2 * k as f32)
                .unwrap();
        }
        let mut scratch = BatchScratch::new();
        let mut worst = 0.0f32;
        for frame in 0..30 {
            worst = worst.max(step_both(&mut scratch, &mut single, &mut batch, frame));
        }
        assert!(
            worst <= 1e-5,
            "batch vs one-by-one: max abs difference {worst:e}"
        );
        // Only single steps make a character's own engine.
        assert!(single.iter().all(|c| c.engine.is_some()));
        assert!(batch.iter().all(|c| c.engine.is_none()));
    }

    // --- clock::advance_batch against advance, as step_batch against step above -----------

    /// A character of the fixture model with a target `metres` ahead in `seconds`.
    fn walker(
        m: &std::sync::Arc<crate::model::Model>,
        seed: u64,
        metres: f32,
        seconds: f32,
    ) -> Character {
        let mut c = Character::new(m.clone(), Start::Builtin("walk"), seed).unwrap();
        let mut t = c.current_pose().to_vec();
        t[2] += metres;
        c.set_target(&t, None, None, seconds).unwrap();
        c
    }

    /// `advance_batch` over `chars` into fresh buffers: the poses (stride: one pose) and flags.
    fn advance_all(
        scratch: &mut BatchScratch,
        clocks: &mut ClockScratch,
        chars: &mut [Character],
        dt: f32,
    ) -> Result<(Vec<f32>, Vec<StepFlags>)> {
        let n = chars[0].pose_floats();
        let mut outs = vec![0.0; chars.len() * n];
        let mut flags = vec![StepFlags::NONE; chars.len()];
        let mut refs: Vec<&mut Character> = chars.iter_mut().collect();
        let order = |refs: &[&mut Character]| -> Vec<*const Character> {
            refs.iter().map(|c| &**c as *const Character).collect()
        };
        let before = order(&refs);
        let r = advance_batch(scratch, clocks, &mut refs, dt, &mut outs, n, &mut flags);
        assert_eq!(order(&refs), before, "the caller's order is restored");
        r?;
        Ok((outs, flags))
    }

    /// The shown pose is the last two model frames interpolated at the time elapsed since the
    /// newest: against the frames of a twin stepped one by one.
    #[test]
    fn the_pose_shown_is_interpolated_between_the_last_two_model_frames() {
        let m = model();
        let fps = m.manifest().fps;
        let mut chars = vec![walker(&m, 1, 1.0, 1.0)];
        let mut twin = walker(&m, 1, 1.0, 1.0);
        let n = twin.pose_floats();
        let mut frames = vec![twin.current_pose().to_vec()];
        let mut one = vec![0.0; n];
        for _ in 0..6 {
            twin.step(&mut one).unwrap();
            frames.push(one.clone());
        }
        let (mut scratch, mut clocks) = (BatchScratch::new(), ClockScratch::new());
        // 0.35 frames a call: never on a frame boundary in 15 calls.
        let dt = 0.35 / fps;
        let mut shown = vec![0.0; n];
        for k in 1..=15 {
            let (outs, flags) = advance_all(&mut scratch, &mut clocks, &mut chars, dt).unwrap();
            let t = 0.35 * k as f64;
            let (s, frac) = (t.floor() as usize, t.fract() as f32);
            let prev = &frames[s.saturating_sub(1)];
            lerp_pose(prev, &frames[s], frac, &mut shown);
            let d = max_diff(&outs, &shown);
            assert!(
                d <= 1e-5,
                "call {k}: {s} frames stepped, at {frac}: differs by {d}"
            );
            assert!(
                flags[0].contains(StepFlags::IN_TRANSITION),
                "call {k}: {:?}",
                flags[0]
            );
        }
    }

    /// Characters whose clocks are out of phase: in one call some are due a frame, some not.
    #[test]
    fn only_the_characters_due_a_frame_step() {
        let m = model();
        let fps = m.manifest().fps;
        let mut chars = vec![walker(&m, 1, 1.0, 1.0), walker(&m, 2, 1.5, 1.2)];
        let mut out = vec![0.0; chars[0].pose_floats()];
        chars[0].advance(0.6 / fps, &mut out).unwrap();
        let left = [chars[0].frames_left(), chars[1].frames_left()];
        let newest = chars[1].current_pose().to_vec();
        let (mut scratch, mut clocks) = (BatchScratch::new(), ClockScratch::new());
        let (outs, flags) = advance_all(&mut scratch, &mut clocks, &mut chars, 0.6 / fps).unwrap();
        assert_eq!(
            chars[0].frames_left(),
            left[0] - 1,
            "1.2 frames elapsed: one step"
        );
        assert_eq!(chars[1].frames_left(), left[1], "0.6 frames elapsed: none");
        assert_eq!(flags, [StepFlags::IN_TRANSITION; 2]);
        let n = out.len();
        let d = max_diff(&outs[n..], &newest);
        assert!(d <= 1e-6, "a clock just started shows the newest pose: {d}");
        assert_eq!(chars[1].root_motion(), Default::default());
    }

    /// Four characters (one holding) on an uneven engine clock, out of phase, one given a pushed
    /// frame and a new target mid-way: each shows what `Character::advance` shows alone, with the
    /// same flags and root motion, within the batch tolerance.
    #[test]
    fn a_batch_advance_equals_per_character_advance() {
        let m = model();
        let fps = m.manifest().fps;
        let make = |seed: u64| match seed {
            3 => Character::new(m.clone(), Start::Builtin("walk"), seed).unwrap(),
            _ => walker(&m, seed, 1.0 + 0.4 * seed as f32, 0.7 + 0.3 * seed as f32),
        };
        let mut batch: Vec<Character> = (0..4).map(make).collect();
        let mut alone: Vec<Character> = (0..4).map(make).collect();
        let n = batch[0].pose_floats();
        let mut out = vec![0.0; n];
        for c in [&mut batch[1], &mut alone[1]] {
            c.advance(0.45 / fps, &mut out).unwrap();
        }
        let dts = [
            1.0 / 60.0,
            1.0 / 144.0,
            0.0,
            0.1,
            1.0 / 30.0,
            0.05,
            1.0 / 60.0,
        ];
        let (mut scratch, mut clocks) = (BatchScratch::new(), ClockScratch::new());
        let mut worst = 0.0f32;
        let mut arrived = 0;
        for frame in 0..120 {
            if frame == 40 {
                for c in [&mut batch[2], &mut alone[2]] {
                    let mut p = c.current_pose().to_vec();
                    p[0] += 0.1;
                    c.push_frame(&p).unwrap();
                    p[2] += 1.0;
                    c.set_target(&p, None, None, 0.9).unwrap();
                }
            }
            let dt = dts[frame % dts.len()];
            let (outs, flags) = advance_all(&mut scratch, &mut clocks, &mut batch, dt).unwrap();
            for (k, (b, a)) in batch.iter().zip(alone.iter_mut()).enumerate() {
                let f = a.advance(dt, &mut out).unwrap();
                assert_eq!(flags[k], f, "frame {frame}, character {k}");
                worst = worst.max(max_diff(&outs[k * n..(k + 1) * n], &out));
                let (x, y) = (b.root_motion(), a.root_motion());
                let motion = [
                    max_diff(&x.delta_pos, &y.delta_pos),
                    max_diff(&x.delta_pos_local, &y.delta_pos_local),
                    (x.delta_yaw - y.delta_yaw).abs(),
                ];
                assert!(motion.iter().all(|&d| d <= 1e-5), "{x:?} vs {y:?}");
                arrived += f.contains(StepFlags::ARRIVED) as u32;
            }
        }
        assert!(worst <= 1e-5, "batch vs per-character advance: {worst:e}");
        assert_eq!(arrived, 3, "two targets and the mid-way one were reached");
        // Only single advances make a character's own engine.
        assert!(alone.iter().all(|c| c.engine.is_some()));
        assert!(batch.iter().all(|c| c.engine.is_none()));
    }

    #[test]
    fn a_long_gap_steps_one_second_and_no_time_steps_nothing() {
        let m = model();
        let fps = m.manifest().fps;
        let mut chars = vec![walker(&m, 7, 10.0, 80.0 / fps)];
        let (mut scratch, mut clocks) = (BatchScratch::new(), ClockScratch::new());
        let left = chars[0].frames_left();
        advance_all(&mut scratch, &mut clocks, &mut chars, 10.0).unwrap();
        assert_eq!(
            (left - chars[0].frames_left()) as f32,
            fps.ceil(),
            "a 10 s gap"
        );
        let (shown, _) = advance_all(&mut scratch, &mut clocks, &mut chars, 0.3 / fps).unwrap();
        let left = chars[0].frames_left();
        let (again, flags) = advance_all(&mut scratch, &mut clocks, &mut chars, 0.0).unwrap();
        assert_eq!(chars[0].frames_left(), left, "dt = 0 steps nothing");
        assert_eq!(again, shown, "and shows the same pose");
        assert_eq!(flags[0], StepFlags::IN_TRANSITION);
        assert_eq!(chars[0].root_motion(), Default::default());
    }

    #[test]
    fn bad_advance_batch_arguments_are_errors_that_change_nothing() {
        let m = model();
        let mut chars = vec![walker(&m, 1, 1.0, 1.0), walker(&m, 2, 1.0, 1.0)];
        let (mut scratch, mut clocks) = (BatchScratch::new(), ClockScratch::new());
        advance_all(&mut scratch, &mut clocks, &mut chars, 0.05).unwrap();
        let blobs: Vec<Vec<u8>> = chars.iter().map(|c| c.save_state()).collect();
        let n = chars[0].pose_floats();
        let mut refs: Vec<&mut Character> = chars.iter_mut().collect();
        let mut call = |dt, outs: &mut [f32], stride, flags: &mut [StepFlags]| {
            advance_batch(
                &mut scratch,
                &mut clocks,
                &mut refs,
                dt,
                outs,
                stride,
                flags,
            )
        };
        let mut outs = vec![7.0; 2 * n];
        let mut flags = vec![StepFlags::ARRIVED; 2];
        for dt in [f32::NAN, f32::INFINITY, -0.01] {
            let e = call(dt, &mut outs, n, &mut flags);
            assert!(
                matches!(e, Err(Error::InvalidArgument(_))),
                "dt {dt}: {e:?}"
            );
        }
        let mut short = vec![7.0; 2 * (n - 1)];
        let mut few = vec![StepFlags::ARRIVED; 1];
        let e = [
            call(0.1, &mut short, n - 1, &mut flags),
            call(0.1, &mut outs[..n], n, &mut flags),
            call(0.1, &mut outs, n, &mut few),
        ];
        assert!(
            e.iter().all(|r| matches!(r, Err(Error::WrongSize(_)))),
            "{e:?}"
        );
        assert!(
            outs.iter().chain(&short).all(|&x| x == 7.0),
            "outputs written"
        );
        assert!(flags.iter().chain(&few).all(|&f| f == StepFlags::ARRIVED));
        let after: Vec<Vec<u8>> = chars.iter().map(|c| c.save_state()).collect();
        assert_eq!(after, blobs);
    }
}
