//! A character's state as the batch engine ([`crate::batch`]) steps it: the history, the
//! transition and the plan it is resolved from, the noise stream, and the work buffers. The
//! engine calls the hooks here; [`super::Character`] is the public face that owns one.
//!
//! Poses are native convention, metres; the transition is in its canonical frame, cm.

use std::sync::Arc;

use glam::{Quat, Vec3};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;

use crate::features::{
    CONTEXT, Layout, canonical_frame, global_to_pose, pae_features, pos_rot_features,
    pose_to_global, state_features,
};
use crate::geometry::{CanonicalFrame, quat_apply, quat_inv, quat_mul, quat_normalize};
use crate::model::Model;
use crate::style::Style;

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
    pub(crate) const ALL: u32 = 31;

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
    pub fn new(layout: &Layout) -> Transition {
        Transition {
            active: false,
            frame: CanonicalFrame::default(),
            len: 0,
            k: 0,
            clamped: false,
            target_pos: vec![0.0; layout.pos],
            target_rot: vec![0.0; layout.rot],
            latent: vec![0.0; layout.enc],
            eps: vec![0.0; layout.noise],
            pos: vec![0.0; layout.pos],
            vel: vec![0.0; layout.pos],
            rot: vec![0.0; layout.rot],
            phase: vec![0.0; layout.phase],
            h: vec![0.0; layout.hidden],
            c: vec![0.0; layout.hidden],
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

impl Plan {
    pub fn new(layout: &Layout) -> Plan {
        Plan {
            active: false,
            target: vec![0.0; layout.pose],
            target_prev: vec![0.0; layout.pose],
            len: 0,
            clamped: false,
            eps: vec![0.0; layout.noise],
            has_phase: false,
            phase: vec![0.0; layout.phase],
        }
    }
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
    target_gpos: Vec<Vec3>,
    target_grot: Vec<Quat>,
    target_p: Vec<f32>,
    target_r6: Vec<f32>,
    /// Post-processing output, J each.
    x: Vec<Vec3>,
    q: Vec<Quat>,
    /// The transition being prepared from a plan.
    pub next: Transition,
}

impl Scratch {
    pub fn new(layout: &Layout) -> Scratch {
        let j = layout.joints;
        Scratch {
            gpos: vec![Vec3::ZERO; CONTEXT * j],
            grot: vec![Quat::IDENTITY; CONTEXT * j],
            p: vec![0.0; CONTEXT * layout.pos],
            r6: vec![0.0; CONTEXT * layout.rot],
            target_gpos: vec![Vec3::ZERO; 2 * j],
            target_grot: vec![Quat::IDENTITY; 2 * j],
            target_p: vec![0.0; 2 * layout.pos],
            target_r6: vec![0.0; 2 * layout.rot],
            x: vec![Vec3::ZERO; j],
            q: vec![Quat::IDENTITY; j],
            next: Transition::new(layout),
        }
    }
}

/// One character's state: what a snapshot saves (every field up to `scratch`) and what a step
/// reads and writes.
#[derive(Debug)]
pub(crate) struct CharacterState {
    pub model: Arc<Model>,
    pub style: Option<Arc<Style>>,
    pub seed: u64,
    pub rng: ChaCha8Rng,
    pub noise_scale: f32,
    /// `CONTEXT` poses by slot; `head` is the slot of the oldest.
    pub history: Vec<f32>,
    pub head: usize,
    pub generated: [bool; CONTEXT],
    pub has_carried: bool,
    pub carried: Vec<f32>,
    pub has_override: bool,
    pub override_phase: Vec<f32>,
    pub transition: Transition,
    pub plan: Plan,
    pub last_flags: StepFlags,
    pub emitted_pos: Vec3,
    pub emitted_rot: Quat,
    pub motion: RootMotion,
    /// Work buffers (not saved).
    pub scratch: Scratch,
    /// The residual of the last arrival since the last target (not saved).
    pub arrival: Option<Arrival>,
}

impl CharacterState {
    /// At rest on `history` (`CONTEXT` checked native poses, oldest first), holding.
    pub fn new(
        model: Arc<Model>,
        history: Vec<f32>,
        seed: u64,
        style: Option<Arc<Style>>,
    ) -> CharacterState {
        let layout = model.layout();
        let (emitted_pos, emitted_rot) = root_of(&history[(CONTEXT - 1) * layout.pose..]);
        CharacterState {
            style,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise_scale: 1.0,
            history,
            head: 0,
            generated: [false; CONTEXT],
            has_carried: false,
            carried: vec![0.0; layout.phase],
            has_override: false,
            override_phase: vec![0.0; layout.phase],
            transition: Transition::new(layout),
            plan: Plan::new(layout),
            last_flags: StepFlags::HOLDING,
            emitted_pos,
            emitted_rot,
            motion: RootMotion::default(),
            scratch: Scratch::new(layout),
            arrival: None,
            model,
        }
    }

    pub fn layout(&self) -> &Layout {
        self.model.layout()
    }

    /// In a transition or with a target pending.
    pub fn is_in_transition(&self) -> bool {
        self.plan.active || self.transition.active
    }

    // --- history ---------------------------------------------------------------------------

    #[inline]
    pub fn slot(&self, i: usize) -> usize {
        (self.head + i) % CONTEXT
    }
    /// Pose `i` of the history, 0 the oldest, `CONTEXT − 1` the newest.
    pub fn history_pose(&self, i: usize) -> &[f32] {
        let (s, n) = (self.slot(i), self.layout().pose);
        &self.history[s * n..(s + 1) * n]
    }
    pub fn append(&mut self, pose: &[f32], generated: bool) {
        let (s, n) = (self.head, self.model.layout().pose);
        self.history[s * n..(s + 1) * n].copy_from_slice(pose);
        self.generated[s] = generated;
        self.head = (s + 1) % CONTEXT;
    }

    /// Root motion from the last emitted pose to `pose`, which becomes the last emitted.
    pub fn emit(&mut self, pose: &[f32]) {
        let (p, r) = root_of(pose);
        let d = p - self.emitted_pos;
        let inv = quat_inv(self.emitted_rot);
        let dq = quat_mul(inv, r);
        let mut yaw = 2.0 * dq.y.atan2(dq.w);
        if yaw > std::f32::consts::PI {
            yaw -= std::f32::consts::TAU;
        } else if yaw <= -std::f32::consts::PI {
            yaw += std::f32::consts::TAU;
        }
        self.motion = RootMotion {
            delta_pos: d.to_array(),
            delta_pos_local: quat_apply(inv, d).to_array(),
            delta_yaw: yaw,
        };
        self.emitted_pos = p;
        self.emitted_rot = r;
    }

    // --- engine hooks (crate::batch) --------------------------------------------------------

    /// First half of resolving the plan: context and target features into the scratch and
    /// `target_row` (the `target` graph input). Returns whether the initial phase needs the
    /// `phase` graph. Changes no state.
    pub fn prepare_plan(&mut self, target_row: &mut [f32]) -> bool {
        let layout = self.model.layout();
        let scratch = &mut self.scratch;
        let (skel, j, n) = (&layout.skel, layout.joints, layout.pose);
        for i in 0..CONTEXT {
            let s = (self.head + i) % CONTEXT;
            pose_to_global(
                skel,
                &self.history[s * n..(s + 1) * n],
                &mut scratch.gpos[i * j..(i + 1) * j],
                &mut scratch.grot[i * j..(i + 1) * j],
            );
        }
        let frame = canonical_frame(skel, &scratch.gpos[(CONTEXT - 1) * j..]);
        for i in 0..CONTEXT {
            pos_rot_features(
                skel,
                &frame,
                &scratch.gpos[i * j..(i + 1) * j],
                &scratch.grot[i * j..(i + 1) * j],
                &mut scratch.p[i * layout.pos..(i + 1) * layout.pos],
                &mut scratch.r6[i * layout.rot..(i + 1) * layout.rot],
            );
        }
        let plan = &self.plan;
        for (k, pose) in [&plan.target_prev, &plan.target].into_iter().enumerate() {
            let (gp, gr) = (
                &mut scratch.target_gpos[k * j..(k + 1) * j],
                &mut scratch.target_grot[k * j..(k + 1) * j],
            );
            pose_to_global(skel, pose, gp, gr);
            pos_rot_features(
                skel,
                &frame,
                gp,
                gr,
                &mut scratch.target_p[k * layout.pos..(k + 1) * layout.pos],
                &mut scratch.target_r6[k * layout.rot..(k + 1) * layout.rot],
            );
        }
        let (prev_p, target_p) = scratch.target_p.split_at(layout.pos);
        let target_r6 = &scratch.target_r6[layout.rot..];
        state_features(target_p, prev_p, target_r6, target_row);
        let next = &mut scratch.next;
        next.frame = frame;
        next.len = plan.len;
        next.k = 0;
        next.clamped = plan.clamped;
        next.target_pos.copy_from_slice(target_p);
        next.target_rot.copy_from_slice(target_r6);
        next.eps.copy_from_slice(&plan.eps);
        next.h.fill(0.0);
        next.c.fill(0.0);
        if plan.has_phase {
            next.phase.copy_from_slice(&plan.phase);
            false
        } else if self.has_carried && self.generated.iter().all(|&g| g) {
            next.phase.copy_from_slice(&self.carried);
            false
        } else {
            true
        }
    }

    /// The `phase` graph input (`9 × 3·J`) from the context globals of `prepare_plan`.
    pub fn write_phase_context(&self, row: &mut [f32]) {
        pae_features(self.model.skeleton(), &self.scratch.gpos, row);
    }

    /// Last half of resolving the plan: the prepared transition becomes the current one.
    pub fn commit_plan(&mut self) {
        let (layout, scratch) = (self.model.layout(), &mut self.scratch);
        let pos = layout.pos;
        let (p8, p9) = (&scratch.p[8 * pos..9 * pos], &scratch.p[9 * pos..10 * pos]);
        for i in 0..pos {
            scratch.next.vel[i] = p9[i] - p8[i];
        }
        scratch.next.pos.copy_from_slice(p9);
        scratch
            .next
            .rot
            .copy_from_slice(&scratch.r6[9 * layout.rot..10 * layout.rot]);
        scratch.next.active = true;
        std::mem::swap(&mut self.transition, &mut scratch.next);
        self.plan.active = false;
    }

    /// Undoes [`CharacterState::commit_plan`] when the step it was resolved for fails: the
    /// transition before it comes back (the swap left it in the scratch) and the plan is pending
    /// again, so the character is as it was before the call.
    pub fn uncommit_plan(&mut self) {
        std::mem::swap(&mut self.transition, &mut self.scratch.next);
        self.plan.active = true;
    }

    /// Takes one step's network outputs (this character's rows), post-processes, appends the
    /// pose to the history and writes it to `out`.
    pub fn commit_step(&mut self, outs: [&[f32]; 6], out: &mut [f32]) -> StepFlags {
        let model = &*self.model;
        let transition = &mut self.transition;
        transition.pos.copy_from_slice(outs[0]);
        transition.vel.copy_from_slice(outs[1]);
        transition.rot.copy_from_slice(outs[2]);
        transition.phase.copy_from_slice(outs[3]);
        transition.h.copy_from_slice(outs[4]);
        transition.c.copy_from_slice(outs[5]);
        transition.k += 1;
        let skel = model.skeleton();
        let scratch = &mut self.scratch;
        model.post().run(
            skel,
            &transition.pos,
            &transition.rot,
            &mut scratch.x,
            &mut scratch.q,
        );
        for (x, q) in scratch.x.iter_mut().zip(scratch.q.iter_mut()) {
            *x = transition.frame.from_canonical_pos(*x);
            *q = transition.frame.from_canonical_rot(*q);
        }
        let n = model.layout().pose;
        let s = self.head;
        global_to_pose(
            skel,
            &scratch.x,
            &scratch.q,
            &mut self.history[s * n..(s + 1) * n],
        );
        self.generated[s] = true;
        self.head = (s + 1) % CONTEXT;
        out[..n].copy_from_slice(&self.history[s * n..(s + 1) * n]);
        self.carried.copy_from_slice(&transition.phase);
        self.has_carried = true;
        let clamped = if transition.clamped {
            StepFlags::CLAMPED
        } else {
            StepFlags::NONE
        };
        let range = match model.pose_range() {
            Some(r) if r.outside(&out[..n]).is_some() => StepFlags::OUT_OF_RANGE,
            _ => StepFlags::NONE,
        };
        if transition.k >= transition.len {
            transition.active = false;
            self.arrival = Some(arrival_residual(&out[..n], &self.plan.target));
            StepFlags::ARRIVED | clamped | range
        } else {
            StepFlags::IN_TRANSITION | clamped | range
        }
    }

    /// A holding step: the newest pose again.
    pub fn hold(&mut self, out: &mut [f32]) -> StepFlags {
        let newest = self.history_pose(CONTEXT - 1);
        out[..newest.len()].copy_from_slice(newest);
        StepFlags::HOLDING
    }

    /// Bookkeeping after any step.
    pub fn finish_step(&mut self, flags: StepFlags, out: &[f32]) {
        self.last_flags = flags;
        self.emit(&out[..self.model.layout().pose]);
    }
}

/// The root of a native pose: position and (normalised) rotation.
pub(crate) fn root_of(pose: &[f32]) -> (Vec3, Quat) {
    (
        Vec3::new(pose[0], pose[1], pose[2]),
        quat_normalize(Quat::from_xyzw(pose[3], pose[4], pose[5], pose[6])),
    )
}

/// Heading of a root rotation: the angle about +Y of its front (+Z), radians.
pub(crate) fn heading_of(q: Quat) -> f32 {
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
    let (pos, rot) = root_of(pose);
    let (target_pos, target_rot) = root_of(target);
    let mut facing = (heading_of(rot) - heading_of(target_rot)).abs() % std::f32::consts::TAU;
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
        root_distance: (pos - target_pos).length(),
        facing_error: facing,
        max_joint_angle: worst,
        joint,
    }
}
