//! Batch stepping that the host schedules, in the C API: a batch job (`rsmt_create_batch_job`)
//! cuts one `rsmt_step_batch` or `rsmt_advance_batch` into parts (`rsmt_prepare_step_job`,
//! `rsmt_prepare_advance_job`), the engine's workers run them (`rsmt_run_job_part`), and
//! `rsmt_finish_job` writes what the batch call would have written, to the bit. The core is
//! `crate::job`; this layer holds the characters' locks from prepare to finish and converts each
//! pose into its character's convention and rig inside its part.

use std::sync::Arc;

use parking_lot::Mutex;

use super::RsmtBatchJob;
use super::RsmtCharacter;
use super::character::CHARACTERS;
use super::handles::{HandleKind, OwnedLock, Registry};
use super::panic::ffi_boundary;
use super::ptr::{self, opt_out};
use super::status::RsmtStatus;
use crate::batch::sealed::HasState;
use crate::character::state::CharacterState;
use crate::clock::{Clock, check_dt, sealed::HasClock};
use crate::error::{Error, Result};
use crate::job::{BatchJob, JobItem};
use crate::pose_io::CharacterIo;

/// A character locked by a prepared job.
pub(crate) struct JobCharacter(OwnedLock<CharacterIo>);

#[allow(private_interfaces)] // see `batch::sealed`
impl HasState for JobCharacter {
    fn state(&self) -> &CharacterState {
        self.0.character().state()
    }
    fn state_mut(&mut self) -> &mut CharacterState {
        self.0.character_mut().state_mut()
    }
}

#[allow(private_interfaces)] // see `clock::sealed`
impl HasClock for JobCharacter {
    fn clock_and_state(&mut self) -> (&mut Clock, &mut CharacterState) {
        self.0.character_mut().clock_and_state()
    }
}

impl JobItem for JobCharacter {
    fn out_floats(&self) -> usize {
        self.0.pose_floats()
    }
    fn write_out(&mut self, pose: &[f32], out: &mut [f32]) -> Result<()> {
        self.0.pose_from_model(pose, out)
    }
    fn poison(&mut self) {
        self.0.poison();
    }
}

/// What only prepare and finish touch: the call's sizes, the characters refused at prepare, and
/// the locks on their way into the core job.
#[derive(Default)]
struct Front {
    prepared: bool,
    /// "stepped" or "advanced", for the call's message.
    done: &'static str,
    count: usize,
    n_each: usize,
    failures: Vec<(usize, Error)>,
    locks: Vec<(usize, JobCharacter)>,
}

/// A batch job behind a handle.
#[allow(private_interfaces)]
pub struct Job {
    core: BatchJob<JobCharacter>,
    front: Mutex<Front>,
}

/// Every live batch job.
pub static JOBS: Registry<Job> = Registry::new(HandleKind::BatchJob);

/// Frees the pooled engines of models that are gone in every job that is not running parts
/// (the others free them at their finish).
pub fn release_job_engines() {
    for h in JOBS.handles() {
        if let Ok(j) = JOBS.get(h) {
            j.core.release_dead();
        }
    }
}

/// Creates a batch job and returns its handle in `*out`: one batch step or advance at a time,
/// cut into parts that the host's worker threads run. Keep one per batch the game steps each
/// frame and reuse it: its parts' tract states and buffers are kept between frames, so a steady
/// frame allocates nothing in rsmt's own code. Destroy it with `rsmt_destroy_batch_job` (or
/// `rsmt_destroy_all`). `RSMT_STATUS_NULL_ARGUMENT` if `out` is NULL. (ABI 1.6)
///
/// # Safety
/// `out` must point to a writable `rsmt_batch_job`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_create_batch_job(out: *mut RsmtBatchJob) -> RsmtStatus {
    ffi_boundary!({
        let out = ptr::out_ptr(out, "out")?;
        super::pool::on_release(release_job_engines);
        let h = JOBS.insert(Job {
            core: BatchJob::new(),
            front: Mutex::new(Front::default()),
        })?;
        unsafe { out.write(h) };
        Ok(())
    })
}

/// Destroys a batch job. The handle is invalid at once. A prepared job that is destroyed
/// releases its characters without writing anything: the parts that ran have stepped their
/// characters (their poses are lost), the others have not. A part running on another thread
/// meanwhile runs to its end; the job, and its hold on the characters, go when it returns. The
/// null handle (0) is accepted and ignored; a stale or foreign handle returns
/// `RSMT_STATUS_STALE_HANDLE`. (ABI 1.6)
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_destroy_batch_job(job: RsmtBatchJob) -> RsmtStatus {
    ffi_boundary!({
        if job == 0 {
            return Ok(());
        }
        drop(JOBS.remove(job)?);
        Ok(())
    })
}

/// Prepares one model frame for `count` characters, as `rsmt_step_batch` steps them (same
/// characters, same `n_each`): locks them (until `rsmt_finish_job`), cuts the batch into parts
/// and writes their number into `*parts_out`. Then call `rsmt_run_job_part(job, i)` once for
/// each `i` in `0 .. *parts_out`, from any threads, in any order, distinct parts at once, and
/// `rsmt_finish_job` when all have returned: its outputs are the bits `rsmt_step_batch` would
/// have written. The parts are rsmt's (see THREADING in the header): they depend on the batch
/// (its characters, their models, styles and what each must do), never on the threads, so
/// every run of the same calls gives the same bits. `*parts_out` may be 0 (no characters, or
/// none usable). `characters` may be NULL when `count` is 0. A character may appear only once.
///
/// A character that cannot be stepped (a stale handle, busy on another thread, a duplicate, no
/// style, a pose larger than `n_each`) is not locked and is reported failed by
/// `rsmt_finish_job`, as `rsmt_step_batch` reports it. Errors of the call itself, with nothing
/// locked and the job unchanged: the job's handle statuses, `RSMT_STATUS_NULL_ARGUMENT` (NULL
/// `parts_out`, or NULL `characters` with `count` > 0), `RSMT_STATUS_INVALID_ARGUMENT`
/// (misaligned arrays, `count * n_each` overflows, the job is prepared and not finished),
/// `RSMT_STATUS_BUSY` (another thread is preparing or finishing the job, or its parts are
/// running). (ABI 1.6)
///
/// # Safety
/// `characters` must point to `count` readable handles; `parts_out` to a writable `uint32_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_prepare_step_job(
    job: RsmtBatchJob,
    characters: *const RsmtCharacter,
    count: usize,
    n_each: usize,
    parts_out: *mut u32,
) -> RsmtStatus {
    ffi_boundary!({ unsafe { prepare(job, characters, count, n_each, parts_out, None) } })
}

/// Prepares an advance of `count` characters by `dt_seconds` of engine time (finite, >= 0), as
/// `rsmt_advance_batch` advances them: otherwise as `rsmt_prepare_step_job`. Each character's
/// clock takes the time here; the model frames it makes due are stepped in the character's
/// part, and `rsmt_finish_job` writes the interpolated poses, flags and statuses that
/// `rsmt_advance_batch` would have written. `RSMT_STATUS_NOT_FINITE` or
/// `RSMT_STATUS_INVALID_ARGUMENT` for `dt_seconds`, checked first. (ABI 1.6)
///
/// # Safety
/// As `rsmt_prepare_step_job`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_prepare_advance_job(
    job: RsmtBatchJob,
    characters: *const RsmtCharacter,
    count: usize,
    dt_seconds: f32,
    n_each: usize,
    parts_out: *mut u32,
) -> RsmtStatus {
    ffi_boundary!({
        if !dt_seconds.is_finite() {
            return Err(Error::NotFinite(format!("dt_seconds = {dt_seconds}")));
        }
        check_dt(dt_seconds)?;
        unsafe { prepare(job, characters, count, n_each, parts_out, Some(dt_seconds)) }
    })
}

/// The body of both prepares.
///
/// # Safety
/// As `rsmt_prepare_step_job`.
unsafe fn prepare(
    job: RsmtBatchJob,
    characters: *const RsmtCharacter,
    count: usize,
    n_each: usize,
    parts_out: *mut u32,
    dt: Option<f32>,
) -> Result<()> {
    let parts_out = ptr::out_ptr(parts_out, "parts_out")?;
    let hs = unsafe { ptr::in_slice(characters, count, "characters") }?;
    count.checked_mul(n_each).ok_or_else(|| {
        Error::InvalidArgument(format!("count {count} * n_each {n_each} overflows"))
    })?;
    let j = JOBS.get(job)?;
    let mut front = j.front.try_lock().ok_or_else(|| {
        Error::Busy("the job is being prepared or finished on another thread".into())
    })?;
    if front.prepared {
        return Err(Error::InvalidArgument(
            "the job is prepared: finish it before preparing it again".into(),
        ));
    }
    let Front {
        failures, locks, ..
    } = &mut *front;
    failures.clear();
    locks.clear();
    for (i, &h) in hs.iter().enumerate() {
        let arc = match CHARACTERS.get(h) {
            Ok(a) => a,
            Err(e) => {
                failures.push((i, e));
                continue;
            }
        };
        match arc.try_lock_owned() {
            Ok(l) => locks.push((i, JobCharacter(l))),
            Err(e) => {
                let e = match locks.iter().find(|(_, c)| c.0.locks(&arc)) {
                    Some((d, _)) => Error::InvalidArgument(format!(
                        "characters[{i}] is the same character as characters[{d}]"
                    )),
                    None => e,
                };
                failures.push((i, e));
            }
        }
    }
    let r = match dt {
        None => j.core.prepare_step(locks.drain(..), n_each),
        Some(dt) => j.core.prepare_advance(locks.drain(..), dt, n_each),
    };
    let parts = r?;
    let parts = u32::try_from(parts)
        .map_err(|_| Error::InvalidArgument(format!("{parts} parts do not fit a uint32_t")))?;
    front.prepared = true;
    front.done = if dt.is_some() { "advanced" } else { "stepped" };
    front.count = count;
    front.n_each = n_each;
    unsafe { parts_out.write(parts) };
    Ok(())
}

/// Runs part `part` of the job's prepared batch on the calling thread (any thread; rsmt starts
/// none). Distinct parts of one job may run at once on different threads; the parts of
/// different jobs too, when the jobs share no character. Each part must run exactly once
/// between prepare and finish. A part owns its characters, tract states and buffers: parts
/// share only the immutable models and styles. Returns the part's status: a failed network run
/// fails the part's characters (reported again by `rsmt_finish_job`, and those characters have
/// not advanced). A panic inside the part is caught: `RSMT_STATUS_PANIC`, and its characters
/// are poisoned (`RSMT_STATUS_POISONED` from then on; destroy them). Misuse, with nothing run:
/// `RSMT_STATUS_INVALID_ARGUMENT` (the job is not prepared, `part` is not one of its parts, or
/// it already ran), `RSMT_STATUS_BUSY` (the part is running on another thread, or the job is
/// being prepared or finished), the job's handle statuses. (ABI 1.6)
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_run_job_part(job: RsmtBatchJob, part: u32) -> RsmtStatus {
    ffi_boundary!({ JOBS.get(job)?.core.run_part(part as usize) })
}

/// Ends the job's prepared batch once every part has run, and writes what `rsmt_step_batch` (or
/// `rsmt_advance_batch`) would have written for the characters and `n_each` given to prepare:
/// character `i`'s pose at `poses_out + i * n_each` (`count * n_each` floats; its
/// `pose_floats`, its convention; the floats past it and a failed character's are left alone),
/// its `RSMT_FLAG_*` bits at `flags_out[i]` (0 when it failed) and its status at
/// `status_out[i]` (`flags_out` and `status_out` may be NULL; `count` entries each). Then it
/// unlocks the characters, and the job may be prepared again. Returns `RSMT_STATUS_OK` when
/// every character stepped, `RSMT_STATUS_PARTIAL` when some did, the first failure's status
/// when none did, as the batch call does. `poses_out` may be NULL when `count` was 0.
///
/// Misuse, with nothing written and the job still prepared (run the missing parts, or fix the
/// arguments, and call again): `RSMT_STATUS_INVALID_ARGUMENT` (the job is not prepared, a part
/// has not run, misaligned arrays), `RSMT_STATUS_NULL_ARGUMENT` (NULL `poses_out`),
/// `RSMT_STATUS_BUSY` (parts still running, or another thread is preparing or finishing the
/// job), the job's handle statuses. A character destroyed while the job held it is stepped and
/// written as the others, and freed here. (ABI 1.6)
///
/// # Safety
/// `poses_out` must point to `count * n_each` writable floats; `flags_out` and `status_out`,
/// when not NULL, to `count` writable entries.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_finish_job(
    job: RsmtBatchJob,
    poses_out: *mut f32,
    flags_out: *mut u32,
    status_out: *mut RsmtStatus,
) -> RsmtStatus {
    ffi_boundary!({
        let j: Arc<Job> = JOBS.get(job)?;
        let mut front = j.front.try_lock().ok_or_else(|| {
            Error::Busy("the job is being prepared or finished on another thread".into())
        })?;
        if !front.prepared {
            return Err(Error::InvalidArgument("the job is not prepared".into()));
        }
        let (count, n_each) = (front.count, front.n_each);
        if poses_out.is_null() && count > 0 {
            return Err(Error::NullArgument("poses_out".into()));
        }
        let outs = unsafe { ptr::out_slice(poses_out, count * n_each, "poses_out") }?;
        let flags = match opt_out(flags_out, "flags_out")? {
            Some(p) => Some(unsafe { ptr::out_slice(p, count, "flags_out") }?),
            None => None,
        };
        let status = match opt_out(status_out, "status_out")? {
            Some(p) => Some(unsafe { ptr::out_slice(p, count, "status_out") }?),
            None => None,
        };
        let mut w = Writer {
            flags,
            status,
            failed: 0,
            first: None,
        };
        j.core.finish(|i, character, r| {
            match r {
                Ok((pose, f)) => {
                    outs[i * n_each..i * n_each + pose.len()].copy_from_slice(pose);
                    w.done(i, f.bits());
                }
                Err(e) => w.fail(i, e),
            }
            drop(character); // unlocks it
        })?;
        let Front {
            failures,
            prepared,
            done,
            ..
        } = &mut *front;
        for (i, e) in failures.drain(..) {
            w.fail(i, e);
        }
        *prepared = false;
        w.result(count, done)
    })
}

/// The per-character outputs of `rsmt_finish_job`.
struct Writer<'a> {
    flags: Option<&'a mut [u32]>,
    status: Option<&'a mut [RsmtStatus]>,
    failed: usize,
    /// The failure of the lowest index.
    first: Option<(usize, Error)>,
}

impl Writer<'_> {
    fn done(&mut self, i: usize, flags: u32) {
        if let Some(f) = self.flags.as_deref_mut() {
            f[i] = flags;
        }
        if let Some(s) = self.status.as_deref_mut() {
            s[i] = RsmtStatus::Ok;
        }
    }

    fn fail(&mut self, i: usize, e: Error) {
        if let Some(f) = self.flags.as_deref_mut() {
            f[i] = 0;
        }
        if let Some(s) = self.status.as_deref_mut() {
            s[i] = RsmtStatus::from(&e);
        }
        self.failed += 1;
        if self.first.as_ref().is_none_or(|(j, _)| i < *j) {
            self.first = Some((i, e));
        }
    }

    /// The call's status, as the batch calls give it.
    fn result(self, count: usize, done: &str) -> Result<()> {
        match self.first {
            None => Ok(()),
            Some((i, e)) if self.failed == count => Err(e.context(format!("characters[{i}]"))),
            Some((i, e)) => Err(Error::Partial(format!(
                "{} of {count} characters were not {done}; characters[{i}]: {e}",
                self.failed
            ))),
        }
    }
}
