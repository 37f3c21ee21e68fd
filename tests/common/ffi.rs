//! Helpers of the tests that call the C API from Rust: the thread's last error message, and
//! status assertions that print it.
#![allow(dead_code)]

use std::ffi::c_char;

use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::status::rsmt_last_error;

/// This thread's `rsmt_last_error` message.
pub fn last_error() -> String {
    let mut buf = vec![0u8; 4096];
    let mut needed = 0usize;
    unsafe { rsmt_last_error(buf.as_mut_ptr() as *mut c_char, buf.len(), &mut needed) };
    let end = buf.iter().position(|&b| b == 0).unwrap_or(0);
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

#[track_caller]
pub fn ok(s: S) {
    assert_eq!(s, S::Ok, "expected OK, got {s:?}: {}", last_error());
}

/// Asserts the status and returns the message.
#[track_caller]
pub fn fails(s: S, want: S) -> String {
    assert_eq!(s, want, "expected {want:?}: {}", last_error());
    last_error()
}
