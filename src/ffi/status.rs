//! Status codes, their strings, and the thread-local last-error message.

use std::cell::RefCell;
use std::ffi::{CStr, c_char};

use crate::error::Error;

/// The result of every `rsmt_*` call that can fail. 32-bit; numbers are stable and never reused
/// (retired ones stay listed as comments). Blocks: 1xx arguments, 2xx handles, 3xx bundles and
/// files, 4xx running, 5xx this build, 9xx internal. Success with detail (a clamped duration, ...)
/// is reported in output flags, so `RSMT_STATUS_OK` is the only success value.
/// `rsmt_status_string` gives a static description; `rsmt_last_error` the detailed message.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RsmtStatus {
    /// Success.
    Ok = 0,
    /// A required pointer argument was NULL.
    NullArgument = 100,
    /// An argument is out of range, misaligned or otherwise unusable.
    InvalidArgument = 101,
    /// An input value is NaN or infinite.
    NotFinite = 102,
    /// A caller buffer is too small; the call's `needed` out-parameter says how large it must be.
    BufferTooSmall = 103,
    /// A `struct_size` or element count is wrong.
    WrongSize = 104,
    /// The handle's object was destroyed, or the handle was never issued.
    StaleHandle = 200,
    /// A handle of another kind was passed (a style where a model was expected, ...).
    WrongHandleKind = 201,
    /// The null handle (0) was passed where an object is required.
    NullHandle = 202,
    /// The bundle's format version (or a caller struct's version) is not supported.
    VersionMismatch = 300,
    /// The bundle cannot be parsed (not safetensors, bad JSON, bad ONNX, truncated).
    BundleFormat = 301,
    /// The bundle parses but breaks the format contract (shapes, names, graph I/O).
    BundleContract = 302,
    /// Data does not fit the model's skeleton.
    SkeletonMismatch = 303,
    /// A file could not be read.
    Io = 304,
    /// Running a network failed or produced unusable output.
    Inference = 400,
    /// A batched call failed for some items; per-item statuses say which.
    Partial = 401,
    /// An object was used from two threads at once, against the threading contract.
    Busy = 402,
    /// This build lacks what the call needs (a cargo feature, an embedded model).
    Unsupported = 500,
    /// rsmt caught an internal panic (a bug; please report it with `rsmt_last_error`).
    Panic = 900,
    /// The object is unusable because an earlier call panicked while using it; destroy it.
    Poisoned = 901,
    /// Forces the enum to 32 bits. Never returned.
    Force32 = 0x7FFF_FFFF,
}

/// Every status, in number order (Force32 excluded).
const ALL_STATUSES: [RsmtStatus; 20] = [
    RsmtStatus::Ok,
    RsmtStatus::NullArgument,
    RsmtStatus::InvalidArgument,
    RsmtStatus::NotFinite,
    RsmtStatus::BufferTooSmall,
    RsmtStatus::WrongSize,
    RsmtStatus::StaleHandle,
    RsmtStatus::WrongHandleKind,
    RsmtStatus::NullHandle,
    RsmtStatus::VersionMismatch,
    RsmtStatus::BundleFormat,
    RsmtStatus::BundleContract,
    RsmtStatus::SkeletonMismatch,
    RsmtStatus::Io,
    RsmtStatus::Inference,
    RsmtStatus::Partial,
    RsmtStatus::Busy,
    RsmtStatus::Unsupported,
    RsmtStatus::Panic,
    RsmtStatus::Poisoned,
];

impl RsmtStatus {
    /// Every status, in number order (Force32 excluded).
    pub fn all() -> &'static [RsmtStatus] {
        &ALL_STATUSES
    }

    /// The status with this number, if any (C may pass any `uint32_t`).
    pub fn from_u32(v: u32) -> Option<RsmtStatus> {
        ALL_STATUSES.iter().copied().find(|s| *s as u32 == v)
    }

    /// Static English description.
    pub fn description(self) -> &'static CStr {
        use RsmtStatus::*;
        match self {
            Ok => c"ok",
            NullArgument => c"a required pointer argument is NULL",
            InvalidArgument => c"invalid argument",
            NotFinite => c"a value is NaN or infinite",
            BufferTooSmall => c"buffer too small",
            WrongSize => c"wrong struct_size or element count",
            StaleHandle => c"stale handle: the object was destroyed or never created",
            WrongHandleKind => c"wrong kind of handle",
            NullHandle => c"null handle",
            VersionMismatch => c"unsupported version",
            BundleFormat => c"the model bundle cannot be parsed",
            BundleContract => c"the model bundle breaks the format contract",
            SkeletonMismatch => c"data does not match the model's skeleton",
            Io => c"i/o error",
            Inference => c"running a network failed",
            Partial => c"some items of a batched call failed",
            Busy => c"object used from two threads at once",
            Unsupported => c"not supported by this build",
            Panic => c"internal panic (a bug in rsmt)",
            Poisoned => c"object poisoned by an earlier internal panic",
            Force32 => c"unknown status",
        }
    }
}

impl From<&Error> for RsmtStatus {
    fn from(e: &Error) -> RsmtStatus {
        use RsmtStatus as S;
        match e {
            Error::NullArgument(_) => S::NullArgument,
            Error::InvalidArgument(_) => S::InvalidArgument,
            Error::NotFinite(_) => S::NotFinite,
            Error::BufferTooSmall { .. } => S::BufferTooSmall,
            Error::WrongSize(_) => S::WrongSize,
            Error::StaleHandle(_) => S::StaleHandle,
            Error::WrongHandleKind { .. } => S::WrongHandleKind,
            Error::NullHandle(_) => S::NullHandle,
            Error::VersionMismatch(_) => S::VersionMismatch,
            Error::BundleFormat(_) => S::BundleFormat,
            Error::BundleContract(_) => S::BundleContract,
            Error::SkeletonMismatch(_) => S::SkeletonMismatch,
            Error::Io(_) => S::Io,
            Error::Inference(_) => S::Inference,
            Error::Partial(_) => S::Partial,
            Error::Busy(_) => S::Busy,
            Error::Unsupported(_) => S::Unsupported,
            Error::Panic(_) => S::Panic,
            Error::Poisoned(_) => S::Poisoned,
        }
    }
}

impl From<Error> for RsmtStatus {
    fn from(e: Error) -> RsmtStatus {
        RsmtStatus::from(&e)
    }
}

thread_local! {
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

/// Records `e` as this thread's last error (what `rsmt_last_error` returns).
pub fn set_last_error(e: &Error) {
    let msg = e.to_string().replace('\0', "\\0");
    // try_with: a call during thread teardown must not panic.
    let _ = LAST_ERROR.try_with(|m| {
        if let Ok(mut m) = m.try_borrow_mut() {
            *m = msg;
        }
    });
}

/// This thread's last error message ("" if none yet).
pub fn last_error() -> String {
    LAST_ERROR
        .try_with(|m| m.try_borrow().map(|s| s.clone()).unwrap_or_default())
        .unwrap_or_default()
}

/// Clears this thread's last error message.
pub fn clear_last_error() {
    let _ = LAST_ERROR.try_with(|m| {
        if let Ok(mut m) = m.try_borrow_mut() {
            m.clear();
        }
    });
}

/// Returns a static, NUL-terminated English description of `status` (any `rsmt_status` value;
/// unknown numbers give "unknown status"). Never NULL; the string lives for the whole process
/// and must not be freed.
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_status_string(status: u32) -> *const c_char {
    match RsmtStatus::from_u32(status) {
        Some(s) => s.description().as_ptr(),
        None => c"unknown status".as_ptr(),
    }
}

/// Copies the detailed message of the most recent failing `rsmt_*` call **on this thread** into
/// `buf`, UTF-8, NUL-terminated (two-call pattern). The message is kept until the next failure on
/// the same thread; successful calls and this function itself leave it unchanged. It is "" when
/// no call has failed yet.
///
/// - `needed` (may be NULL): receives the bytes the whole message needs, NUL included.
/// - `buf` may be NULL only when `len` is 0 (a size query).
/// - Returns `RSMT_STATUS_OK` when the message fits; `RSMT_STATUS_BUFFER_TOO_SMALL` when it does
///   not, after writing as much as fits (cut at a UTF-8 boundary) and a NUL when `len > 0`;
///   `RSMT_STATUS_NULL_ARGUMENT` when `buf` is NULL and `len > 0`.
///
/// # Safety
/// `buf` must point to `len` writable bytes; `needed`, when not NULL, to a writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_last_error(
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    // Not through ffi_boundary!: this call must never overwrite the message it reports.
    let msg = last_error();
    match std::panic::catch_unwind(|| unsafe { super::ptr::write_string(&msg, buf, len, needed) }) {
        Ok(Ok(())) => RsmtStatus::Ok,
        Ok(Err(e)) => RsmtStatus::from(&e),
        Err(_) => RsmtStatus::Panic,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_stable() {
        assert_eq!(RsmtStatus::Ok as u32, 0);
        assert_eq!(RsmtStatus::NullArgument as u32, 100);
        assert_eq!(RsmtStatus::StaleHandle as u32, 200);
        assert_eq!(RsmtStatus::VersionMismatch as u32, 300);
        assert_eq!(RsmtStatus::Inference as u32, 400);
        assert_eq!(RsmtStatus::Panic as u32, 900);
        assert_eq!(RsmtStatus::Force32 as u32, 0x7FFF_FFFF);
        assert_eq!(std::mem::size_of::<RsmtStatus>(), 4);
        for &s in RsmtStatus::all() {
            assert_eq!(RsmtStatus::from_u32(s as u32), Some(s));
        }
        assert_eq!(RsmtStatus::from_u32(7), None);
    }

    #[test]
    fn status_strings_are_static_and_never_null() {
        for v in [0u32, 100, 301, 900, 12345, u32::MAX] {
            let p = rsmt_status_string(v);
            assert!(!p.is_null());
            let s = unsafe { CStr::from_ptr(p) }.to_str().unwrap();
            assert!(!s.is_empty());
        }
        let s = unsafe { CStr::from_ptr(rsmt_status_string(12345)) };
        assert_eq!(s.to_str().unwrap(), "unknown status");
    }

    #[test]
    fn every_error_maps_to_its_status() {
        let cases = [
            (Error::NullArgument("x".into()), RsmtStatus::NullArgument),
            (
                Error::BufferTooSmall { needed: 3 },
                RsmtStatus::BufferTooSmall,
            ),
            (
                Error::WrongHandleKind {
                    expected: "model",
                    found: "style",
                },
                RsmtStatus::WrongHandleKind,
            ),
            (
                Error::BundleContract("x".into()),
                RsmtStatus::BundleContract,
            ),
            (Error::Panic("x".into()), RsmtStatus::Panic),
        ];
        for (e, s) in cases {
            assert_eq!(RsmtStatus::from(&e), s);
        }
    }

    fn last_error_via_c(len: usize) -> (RsmtStatus, Vec<u8>, usize) {
        let mut buf = vec![0x55u8; len];
        let mut needed = 0usize;
        let p = if len == 0 {
            std::ptr::null_mut()
        } else {
            buf.as_mut_ptr() as *mut c_char
        };
        let s = unsafe { rsmt_last_error(p, len, &mut needed) };
        (s, buf, needed)
    }

    #[test]
    fn last_error_two_call_pattern() {
        set_last_error(&Error::InvalidArgument("héllo".into()));
        let full = "invalid argument: héllo";
        // Size query.
        let (s, _, needed) = last_error_via_c(0);
        assert_eq!(s, RsmtStatus::BufferTooSmall);
        assert_eq!(needed, full.len() + 1);
        // Exact fit.
        let (s, buf, n2) = last_error_via_c(needed);
        assert_eq!(s, RsmtStatus::Ok);
        assert_eq!(n2, needed);
        assert_eq!(&buf[..full.len()], full.as_bytes());
        assert_eq!(buf[full.len()], 0);
        // Too small: truncated at a char boundary, NUL-terminated. "invalid argument: h" is 19
        // bytes and 'é' is 2, so a 21-byte buffer holds 19 + NUL (not half of é).
        let (s, buf, n3) = last_error_via_c(21);
        assert_eq!(s, RsmtStatus::BufferTooSmall);
        assert_eq!(n3, needed);
        assert_eq!(&buf[..20], b"invalid argument: h\0");
        // The failed query did not overwrite the message.
        assert_eq!(last_error(), full);
        // NULL buffer with a length.
        let mut needed = 0usize;
        let s = unsafe { rsmt_last_error(std::ptr::null_mut(), 4, &mut needed) };
        assert_eq!(s, RsmtStatus::NullArgument);
        // needed may be NULL.
        let mut buf = [0u8; 64];
        let s =
            unsafe { rsmt_last_error(buf.as_mut_ptr() as *mut c_char, 64, std::ptr::null_mut()) };
        assert_eq!(s, RsmtStatus::Ok);
    }

    #[test]
    fn last_error_is_per_thread() {
        set_last_error(&Error::Io("main".into()));
        std::thread::spawn(|| {
            assert_eq!(last_error(), "");
            set_last_error(&Error::Io("other".into()));
        })
        .join()
        .unwrap();
        assert_eq!(last_error(), "i/o: main");
    }
}
