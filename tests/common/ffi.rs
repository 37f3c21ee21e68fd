//! Helpers of the tests that call the C API from Rust: the thread's last error message,
//! status assertions that print it, the fixture model loaded by path, and a lock for tests that
//! must not overlap.
#![allow(dead_code)]

use std::ffi::{CString, c_char};
use std::sync::{Mutex, MutexGuard};

use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::{RsmtTargetDesc, rsmt_target_desc_default};
use rsmt::ffi::model::rsmt_load_model;
use rsmt::ffi::status::rsmt_last_error;

static SERIAL: Mutex<()> = Mutex::new(());

/// Held by the tests of one binary that must not overlap (allocation counts, destroy_all).
pub fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

/// The tiny test bundle's path.
pub fn fixture_path() -> CString {
    CString::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/tiny.rsmt"
    ))
    .unwrap()
}

/// The tiny test bundle, loaded from its path.
pub fn load_fixture() -> u64 {
    let mut m = 0;
    ok(unsafe { rsmt_load_model(fixture_path().as_ptr(), &mut m) });
    m
}

/// A target description with the defaults: arrive at `target` in `seconds`.
pub fn target_desc(target: &[f32], seconds: f32) -> RsmtTargetDesc {
    let mut d = RsmtTargetDesc::default();
    ok(unsafe { rsmt_target_desc_default(&mut d) });
    d.pose_floats = target.len() as u32;
    d.target = target.as_ptr();
    d.seconds = seconds;
    d
}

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
