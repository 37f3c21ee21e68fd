//! Helpers for the tests that drive the C API from Rust (hostile input, threads, soak): a
//! fixture model, characters, steps and state blobs, each asserting success with the message.
#![allow(dead_code)]

use std::ffi::c_void;
use std::ptr::null_mut;

use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::*;
use rsmt::ffi::model::*;
use rsmt::ffi::style::*;

#[path = "../common/ffi.rs"]
mod ffi_helpers;
#[allow(unused_imports)]
pub use ffi_helpers::{fails, last_error, ok, target_desc};

pub const TINY: &[u8] = include_bytes!("../fixtures/tiny.rsmt");

/// Asserts the status and returns this thread's message for it, which must not be empty.
#[track_caller]
pub fn status(s: S, want: S) -> String {
    let m = fails(s, want);
    assert!(!m.is_empty(), "{want:?} without a message");
    m
}

pub fn load() -> u64 {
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
