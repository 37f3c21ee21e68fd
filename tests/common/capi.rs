//! Helpers of the tests that call the C API from Rust (tests/c_api): the lock on the
//! process-wide registries, the thread's last error message, status assertions that print it,
//! the fixture model (by path or from memory), characters, steps and state blobs, each
//! asserting success with the message.
//!
//! The registries (models, styles, characters, retarget maps) and the pool of batch engines are
//! process-wide, and the tests of one binary run on parallel threads. A test that clears them
//! (`rsmt_destroy_all`), or measures what the whole process or the shared pool does (live heap
//! bytes, resident size, allocations of a batch step), holds [`exclusive`]; every other test
//! that calls the C API holds [`shared`], so that it never runs beside those. The helpers that
//! load a model check that the calling thread holds one of the two.
#![allow(dead_code)]

use std::cell::Cell;
use std::ffi::{CString, c_char, c_void};
use std::ptr::null_mut;
use std::sync::{RwLock, RwLockReadGuard, RwLockWriteGuard};

use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::*;
use rsmt::ffi::model::*;
use rsmt::ffi::status::rsmt_last_error;
use rsmt::ffi::style::*;

static REGISTRIES: RwLock<()> = RwLock::new(());
thread_local! {
    /// Guards of [`REGISTRIES`] this thread holds.
    static HELD: Cell<usize> = const { Cell::new(0) };
}

/// A test's hold on the registries; see the module docs.
pub enum Registries {
    Shared(RwLockReadGuard<'static, ()>),
    Exclusive(RwLockWriteGuard<'static, ()>),
}

impl Drop for Registries {
    fn drop(&mut self) {
        HELD.with(|h| h.set(h.get() - 1));
    }
}

/// Held by a test that uses the C API beside other such tests. Take it once, first.
pub fn shared() -> Registries {
    let g = REGISTRIES.read().unwrap_or_else(|p| p.into_inner());
    HELD.with(|h| h.set(h.get() + 1));
    Registries::Shared(g)
}

/// Held by a test that must run alone: it clears the registries or measures the process.
pub fn exclusive() -> Registries {
    let g = REGISTRIES.write().unwrap_or_else(|p| p.into_inner());
    HELD.with(|h| h.set(h.get() + 1));
    Registries::Exclusive(g)
}

#[track_caller]
fn assert_held() {
    assert!(
        HELD.with(Cell::get) > 0,
        "this test uses the C API without holding capi::shared() or capi::exclusive() \
         (tests/common/capi.rs): another test's rsmt_destroy_all could clear its handles"
    );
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
#[track_caller]
pub fn load_fixture() -> u64 {
    assert_held();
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

pub const TINY: &[u8] = include_bytes!("../fixtures/tiny.rsmt");

/// Asserts the status and returns this thread's message for it, which must not be empty.
#[track_caller]
pub fn status(s: S, want: S) -> String {
    let m = fails(s, want);
    assert!(!m.is_empty(), "{want:?} without a message");
    m
}

/// The tiny test bundle, loaded from memory.
#[track_caller]
pub fn load() -> u64 {
    assert_held();
    let mut m = 0;
    ok(unsafe { rsmt_load_model_from_memory(TINY.as_ptr(), TINY.len(), &mut m) });
    m
}

pub fn model_info(m: u64) -> RsmtModelInfo {
    let mut i = RsmtModelInfo {
        struct_size: std::mem::size_of::<RsmtModelInfo>() as u32,
        ..Default::default()
    };
    ok(unsafe { rsmt_get_model_info(m, &mut i) });
    i
}

pub fn character(m: u64, seed: u64, style: u64) -> u64 {
    let mut d = RsmtCharacterDesc::default();
    ok(unsafe { rsmt_character_desc_default(&mut d) });
    d.seed = seed;
    d.style = style;
    let mut c = 0;
    ok(unsafe { rsmt_create_character(m, &d, &mut c) });
    c
}

pub fn builtin_style(m: u64) -> u64 {
    let mut s = 0;
    ok(unsafe { rsmt_get_builtin_style(m, c"neutral".as_ptr(), &mut s) });
    s
}

pub fn step(c: u64, n: usize) -> (Vec<f32>, u32) {
    let mut pose = vec![0.0f32; n];
    let mut flags = 0;
    ok(unsafe { rsmt_step(c, pose.as_mut_ptr(), n, &mut flags) });
    (pose, flags)
}

/// `pose` moved `dx`, `dz` metres on the ground.
pub fn moved(pose: &[f32], dx: f32, dz: f32) -> Vec<f32> {
    let mut t = pose.to_vec();
    t[0] += dx;
    t[2] += dz;
    t
}

pub fn retarget(c: u64, target: &[f32], seconds: f32) {
    ok(unsafe { rsmt_set_target(c, &target_desc(target, seconds)) });
}

pub fn saved(c: u64) -> Vec<u8> {
    let mut need = 0usize;
    // A size query is not an error.
    ok(unsafe { rsmt_save_state(c, null_mut(), 0, &mut need) });
    let mut b = vec![0u8; need];
    ok(unsafe { rsmt_save_state(c, b.as_mut_ptr() as *mut c_void, b.len(), &mut need) });
    b
}

pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The model's built-in start clip `walk`, native convention.
pub fn walk_clip(m: u64) -> Vec<f32> {
    get_model(m)
        .unwrap()
        .bundle()
        .start_clip("walk")
        .unwrap()
        .1
        .to_vec()
}

/// A view of `poses` (whole poses of `pose_floats` floats) at 30 fps, native convention.
pub fn clip_view(poses: &[f32], pose_floats: usize) -> RsmtClipView {
    RsmtClipView {
        frames: (poses.len() / pose_floats) as u32,
        pose_floats: pose_floats as u32,
        fps: 30.0,
        poses: poses.as_ptr(),
        ..Default::default()
    }
}
