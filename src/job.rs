//! Batch stepping that the host schedules (docs/ARCHITECTURE.md §7): one batch step or advance
//! cut into parts ([`crate::parts`]) that the host's worker threads run, with the bits of
//! [`crate::batch::step_batch`] and [`crate::clock::advance_batch`], which run the same parts
//! one after the other. rsmt starts no thread: the host calls [`BatchJob::run_part`] for every
//! part, on any threads, in any order.
//!
//! A job is kept and reused: [`BatchJob::prepare_step`] (or [`BatchJob::prepare_advance`]) takes
//! the characters and cuts the batch, `run_part(i)` for each part `i` (concurrently for
//! distinct parts; each part owns its characters, tract states and buffers, taken from the
//! job's pool at prepare and kept for the next frame), then [`BatchJob::finish`] hands back
//! every character with its pose, flags and status. Misuse is an error, never a race: preparing
//! a prepared job, running a part twice or while it runs, finishing before every part ran, or
//! preparing or finishing while parts run. A part that panics is caught: its characters are
//! poisoned ([`JobItem::poison`]) and reported failed at `finish`.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;

use parking_lot::{Mutex, RwLock};

use crate::batch::{Engine, part_info};
use crate::character::{Character, StepFlags};
use crate::clock::{Clocked, Tick, advance_part, advance_work, check_dt};
use crate::error::{Error, Result, panic_message};
use crate::model::Model;
use crate::parts::{PartKey, Parts, Work};

/// What a [`BatchJob`] steps: a character it holds from prepare to finish (a [`Character`], or
/// a handle that owns one), and how its pose goes out.
pub trait JobItem: Clocked + Send {
    /// Floats of this character's pose out (the model's pose floats by default).
    fn out_floats(&self) -> usize {
        self.state().layout().pose
    }

    /// Writes the native model pose `pose` into `out` (`out_floats()` floats) as this
    /// character's output (a copy by default).
    fn write_out(&mut self, pose: &[f32], out: &mut [f32]) -> Result<()> {
        out.copy_from_slice(&pose[..out.len()]);
        Ok(())
    }

    /// Marks the character unusable after a panic in its part (nothing by default).
    fn poison(&mut self) {}
}

impl JobItem for Character {}

/// What a prepared job does.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Step,
    Advance,
}

#[derive(Debug, PartialEq)]
enum Run {
    Ready,
    Ran,
    Panicked(String),
}

/// One part: its characters in part order, their caller indices, and its buffers.
#[derive(Debug)]
struct Slot<C> {
    items: Vec<C>,
    at: Vec<usize>,
    ticks: Vec<Tick>,
    /// `0..items.len()`: the part's characters, for the engine.
    idx: Vec<usize>,
    engine: Option<(PartKey, Engine)>,
    /// Native poses (`stride` apart), poses out (`out_stride` apart), flags.
    native: Vec<f32>,
    out: Vec<f32>,
    flags: Vec<StepFlags>,
    /// An advance's rounds: their poses and flags.
    round_poses: Vec<f32>,
    round_flags: Vec<StepFlags>,
    due: Vec<usize>,
    /// A character's own failure (its pose out), and the part's.
    errors: Vec<Option<Error>>,
    part_err: Option<Error>,
    run: Run,
}

impl<C> Default for Slot<C> {
    fn default() -> Slot<C> {
        Slot {
            items: Vec::new(),
            at: Vec::new(),
            ticks: Vec::new(),
            idx: Vec::new(),
            engine: None,
            native: Vec::new(),
            out: Vec::new(),
            flags: Vec::new(),
            round_poses: Vec::new(),
            round_flags: Vec::new(),
            due: Vec::new(),
            errors: Vec::new(),
            part_err: None,
            run: Run::Ready,
        }
    }
}

impl<C: JobItem> Slot<C> {
    /// Runs the part: the engine's step or the advance's rounds, then each pose out.
    fn run(&mut self, kind: Kind, stride: usize, out_stride: usize) -> Result<()> {
        let m = self.items.len();
        self.native.resize(m * stride, 0.0);
        self.out.resize(m * out_stride, 0.0);
        self.flags.clear();
        self.flags.resize(m, StepFlags::NONE);
        self.errors.clear();
        self.errors.resize(m, None);
        self.part_err = None;
        let Some((_, engine)) = self.engine.as_mut() else {
            return Err(Error::Inference("the part has no engine".into()));
        };
        let r = match kind {
            Kind::Step => {
                let r = engine.step_group(
                    &mut self.items,
                    &self.idx,
                    &mut self.native,
                    stride,
                    &mut self.flags,
                );
                if r.is_err() {
                    self.flags.fill(StepFlags::NONE);
                }
                r
            }
            Kind::Advance => {
                self.round_poses.resize(m * stride, 0.0);
                self.round_flags.clear();
                self.round_flags.resize(m, StepFlags::NONE);
                let r = advance_part(
                    engine,
                    &mut self.items,
                    &self.idx,
                    &mut self.ticks,
                    &mut self.round_poses,
                    stride,
                    &mut self.round_flags,
                    &mut self.due,
                );
                for p in 0..m {
                    if !self.ticks[p].is_failed() {
                        let (clock, state) = self.items[p].clock_and_state();
                        let n = state.layout().pose;
                        let out = &mut self.native[p * stride..p * stride + n];
                        self.flags[p] = self.ticks[p].finish(clock, state, out);
                    }
                }
                r
            }
        };
        for p in 0..m {
            if self.flags[p] == StepFlags::NONE {
                continue;
            }
            let item = &mut self.items[p];
            let (n, k) = (item.state().layout().pose, item.out_floats());
            let pose = &self.native[p * stride..p * stride + n];
            let out = &mut self.out[p * out_stride..p * out_stride + k];
            if let Err(e) = item.write_out(pose, out) {
                self.errors[p] = Some(e);
            }
        }
        if let Err(e) = &r {
            self.part_err = Some(e.clone());
        }
        r
    }
}

/// Everything but the parts' own state: written by prepare and finish, read by the parts.
#[derive(Debug)]
struct Inner<C> {
    kind: Option<Kind>,
    /// Parts of the prepared batch (the first `used` of `parts`).
    used: usize,
    parts: Vec<Mutex<Slot<C>>>,
    stride: usize,
    out_stride: usize,
    /// What only prepare and finish touch (behind a lock of its own so that the parts may
    /// share the rest: they never take it).
    front: Mutex<Front<C>>,
}

#[derive(Debug)]
struct Front<C> {
    cut: Parts,
    /// The characters taken at prepare, before they move into their parts.
    staged: Vec<Option<C>>,
    staged_at: Vec<usize>,
    staged_ticks: Vec<Tick>,
    /// Characters refused at prepare, handed back at finish.
    rejected: Vec<(usize, C, Error)>,
    /// Engines of parts not in use, by part key.
    pool: Vec<(PartKey, Engine)>,
}

/// One batch step or advance that the host runs in parts (see the module docs). Keep one per
/// batch the game steps each frame: its parts' tract states and buffers are reused, so a steady
/// frame allocates nothing in rsmt's own code.
#[derive(Debug)]
pub struct BatchJob<C> {
    inner: RwLock<Inner<C>>,
}

impl<C: JobItem> Default for BatchJob<C> {
    fn default() -> BatchJob<C> {
        BatchJob::new()
    }
}

/// A character's result at [`BatchJob::finish`]: its pose out and flags, or why it failed.
pub type ItemResult<'a> = std::result::Result<(&'a [f32], StepFlags), Error>;

impl<C: JobItem> BatchJob<C> {
    pub fn new() -> BatchJob<C> {
        BatchJob {
            inner: RwLock::new(Inner {
                kind: None,
                used: 0,
                parts: Vec::new(),
                stride: 0,
                out_stride: 0,
                front: Mutex::new(Front {
                    cut: Parts::default(),
                    staged: Vec::new(),
                    staged_at: Vec::new(),
                    staged_ticks: Vec::new(),
                    rejected: Vec::new(),
                    pool: Vec::new(),
                }),
            }),
        }
    }

    /// Prepares one model frame for each character, as [`crate::batch::step_batch`] steps them:
    /// takes `characters` (each with its index in the caller's batch, which orders the cut), cuts
    /// the batch into parts and returns how many. Each character's pose out has
    /// [`JobItem::out_floats`] floats and must fit `out_stride`. A character without a style or
    /// with a larger pose is not stepped: [`BatchJob::finish`] hands it back with the error.
    /// Errors (the characters are not taken): [`Error::Busy`] while parts run,
    /// [`Error::InvalidArgument`] when the job is prepared and not finished.
    pub fn prepare_step(
        &self,
        characters: impl IntoIterator<Item = (usize, C)>,
        out_stride: usize,
    ) -> Result<usize> {
        self.prepare(characters, out_stride, None)
    }

    /// Prepares an advance by `dt_seconds` of engine time (finite, >= 0), as
    /// [`crate::clock::advance_batch`] advances the characters: otherwise as
    /// [`BatchJob::prepare_step`]. Each character's clock takes the time now; the model frames
    /// it makes due are stepped in the character's part.
    pub fn prepare_advance(
        &self,
        characters: impl IntoIterator<Item = (usize, C)>,
        dt_seconds: f32,
        out_stride: usize,
    ) -> Result<usize> {
        check_dt(dt_seconds)?;
        self.prepare(characters, out_stride, Some(dt_seconds))
    }

    fn prepare(
        &self,
        characters: impl IntoIterator<Item = (usize, C)>,
        out_stride: usize,
        dt: Option<f32>,
    ) -> Result<usize> {
        let mut g = self
            .inner
            .try_write()
            .ok_or_else(|| Error::Busy("the job's parts are running on other threads".into()))?;
        if g.kind.is_some() {
            return Err(Error::InvalidArgument(
                "the job is prepared: finish it before preparing it again".into(),
            ));
        }
        let inner = &mut *g;
        let front = inner.front.get_mut();
        front.pool.retain(|(_, e)| e.is_live());
        front.staged.clear();
        front.staged_at.clear();
        front.staged_ticks.clear();
        front.rejected.clear();
        inner.stride = 0;
        for (i, mut c) in characters {
            let (has_style, n, k) = (
                c.state().style.is_some(),
                c.state().layout().pose,
                c.out_floats(),
            );
            let refused = if !has_style {
                Some(Error::InvalidArgument(format!(
                    "characters[{i}] has no style"
                )))
            } else if k > out_stride {
                Some(Error::WrongSize(format!(
                    "the job's out stride is {out_stride}, characters[{i}]'s poses have {k} floats"
                )))
            } else {
                None
            };
            if let Some(e) = refused {
                front.rejected.push((i, c, e));
                continue;
            }
            inner.stride = inner.stride.max(n);
            if let Some(dt) = dt {
                let (clock, state) = c.clock_and_state();
                front.staged_ticks.push(Tick::begin(clock, state, dt));
            }
            front.staged.push(Some(c));
            front.staged_at.push(i);
        }
        let n = front.staged.len();
        {
            let (staged, ticks) = (&front.staged, &front.staged_ticks);
            front.cut.plan(n, |p| {
                let state = staged[p].as_ref().expect("staged").state();
                let work = match dt {
                    None => Work::of_step(state),
                    Some(_) => advance_work(&ticks[p], state),
                };
                part_info(state, work)
            });
        }
        let used = front.cut.parts.len();
        while inner.parts.len() < used {
            inner.parts.push(Mutex::new(Slot::default()));
        }
        for j in 0..used {
            let part = front.cut.parts[j];
            let slot = inner.parts[j].get_mut();
            slot.items.clear();
            slot.at.clear();
            slot.ticks.clear();
            for &p in &front.cut.order[part.start..part.end] {
                slot.items
                    .push(front.staged[p].take().expect("each character in one part"));
                slot.at.push(front.staged_at[p]);
                if dt.is_some() {
                    slot.ticks.push(front.staged_ticks[p]);
                }
            }
            slot.idx.clear();
            slot.idx.extend(0..slot.items.len());
            slot.run = Run::Ready;
            slot.part_err = None;
            let model: Arc<Model> = slot.items[0].state().model.clone();
            let engine = match front.pool.iter().position(|(k, _)| *k == part.key) {
                Some(at) => front.pool.swap_remove(at).1,
                None => match Engine::new(&model, slot.items.len(), true) {
                    Ok(e) => e,
                    Err(e) => {
                        // The part runs and fails: its characters are reported at finish.
                        slot.engine = None;
                        slot.part_err = Some(e);
                        continue;
                    }
                },
            };
            slot.engine = Some((part.key, engine));
        }
        inner.out_stride = out_stride;
        inner.used = used;
        inner.kind = Some(if dt.is_some() {
            Kind::Advance
        } else {
            Kind::Step
        });
        Ok(used)
    }

    /// Parts of the prepared batch (0 when not prepared).
    pub fn parts(&self) -> usize {
        self.inner.try_read().map_or(0, |g| g.used)
    }

    /// Runs part `i` of the prepared batch on the calling thread. Distinct parts may run at once
    /// on different threads; each must run once. Returns the part's failure (its characters
    /// are then reported failed at [`BatchJob::finish`]); [`Error::Busy`] when part `i` is
    /// running on another thread or the job is being prepared or finished,
    /// [`Error::InvalidArgument`] when the job is not prepared, `i` is not one of its parts,
    /// or part `i` already ran; [`Error::Panic`] when the part panicked (caught here).
    pub fn run_part(&self, i: usize) -> Result<()> {
        let g = self.inner.try_read().ok_or_else(|| {
            Error::Busy("the job is being prepared or finished on another thread".into())
        })?;
        let kind = g
            .kind
            .ok_or_else(|| Error::InvalidArgument("the job is not prepared".into()))?;
        if i >= g.used {
            return Err(Error::InvalidArgument(format!(
                "part {i}: the prepared batch has {} parts",
                g.used
            )));
        }
        let mut slot = g.parts[i]
            .try_lock()
            .ok_or_else(|| Error::Busy(format!("part {i} is running on another thread")))?;
        if slot.run != Run::Ready {
            return Err(Error::InvalidArgument(format!(
                "part {i} already ran in this job"
            )));
        }
        if let Some(e) = &slot.part_err {
            // No engine could be made at prepare: nothing stepped.
            let e = e.clone();
            slot.flags.clear();
            slot.run = Run::Ran;
            return Err(e);
        }
        let (stride, out_stride) = (g.stride, g.out_stride);
        let r = catch_unwind(AssertUnwindSafe(|| slot.run(kind, stride, out_stride)));
        match r {
            Ok(r) => {
                slot.run = Run::Ran;
                r
            }
            Err(p) => {
                let msg = panic_message(&*p);
                slot.items.iter_mut().for_each(JobItem::poison);
                slot.engine = None; // its tract states may be half-way through a run
                slot.run = Run::Panicked(msg.clone());
                Err(Error::Panic(msg))
            }
        }
    }

    /// Runs, on the calling thread, every part that has not run (a host whose workers could not
    /// take them all).
    pub fn run_remaining(&self) -> Result<()> {
        for i in 0..self.parts() {
            let ready = self
                .inner
                .try_read()
                .is_some_and(|g| g.parts[i].try_lock().is_some_and(|s| s.run == Run::Ready));
            if ready {
                // Its failure is reported at finish.
                let _ = self.run_part(i);
            }
        }
        Ok(())
    }

    /// Ends the prepared batch: hands every character back to `sink` with its index in the
    /// caller's batch and its result (its pose out and flags, or its failure), part by part, then
    /// the characters refused at prepare. The job is then ready to prepare again. Errors, with
    /// nothing handed back and the job still prepared: [`Error::Busy`] while parts run,
    /// [`Error::InvalidArgument`] when the job is not prepared or a part has not run.
    pub fn finish(&self, mut sink: impl FnMut(usize, C, ItemResult<'_>)) -> Result<()> {
        let mut g = self
            .inner
            .try_write()
            .ok_or_else(|| Error::Busy("the job's parts are running on other threads".into()))?;
        if g.kind.is_none() {
            return Err(Error::InvalidArgument("the job is not prepared".into()));
        }
        let used = g.used;
        if let Some(j) = (0..used).find(|&j| g.parts[j].get_mut().run == Run::Ready) {
            return Err(Error::InvalidArgument(format!(
                "part {j} of {used} has not run: run every part before finishing"
            )));
        }
        let inner = &mut *g;
        let out_stride = inner.out_stride;
        let front = inner.front.get_mut();
        for j in 0..used {
            let slot = inner.parts[j].get_mut();
            let Slot {
                items,
                at,
                out,
                flags,
                errors,
                part_err,
                run,
                engine,
                ..
            } = slot;
            for (p, item) in items.drain(..).enumerate() {
                let r = if let Run::Panicked(m) = &*run {
                    Err(Error::Panic(m.clone()))
                } else if flags.get(p).is_none_or(|&f| f == StepFlags::NONE) {
                    Err(part_err.clone().unwrap_or_else(|| {
                        Error::Inference("the character was not stepped".into())
                    }))
                } else if let Some(e) = errors[p].take() {
                    Err(e)
                } else {
                    let k = item.out_floats();
                    Ok((&out[p * out_stride..p * out_stride + k], flags[p]))
                };
                sink(at[p], item, r);
            }
            if let Some(e) = engine.take() {
                front.pool.push(e);
            }
        }
        for (i, c, e) in front.rejected.drain(..) {
            sink(i, c, Err(e));
        }
        front.pool.retain(|(_, e)| e.is_live());
        inner.kind = None;
        inner.used = 0;
        Ok(())
    }

    /// Frees the pooled engines of models that are gone (also done at every prepare and
    /// finish); nothing while the job's parts run.
    pub fn release_dead(&self) {
        if let Some(mut g) = self.inner.try_write() {
            g.front.get_mut().pool.retain(|(_, e)| e.is_live());
        }
    }
}

/// Steps `characters` one model frame through `job`, running its parts through `dispatch`:
/// `dispatch(parts, run)` must call `run(i)` once for each `i` in `0..parts`, on any threads,
/// and return when all have returned (a job system's parallel-for). A part the dispatch did
/// not run is run here. Gives the bits of [`crate::batch::step_batch`]. `sink` gets each
/// character back as [`BatchJob::finish`] hands it.
pub fn step_parallel<C: JobItem>(
    job: &BatchJob<C>,
    characters: impl IntoIterator<Item = (usize, C)>,
    out_stride: usize,
    dispatch: impl FnOnce(usize, &(dyn Fn(usize) + Sync)),
    sink: impl FnMut(usize, C, ItemResult<'_>),
) -> Result<()> {
    let parts = job.prepare_step(characters, out_stride)?;
    run_and_finish(job, parts, dispatch, sink)
}

/// [`step_parallel`] for an advance by `dt_seconds` (the bits of
/// [`crate::clock::advance_batch`]).
pub fn advance_parallel<C: JobItem>(
    job: &BatchJob<C>,
    characters: impl IntoIterator<Item = (usize, C)>,
    dt_seconds: f32,
    out_stride: usize,
    dispatch: impl FnOnce(usize, &(dyn Fn(usize) + Sync)),
    sink: impl FnMut(usize, C, ItemResult<'_>),
) -> Result<()> {
    let parts = job.prepare_advance(characters, dt_seconds, out_stride)?;
    run_and_finish(job, parts, dispatch, sink)
}

fn run_and_finish<C: JobItem>(
    job: &BatchJob<C>,
    parts: usize,
    dispatch: impl FnOnce(usize, &(dyn Fn(usize) + Sync)),
    sink: impl FnMut(usize, C, ItemResult<'_>),
) -> Result<()> {
    // A part's failure is its characters' (handed to `sink`); the call's own errors are misuse.
    dispatch(parts, &|i| {
        let _ = job.run_part(i);
    });
    job.run_remaining()?;
    job.finish(sink)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::sealed::HasState;
    use crate::character::Start;
    use crate::character::state::CharacterState;
    use crate::clock::{Clock, sealed::HasClock};
    use crate::model::test_fixture as model;

    /// A character whose pose out panics when asked to, and that records being poisoned.
    struct Probe {
        ch: Character,
        panics: bool,
        poisoned: bool,
    }

    #[allow(private_interfaces)]
    impl HasState for Probe {
        fn state(&self) -> &CharacterState {
            self.ch.state()
        }
        fn state_mut(&mut self) -> &mut CharacterState {
            self.ch.state_mut()
        }
    }

    #[allow(private_interfaces)]
    impl HasClock for Probe {
        fn clock_and_state(&mut self) -> (&mut Clock, &mut CharacterState) {
            self.ch.clock_and_state()
        }
    }

    impl JobItem for Probe {
        fn write_out(&mut self, pose: &[f32], out: &mut [f32]) -> Result<()> {
            assert!(!self.panics, "a probe that panics");
            out.copy_from_slice(&pose[..out.len()]);
            Ok(())
        }
        fn poison(&mut self) {
            self.poisoned = true;
        }
    }

    #[test]
    fn a_part_that_panics_is_caught_and_its_characters_reported() {
        let m = model();
        let n = m.layout().pose;
        let probe = |seed: u64, steps: usize, panics: bool| {
            let mut ch = Character::new(m.clone(), Start::Builtin("walk"), seed).unwrap();
            let mut t = ch.current_pose().to_vec();
            t[2] += 1.0;
            ch.set_target(&t, None, None, 1.0).unwrap();
            let mut out = vec![0.0; n];
            for _ in 0..steps {
                ch.step(&mut out).unwrap();
            }
            Probe {
                ch,
                panics,
                poisoned: false,
            }
        };
        // One starting character (part 0) whose pose out panics, one steady (part 1).
        let job = BatchJob::new();
        let parts = job
            .prepare_step([(0, probe(1, 0, true)), (1, probe(2, 1, false))], n)
            .unwrap();
        assert_eq!(parts, 2);
        let e = job.run_part(0).unwrap_err();
        assert!(
            matches!(&e, Error::Panic(m) if m.contains("a probe that panics")),
            "{e:?}"
        );
        assert!(matches!(job.run_part(0), Err(Error::InvalidArgument(_))));
        job.run_part(1).unwrap();
        let mut back = Vec::new();
        job.finish(|i, p, r| {
            back.push((
                i,
                p.poisoned,
                r.map(|(pose, f)| (pose.len(), f)).map_err(|e| e),
            ));
        })
        .unwrap();
        back.sort_by_key(|b| b.0);
        assert!(back[0].1, "the panicked part's character is poisoned");
        assert!(
            matches!(&back[0].2, Err(Error::Panic(_))),
            "{:?}",
            back[0].2
        );
        assert!(!back[1].1);
        assert_eq!(back[1].2.as_ref().unwrap(), &(n, StepFlags::IN_TRANSITION));
        // The job is usable again: the panicked part's engine was dropped and is made anew.
        let parts = job.prepare_step([(0, probe(3, 0, false))], n).unwrap();
        job.run_part(parts - 1).unwrap();
        job.finish(|_, _, r| assert!(r.is_ok())).unwrap();
    }
}
