//! The fixed-step clock of the C API for many characters: `rsmt_advance_batch` (the clock is
//! `crate::clock`'s; `rsmt_advance` is its one-character call).

use super::RsmtCharacter;
use super::character::batch_call;
use super::panic::ffi_boundary;
use super::status::RsmtStatus;
use crate::clock::advance_batch;
use crate::error::Error;

/// Advances `count` characters by `dt_seconds` of engine time (finite, >= 0), as `rsmt_advance`
/// would one by one: each character's clock adds the time at its model's fps, the characters
/// due a model frame step together in the parts `rsmt_step_batch` would cut them into (one
/// network run per part; a character due k frames takes part in k rounds of its part), and
/// each writes the pose interpolated between its last two model frames. At most one second of
/// model frames per character and call; a longer gap is dropped. The arguments and results are
/// `rsmt_step_batch`'s: character `i`'s pose goes to `poses_out + i * n_each` (its
/// `pose_floats` floats, its own convention; `n_each` at least the largest `pose_floats`,
/// floats past a character's pose left alone), its `RSMT_FLAG_*` bits to `flags_out[i]` (the
/// union of the flags of its steps, or its current state when none was due) and its status to
/// `status_out[i]` (`flags_out` and `status_out` may be NULL; each has `count` entries).
/// `characters` may be NULL when `count` is 0. A character may appear only once. Each
/// character has one clock, shared with `rsmt_advance`; `rsmt_step` does not update it.
/// (ABI 1.5)
///
/// Returns `RSMT_STATUS_OK` when every character advanced. When some fail (a stale handle, a
/// character busy on another thread, `n_each` too small, a failed network run for its part)
/// the others still advance: the call returns `RSMT_STATUS_PARTIAL`, or the first failure's
/// status when none advanced, and a failed character's `status_out` entry says why, its
/// `flags_out` entry is 0 and its pose floats are unchanged; a failure in its first model
/// frame of the call leaves it as it was, one in a later frame keeps the frames stepped before
/// it. Argument errors of the call itself (`RSMT_STATUS_NOT_FINITE` or
/// `RSMT_STATUS_INVALID_ARGUMENT` for `dt_seconds`, checked first; `RSMT_STATUS_NULL_ARGUMENT`
/// for NULL `characters` or `poses_out`; `RSMT_STATUS_INVALID_ARGUMENT` for misaligned arrays
/// or sizes that overflow) write nothing and advance nothing.
///
/// Threading: concurrent batches on different threads are fine when they share no character.
/// Determinism: when no character is due more than one frame, the model frames are the bits
/// `rsmt_step_batch` gives the characters due (in the order of `characters`); they are within
/// 1e-5 of `rsmt_advance`'s one by one. `rsmt_prepare_advance_job` gives the same bits.
///
/// # Safety
/// As `rsmt_step_batch`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_advance_batch(
    characters: *const RsmtCharacter,
    count: usize,
    dt_seconds: f32,
    poses_out: *mut f32,
    n_each: usize,
    flags_out: *mut u32,
    status_out: *mut RsmtStatus,
) -> RsmtStatus {
    ffi_boundary!({
        if !dt_seconds.is_finite() {
            return Err(Error::NotFinite(format!("dt_seconds = {dt_seconds}")));
        }
        crate::clock::check_dt(dt_seconds)?;
        unsafe {
            batch_call(
                characters,
                count,
                poses_out,
                n_each,
                flags_out,
                status_out,
                "advanced",
                |b| {
                    advance_batch(
                        b.scratch, b.clocks, b.chars, dt_seconds, b.outs, b.stride, b.flags,
                    )
                },
            )
        }
    })
}
