//! The reusable contexts of the batch calls (`rsmt_step_batch`, `rsmt_prepare_batch`,
//! `rsmt_advance_batch`): their tract states and buffers live here between calls, so that a
//! steady-state batch allocates nothing in the C API, and are freed when their models go.

use std::sync::Arc;

use super::handles::{Guarded, GuardedLock};
use crate::batch::BatchScratch;
use crate::character::{Character, StepFlags};
use crate::clock::ClockScratch;
use crate::pose_io::CharacterIo;

/// Buffers of one batch call, reused across calls. `locks` and `refs` are always empty between
/// calls (only their allocations are kept: see [`recycle`]).
#[derive(Default)]
pub struct BatchCtx {
    pub scratch: BatchScratch,
    pub clocks: ClockScratch,
    pub arcs: Vec<Arc<Guarded<CharacterIo>>>,
    /// Position in the caller's array of each entry of `arcs`, then of each locked character.
    pub at: Vec<usize>,
    pub locked_at: Vec<usize>,
    /// Native model poses out of the core, `stride` apart.
    pub out: Vec<f32>,
    pub flags: Vec<StepFlags>,
    pub locks: Vec<GuardedLock<'static, CharacterIo>>,
    pub refs: Vec<&'static mut Character>,
}

// SAFETY: a context is only sent between threads while it sits in `BATCH_POOL`, and then
// `locks` (lock guards, the one field that is not `Send`) is empty, as are `arcs` and `refs`;
// only their allocations move. Everything else is `Send`.
unsafe impl Send for BatchCtx {}

/// An empty vector of another element type of the same size and alignment, in the allocation of
/// `v`: the in-place `collect` of a `Vec`'s own iterator keeps it (no element is ever mapped).
/// This is how a call's lock guards and references, which borrow from the call, keep their
/// vectors between calls without outliving the call.
pub fn recycle<T, U>(mut v: Vec<T>) -> Vec<U> {
    v.clear();
    v.into_iter()
        .map(|_| unreachable!("the vector is empty"))
        .collect()
}

/// Idle batch contexts: a call takes one (or makes one) and puts it back, so concurrent batches
/// on different threads each have their own. The contexts hold tract states; they live here
/// rather than in thread-locals because tract states must not be dropped while a thread's
/// locals are being destroyed (tract touches its own thread-locals on drop), and so that
/// destroying a model frees its engines at once ([`release_batch_engines`]).
static BATCH_POOL: parking_lot::Mutex<Vec<BatchCtx>> = parking_lot::Mutex::new(Vec::new());

/// What frees the engines kept outside the pool (batch jobs' parts): set by the first
/// `rsmt_create_batch_job` ([`on_release`]), so that the pool needs nothing of the jobs.
static RELEASE_ELSEWHERE: std::sync::OnceLock<fn()> = std::sync::OnceLock::new();

/// Makes [`release_batch_engines`] call `release` too (the first call's function stays).
pub fn on_release(release: fn()) {
    let _ = RELEASE_ELSEWHERE.set(release);
}

/// Frees the pooled batch engines of models that are gone (every engine with `all`), and those
/// kept by batch jobs: called after anything that may drop a model's last reference, and by
/// `rsmt_destroy_all`. Engines in use by a batch on another thread, or by a job's running
/// parts, are freed when it returns them.
pub fn release_batch_engines(all: bool) {
    if let Some(release_elsewhere) = RELEASE_ELSEWHERE.get() {
        release_elsewhere();
    }
    let dropped: Vec<BatchCtx> = {
        let mut pool = BATCH_POOL.lock();
        if all {
            std::mem::take(&mut *pool)
        } else {
            pool.iter_mut().for_each(|c| c.scratch.release_dead());
            Vec::new()
        }
    };
    drop(dropped); // outside the lock
}

/// Runs `f` with a pooled context.
pub fn with_batch_ctx<R>(f: impl FnOnce(&mut BatchCtx) -> R) -> R {
    let mut ctx = BATCH_POOL.lock().pop().unwrap_or_default();
    let r = f(&mut ctx);
    ctx.scratch.release_dead();
    BATCH_POOL.lock().push(ctx);
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recycling_keeps_the_allocation() {
        let x = 1u32;
        let mut v: Vec<&u32> = Vec::with_capacity(16);
        v.push(&x);
        let at = v.as_ptr() as usize;
        let w: Vec<&'static u32> = recycle(v);
        assert!(w.is_empty());
        assert_eq!((w.as_ptr() as usize, w.capacity()), (at, 16));
    }
}
