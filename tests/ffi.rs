//! The C API called from Rust, function by function: the lifecycle, every error path (one broken
//! argument at a time, then proof that nothing changed against a twin character that never saw
//! the bad call), batch against single steps, save/restore, `rsmt_destroy_all`, a model
//! destroyed under live characters, the four conventions, and allocations in a steady step.
//!
//! The registries are process-wide and `rsmt_destroy_all` clears them, so the tests take one
//! lock and run one at a time.

use std::ffi::c_void;
use std::ptr::{null, null_mut};

use rsmt::convention::Convention;
use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::*;
use rsmt::ffi::model::*;
use rsmt::ffi::style::*;
use rsmt::ffi::*;

#[path = "common/alloc.rs"]
mod alloc_count;
use alloc_count::allocs;

#[path = "common/ffi.rs"]
mod ffi_helpers;
use ffi_helpers::{fails, last_error, load_fixture as load, ok, serial, target_desc as tdesc};

fn info(m: RsmtModel) -> RsmtModelInfo {
    let mut i = RsmtModelInfo {
        struct_size: std::mem::size_of::<RsmtModelInfo>() as u32,
        ..Default::default()
    };
    ok(unsafe { rsmt_get_model_info(m, &mut i) });
    i
}

fn desc() -> RsmtCharacterDesc {
    let mut d = RsmtCharacterDesc {
        struct_size: 0,
        ..Default::default()
    };
    d.struct_size = std::mem::size_of::<RsmtCharacterDesc>() as u32;
    ok(unsafe { rsmt_character_desc_default(&mut d) });
    d
}

fn create(m: RsmtModel, d: &RsmtCharacterDesc) -> RsmtCharacter {
    let mut c = 0;
    ok(unsafe { rsmt_create_character(m, d, &mut c) });
    c
}

fn create_seeded(m: RsmtModel, seed: u64, conv: u32) -> RsmtCharacter {
    let mut d = desc();
    d.seed = seed;
    d.convention = conv;
    create(m, &d)
}

fn step(c: RsmtCharacter, n: usize) -> (Vec<f32>, u32) {
    let mut out = vec![0.0f32; n];
    let mut f = 0u32;
    ok(unsafe { rsmt_step(c, out.as_mut_ptr(), n, &mut f) });
    (out, f)
}

/// The current pose (a holding character's step returns it).
fn forward_target(cur: &[f32], metres: f32) -> Vec<f32> {
    let mut t = cur.to_vec();
    t[2] += metres;
    t
}

fn save(c: RsmtCharacter) -> Vec<u8> {
    let mut needed = 0usize;
    // A size query is not an error.
    ok(unsafe { rsmt_save_state(c, null_mut(), 0, &mut needed) });
    let mut buf = vec![0u8; needed];
    ok(unsafe { rsmt_save_state(c, buf.as_mut_ptr() as *mut c_void, buf.len(), &mut needed) });
    assert_eq!(needed, buf.len());
    buf
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn walk_clip(m: RsmtModel) -> (Vec<f32>, usize) {
    // The built-in start clip, read through the core (the C API has no accessor for it).
    let model = get_model(m).unwrap();
    let (frames, poses) = model.bundle().start_clip("walk").unwrap();
    (poses.to_vec(), frames)
}

#[test]
fn lifecycle_from_load_to_destroy() {
    let _s = serial();
    let m = load();
    let i = info(m);
    let n = i.pose_floats as usize;
    assert_eq!(n, 10 + 4 * i.joint_count as usize);

    let mut st = 0;
    ok(unsafe { rsmt_get_builtin_style(m, c"neutral".as_ptr(), &mut st) });
    assert_ne!(st, 0);
    let mut d = desc();
    assert_eq!(d.noise_scale, 1.0);
    assert_eq!(d.convention, RSMT_CONVENTION_NATIVE);
    d.style = st;
    d.start_name = c"walk".as_ptr();
    d.seed = 7;
    let c = create(m, &d);
    // The style and model handles may go: the character holds its own references.
    ok(rsmt_destroy_style(st));

    let (cur, f) = step(c, n);
    assert_eq!(f, RSMT_FLAG_HOLDING);
    let target = forward_target(&cur, 1.0);
    let mut t = tdesc(&target, 1.0);
    t.flags = RSMT_TARGET_USE_ROOT_VELOCITY;
    t.root_velocity = [0.0, 0.0, 1.0];
    ok(unsafe { rsmt_set_target(c, &t) });
    let mut left = 0u32;
    ok(unsafe { rsmt_get_frames_left(c, &mut left) });
    assert_eq!(left, 30);
    for k in 0..30 {
        let (pose, f) = step(c, n);
        assert!(pose.iter().all(|v| v.is_finite()));
        let want = if k < 29 {
            RSMT_FLAG_IN_TRANSITION
        } else {
            RSMT_FLAG_ARRIVED
        };
        assert_eq!(f, want, "frame {k}");
    }
    let (_, f) = step(c, n);
    assert_eq!(f, RSMT_FLAG_HOLDING);
    let (mut dp, mut dr) = ([9.0f32; 3], [9.0f32; 4]);
    ok(unsafe { rsmt_get_root_motion(c, dp.as_mut_ptr(), dr.as_mut_ptr()) });
    assert_eq!(dp, [0.0; 3], "holding: no root motion");
    assert_eq!(dr, [0.0, 0.0, 0.0, 1.0]);

    // Clamped durations are flagged.
    ok(unsafe { rsmt_set_target(c, &tdesc(&cur, 0.05)) });
    let (_, f) = step(c, n);
    assert_eq!(f, RSMT_FLAG_IN_TRANSITION | RSMT_FLAG_CLAMPED);

    // advance at 60 Hz: two calls per model frame.
    let mut out = vec![0.0f32; n];
    let mut f = 0;
    ok(unsafe { rsmt_advance(c, 1.0 / 60.0, out.as_mut_ptr(), n, &mut f) });
    ok(unsafe { rsmt_advance(c, 1.0 / 60.0, out.as_mut_ptr(), n, null_mut()) });

    // A style clip and a created style.
    let (clip, frames) = walk_clip(m);
    let view = RsmtClipView {
        frames: frames as u32,
        pose_floats: n as u32,
        fps: i.fps,
        poses: clip.as_ptr(),
        ..Default::default()
    };
    ok(unsafe { rsmt_set_style_clip(c, &view) });
    let mut st2 = 0;
    ok(unsafe { rsmt_create_style(m, &view, &mut st2) });
    ok(rsmt_set_style(c, st2));
    step(c, n);

    ok(rsmt_destroy_character(c));
    ok(rsmt_destroy_style(st2));
    ok(rsmt_destroy_model(m));
    fails(rsmt_destroy_character(c), S::StaleHandle);
    fails(rsmt_destroy_style(st2), S::StaleHandle);
    let mut out = vec![0.0f32; n];
    fails(
        unsafe { rsmt_step(c, out.as_mut_ptr(), n, null_mut()) },
        S::StaleHandle,
    );
    ok(rsmt_destroy_character(0));
    ok(rsmt_destroy_style(0));
}

#[test]
fn every_error_path_leaves_the_character_as_a_twin_that_never_saw_it() {
    let _s = serial();
    let m = load();
    let i = info(m);
    let n = i.pose_floats as usize;
    let np = 2 * i.phase_channels as usize;
    let a = create_seeded(m, 3, RSMT_CONVENTION_UNITY);
    let twin = create_seeded(m, 3, RSMT_CONVENTION_UNITY);
    let (cur, _) = step(a, n);
    step(twin, n);
    let good = forward_target(&cur, 1.0);
    let mut nan = good.clone();
    nan[12] = f32::NAN;
    let mut inf = good.clone();
    inf[1] = f32::INFINITY;
    let mut st = 0;
    ok(unsafe { rsmt_get_builtin_style(m, c"neutral".as_ptr(), &mut st) });
    let before = save(a);

    // A misaligned float pointer: one byte into the buffer.
    let bytes = vec![0u8; 4 * (n + 2)];
    let misaligned = unsafe { bytes.as_ptr().add(1) } as *const f32;
    let mut out = vec![0.0f32; n + 1];
    let mis_out = unsafe { (out.as_mut_ptr() as *mut u8).add(1) } as *mut f32;

    // rsmt_set_target: one broken field at a time.
    let base = tdesc(&good, 1.0);
    let cases: Vec<(&str, RsmtTargetDesc, S)> = vec![
        (
            "struct_size 0",
            RsmtTargetDesc {
                struct_size: 0,
                ..base
            },
            S::WrongSize,
        ),
        (
            "struct_size too big",
            RsmtTargetDesc {
                struct_size: 4096,
                ..base
            },
            S::WrongSize,
        ),
        (
            "target NULL",
            RsmtTargetDesc {
                target: null(),
                ..base
            },
            S::NullArgument,
        ),
        (
            "pose_floats short",
            RsmtTargetDesc {
                pose_floats: n as u32 - 1,
                ..base
            },
            S::WrongSize,
        ),
        (
            "pose_floats 0",
            RsmtTargetDesc {
                pose_floats: 0,
                ..base
            },
            S::WrongSize,
        ),
        (
            "target NaN",
            RsmtTargetDesc {
                target: nan.as_ptr(),
                ..base
            },
            S::NotFinite,
        ),
        (
            "target inf",
            RsmtTargetDesc {
                target: inf.as_ptr(),
                ..base
            },
            S::NotFinite,
        ),
        (
            "target_prev NaN",
            RsmtTargetDesc {
                target_prev: nan.as_ptr(),
                ..base
            },
            S::NotFinite,
        ),
        (
            "target misaligned",
            RsmtTargetDesc {
                target: misaligned,
                ..base
            },
            S::InvalidArgument,
        ),
        (
            "seconds 0",
            RsmtTargetDesc {
                seconds: 0.0,
                ..base
            },
            S::InvalidArgument,
        ),
        (
            "seconds negative",
            RsmtTargetDesc {
                seconds: -1.0,
                ..base
            },
            S::InvalidArgument,
        ),
        (
            "seconds NaN",
            RsmtTargetDesc {
                seconds: f32::NAN,
                ..base
            },
            S::NotFinite,
        ),
        (
            "seconds inf",
            RsmtTargetDesc {
                seconds: f32::INFINITY,
                ..base
            },
            S::NotFinite,
        ),
        (
            "unknown flag",
            RsmtTargetDesc { flags: 2, ..base },
            S::InvalidArgument,
        ),
        (
            "target_prev and velocity",
            RsmtTargetDesc {
                target_prev: good.as_ptr(),
                flags: RSMT_TARGET_USE_ROOT_VELOCITY,
                ..base
            },
            S::InvalidArgument,
        ),
        (
            "velocity NaN",
            RsmtTargetDesc {
                flags: RSMT_TARGET_USE_ROOT_VELOCITY,
                root_velocity: [0.0, f32::NAN, 0.0],
                ..base
            },
            S::NotFinite,
        ),
    ];
    for (what, d, want) in &cases {
        let s = unsafe { rsmt_set_target(a, d) };
        assert_eq!(s, *want, "set_target with {what}: {}", last_error());
        assert!(!last_error().is_empty());
    }
    fails(unsafe { rsmt_set_target(a, null()) }, S::NullArgument);
    let mis_desc =
        unsafe { (&base as *const RsmtTargetDesc as *const u8).add(4) } as *const RsmtTargetDesc;
    fails(unsafe { rsmt_set_target(a, mis_desc) }, S::InvalidArgument);

    // Handles: null, stale, wrong kind, foreign.
    fails(unsafe { rsmt_set_target(0, &base) }, S::NullHandle);
    fails(unsafe { rsmt_set_target(m, &base) }, S::WrongHandleKind);
    fails(unsafe { rsmt_set_target(st, &base) }, S::WrongHandleKind);
    fails(
        unsafe { rsmt_set_target(0xDEAD_BEEF, &base) },
        S::StaleHandle,
    );
    let gone = create_seeded(m, 1, 0);
    ok(rsmt_destroy_character(gone));
    fails(unsafe { rsmt_set_target(gone, &base) }, S::StaleHandle);

    // rsmt_set_phase.
    let phase = vec![0.5f32; np];
    let mut bad_phase = phase.clone();
    bad_phase[1] = f32::NAN;
    fails(unsafe { rsmt_set_phase(a, null(), np) }, S::NullArgument);
    fails(
        unsafe { rsmt_set_phase(a, phase.as_ptr(), np - 1) },
        S::WrongSize,
    );
    fails(
        unsafe { rsmt_set_phase(a, phase.as_ptr(), 0) },
        S::WrongSize,
    );
    fails(
        unsafe { rsmt_set_phase(a, bad_phase.as_ptr(), np) },
        S::NotFinite,
    );
    fails(
        unsafe { rsmt_set_phase(a, misaligned, np) },
        S::InvalidArgument,
    );
    fails(
        unsafe { rsmt_set_phase(gone, phase.as_ptr(), np) },
        S::StaleHandle,
    );

    // rsmt_push_frame.
    fails(unsafe { rsmt_push_frame(a, null(), n) }, S::NullArgument);
    fails(
        unsafe { rsmt_push_frame(a, good.as_ptr(), n + 1) },
        S::WrongSize,
    );
    fails(unsafe { rsmt_push_frame(a, nan.as_ptr(), n) }, S::NotFinite);
    fails(unsafe { rsmt_push_frame(a, inf.as_ptr(), n) }, S::NotFinite);
    fails(
        unsafe { rsmt_push_frame(a, misaligned, n) },
        S::InvalidArgument,
    );
    fails(
        unsafe { rsmt_push_frame(m, good.as_ptr(), n) },
        S::WrongHandleKind,
    );

    // rsmt_step / rsmt_advance: outputs untouched on error.
    let mut f = 77u32;
    out.fill(-3.0);
    fails(
        unsafe { rsmt_step(a, null_mut(), n, &mut f) },
        S::NullArgument,
    );
    fails(
        unsafe { rsmt_step(a, out.as_mut_ptr(), n - 1, &mut f) },
        S::WrongSize,
    );
    fails(
        unsafe { rsmt_step(a, out.as_mut_ptr(), n + 1, &mut f) },
        S::WrongSize,
    );
    fails(
        unsafe { rsmt_step(a, mis_out, n, &mut f) },
        S::InvalidArgument,
    );
    let mis_flags = unsafe { (&mut f as *mut u32 as *mut u8).add(1) } as *mut u32;
    fails(
        unsafe { rsmt_step(a, out.as_mut_ptr(), n, mis_flags) },
        S::InvalidArgument,
    );
    fails(
        unsafe { rsmt_step(gone, out.as_mut_ptr(), n, &mut f) },
        S::StaleHandle,
    );
    fails(
        unsafe { rsmt_advance(a, f32::NAN, out.as_mut_ptr(), n, &mut f) },
        S::NotFinite,
    );
    fails(
        unsafe { rsmt_advance(a, f32::INFINITY, out.as_mut_ptr(), n, &mut f) },
        S::NotFinite,
    );
    fails(
        unsafe { rsmt_advance(a, -0.1, out.as_mut_ptr(), n, &mut f) },
        S::InvalidArgument,
    );
    fails(
        unsafe { rsmt_advance(a, 0.1, out.as_mut_ptr(), n - 1, &mut f) },
        S::WrongSize,
    );
    fails(
        unsafe { rsmt_advance(a, 0.1, null_mut(), n, &mut f) },
        S::NullArgument,
    );
    assert_eq!(f, 77, "flags written on error");
    assert!(
        out[..n].iter().all(|&v| v == -3.0),
        "pose_out written on error"
    );

    // Root motion, frames left.
    let mut dp = [0.0f32; 4];
    let mis_dp = unsafe { (dp.as_mut_ptr() as *mut u8).add(2) } as *mut f32;
    fails(
        unsafe { rsmt_get_root_motion(a, mis_dp, null_mut()) },
        S::InvalidArgument,
    );
    fails(
        unsafe { rsmt_get_root_motion(gone, dp.as_mut_ptr(), null_mut()) },
        S::StaleHandle,
    );
    fails(
        unsafe { rsmt_get_frames_left(a, null_mut()) },
        S::NullArgument,
    );

    // Styles.
    fails(rsmt_set_style(a, 0), S::NullHandle);
    fails(rsmt_set_style(a, m), S::WrongHandleKind);
    fails(rsmt_set_style(a, a), S::WrongHandleKind);
    let m2 = load();
    let mut other_style = 0;
    ok(unsafe { rsmt_get_builtin_style(m2, c"neutral".as_ptr(), &mut other_style) });
    // Another Model object with the same content: accepted by the core (identical manifest), so
    // only a destroyed-style handle is an error here.
    let mut dead = 0;
    ok(unsafe { rsmt_get_builtin_style(m, c"neutral".as_ptr(), &mut dead) });
    ok(rsmt_destroy_style(dead));
    fails(rsmt_set_style(a, dead), S::StaleHandle);
    let (clip, frames) = walk_clip(m);
    let view = RsmtClipView {
        frames: frames as u32,
        pose_floats: n as u32,
        fps: i.fps,
        poses: clip.as_ptr(),
        ..Default::default()
    };
    let mut nan_clip = clip.clone();
    nan_clip[n + 4] = f32::NAN;
    let clip_cases: Vec<(&str, RsmtClipView, S)> = vec![
        (
            "struct_size 0",
            RsmtClipView {
                struct_size: 0,
                ..view
            },
            S::WrongSize,
        ),
        (
            "poses NULL",
            RsmtClipView {
                poses: null(),
                ..view
            },
            S::NullArgument,
        ),
        (
            "pose_floats",
            RsmtClipView {
                pose_floats: n as u32 + 4,
                ..view
            },
            S::WrongSize,
        ),
        (
            "frames 0",
            RsmtClipView { frames: 0, ..view },
            S::InvalidArgument,
        ),
        (
            "frames 5",
            RsmtClipView { frames: 5, ..view },
            S::InvalidArgument,
        ),
        (
            "fps 0",
            RsmtClipView { fps: 0.0, ..view },
            S::InvalidArgument,
        ),
        (
            "fps NaN",
            RsmtClipView {
                fps: f32::NAN,
                ..view
            },
            S::NotFinite,
        ),
        (
            "NaN pose",
            RsmtClipView {
                poses: nan_clip.as_ptr(),
                ..view
            },
            S::NotFinite,
        ),
        (
            "convention 9",
            RsmtClipView {
                convention: 9,
                ..view
            },
            S::InvalidArgument,
        ),
        (
            "misaligned",
            RsmtClipView {
                poses: misaligned,
                frames: 1,
                ..view
            },
            S::InvalidArgument,
        ),
    ];
    for (what, v, want) in &clip_cases {
        let s = unsafe { rsmt_set_style_clip(a, v) };
        assert_eq!(s, *want, "set_style_clip with {what}: {}", last_error());
        let mut h = 5;
        let s = unsafe { rsmt_create_style(m, v, &mut h) };
        assert_eq!(s, *want, "create_style with {what}: {}", last_error());
        assert_eq!(h, 5, "create_style wrote *out on error");
    }
    fails(unsafe { rsmt_set_style_clip(a, null()) }, S::NullArgument);
    let mut h = 5;
    fails(
        unsafe { rsmt_create_style(m, &view, null_mut()) },
        S::NullArgument,
    );
    fails(
        unsafe { rsmt_create_style(a, &view, &mut h) },
        S::WrongHandleKind,
    );
    fails(
        unsafe { rsmt_create_style(0, &view, &mut h) },
        S::NullHandle,
    );
    let msg = fails(
        unsafe { rsmt_get_builtin_style(m, c"nope".as_ptr(), &mut h) },
        S::InvalidArgument,
    );
    assert!(
        msg.contains("nope") && msg.contains("neutral"),
        "the message lists the styles: {msg}"
    );
    fails(
        unsafe { rsmt_get_builtin_style(m, null(), &mut h) },
        S::NullArgument,
    );
    fails(
        unsafe { rsmt_get_builtin_style(m, c"neutral".as_ptr(), null_mut()) },
        S::NullArgument,
    );
    assert_eq!(h, 5);

    // Save / restore.
    let blob = save(a);
    let mut small = vec![0u8; blob.len() - 1];
    let mut needed = 0;
    fails(
        unsafe {
            rsmt_save_state(
                a,
                small.as_mut_ptr() as *mut c_void,
                small.len(),
                &mut needed,
            )
        },
        S::BufferTooSmall,
    );
    assert_eq!(needed, blob.len());
    assert!(
        small.iter().all(|&b| b == 0),
        "a short buffer is left alone"
    );
    fails(
        unsafe { rsmt_save_state(a, null_mut(), 10, &mut needed) },
        S::NullArgument,
    );
    fails(
        unsafe { rsmt_restore_state(a, null(), 10) },
        S::NullArgument,
    );
    fails(
        unsafe { rsmt_restore_state(a, blob.as_ptr() as *const c_void, blob.len() - 1) },
        S::InvalidArgument,
    );
    let mut damaged = blob.clone();
    damaged[blob.len() / 2] ^= 4;
    fails(
        unsafe { rsmt_restore_state(a, damaged.as_ptr() as *const c_void, damaged.len()) },
        S::InvalidArgument,
    );
    let mut v2 = blob.clone();
    v2[4] = 2;
    fails(
        unsafe { rsmt_restore_state(a, v2.as_ptr() as *const c_void, v2.len()) },
        S::VersionMismatch,
    );

    // Creation errors write nothing.
    let d = desc();
    let mut out_h: RsmtCharacter = 5;
    let hist: Vec<f32> = clip[..12 * n].to_vec();
    let mut nan_hist = hist.clone();
    nan_hist[3 * n + 1] = f32::NAN;
    let create_cases: Vec<(&str, RsmtCharacterDesc, S)> = vec![
        (
            "struct_size",
            RsmtCharacterDesc {
                struct_size: 3,
                ..d
            },
            S::WrongSize,
        ),
        (
            "convention",
            RsmtCharacterDesc { convention: 4, ..d },
            S::InvalidArgument,
        ),
        (
            "noise NaN",
            RsmtCharacterDesc {
                noise_scale: f32::NAN,
                ..d
            },
            S::NotFinite,
        ),
        (
            "noise negative",
            RsmtCharacterDesc {
                noise_scale: -1.0,
                ..d
            },
            S::InvalidArgument,
        ),
        (
            "unknown start",
            RsmtCharacterDesc {
                start_name: c"fly".as_ptr(),
                ..d
            },
            S::InvalidArgument,
        ),
        (
            "start and history",
            RsmtCharacterDesc {
                start_name: c"walk".as_ptr(),
                history: hist.as_ptr(),
                history_frames: 12,
                pose_floats: n as u32,
                ..d
            },
            S::InvalidArgument,
        ),
        (
            "9 history frames",
            RsmtCharacterDesc {
                history: hist.as_ptr(),
                history_frames: 9,
                pose_floats: n as u32,
                ..d
            },
            S::WrongSize,
        ),
        (
            "history pose_floats",
            RsmtCharacterDesc {
                history: hist.as_ptr(),
                history_frames: 10,
                pose_floats: 14,
                ..d
            },
            S::WrongSize,
        ),
        (
            "history NaN",
            RsmtCharacterDesc {
                history: nan_hist.as_ptr(),
                history_frames: 12,
                pose_floats: n as u32,
                ..d
            },
            S::NotFinite,
        ),
        (
            "history NULL with frames",
            RsmtCharacterDesc {
                history_frames: 12,
                ..d
            },
            S::NullArgument,
        ),
        (
            "stale style",
            RsmtCharacterDesc { style: dead, ..d },
            S::StaleHandle,
        ),
        (
            "model as style",
            RsmtCharacterDesc { style: m, ..d },
            S::WrongHandleKind,
        ),
    ];
    for (what, d, want) in &create_cases {
        let s = unsafe { rsmt_create_character(m, d, &mut out_h) };
        assert_eq!(s, *want, "create_character with {what}: {}", last_error());
        assert_eq!(out_h, 5, "create_character wrote *out on error ({what})");
    }
    fails(
        unsafe { rsmt_create_character(m, null(), &mut out_h) },
        S::NullArgument,
    );
    fails(
        unsafe { rsmt_create_character(m, &d, null_mut()) },
        S::NullArgument,
    );
    fails(
        unsafe { rsmt_create_character(st, &d, &mut out_h) },
        S::WrongHandleKind,
    );
    let mut short = RsmtCharacterDesc {
        struct_size: 8,
        ..Default::default()
    };
    fails(
        unsafe { rsmt_character_desc_default(&mut short) },
        S::WrongSize,
    );
    fails(
        unsafe { rsmt_character_desc_default(null_mut()) },
        S::NullArgument,
    );
    fails(
        unsafe { rsmt_target_desc_default(null_mut()) },
        S::NullArgument,
    );

    // Batch errors of the call itself.
    let hs = [a];
    fails(
        unsafe { rsmt_step_batch(null(), 1, out.as_mut_ptr(), n, null_mut(), null_mut()) },
        S::NullArgument,
    );
    fails(
        unsafe { rsmt_step_batch(hs.as_ptr(), 1, null_mut(), n, null_mut(), null_mut()) },
        S::NullArgument,
    );
    fails(
        unsafe { rsmt_step_batch(hs.as_ptr(), 1, mis_out, n, null_mut(), null_mut()) },
        S::InvalidArgument,
    );
    fails(
        unsafe {
            rsmt_step_batch(
                hs.as_ptr(),
                2,
                out.as_mut_ptr(),
                usize::MAX,
                null_mut(),
                null_mut(),
            )
        },
        S::InvalidArgument,
    );
    let mut st_out = [S::Ok; 1];
    fails(
        unsafe {
            rsmt_step_batch(
                hs.as_ptr(),
                1,
                out.as_mut_ptr(),
                n - 1,
                null_mut(),
                st_out.as_mut_ptr(),
            )
        },
        S::WrongSize,
    );
    assert_eq!(st_out[0], S::WrongSize);
    ok(unsafe { rsmt_step_batch(null(), 0, null_mut(), 0, null_mut(), null_mut()) });

    // Nothing changed: the state blob is the same, and the same valid calls give the same motion.
    assert_eq!(
        save(a),
        before,
        "an invalid call changed the character's state"
    );
    for c in [a, twin] {
        ok(unsafe { rsmt_set_phase(c, phase.as_ptr(), np) });
        ok(unsafe { rsmt_set_target(c, &base) });
    }
    for k in 0..35 {
        let (pa, fa) = step(a, n);
        let (pb, fb) = step(twin, n);
        assert_eq!(fa, fb, "frame {k}");
        assert_eq!(
            pa, pb,
            "frame {k}: the character that saw the bad calls moves differently"
        );
    }
    assert_eq!(save(a), save(twin));
    rsmt_destroy_all();
}

#[test]
fn batch_equals_single_steps_and_reports_failures_per_character() {
    let _s = serial();
    let m = load();
    let n = info(m).pose_floats as usize;
    let k = 4;
    let convs = [
        RSMT_CONVENTION_NATIVE,
        RSMT_CONVENTION_UNITY,
        RSMT_CONVENTION_UNREAL,
        RSMT_CONVENTION_GODOT,
    ];
    let single: Vec<_> = (0..k)
        .map(|i| create_seeded(m, i as u64, convs[i]))
        .collect();
    let batch: Vec<_> = (0..k)
        .map(|i| create_seeded(m, i as u64, convs[i]))
        .collect();
    for i in 0..k {
        let (cur, _) = step(single[i], n);
        step(batch[i], n);
        if i == 3 {
            continue; // holds
        }
        let mut t = cur.clone();
        // Forward in every convention: the front axis is z for all but Unreal (x, cm).
        if convs[i] == RSMT_CONVENTION_UNREAL {
            t[0] += 150.0;
        } else {
            t[2] += 1.5;
        }
        let d = tdesc(&t, 0.6 + 0.2 * i as f32);
        ok(unsafe { rsmt_set_target(single[i], &d) });
        ok(unsafe { rsmt_set_target(batch[i], &d) });
    }
    let mut outs = vec![0.0f32; k * n];
    let mut flags = vec![0u32; k];
    let mut sts = vec![S::Panic; k];
    let mut worst = 0.0f32;
    for frame in 0..45 {
        ok(unsafe {
            rsmt_step_batch(
                batch.as_ptr(),
                k,
                outs.as_mut_ptr(),
                n,
                flags.as_mut_ptr(),
                sts.as_mut_ptr(),
            )
        });
        assert!(sts.iter().all(|&s| s == S::Ok));
        for i in 0..k {
            let (p, f) = step(single[i], n);
            assert_eq!(f, flags[i], "frame {frame} character {i}");
            // Unreal poses are in cm: compare in metres.
            let scale = if convs[i] == RSMT_CONVENTION_UNREAL {
                0.01
            } else {
                1.0
            };
            let d = p
                .iter()
                .zip(&outs[i * n..(i + 1) * n])
                .enumerate()
                .map(|(j, (a, b))| {
                    (a - b).abs()
                        * if j < 3 || (7..10).contains(&j) {
                            scale
                        } else {
                            1.0
                        }
                })
                .fold(0.0, f32::max);
            worst = worst.max(d);
        }
    }
    assert!(worst <= 1e-5, "batch vs single: {worst:e}");
    println!("batch vs single over 45 frames, 4 conventions: max |difference| {worst:.3e}");

    // A stale, a foreign and a duplicate entry fail alone; the others step.
    let gone = create_seeded(m, 9, 0);
    ok(rsmt_destroy_character(gone));
    let mixed = [batch[0], gone, batch[1], 12345u64, batch[0], m];
    let kk = mixed.len();
    let mut outs = vec![-7.0f32; kk * (n + 2)];
    let mut flags = vec![99u32; kk];
    let mut sts = vec![S::Panic; kk];
    let s = unsafe {
        rsmt_step_batch(
            mixed.as_ptr(),
            kk,
            outs.as_mut_ptr(),
            n + 2,
            flags.as_mut_ptr(),
            sts.as_mut_ptr(),
        )
    };
    let msg = fails(s, S::Partial);
    assert!(msg.contains("4 of 6"), "{msg}");
    assert_eq!(
        sts,
        vec![
            S::Ok,
            S::StaleHandle,
            S::Ok,
            S::StaleHandle,
            S::InvalidArgument,
            S::WrongHandleKind
        ]
    );
    for i in [1, 3, 4, 5] {
        assert_eq!(flags[i], 0);
        assert!(
            outs[i * (n + 2)..(i + 1) * (n + 2)]
                .iter()
                .all(|&v| v == -7.0)
        );
    }
    for i in [0, 2] {
        assert_ne!(flags[i], 0);
        assert!(
            outs[i * (n + 2)..i * (n + 2) + n]
                .iter()
                .all(|v| v.is_finite())
        );
        assert_eq!(
            &outs[i * (n + 2) + n..(i + 1) * (n + 2)],
            &[-7.0, -7.0],
            "floats past the pose"
        );
    }
    // All failing: the first failure's status.
    let s = unsafe {
        rsmt_step_batch(
            [gone].as_ptr(),
            1,
            outs.as_mut_ptr(),
            n,
            null_mut(),
            null_mut(),
        )
    };
    fails(s, S::StaleHandle);
    rsmt_destroy_all();
}

#[test]
fn save_and_restore_continue_identically() {
    let _s = serial();
    let m = load();
    let n = info(m).pose_floats as usize;
    let a = create_seeded(m, 11, RSMT_CONVENTION_UNREAL);
    let (cur, _) = step(a, n);
    let mut t = cur.clone();
    t[0] += 120.0;
    ok(unsafe { rsmt_set_target(a, &tdesc(&t, 1.2)) });
    let pending = save(a);
    for _ in 0..12 {
        step(a, n);
    }
    let mid = save(a);
    let rest: Vec<_> = (0..30).map(|_| step(a, n)).collect();

    // Into a character of another seed and convention: the blob has no convention, so compare
    // in one convention.
    let b = create_seeded(m, 99, RSMT_CONVENTION_UNREAL);
    ok(unsafe { rsmt_restore_state(b, mid.as_ptr() as *const c_void, mid.len()) });
    let again: Vec<_> = (0..30).map(|_| step(b, n)).collect();
    assert_eq!(again, rest);
    let c = create_seeded(m, 5, RSMT_CONVENTION_UNREAL);
    ok(unsafe { rsmt_restore_state(c, pending.as_ptr() as *const c_void, pending.len()) });
    for _ in 0..12 {
        step(c, n);
    }
    assert_eq!(save(c), mid);
    rsmt_destroy_all();
}

#[test]
fn destroy_all_makes_every_handle_stale() {
    let _s = serial();
    let m = load();
    let mut st = 0;
    ok(unsafe { rsmt_get_builtin_style(m, c"neutral".as_ptr(), &mut st) });
    let c = create_seeded(m, 1, 0);
    ok(rsmt_destroy_all());
    let n = 102;
    let mut out = vec![0.0f32; n];
    fails(
        unsafe { rsmt_step(c, out.as_mut_ptr(), n, null_mut()) },
        S::StaleHandle,
    );
    fails(rsmt_destroy_style(st), S::StaleHandle);
    fails(rsmt_destroy_model(m), S::StaleHandle);
    let mut i = RsmtModelInfo {
        struct_size: std::mem::size_of::<RsmtModelInfo>() as u32,
        ..Default::default()
    };
    fails(unsafe { rsmt_get_model_info(m, &mut i) }, S::StaleHandle);
    // And the library works afterwards.
    let m = load();
    let c = create_seeded(m, 1, 0);
    step(c, info(m).pose_floats as usize);
    rsmt_destroy_all();
}

#[test]
fn a_model_destroyed_under_live_characters_keeps_them_working() {
    let _s = serial();
    let m = load();
    let n = info(m).pose_floats as usize;
    let mut st = 0;
    ok(unsafe { rsmt_get_builtin_style(m, c"neutral".as_ptr(), &mut st) });
    let c = create_seeded(m, 2, 0);
    let (cur, _) = step(c, n);
    ok(rsmt_destroy_model(m));
    let mut out_h = 0;
    fails(
        unsafe { rsmt_create_character(m, &desc(), &mut out_h) },
        S::StaleHandle,
    );
    fails(
        unsafe { rsmt_get_builtin_style(m, c"neutral".as_ptr(), &mut out_h) },
        S::StaleHandle,
    );
    // The character still has its model, and the style of the destroyed handle still attaches.
    ok(rsmt_set_style(c, st));
    ok(unsafe { rsmt_set_target(c, &tdesc(&forward_target(&cur, 1.0), 0.5)) });
    let mut last = 0;
    for _ in 0..15 {
        last = step(c, n).1;
    }
    assert_eq!(last, RSMT_FLAG_ARRIVED);
    let blob = save(c);
    ok(unsafe { rsmt_restore_state(c, blob.as_ptr() as *const c_void, blob.len()) });
    ok(rsmt_destroy_style(st));
    ok(rsmt_destroy_character(c));
    rsmt_destroy_all();
}

#[test]
fn each_convention_round_trips_and_moves_like_native() {
    let _s = serial();
    let m = load();
    let n = info(m).pose_floats as usize;
    let j = (n - 10) / 4;
    let (clip, frames) = walk_clip(m);
    let native = create_seeded(m, 4, RSMT_CONVENTION_NATIVE);
    let (cur, _) = step(native, n);
    let target = forward_target(&cur, 1.0);
    ok(unsafe { rsmt_set_target(native, &tdesc(&target, 0.8)) });
    let want: Vec<_> = (0..26).map(|_| step(native, n)).collect();
    let mut want_motion = ([0.0f32; 3], [0.0f32; 4]);
    ok(unsafe {
        rsmt_get_root_motion(
            native,
            want_motion.0.as_mut_ptr(),
            want_motion.1.as_mut_ptr(),
        )
    });

    for conv in Convention::ALL {
        let cv = conv as u32;
        // Round trip: a pushed pose comes back from a holding step.
        let c = create_seeded(m, 4, cv);
        let mut pose = clip[3 * n..4 * n].to_vec();
        conv.pose_to_engine(&mut pose).unwrap();
        ok(unsafe { rsmt_push_frame(c, pose.as_ptr(), n) });
        let (back, f) = step(c, n);
        assert_eq!(f, RSMT_FLAG_HOLDING);
        let tol = if conv == Convention::Unreal {
            1e-3
        } else {
            1e-6
        };
        assert!(
            max_diff(&back, &pose) <= tol,
            "{conv:?}: push then hold {}",
            max_diff(&back, &pose)
        );
        ok(rsmt_destroy_character(c));

        // The same start history and target, given in the convention, move as native does.
        let mut hist = clip.clone();
        conv.poses_to_engine(&mut hist, j).unwrap();
        let mut d = desc();
        d.seed = 4;
        d.convention = cv;
        d.history = hist.as_ptr();
        d.history_frames = frames as u32;
        d.pose_floats = n as u32;
        let c = create(m, &d);
        let (c_cur, _) = step(c, n);
        let mut c_native = c_cur.clone();
        conv.pose_from_engine(&mut c_native).unwrap();
        assert!(max_diff(&c_native, &cur) < 1e-5, "{conv:?}: start pose");
        let mut t = target.clone();
        conv.pose_to_engine(&mut t).unwrap();
        ok(unsafe { rsmt_set_target(c, &tdesc(&t, 0.8)) });
        let mut worst = 0.0f32;
        for (k, (wp, wf)) in want.iter().enumerate() {
            let (mut p, f) = step(c, n);
            assert_eq!(f, *wf, "{conv:?} frame {k}");
            conv.pose_from_engine(&mut p).unwrap();
            worst = worst.max(max_diff(&p, wp));
        }
        assert!(worst < 1e-4, "{conv:?}: differs from native by {worst}");
        let (mut dp, mut dr) = ([0.0f32; 3], [0.0f32; 4]);
        ok(unsafe { rsmt_get_root_motion(c, dp.as_mut_ptr(), dr.as_mut_ptr()) });
        let p = conv.pos_from_engine(glam::Vec3::from_array(dp));
        let q = conv.quat_from_engine(glam::Quat::from_array(dr));
        assert!(
            (p - glam::Vec3::from_array(want_motion.0))
                .abs()
                .max_element()
                < 1e-4,
            "{conv:?} root motion"
        );
        assert!(
            (q - glam::Quat::from_array(want_motion.1)).length() < 1e-4,
            "{conv:?} root turn"
        );
        // Root velocity is in engine units too: 1 m/s forward.
        let mut td = tdesc(&t, 0.5);
        td.flags = RSMT_TARGET_USE_ROOT_VELOCITY;
        td.root_velocity = conv
            .pos_to_engine(glam::Vec3::new(0.0, 0.0, 1.0))
            .to_array();
        ok(unsafe { rsmt_set_target(c, &td) });
        ok(rsmt_destroy_character(c));
    }
    rsmt_destroy_all();
}

#[test]
fn a_steady_step_allocates_no_more_than_the_core() {
    let _s = serial();
    let m = load();
    let n = info(m).pose_floats as usize;
    let c = create_seeded(m, 1, RSMT_CONVENTION_UNREAL);
    let mut out = vec![0.0f32; n];
    let mut f = 0;
    for _ in 0..3 {
        ok(unsafe { rsmt_step(c, out.as_mut_ptr(), n, &mut f) });
    }
    let a0 = allocs();
    ok(unsafe { rsmt_step(c, out.as_mut_ptr(), n, &mut f) });
    assert_eq!(allocs() - a0, 0, "a holding rsmt_step allocated");
    let a0 = allocs();
    ok(unsafe { rsmt_push_frame(c, out.as_ptr(), n) });
    assert_eq!(allocs() - a0, 0, "rsmt_push_frame allocated");

    // In a transition: as many as the core's own step (tract's allocations inside a run).
    let core_model = get_model(m).unwrap();
    let mut core =
        rsmt::character::Character::new(core_model, rsmt::character::Start::Builtin("walk"), 1)
            .unwrap();
    let mut native = out.clone();
    Convention::Unreal.pose_from_engine(&mut native).unwrap();
    core.push_frame(&native).unwrap();
    let t = forward_target(&native, 1.0);
    core.set_target(&t, None, None, 1.0).unwrap();
    let mut te = t.clone();
    Convention::Unreal.pose_to_engine(&mut te).unwrap();
    let td = tdesc(&te, 1.0);
    let a0 = allocs();
    ok(unsafe { rsmt_set_target(c, &td) });
    assert_eq!(allocs() - a0, 0, "rsmt_set_target allocated");
    let mut core_out = vec![0.0f32; n];
    for _ in 0..3 {
        ok(unsafe { rsmt_step(c, out.as_mut_ptr(), n, &mut f) });
        core.step(&mut core_out).unwrap();
    }
    let a0 = allocs();
    core.step(&mut core_out).unwrap();
    let core_allocs = allocs() - a0;
    let a0 = allocs();
    ok(unsafe { rsmt_step(c, out.as_mut_ptr(), n, &mut f) });
    let ffi_allocs = allocs() - a0;
    assert!(
        ffi_allocs <= core_allocs,
        "rsmt_step {ffi_allocs} allocations, the core's step {core_allocs}"
    );

    // Batch: after warm-up, no more than the core's step_batch.
    let hs: Vec<_> = (0..3).map(|s| create_seeded(m, s, 0)).collect();
    for &h in &hs {
        let (cur, _) = step(h, n);
        ok(unsafe { rsmt_set_target(h, &tdesc(&forward_target(&cur, 1.0), 2.0)) });
    }
    let mut outs = vec![0.0f32; 3 * n];
    let mut flags = vec![0u32; 3];
    for _ in 0..3 {
        ok(unsafe {
            rsmt_step_batch(
                hs.as_ptr(),
                3,
                outs.as_mut_ptr(),
                n,
                flags.as_mut_ptr(),
                null_mut(),
            )
        });
    }
    let a0 = allocs();
    ok(unsafe {
        rsmt_step_batch(
            hs.as_ptr(),
            3,
            outs.as_mut_ptr(),
            n,
            flags.as_mut_ptr(),
            null_mut(),
        )
    });
    let ffi_batch = allocs() - a0;
    let cm = get_model(m).unwrap();
    let mut chars: Vec<_> = (0..3)
        .map(|s| {
            rsmt::character::Character::new(cm.clone(), rsmt::character::Start::Builtin("walk"), s)
                .unwrap()
        })
        .collect();
    for ch in &mut chars {
        let t = forward_target(ch.current_pose(), 1.0);
        ch.set_target(&t, None, None, 2.0).unwrap();
    }
    let mut scratch = rsmt::batch::BatchScratch::new();
    let mut sf = vec![rsmt::character::StepFlags::NONE; 3];
    let mut refs: Vec<&mut rsmt::character::Character> = chars.iter_mut().collect();
    for _ in 0..4 {
        rsmt::batch::step_batch(&mut scratch, &mut refs, &mut outs, n, &mut sf).unwrap();
    }
    let a0 = allocs();
    rsmt::batch::step_batch(&mut scratch, &mut refs, &mut outs, n, &mut sf).unwrap();
    let core_batch = allocs() - a0;
    assert!(
        ffi_batch <= core_batch,
        "rsmt_step_batch {ffi_batch} allocations, the core's {core_batch}"
    );
    println!(
        "allocations: rsmt_step {ffi_allocs} (core {core_allocs}), rsmt_step_batch(3) {ffi_batch} (core {core_batch})"
    );

    // rsmt_advance_batch of holding characters (no network runs): none, once its buffers grew.
    let still: Vec<_> = (0..3).map(|s| create_seeded(m, 10 + s, 0)).collect();
    let advance = |outs: &mut [f32]| unsafe {
        rsmt::ffi::clock::rsmt_advance_batch(
            still.as_ptr(),
            3,
            0.05,
            outs.as_mut_ptr(),
            n,
            null_mut(),
            null_mut(),
        )
    };
    for _ in 0..3 {
        ok(advance(&mut outs));
    }
    let a0 = allocs();
    ok(advance(&mut outs));
    assert_eq!(allocs() - a0, 0, "a holding rsmt_advance_batch allocated");
    rsmt_destroy_all();
}

#[test]
fn a_character_busy_on_another_thread_is_reported() {
    let _s = serial();
    let m = load();
    let n = info(m).pose_floats as usize;
    let c = create_seeded(m, 1, 0);
    // Hold the character's lock from this thread through the registry, then call from another.
    let g = CHARACTERS.get(c).unwrap();
    let held = g.lock().unwrap();
    let s = std::thread::spawn(move || {
        let mut out = vec![0.0f32; n];
        let s = unsafe { rsmt_step(c, out.as_mut_ptr(), n, null_mut()) };
        let hs = [c];
        let mut st = [S::Ok];
        let b = unsafe {
            rsmt_step_batch(
                hs.as_ptr(),
                1,
                out.as_mut_ptr(),
                n,
                null_mut(),
                st.as_mut_ptr(),
            )
        };
        (s, b, st[0])
    })
    .join()
    .unwrap();
    drop(held);
    assert_eq!(s, (S::Busy, S::Busy, S::Busy));
    step(c, n);
    rsmt_destroy_all();
}
