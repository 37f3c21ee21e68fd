//! The fixed-step clock: engine time in (seconds), model frames inside.
//!
//! The model steps in whole frames of `1 / fps` seconds; an engine's frames last what they last.
//! Each character keeps a `Clock`, and every advance by `dt` seconds does this, defined here
//! once for [`Character::advance`] (one character on its own engine) and [`advance_batch`]
//! (many, stepped together):
//!
//! - **Start.** The clock starts at the first advance after the character was made, placed or
//!   given pushed frames: both frames it keeps are the newest history pose, and no time has
//!   elapsed.
//! - **Accumulation.** `acc`, in model frames (f64), is the time elapsed since the newest model
//!   frame `cur`. An advance adds `dt · fps` and steps the model once per whole frame elapsed
//!   (`prev ← cur`, `cur ←` the new frame, `acc −= 1`), leaving `acc` in [0, 1).
//! - **Long gaps.** One advance steps at most one second of frames (`ceil(fps)`, at least one);
//!   the rest of a longer gap is dropped, its fraction of a frame kept.
//! - **Interpolation.** The pose shown is `prev → cur` at `acc` (positions lerp, rotations
//!   slerp: [`lerp_pose`]), the model time one frame back: it lags the newest model frame by up
//!   to one frame and moves continuously.
//! - **Flags** are the union of the steps' flags, or, when none was due, the character's
//!   status (in transition, clamped as planned, or holding). Root motion is reported between
//!   consecutive advance outputs.
//! - **Errors.** A step that fails ends that character's advance: its output is not written;
//!   failing in its first frame leaves it as it was, in a later frame keeps the frames stepped
//!   before it (and their elapsed time).
//!
//! [`advance_batch`] cuts the characters due a frame into parts as
//! [`crate::batch::step_batch`] cuts a batch ([`crate::parts`]), and steps each part's
//! characters due a frame together (a character due k frames takes part in k batched rounds of
//! its part), so its poses equal per-character [`Character::advance`] within the batch
//! tolerance (1e-5, `crate::batch`); when no character is due more than one frame they are
//! `step_batch`'s of the characters due, to the bit. [`crate::job::BatchJob`] runs the same
//! parts on the host's threads, with the same bits.
//!
//! [`Character::advance`]: crate::character::Character::advance

use glam::{Quat, Vec3};

use crate::batch::{BatchScratch, Batched, Engine, check_batch, part_info};
use crate::character::state::{CharacterState, StepFlags};
use crate::error::{Error, Result};
use crate::features::CONTEXT;
use crate::parts::Work;
use crate::style::lerp_pose;
use sealed::HasClock;

/// What [`advance_batch`] advances: a [`crate::character::Character`]. Sealed: the clock works
/// on the character's clock and state, which are not public.
pub trait Clocked: Batched + HasClock {}
impl<T: Batched + HasClock> Clocked for T {}

// As `crate::batch::sealed`: outside code may name the bound, not use it.
#[allow(private_interfaces)]
pub(crate) mod sealed {
    use super::Clock;
    use crate::character::state::CharacterState;

    /// One character's clock and the state it reads and writes.
    pub trait HasClock {
        fn clock_and_state(&mut self) -> (&mut Clock, &mut CharacterState);
    }

    impl<T: HasClock + ?Sized> HasClock for &mut T {
        fn clock_and_state(&mut self) -> (&mut Clock, &mut CharacterState) {
            (**self).clock_and_state()
        }
    }
}

/// A character's clock (in its `save_state` blob): the last two model frames and the time
/// elapsed since the newest. Poses are native, `10 + 4·J` floats.
#[derive(Clone, Debug)]
pub(crate) struct Clock {
    /// Started (`prev`, `cur` and `acc` hold); reset by anything that moves the history.
    pub ready: bool,
    /// Model frames elapsed since `cur`, in [0, 1) between advances.
    pub acc: f64,
    pub prev: Vec<f32>,
    pub cur: Vec<f32>,
    /// Where the next model frame is stepped into (not state).
    pub tmp: Vec<f32>,
}

impl Clock {
    /// A clock not yet started, for poses of `n` floats.
    pub fn new(n: usize) -> Clock {
        Clock {
            ready: false,
            acc: 0.0,
            prev: vec![0.0; n],
            cur: vec![0.0; n],
            tmp: vec![0.0; n],
        }
    }
}

/// Refuses a `dt` that is not finite and >= 0 (every advance checks it first).
pub fn check_dt(dt_seconds: f32) -> Result<()> {
    if dt_seconds.is_finite() && dt_seconds >= 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "dt = {dt_seconds} s must be finite and >= 0"
        )))
    }
}

/// `acc` model frames plus `dt_seconds` at `fps`, under the long-gap rule.
fn elapsed(acc: f64, dt_seconds: f32, fps: f32) -> f64 {
    let max_steps = (fps.ceil() as f64).max(1.0);
    let acc = acc + dt_seconds as f64 * fps as f64;
    if acc >= max_steps + 1.0 {
        max_steps + acc.fract()
    } else {
        acc
    }
}

/// The flags of an advance that stepped nothing: the character's status.
fn idle_flags(state: &CharacterState) -> StepFlags {
    if !state.is_in_transition() {
        return StepFlags::HOLDING;
    }
    let clamped = if state.plan.active {
        state.plan.clamped
    } else {
        state.transition.clamped
    };
    if clamped {
        StepFlags::IN_TRANSITION | StepFlags::CLAMPED
    } else {
        StepFlags::IN_TRANSITION
    }
}

/// One character's advance in progress: the model frames still due and what an error undoes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tick {
    /// Model frames elapsed since the clock's `cur`, this advance's time included.
    acc: f64,
    was_ready: bool,
    /// The last emitted root before this advance (the steps emit too; the advance's output
    /// replaces them).
    emitted: (Vec3, Quat),
    flags: StepFlags,
    stepped: bool,
    failed: bool,
}

impl Tick {
    /// Starts advancing a character (its `clock` and `state`) by `dt_seconds` (checked by the
    /// caller): starts the clock when it is not running and adds the time.
    pub fn begin(clock: &mut Clock, state: &CharacterState, dt_seconds: f32) -> Tick {
        let was_ready = clock.ready;
        if !was_ready {
            let newest = state.history_pose(CONTEXT - 1);
            clock.prev.copy_from_slice(newest);
            clock.cur.copy_from_slice(newest);
            clock.acc = 0.0;
            clock.ready = true;
        }
        Tick {
            acc: elapsed(clock.acc, dt_seconds, state.layout().fps),
            was_ready,
            emitted: (state.emitted_pos, state.emitted_rot),
            flags: StepFlags::NONE,
            stepped: false,
            failed: false,
        }
    }

    /// Whether a step of this advance failed (it ended there).
    pub fn is_failed(&self) -> bool {
        self.failed
    }

    /// Whether a model frame is due.
    pub fn due(&self) -> bool {
        !self.failed && self.acc >= 1.0
    }

    /// Takes the model frame just stepped into the clock's `tmp`, with its flags.
    pub fn stepped(&mut self, clock: &mut Clock, flags: StepFlags) {
        std::mem::swap(&mut clock.prev, &mut clock.cur);
        std::mem::swap(&mut clock.cur, &mut clock.tmp);
        self.acc -= 1.0;
        clock.acc = self.acc;
        self.flags |= flags;
        self.stepped = true;
    }

    /// Ends the advance on a failed step (see the module docs); nothing is written.
    pub fn fail(&mut self, clock: &mut Clock, state: &mut CharacterState) {
        (state.emitted_pos, state.emitted_rot) = self.emitted;
        if !self.stepped {
            clock.ready = self.was_ready;
        }
        self.failed = true;
    }

    /// Ends the advance: writes the interpolated pose into `out` (the pose's floats) and
    /// returns the flags.
    pub fn finish(
        &self,
        clock: &mut Clock,
        state: &mut CharacterState,
        out: &mut [f32],
    ) -> StepFlags {
        clock.acc = self.acc;
        lerp_pose(&clock.prev, &clock.cur, self.acc as f32, out);
        let flags = if self.stepped {
            self.flags
        } else {
            idle_flags(state)
        };
        (state.emitted_pos, state.emitted_rot) = self.emitted;
        state.emit(out);
        flags
    }
}

/// Reusable buffers of [`advance_batch`], beside the [`BatchScratch`] of its steps: grown on
/// demand and kept, so that steady-state calls allocate nothing in rsmt's own code.
#[derive(Debug, Default)]
pub struct ClockScratch {
    /// Per character, by its index in the batch.
    ticks: Vec<Tick>,
    /// One round's poses and flags, by index in the batch.
    poses: Vec<f32>,
    flags: Vec<StepFlags>,
    /// The characters of a part due a frame in the round.
    due: Vec<usize>,
}

impl ClockScratch {
    pub fn new() -> ClockScratch {
        ClockScratch::default()
    }
}

impl Tick {
    /// Model frames still due.
    pub fn frames_due(&self) -> u32 {
        if self.failed {
            0
        } else {
            self.acc.max(0.0) as u32
        }
    }
}

/// What an advance does for the cut of its batch ([`crate::parts`]): a character due no frame is
/// idle, the others do what their step does.
pub(crate) fn advance_work(tick: &Tick, state: &CharacterState) -> Work {
    if tick.frames_due() == 0 {
        Work::Idle
    } else {
        Work::of_step(state)
    }
}

/// Advances the characters `idx` of `chars` (one part of a batch: one model and style length)
/// through the model frames their `ticks` make due, round by round: the characters due a frame
/// step together through `engine` (a character due k frames takes part in k rounds). `poses`
/// and `flags` are a round's, indexed like `chars`; `due` is scratch. A failed step ends its
/// character's advance ([`Tick::fail`]); returns the first failure.
#[allow(clippy::too_many_arguments)]
pub(crate) fn advance_part<C: Clocked>(
    engine: &mut Engine,
    chars: &mut [C],
    idx: &[usize],
    ticks: &mut [Tick],
    poses: &mut [f32],
    stride: usize,
    flags: &mut [StepFlags],
    due: &mut Vec<usize>,
) -> Result<()> {
    let mut first_err = None;
    loop {
        due.clear();
        due.extend(idx.iter().copied().filter(|&i| ticks[i].due()));
        if due.is_empty() {
            break;
        }
        for &i in due.iter() {
            flags[i] = StepFlags::NONE;
        }
        // On error no flag is written: every character of the round fails.
        let r = engine.step_group(chars, due, poses, stride, flags);
        for &i in due.iter() {
            let (clock, state) = chars[i].clock_and_state();
            if flags[i] == StepFlags::NONE {
                ticks[i].fail(clock, state);
                continue;
            }
            let m = state.layout().pose;
            clock
                .tmp
                .copy_from_slice(&poses[i * stride..i * stride + m]);
            ticks[i].stepped(clock, flags[i]);
        }
        if let Err(e) = r {
            first_err.get_or_insert(e);
        }
    }
    first_err.map_or(Ok(()), Err)
}

/// Advances every character by `dt_seconds` of engine time, as [`Character::advance`] would one
/// by one (see the module docs), stepping the characters due a model frame together through
/// the batch engine, part by part ([`crate::parts`]: the parts are cut from the characters due
/// a frame, and each part's characters go through their rounds together;
/// [`crate::job::BatchJob`] runs the same parts on other threads and gives the same bits).
/// Character `i`'s interpolated pose (`10 + 4·J` floats of its model) goes to
/// `outs[i·stride..]`, its flags to `flags[i]`; `stride` must fit the largest pose and `outs`
/// holds `characters.len() · stride` floats. `dt` (finite, >= 0), sizes and styles are checked
/// before anything changes. A character whose step fails gets flags [`StepFlags::NONE`], its
/// pose floats are not written, and the call returns [`Error::Partial`] (or the error when every
/// character failed).
///
/// [`Character::advance`]: crate::character::Character::advance
pub fn advance_batch<C: Clocked>(
    scratch: &mut BatchScratch,
    clocks: &mut ClockScratch,
    characters: &mut [&mut C],
    dt_seconds: f32,
    outs: &mut [f32],
    stride: usize,
    flags: &mut [StepFlags],
) -> Result<()> {
    check_dt(dt_seconds)?;
    check_batch(characters, outs.len(), stride, flags.len())?;
    let n = characters.len();
    let ClockScratch {
        ticks,
        poses,
        flags: round_flags,
        due,
    } = clocks;
    ticks.clear();
    ticks.extend(characters.iter_mut().map(|ch| {
        let (clock, state) = ch.clock_and_state();
        Tick::begin(clock, state, dt_seconds)
    }));
    if poses.len() < n * stride {
        poses.resize(n * stride, 0.0);
    }
    round_flags.clear();
    round_flags.resize(n, StepFlags::NONE);
    let ticks_now: &[Tick] = ticks;
    let mut first_err = None;
    let mut parts = std::mem::take(&mut scratch.parts);
    parts.plan(n, |i| {
        let s = characters[i].state();
        part_info(s, advance_work(&ticks_now[i], s))
    });
    scratch.release_dead();
    for p in &parts.parts {
        let idx = &parts.order[p.start..p.end];
        let model = characters[idx[0]].state().model.clone();
        let r = scratch.engine(&model, p.key, idx.len()).and_then(|engine| {
            advance_part(
                engine,
                characters,
                idx,
                ticks,
                &mut poses[..n * stride],
                stride,
                round_flags,
                due,
            )
        });
        if let Err(e) = r {
            // A part whose engine could not be made stepped nothing: its due characters fail.
            for &i in idx {
                if ticks[i].due() {
                    let (clock, state) = characters[i].clock_and_state();
                    ticks[i].fail(clock, state);
                }
            }
            first_err.get_or_insert(e);
        }
    }
    scratch.parts = parts;
    let mut failed = 0;
    for (i, ch) in characters.iter_mut().enumerate() {
        flags[i] = if ticks[i].failed {
            failed += 1;
            StepFlags::NONE
        } else {
            let (clock, state) = ch.clock_and_state();
            let m = state.layout().pose;
            ticks[i].finish(clock, state, &mut outs[i * stride..i * stride + m])
        };
    }
    match first_err {
        None => Ok(()),
        Some(e) if failed == n => Err(e),
        Some(e) => Err(Error::Partial(format!(
            "{failed} of {n} characters were not advanced: {e}"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_accumulates_in_model_frames_and_a_long_gap_steps_one_second() {
        // 1/64 s at 32 fps is half a frame, exactly.
        assert_eq!(elapsed(0.0, 1.0 / 64.0, 32.0), 0.5);
        assert_eq!(elapsed(0.5, 1.0 / 64.0, 32.0), 1.0);
        assert_eq!(elapsed(0.25, 0.0, 32.0), 0.25);
        assert_eq!(
            elapsed(0.5, 32.0 / 32.0, 32.0),
            32.5,
            "one second is not a long gap"
        );
        assert_eq!(
            elapsed(0.25, 10.0, 32.0),
            32.25,
            "ten seconds step one, the fraction kept"
        );
        assert_eq!(
            elapsed(0.0, 100.0, 29.97).floor(),
            30.0,
            "a second is ceil(fps) frames"
        );
        assert_eq!(elapsed(0.0, 10.0, 0.5), 1.0, "at least one frame");
    }
}
