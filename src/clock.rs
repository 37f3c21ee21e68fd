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
//! [`advance_batch`] steps the characters due a frame together through [`step_batch`] (grouped
//! by model and style length as it groups them; a character due k frames takes part in k
//! batched rounds), so its poses equal per-character [`Character::advance`] within the batch
//! tolerance (1e-5, `crate::batch`) and [`step_batch`]'s to the bit.

use glam::{Quat, Vec3};

use crate::batch::{BatchScratch, check_batch, step_batch};
use crate::character::{Character, StepFlags};
use crate::error::{Error, Result};
use crate::features::CONTEXT;
use crate::style::lerp_pose;

/// A character's clock (part of its saved state): the last two model frames and the time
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
fn idle_flags(ch: &Character) -> StepFlags {
    if !ch.is_in_transition() {
        return StepFlags::HOLDING;
    }
    let clamped = if ch.st.plan.active {
        ch.st.plan.clamped
    } else {
        ch.st.tr.clamped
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
    /// Starts advancing `ch` by `dt_seconds` (checked by the caller): starts its clock when it
    /// is not running and adds the time.
    pub fn begin(ch: &mut Character, dt_seconds: f32) -> Tick {
        let (n, fps) = (ch.lay.pose, ch.lay.fps);
        let newest = ch.slot(CONTEXT - 1) * n;
        let st = &mut ch.st;
        let was_ready = st.adv.ready;
        if !was_ready {
            let pose = &st.hist[newest..newest + n];
            st.adv.prev.copy_from_slice(pose);
            st.adv.cur.copy_from_slice(pose);
            st.adv.acc = 0.0;
            st.adv.ready = true;
        }
        Tick {
            acc: elapsed(st.adv.acc, dt_seconds, fps),
            was_ready,
            emitted: (st.emitted_pos, st.emitted_rot),
            flags: StepFlags::NONE,
            stepped: false,
            failed: false,
        }
    }

    /// Whether a model frame is due.
    pub fn due(&self) -> bool {
        !self.failed && self.acc >= 1.0
    }

    /// Takes the model frame just stepped into the clock's `tmp`, with its flags.
    pub fn stepped(&mut self, ch: &mut Character, flags: StepFlags) {
        let adv = &mut ch.st.adv;
        std::mem::swap(&mut adv.prev, &mut adv.cur);
        std::mem::swap(&mut adv.cur, &mut adv.tmp);
        self.acc -= 1.0;
        adv.acc = self.acc;
        self.flags |= flags;
        self.stepped = true;
    }

    /// Ends the advance on a failed step (see the module docs); nothing is written.
    pub fn fail(&mut self, ch: &mut Character) {
        (ch.st.emitted_pos, ch.st.emitted_rot) = self.emitted;
        if !self.stepped {
            ch.st.adv.ready = self.was_ready;
        }
        self.failed = true;
    }

    /// Ends the advance: writes the interpolated pose into `out` (the pose's floats) and
    /// returns the flags.
    pub fn finish(&self, ch: &mut Character, out: &mut [f32]) -> StepFlags {
        let adv = &mut ch.st.adv;
        adv.acc = self.acc;
        lerp_pose(&adv.prev, &adv.cur, self.acc as f32, out);
        let flags = if self.stepped {
            self.flags
        } else {
            idle_flags(ch)
        };
        (ch.st.emitted_pos, ch.st.emitted_rot) = self.emitted;
        ch.emit(out);
        flags
    }
}

/// Reusable buffers of [`advance_batch`], beside the [`BatchScratch`] of its steps: grown on
/// demand and kept, so that steady-state calls allocate nothing in rsmt's own code.
#[derive(Debug, Default)]
pub struct ClockScratch {
    /// Per character, by its position in the slice during the call.
    ticks: Vec<Tick>,
    /// The caller's index of the character at each position.
    order: Vec<usize>,
    /// One round's poses and flags.
    poses: Vec<f32>,
    flags: Vec<StepFlags>,
}

impl ClockScratch {
    pub fn new() -> ClockScratch {
        ClockScratch::default()
    }
}

/// Advances every character by `dt_seconds` of engine time, as [`Character::advance`] would one
/// by one (see the module docs), stepping the characters due a model frame together through
/// [`step_batch`]. Character `i`'s interpolated pose (`10 + 4·J` floats of its model) goes to
/// `outs[i·stride..]`, its flags to `flags[i]`; `stride` must fit the largest pose and `outs`
/// holds `characters.len() · stride` floats. `dt` (finite, >= 0), sizes and styles are checked
/// before anything changes. A character whose step fails gets flags [`StepFlags::NONE`], its
/// pose floats are not written, and the call returns [`Error::Partial`] (or the error when every
/// character failed). `characters` is reordered during the call and restored before it returns.
pub fn advance_batch(
    scratch: &mut BatchScratch,
    clocks: &mut ClockScratch,
    characters: &mut [&mut Character],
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
        order,
        poses,
        flags: round_flags,
    } = clocks;
    ticks.clear();
    ticks.extend(characters.iter_mut().map(|ch| Tick::begin(ch, dt_seconds)));
    order.clear();
    order.extend(0..n);
    let mut first_err = None;
    let mut due = n;
    loop {
        // The characters due a frame move to the front, in the caller's order (a stable
        // partition of the previous round's): step_batch steps that prefix.
        let mut k = 0;
        for p in 0..due {
            if ticks[p].due() {
                characters.swap(k, p);
                ticks.swap(k, p);
                order.swap(k, p);
                k += 1;
            }
        }
        if k == 0 {
            break;
        }
        due = k;
        if poses.len() < k * stride {
            poses.resize(k * stride, 0.0);
        }
        round_flags.clear();
        round_flags.resize(k, StepFlags::NONE);
        let r = step_batch(
            scratch,
            &mut characters[..k],
            &mut poses[..k * stride],
            stride,
            round_flags,
        );
        for p in 0..k {
            let ch = &mut *characters[p];
            let f = round_flags[p];
            if f == StepFlags::NONE {
                ticks[p].fail(ch);
                continue;
            }
            let m = ch.pose_floats();
            ch.st
                .adv
                .tmp
                .copy_from_slice(&poses[p * stride..p * stride + m]);
            ticks[p].stepped(ch, f);
        }
        if let Err(e) = r {
            first_err.get_or_insert(e);
        }
    }
    // Back to the caller's order.
    for p in 0..n {
        while order[p] != p {
            let q = order[p];
            characters.swap(p, q);
            ticks.swap(p, q);
            order.swap(p, q);
        }
    }
    let mut failed = 0;
    for (i, ch) in characters.iter_mut().enumerate() {
        flags[i] = if ticks[i].failed {
            failed += 1;
            StepFlags::NONE
        } else {
            let m = ch.pose_floats();
            ticks[i].finish(ch, &mut outs[i * stride..i * stride + m])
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
    use crate::character::Start;
    use crate::model::test_fixture as model;

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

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
    fn bad_arguments_are_errors_that_change_nothing() {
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
