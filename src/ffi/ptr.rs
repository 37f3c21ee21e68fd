//! Checked conversions from C pointers. The only place raw pointers become references, and
//! where caller structs that start with `uint32_t struct_size` are read and written.
//!
//! Unsafety: every function trusts that a non-NULL, aligned pointer really points at `len`
//! valid elements (C cannot tell us otherwise); everything that *can* be checked is checked:
//! NULL, alignment, and `len * size_of::<T>()` overflow.

use std::ffi::{CStr, c_char};

use crate::error::{Error, Result};

fn check_aligned<T>(p: *const T, name: &'static str) -> Result<()> {
    if !(p as usize).is_multiple_of(std::mem::align_of::<T>()) {
        return Err(Error::InvalidArgument(format!(
            "`{name}` is misaligned: {p:p} is not a multiple of {}",
            std::mem::align_of::<T>()
        )));
    }
    Ok(())
}

fn check_len<T>(len: usize, name: &'static str) -> Result<()> {
    match len.checked_mul(std::mem::size_of::<T>()) {
        Some(b) if b <= isize::MAX as usize => Ok(()),
        _ => Err(Error::InvalidArgument(format!(
            "`{name}`: length {len} is too large"
        ))),
    }
}

/// A shared reference from a non-NULL, aligned pointer.
///
/// # Safety
/// `p`, if non-NULL and aligned, must point to a valid `T` that outlives `'a`.
pub unsafe fn in_ref<'a, T>(p: *const T, name: &'static str) -> Result<&'a T> {
    if p.is_null() {
        return Err(Error::NullArgument(name.into()));
    }
    check_aligned(p, name)?;
    Ok(unsafe { &*p })
}

/// Validates an out-pointer (non-NULL, aligned). Write to it with `p.write(v)` only on success.
pub fn out_ptr<T>(p: *mut T, name: &'static str) -> Result<*mut T> {
    if p.is_null() {
        return Err(Error::NullArgument(name.into()));
    }
    check_aligned(p as *const T, name)?;
    Ok(p)
}

/// An optional out-pointer: NULL gives `None`; misaligned is an error.
pub fn opt_out<T>(p: *mut T, name: &'static str) -> Result<Option<*mut T>> {
    if p.is_null() {
        Ok(None)
    } else {
        out_ptr(p, name).map(Some)
    }
}

/// A slice of `len` elements. NULL is accepted only when `len == 0`.
///
/// # Safety
/// A non-NULL `p` must point to `len` readable elements that outlive `'a`.
pub unsafe fn in_slice<'a, T>(p: *const T, len: usize, name: &'static str) -> Result<&'a [T]> {
    if len == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return Err(Error::NullArgument(name.into()));
    }
    check_aligned(p, name)?;
    check_len::<T>(len, name)?;
    Ok(unsafe { std::slice::from_raw_parts(p, len) })
}

/// A mutable slice of `len` elements. NULL is accepted only when `len == 0`.
///
/// # Safety
/// A non-NULL `p` must point to `len` writable elements, not aliased, that outlive `'a`.
pub unsafe fn out_slice<'a, T>(p: *mut T, len: usize, name: &'static str) -> Result<&'a mut [T]> {
    if len == 0 {
        return Ok(&mut []);
    }
    if p.is_null() {
        return Err(Error::NullArgument(name.into()));
    }
    check_aligned(p as *const T, name)?;
    check_len::<T>(len, name)?;
    Ok(unsafe { std::slice::from_raw_parts_mut(p, len) })
}

/// A NUL-terminated C string.
///
/// # Safety
/// A non-NULL `p` must point to a NUL-terminated string that outlives `'a`.
pub unsafe fn in_cstr<'a>(p: *const c_char, name: &'static str) -> Result<&'a CStr> {
    if p.is_null() {
        return Err(Error::NullArgument(name.into()));
    }
    Ok(unsafe { CStr::from_ptr(p) })
}

/// A NUL-terminated UTF-8 C string.
///
/// # Safety
/// As [`in_cstr`].
pub unsafe fn in_str<'a>(p: *const c_char, name: &'static str) -> Result<&'a str> {
    unsafe { in_cstr(p, name) }?
        .to_str()
        .map_err(|e| Error::InvalidArgument(format!("`{name}` is not valid UTF-8: {e}")))
}

/// The two-call string pattern: copies `s` and a NUL into `buf` (`len` bytes).
///
/// `*needed` (when `needed` is not NULL) always receives `s.len() + 1`. If it does not fit and
/// `len > 0`, writes the longest prefix that ends on a UTF-8 boundary plus a NUL and returns
/// `BufferTooSmall`. `buf` may be NULL only with `len == 0`.
///
/// # Safety
/// `buf` must point to `len` writable bytes; a non-NULL `needed` to a writable `usize`.
pub unsafe fn write_string(
    s: &str,
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> Result<()> {
    if len > 0 && buf.is_null() {
        return Err(Error::NullArgument("buf".into()));
    }
    if !needed.is_null() {
        check_aligned(needed as *const usize, "needed")?;
    }
    let need = s.len() + 1;
    if !needed.is_null() {
        unsafe { needed.write(need) };
    }
    if len == 0 {
        return Err(Error::BufferTooSmall { needed: need });
    }
    let fits = need <= len;
    let mut n = if fits { s.len() } else { len - 1 };
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    unsafe {
        std::ptr::copy_nonoverlapping(s.as_ptr(), buf as *mut u8, n);
        buf.add(n).write(0);
    }
    if fits {
        Ok(())
    } else {
        Err(Error::BufferTooSmall { needed: need })
    }
}

/// Reads a caller struct that starts with `uint32_t struct_size`: checks NULL and alignment,
/// requires `v1 <= struct_size <= sizeof(T)`, and copies `struct_size` bytes over `T::default()`
/// (so a caller built against an older, shorter version keeps working).
///
/// # Safety
/// A non-NULL, aligned `p` must point to at least `struct_size` readable bytes.
pub unsafe fn read_struct<T: Copy + Default>(
    p: *const T,
    v1: usize,
    name: &'static str,
) -> Result<T> {
    let r = unsafe { in_ref(p, name) }?;
    let size = unsafe { (r as *const T).cast::<u32>().read() } as usize;
    let max = std::mem::size_of::<T>();
    if size < v1 || size > max {
        return Err(Error::WrongSize(format!(
            "{name}->struct_size = {size}, expected sizeof = {max}"
        )));
    }
    let mut v = T::default();
    // SAFETY: the caller promised `size` readable bytes at `p`; `size <= sizeof(T)`.
    unsafe {
        std::ptr::copy_nonoverlapping(
            (r as *const T).cast::<u8>(),
            (&mut v as *mut T).cast::<u8>(),
            size,
        )
    };
    Ok(v)
}

/// Writes the defaults `v` over a caller struct that starts with `struct_size`, which the caller
/// set: at most `struct_size` bytes, and `struct_size` itself is kept.
///
/// # Safety
/// A non-NULL, aligned `p` must point to at least `struct_size` writable bytes.
pub unsafe fn write_default<T: Copy>(p: *mut T, v1: usize, v: T, name: &'static str) -> Result<()> {
    let p = out_ptr(p, name)?;
    let size = unsafe { struct_size(p) };
    let max = std::mem::size_of::<T>();
    if size < v1 || size > max {
        return Err(Error::WrongSize(format!(
            "{name}->struct_size = {size}: set it to sizeof = {max} before the call"
        )));
    }
    // SAFETY: `size` bytes at `p` are writable; skip the first 4 (struct_size stays).
    unsafe {
        std::ptr::copy_nonoverlapping(
            (&v as *const T).cast::<u8>().add(4),
            p.cast::<u8>().add(4),
            size - 4,
        )
    };
    Ok(())
}

/// The `struct_size` a caller set at the start of its struct.
///
/// # Safety
/// `p` must be a checked out-pointer ([`out_ptr`]) to a struct that starts with a `uint32_t`.
pub unsafe fn struct_size<T>(p: *mut T) -> usize {
    unsafe { p.cast::<u32>().read() as usize }
}

/// Writes `v` over the caller struct at `p`, at most `size` bytes of it (the caller's
/// `struct_size`: a caller built against an older, shorter version gets the fields it has).
///
/// # Safety
/// `p` must be a checked out-pointer ([`out_ptr`]) to at least `size` writable bytes.
pub unsafe fn write_prefix<T: Copy>(p: *mut T, v: &T, size: usize) {
    let n = size.min(std::mem::size_of::<T>());
    // SAFETY: the caller promised `size` writable bytes at `p`; we write `n <= size`.
    unsafe { std::ptr::copy_nonoverlapping((v as *const T).cast::<u8>(), p.cast::<u8>(), n) };
}
