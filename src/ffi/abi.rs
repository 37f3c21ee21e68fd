//! The C API's argument decoding shared by its parts: convention values, pose arrays and string
//! arrays, checked (NULL, size, finiteness) before anything is converted. Pointer work goes
//! through [`super::ptr`].

use std::ffi::c_char;

use super::ptr;
use crate::convention::Convention;
use crate::error::{Error, Result, check_finite};

/// The convention of a `uint32_t` field.
pub fn convention(v: u32, name: &str) -> Result<Convention> {
    Convention::from_u32(v).ok_or_else(|| {
        Error::InvalidArgument(format!(
            "{name} = {v} is not an RSMT_CONVENTION_* value (0 native, 1 unity, 2 unreal, 3 godot)"
        ))
    })
}

/// `count` poses of `pose_floats` floats at `p`, checked for size and finiteness and copied.
/// `what` names the argument in messages.
///
/// # Safety
/// A non-NULL `p` must point to `count * pose_floats` readable floats.
pub unsafe fn poses_in(
    p: *const f32,
    count: usize,
    pose_floats: usize,
    want_pose_floats: usize,
    what: &'static str,
) -> Result<Vec<f32>> {
    if p.is_null() {
        return Err(Error::NullArgument(what.into()));
    }
    if pose_floats != want_pose_floats {
        return Err(Error::WrongSize(format!(
            "{what}: {pose_floats} floats per pose, this model's poses have {want_pose_floats}"
        )));
    }
    let total = count
        .checked_mul(pose_floats)
        .ok_or_else(|| Error::InvalidArgument(format!("{what}: {count} poses is too many")))?;
    let raw = unsafe { ptr::in_slice(p, total, what) }?;
    check_finite(what, raw)?;
    Ok(raw.to_vec())
}

/// One pose argument: non-NULL, `n == want`, aligned, finite.
///
/// # Safety
/// A non-NULL `p` must point to `n` readable floats.
pub unsafe fn pose_arg<'a>(
    p: *const f32,
    n: usize,
    want: usize,
    what: &'static str,
) -> Result<&'a [f32]> {
    if p.is_null() {
        return Err(Error::NullArgument(what.into()));
    }
    if n != want {
        return Err(Error::WrongSize(format!(
            "{what}: {n} floats, this character's poses have {want}"
        )));
    }
    let s = unsafe { ptr::in_slice(p, n, what) }?;
    check_finite(what, s)?;
    Ok(s)
}

/// A pose output argument the caller checked is not NULL (before the checks that come after
/// that one): `n == want`, aligned.
///
/// # Safety
/// A non-NULL `p` must point to `n` writable floats.
pub unsafe fn pose_out_arg<'a>(
    p: *mut f32,
    n: usize,
    want: usize,
    what: &'static str,
) -> Result<&'a mut [f32]> {
    if n != want {
        return Err(Error::WrongSize(format!(
            "{what}: {n} floats, this character's poses have {want}"
        )));
    }
    unsafe { ptr::out_slice(p, n, what) }
}

/// `n` strings at `p`.
///
/// # Safety
/// A non-NULL `p` must point to `n` readable pointers to NUL-terminated strings.
pub unsafe fn strings<'a>(
    p: *const *const c_char,
    n: usize,
    what: &'static str,
) -> Result<Vec<&'a str>> {
    let ps = unsafe { ptr::in_slice(p, n, what) }?;
    ps.iter()
        .enumerate()
        .map(|(i, &s)| {
            if s.is_null() {
                return Err(Error::NullArgument(format!("{what}[{i}]").into()));
            }
            unsafe { ptr::in_str(s, what) }.map_err(|e| e.context(format!("{what}[{i}]")))
        })
        .collect()
}
