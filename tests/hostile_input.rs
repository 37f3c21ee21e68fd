//! Hostile input through the C API, during a transition: NaN, infinities and finite values past
//! the pose limit in poses, targets, velocities, phases, clips and time steps; zero, negative,
//! tiny and over-long durations; poses of another skeleton; NULL and misaligned buffers;
//! destroyed, foreign and wrong-kind handles; a batch with bad entries; damaged bundles and state
//! blobs. Each call must return its
//! documented status with a message, and the character must go on exactly as its twin (same
//! model, seed and calls, minus the bad ones) does: the same state blob, then the same poses.
//!
//! tests/ffi.rs checks each argument of each function one at a time at rest; this file checks
//! the classes of bad input in the middle of a transition and the whole-process guarantees.

mod capi;

use std::ffi::c_void;
use std::ptr::{null, null_mut};

use capi::*;
use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::*;
use rsmt::ffi::model::*;
use rsmt::ffi::style::*;

/// Two characters that have seen the same calls: `a` gets the bad ones too.
struct Twins {
    a: u64,
    b: u64,
    n: usize,
}

impl Twins {
    /// Twins three frames into a 40-frame transition (bad calls land mid-transition).
    fn new(m: u64, seed: u64) -> Twins {
        let n = model_info(m).pose_floats as usize;
        let t = Twins {
            a: character(m, seed, 0),
            b: character(m, seed, 0),
            n,
        };
        let (now, _) = step(t.a, n);
        step(t.b, n);
        let goal = moved(&now, 0.5, 2.0);
        retarget(t.a, &goal, 40.0 / 30.0);
        retarget(t.b, &goal, 40.0 / 30.0);
        for _ in 0..3 {
            t.same_step("setup");
        }
        t
    }

    /// Steps both; asserts bit-identical poses and flags.
    #[track_caller]
    fn same_step(&self, what: &str) -> Vec<f32> {
        let (pa, fa) = step(self.a, self.n);
        let (pb, fb) = step(self.b, self.n);
        assert_eq!(fa, fb, "{what}: flags differ");
        assert!(
            pa == pb,
            "{what}: poses differ by {}",
            max_abs_diff(&pa, &pb)
        );
        assert!(pa.iter().all(|v| v.is_finite()), "{what}: non-finite pose");
        pa
    }

    /// After bad calls on `a`: the same state as `b`, then the same motion through a re-target.
    #[track_caller]
    fn unchanged(&self, what: &str) {
        assert!(saved(self.a) == saved(self.b), "{what}: the state changed");
        let p = self.same_step(what);
        let goal = moved(&p, -0.3, 1.0);
        retarget(self.a, &goal, 0.5);
        retarget(self.b, &goal, 0.5);
        for _ in 0..3 {
            self.same_step(what);
        }
    }

    fn pose(&self) -> Vec<f32> {
        saved(self.a); // (a valid call between bad ones)
        let (p, _) = step(self.a, self.n);
        step(self.b, self.n);
        p
    }

    fn destroy(self) {
        ok(rsmt_destroy_character(self.a));
        ok(rsmt_destroy_character(self.b));
    }
}

/// A copy of `p` with `v` at index `i`.
fn with(p: &[f32], i: usize, v: f32) -> Vec<f32> {
    let mut q = p.to_vec();
    q[i] = v;
    q
}

/// `rsmt_create_character` from history `hist` (whole `n`-float poses) returns `want` and
/// writes no handle.
#[track_caller]
fn refuse_history(m: u64, hist: &[f32], n: usize, want: S) {
    let mut d = RsmtCharacterDesc::default();
    ok(unsafe { rsmt_character_desc_default(&mut d) });
    d.history = hist.as_ptr();
    d.history_frames = (hist.len() / n) as u32;
    d.pose_floats = n as u32;
    let mut c = 0;
    status(unsafe { rsmt_create_character(m, &d, &mut c) }, want);
    assert_eq!(c, 0, "out written on error");
}

const BAD_FLOATS: [f32; 3] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY];

#[test]
fn non_finite_values_anywhere_are_refused_and_change_nothing() {
    let m = load();
    let t = Twins::new(m, 11);
    let n = t.n;
    let np = 2 * model_info(m).phase_channels as usize;
    let base = moved(&t.pose(), 0.0, 1.0);
    // Root position, root rotation, hips offset, the first and last joint rotations.
    let slots = [0, 2, 3, 6, 7, 10, n - 1];
    for bad in BAD_FLOATS {
        for &i in &slots {
            let tgt = with(&base, i, bad);
            let msg = status(
                unsafe { rsmt_set_target(t.a, &target_desc(&tgt, 1.0)) },
                S::NotFinite,
            );
            assert!(
                msg.contains("not finite") || msg.contains("NaN") || msg.contains("inf"),
                "{msg}"
            );
            let mut d = target_desc(&base, 1.0);
            d.target_prev = tgt.as_ptr();
            status(unsafe { rsmt_set_target(t.a, &d) }, S::NotFinite);
            status(
                unsafe { rsmt_push_frame(t.a, tgt.as_ptr(), n) },
                S::NotFinite,
            );
        }
        let mut d = target_desc(&base, 1.0);
        d.flags = RSMT_TARGET_USE_ROOT_VELOCITY;
        d.root_velocity = [0.0, bad, 1.0];
        status(unsafe { rsmt_set_target(t.a, &d) }, S::NotFinite);
        status(
            unsafe { rsmt_set_target(t.a, &target_desc(&base, bad)) },
            S::NotFinite,
        );
        let ph = with(&vec![0.5; np], np - 1, bad);
        status(
            unsafe { rsmt_set_phase(t.a, ph.as_ptr(), np) },
            S::NotFinite,
        );
        let mut out = vec![7.0f32; n];
        let mut fl = 99u32;
        status(
            unsafe { rsmt_advance(t.a, bad, out.as_mut_ptr(), n, &mut fl) },
            S::NotFinite,
        );
        assert!(
            out.iter().all(|&v| v == 7.0) && fl == 99,
            "advance wrote on error"
        );
        // A style clip with one bad value, and one with a bad frame rate.
        let clip = walk_clip(m);
        let bad_clip = with(&clip, clip.len() / 2, bad);
        let view = clip_view(&bad_clip, n);
        status(unsafe { rsmt_set_style_clip(t.a, &view) }, S::NotFinite);
        let mut st = 0;
        status(
            unsafe { rsmt_create_style(m, &view, &mut st) },
            S::NotFinite,
        );
        assert_eq!(st, 0);
        let view = RsmtClipView {
            fps: bad,
            poses: clip.as_ptr(),
            ..view
        };
        status(unsafe { rsmt_set_style_clip(t.a, &view) }, S::NotFinite);
        t.unchanged(&format!("non-finite {bad}"));
    }
    // A character cannot be made from a bad history or noise scale.
    let clip = walk_clip(m);
    refuse_history(m, &with(&clip, 3, f32::NAN), n, S::NotFinite);
    let mut d = RsmtCharacterDesc::default();
    ok(unsafe { rsmt_character_desc_default(&mut d) });
    let mut c = 0;
    d.noise_scale = f32::NAN;
    status(
        unsafe { rsmt_create_character(m, &d, &mut c) },
        S::NotFinite,
    );
    assert_eq!(c, 0, "out written on error");
    t.destroy();
}

/// Finite but absurd: past `rsmt::features::POSE_LIMIT` (1e5; metres for positions).
const HUGE_FLOATS: [f32; 3] = [f32::MAX, -f32::MAX, 2.0e5];

#[test]
fn values_beyond_the_pose_limit_are_refused_and_change_nothing() {
    let m = load();
    let t = Twins::new(m, 12);
    let n = t.n;
    let base = moved(&t.pose(), 0.0, 1.0);
    let slots = [0, 1, 2, 3, 6, 7, 9, 10, n - 1];
    for huge in HUGE_FLOATS {
        for &i in &slots {
            let tgt = with(&base, i, huge);
            let msg = status(
                unsafe { rsmt_set_target(t.a, &target_desc(&tgt, 1.0)) },
                S::InvalidArgument,
            );
            assert!(msg.contains("beyond"), "{msg}");
            let mut d = target_desc(&base, 1.0);
            d.target_prev = tgt.as_ptr();
            status(unsafe { rsmt_set_target(t.a, &d) }, S::InvalidArgument);
            status(
                unsafe { rsmt_push_frame(t.a, tgt.as_ptr(), n) },
                S::InvalidArgument,
            );
        }
        let mut d = target_desc(&base, 1.0);
        d.flags = RSMT_TARGET_USE_ROOT_VELOCITY;
        d.root_velocity = [huge, 0.0, 0.0];
        status(unsafe { rsmt_set_target(t.a, &d) }, S::InvalidArgument);
        let clip = walk_clip(m);
        let bad_clip = with(&clip, n * 3, huge);
        let view = clip_view(&bad_clip, n);
        status(
            unsafe { rsmt_set_style_clip(t.a, &view) },
            S::InvalidArgument,
        );
        let mut st = 0;
        status(
            unsafe { rsmt_create_style(m, &view, &mut st) },
            S::InvalidArgument,
        );
        assert_eq!(st, 0);
        t.unchanged(&format!("beyond the limit: {huge}"));
    }
    // A history that far out makes no character.
    refuse_history(m, &with(&walk_clip(m), 0, f32::MAX), n, S::InvalidArgument);
    // Just inside the limit is accepted, and holding it steps to finite poses (the fuzz finding
    // was a root at FLT_MAX held into an infinite one).
    let far = with(&with(&base, 0, 0.99e5), 2, -0.99e5);
    ok(unsafe { rsmt_push_frame(t.b, far.as_ptr(), n) });
    for _ in 0..3 {
        let (p, _) = step(t.b, n);
        assert!(p.iter().all(|v| v.is_finite()), "holding a far pose: {p:?}");
    }
    t.destroy();
}

#[test]
fn durations_zero_negative_tiny_and_overlong() {
    let m = load();
    let info = model_info(m);
    let t = Twins::new(m, 12);
    let base = moved(&t.pose(), 0.0, 1.0);
    for secs in [0.0, -0.0, -1.0, -1e-30, f32::MIN] {
        let msg = status(
            unsafe { rsmt_set_target(t.a, &target_desc(&base, secs)) },
            S::InvalidArgument,
        );
        assert!(msg.contains("duration"), "{secs}: {msg}");
    }
    for secs in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        status(
            unsafe { rsmt_set_target(t.a, &target_desc(&base, secs)) },
            S::NotFinite,
        );
    }
    let mut out = vec![0.0f32; t.n];
    status(
        unsafe { rsmt_advance(t.a, -0.01, out.as_mut_ptr(), t.n, null_mut()) },
        S::InvalidArgument,
    );
    t.unchanged("bad durations");
    // Positive but outside the trained range: clamped, flagged, and the transition arrives
    // after the clamped number of frames.
    for (secs, frames) in [
        (1e-30, info.min_duration_frames),
        (f32::MIN_POSITIVE, info.min_duration_frames),
        (1e30, info.max_duration_frames),
        (f32::MAX, info.max_duration_frames),
    ] {
        let goal = moved(&t.pose(), 0.2, 0.5);
        retarget(t.a, &goal, secs);
        retarget(t.b, &goal, secs);
        let mut left = 0;
        ok(unsafe { rsmt_get_frames_left(t.a, &mut left) });
        assert_eq!(left, frames, "{secs} s");
        for k in 0..frames {
            let (pa, fa) = step(t.a, t.n);
            let (pb, _) = step(t.b, t.n);
            assert!(pa == pb && pa.iter().all(|v| v.is_finite()));
            assert!(
                fa & RSMT_FLAG_CLAMPED != 0,
                "{secs} s frame {k}: flags {fa}"
            );
            assert_eq!(
                fa & RSMT_FLAG_ARRIVED != 0,
                k + 1 == frames,
                "{secs} s frame {k}"
            );
        }
    }
    // A huge engine time step advances at most one second's worth of frames.
    let mut out = vec![0.0f32; t.n];
    for c in [t.a, t.b] {
        ok(unsafe { rsmt_advance(c, 1e30, out.as_mut_ptr(), t.n, null_mut()) });
        assert!(out.iter().all(|v| v.is_finite()));
    }
    t.unchanged("after clamped durations");
    t.destroy();
}

#[test]
fn poses_of_another_skeleton_and_wrong_struct_sizes() {
    let m = load();
    let t = Twins::new(m, 13);
    let n = t.n;
    let pose = t.pose();
    // A skeleton with one joint fewer or more: 4 floats off; also no joints at all.
    for len in [n - 4, n + 4, 10, 0] {
        let mut p = pose.clone();
        p.resize(len.max(1), 0.0);
        let mut d = target_desc(&p, 1.0);
        d.pose_floats = len as u32;
        if len == 0 {
            status(unsafe { rsmt_set_target(t.a, &d) }, S::WrongSize);
            continue;
        }
        let msg = status(unsafe { rsmt_set_target(t.a, &d) }, S::WrongSize);
        assert!(
            msg.contains(&n.to_string()),
            "the message names the model's size: {msg}"
        );
        status(
            unsafe { rsmt_push_frame(t.a, p.as_ptr(), len) },
            S::WrongSize,
        );
        let mut out = vec![5.0f32; len];
        status(
            unsafe { rsmt_step(t.a, out.as_mut_ptr(), len, null_mut()) },
            S::WrongSize,
        );
        assert!(out.iter().all(|&v| v == 5.0), "step wrote on error");
        let clip: Vec<f32> = p.iter().copied().cycle().take(len * 30).collect();
        let view = clip_view(&clip, len);
        status(unsafe { rsmt_set_style_clip(t.a, &view) }, S::WrongSize);
    }
    // struct_size of an older or a future version of each struct.
    for size in [0u32, 3, 4096, u32::MAX] {
        let d = RsmtTargetDesc {
            struct_size: size,
            ..target_desc(&pose, 1.0)
        };
        status(unsafe { rsmt_set_target(t.a, &d) }, S::WrongSize);
        let clip = walk_clip(m);
        let view = RsmtClipView {
            struct_size: size,
            ..clip_view(&clip, n)
        };
        status(unsafe { rsmt_set_style_clip(t.a, &view) }, S::WrongSize);
    }
    t.unchanged("wrong sizes");
    t.destroy();
}

#[test]
fn null_and_misaligned_buffers_write_nothing() {
    let m = load();
    let t = Twins::new(m, 14);
    let n = t.n;
    let pose = t.pose();
    let mut raw = vec![0u8; 4 * n + 8];
    // Misaligned in and out: one byte into a float buffer.
    let mis_in = unsafe { raw.as_ptr().add(1) } as *const f32;
    let mis_out = unsafe { raw.as_mut_ptr().add(1) } as *mut f32;
    status(
        unsafe { rsmt_step(t.a, null_mut(), n, null_mut()) },
        S::NullArgument,
    );
    status(
        unsafe { rsmt_step(t.a, mis_out, n, null_mut()) },
        S::InvalidArgument,
    );
    let mut out = vec![0.0f32; n];
    let mis_flags = unsafe { (out.as_mut_ptr() as *mut u8).add(1) } as *mut u32;
    let mut out2 = vec![0.0f32; n];
    status(
        unsafe { rsmt_step(t.a, out2.as_mut_ptr(), n, mis_flags) },
        S::InvalidArgument,
    );
    assert!(
        raw.iter().all(|&b| b == 0),
        "a misaligned buffer was written"
    );
    let mut d = target_desc(&pose, 1.0);
    d.target = mis_in;
    status(unsafe { rsmt_set_target(t.a, &d) }, S::InvalidArgument);
    d.target = null();
    status(unsafe { rsmt_set_target(t.a, &d) }, S::NullArgument);
    status(unsafe { rsmt_set_target(t.a, null()) }, S::NullArgument);
    status(unsafe { rsmt_push_frame(t.a, null(), n) }, S::NullArgument);
    status(
        unsafe { rsmt_push_frame(t.a, mis_in, n) },
        S::InvalidArgument,
    );
    status(unsafe { rsmt_set_style_clip(t.a, null()) }, S::NullArgument);
    status(
        unsafe { rsmt_restore_state(t.a, null(), 16) },
        S::NullArgument,
    );
    let mut need = 0usize;
    let mis_need = unsafe { (out.as_mut_ptr() as *mut u8).add(1) } as *mut usize;
    status(
        unsafe { rsmt_save_state(t.a, null_mut(), 0, mis_need) },
        S::InvalidArgument,
    );
    status(
        unsafe { rsmt_save_state(t.a, null_mut(), 64, &mut need) },
        S::NullArgument,
    );
    // A batch with misaligned or NULL arrays writes nothing and steps no one.
    let hs = [t.a, t.a];
    let mut hraw = vec![0u8; 8 * 3];
    let mis_hs = unsafe { hraw.as_mut_ptr().add(4) } as *const u64;
    let mut poses = vec![3.0f32; n];
    let mut st = [S::Panic];
    let s = unsafe { rsmt_step_batch(mis_hs, 1, poses.as_mut_ptr(), n, null_mut(), null_mut()) };
    status(s, S::InvalidArgument);
    let s = unsafe { rsmt_step_batch(hs.as_ptr(), 1, mis_out, n, null_mut(), st.as_mut_ptr()) };
    status(s, S::InvalidArgument);
    let s = unsafe { rsmt_step_batch(hs.as_ptr(), 1, null_mut(), n, null_mut(), st.as_mut_ptr()) };
    status(s, S::NullArgument);
    let s = unsafe { rsmt_step_batch(null(), 1, poses.as_mut_ptr(), n, null_mut(), null_mut()) };
    status(s, S::NullArgument);
    // count * n_each overflows: refused before anything is read.
    let s = unsafe {
        rsmt_step_batch(
            hs.as_ptr(),
            usize::MAX / 2,
            poses.as_mut_ptr(),
            4,
            null_mut(),
            null_mut(),
        )
    };
    status(s, S::InvalidArgument);
    assert!(
        poses.iter().all(|&v| v == 3.0) && st[0] == S::Panic,
        "batch wrote on error"
    );
    hraw.clear();
    t.unchanged("null and misaligned buffers");
    t.destroy();
}

#[test]
fn destroyed_foreign_and_wrong_kind_handles() {
    let m = load();
    let t = Twins::new(m, 15);
    let n = t.n;
    let pose = t.pose();
    let style = builtin_style(m);
    let gone = character(m, 1, 0);
    ok(rsmt_destroy_character(gone));
    // The slot is reused by a new character; the old handle must not reach it.
    let reused = character(m, 15, 0);
    let mut out = vec![0.0f32; n];
    let d = target_desc(&pose, 1.0);
    let cases: [(u64, S); 6] = [
        (gone, S::StaleHandle),
        (0, S::NullHandle),
        (m, S::WrongHandleKind),
        (style, S::WrongHandleKind),
        (u64::MAX, S::StaleHandle),
        (0x0300_0001_0000_7fff, S::StaleHandle), // a character kind, a slot never issued
    ];
    for (h, want) in cases {
        status(
            unsafe { rsmt_step(h, out.as_mut_ptr(), n, null_mut()) },
            want,
        );
        status(unsafe { rsmt_set_target(h, &d) }, want);
        status(rsmt_set_style(h, style), want);
        status(unsafe { rsmt_push_frame(h, pose.as_ptr(), n) }, want);
        status(
            unsafe { rsmt_save_state(h, null_mut(), 0, null_mut()) },
            want,
        );
        if h != 0 {
            status(rsmt_destroy_character(h), want);
        }
    }
    // A character or model handle where a style is wanted.
    status(rsmt_set_style(t.a, t.b), S::WrongHandleKind);
    status(rsmt_set_style(t.a, m), S::WrongHandleKind);
    status(rsmt_set_style(t.a, 0), S::NullHandle);
    status(rsmt_destroy_style(t.a), S::WrongHandleKind);
    status(rsmt_destroy_model(t.a), S::WrongHandleKind);
    let mut info = RsmtModelInfo {
        struct_size: std::mem::size_of::<RsmtModelInfo>() as u32,
        ..Default::default()
    };
    status(
        unsafe { rsmt_get_model_info(style, &mut info) },
        S::WrongHandleKind,
    );
    let mut c = 0;
    let dd = {
        let mut dd = RsmtCharacterDesc::default();
        ok(unsafe { rsmt_character_desc_default(&mut dd) });
        dd
    };
    status(
        unsafe { rsmt_create_character(t.a, &dd, &mut c) },
        S::WrongHandleKind,
    );
    // A destroyed style handle used again: stale (characters keep their own reference).
    ok(rsmt_destroy_style(style));
    status(rsmt_set_style(t.a, style), S::StaleHandle);
    status(rsmt_destroy_style(style), S::StaleHandle);
    t.unchanged("bad handles");
    // The reused slot's character is a fresh one, untouched by calls on the stale handle.
    let fresh = character(m, 15, 0);
    assert!(saved(reused) == saved(fresh));
    for c in [reused, fresh] {
        ok(rsmt_destroy_character(c));
    }
    t.destroy();
}

#[test]
fn a_batch_with_bad_entries_steps_the_good_ones_exactly() {
    let m = load();
    let n = model_info(m).pose_floats as usize;
    let good: Vec<Twins> = (0..3).map(|i| Twins::new(m, 20 + i)).collect();
    let gone = character(m, 9, 0);
    ok(rsmt_destroy_character(gone));
    let style = builtin_style(m);
    let entries = [
        good[0].a, gone, good[1].a, m, style, 0, good[0].a, good[2].a,
    ];
    let want = [
        S::Ok,
        S::StaleHandle,
        S::Ok,
        S::WrongHandleKind,
        S::WrongHandleKind,
        S::NullHandle,
        S::InvalidArgument, // the same character twice
        S::Ok,
    ];
    let k = entries.len();
    for frame in 0..20 {
        let mut poses = vec![-9.0f32; k * n];
        let mut flags = vec![77u32; k];
        let mut st = vec![S::Panic; k];
        let s = unsafe {
            rsmt_step_batch(
                entries.as_ptr(),
                k,
                poses.as_mut_ptr(),
                n,
                flags.as_mut_ptr(),
                st.as_mut_ptr(),
            )
        };
        status(s, S::Partial);
        assert_eq!(st, want, "frame {frame}");
        let mut g = 0;
        for i in 0..k {
            let p = &poses[i * n..(i + 1) * n];
            if want[i] != S::Ok {
                assert_eq!(flags[i], 0, "frame {frame} entry {i}");
                assert!(
                    p.iter().all(|&v| v == -9.0),
                    "entry {i}'s floats were written"
                );
                continue;
            }
            // Stepped as its twin stepped alone (within 1e-5: the header's DETERMINISM).
            let (alone, f) = step(good[g].b, n);
            assert_eq!(flags[i], f, "frame {frame} entry {i}");
            let d = max_abs_diff(p, &alone);
            assert!(d <= 1e-5, "frame {frame} entry {i}: {d:e}");
            g += 1;
        }
    }
    ok(rsmt_destroy_style(style));
    for t in good {
        t.destroy();
    }
}

#[test]
fn damaged_state_blobs_are_refused() {
    let m = load();
    let t = Twins::new(m, 16);
    let blob = saved(t.a);
    let restore =
        |b: &[u8]| unsafe { rsmt_restore_state(t.a, b.as_ptr() as *const c_void, b.len()) };
    for cut in [0, 1, 4, 23, 24, blob.len() / 2, blob.len() - 1] {
        status(restore(&blob[..cut]), S::InvalidArgument);
    }
    let mut long = blob.clone();
    long.extend_from_slice(b"trailing");
    status(restore(&long), S::InvalidArgument);
    for at in [0, 9, 17, 40, blob.len() / 2, blob.len() - 9, blob.len() - 1] {
        let mut b = blob.clone();
        b[at] ^= 0x20;
        assert_ne!(restore(&b), S::Ok, "a flipped byte at {at} was accepted");
    }
    let mut v2 = blob.clone();
    v2[4..8].copy_from_slice(&99u32.to_le_bytes());
    status(restore(&v2), S::VersionMismatch);
    t.unchanged("damaged blobs");
    t.destroy();
}

/// A safetensors file with the fixture's tensors and `manifest`.
fn with_manifest(manifest: &str) -> Vec<u8> {
    let n = u64::from_le_bytes(TINY[..8].try_into().unwrap()) as usize;
    let mut h: serde_json::Value = serde_json::from_slice(&TINY[8..8 + n]).unwrap();
    h["__metadata__"]["rsmt.manifest"] = manifest.into();
    let hb = serde_json::to_vec(&h).unwrap();
    let mut out = (hb.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&hb);
    out.extend_from_slice(&TINY[8 + n..]);
    out
}

fn manifest_text() -> String {
    let n = u64::from_le_bytes(TINY[..8].try_into().unwrap()) as usize;
    let h: serde_json::Value = serde_json::from_slice(&TINY[8..8 + n]).unwrap();
    h["__metadata__"]["rsmt.manifest"]
        .as_str()
        .unwrap()
        .to_string()
}

#[test]
fn damaged_bundles_fail_cleanly_and_live_characters_carry_on() {
    let m = load();
    let t = Twins::new(m, 17);
    let load_bytes = |b: &[u8]| {
        let mut out = 0xABCDu64;
        let s = unsafe { rsmt_load_model_from_memory(b.as_ptr(), b.len(), &mut out) };
        if s != S::Ok {
            assert_eq!(out, 0xABCD, "out written on error");
        }
        (s, out)
    };
    for cut in [0, 7, 8, 100, TINY.len() / 3, TINY.len() - 1] {
        let (s, _) = load_bytes(&TINY[..cut]);
        assert_eq!(
            s,
            S::BundleFormat,
            "cut at {cut}: {}",
            rsmt::ffi::status::last_error()
        );
    }
    let mut trailing = TINY.to_vec();
    trailing.extend_from_slice(&[0xEE; 13]);
    assert_eq!(load_bytes(&trailing).0, S::BundleFormat);
    let mut huge_len = TINY.to_vec();
    huge_len[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    let msg = status(load_bytes(&huge_len).0, S::BundleFormat);
    assert!(msg.contains("limit"), "{msg}");
    let n = u64::from_le_bytes(TINY[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&TINY[8..8 + n]).unwrap();
    let v3 = header.replace("\"rsmt.format\":\"2\"", "\"rsmt.format\":\"3\"");
    assert_ne!(
        v3, header,
        "the fixture's format entry is spelt as expected"
    );
    let mut b = (v3.len() as u64).to_le_bytes().to_vec();
    b.extend_from_slice(v3.as_bytes());
    b.extend_from_slice(&TINY[8 + n..]);
    status(load_bytes(&b).0, S::VersionMismatch);
    // Damaged tensor bytes (format 2 digests): 64 bytes of 0xFF in the step graph.
    let h: serde_json::Value = serde_json::from_str(header).unwrap();
    let start = 8 + n + h["graph.step"]["data_offsets"][0].as_u64().unwrap() as usize;
    let mut damaged = TINY.to_vec();
    damaged[start + 1000..start + 1064].fill(0xFF);
    let msg = status(load_bytes(&damaged).0, S::BundleFormat);
    assert!(msg.contains("tensor `graph.step` is corrupt"), "{msg}");
    // Huge manifests: 200k levels of nesting (no stack overflow), a 30 MB provenance string
    // (accepted: unknown keys are ignored), a million joints (refused by the skeleton checks).
    let deep = format!("{}{}", "[".repeat(200_000), "]".repeat(200_000));
    let msg = status(load_bytes(&with_manifest(&deep)).0, S::BundleFormat);
    assert!(msg.contains("manifest"), "{msg}");
    let mut man: serde_json::Value = serde_json::from_str(&manifest_text()).unwrap();
    man["provenance_blob"] = "x".repeat(30 << 20).into();
    let (s, big) = load_bytes(&with_manifest(&man.to_string()));
    ok(s);
    ok(rsmt_destroy_model(big));
    let mut man: serde_json::Value = serde_json::from_str(&manifest_text()).unwrap();
    man["skeleton"]["joints"] = (0..1_000_000).map(|i| format!("j{i}")).collect();
    let (s, _) = load_bytes(&with_manifest(&man.to_string()));
    assert!(
        matches!(s, S::BundleFormat | S::BundleContract | S::SkeletonMismatch),
        "{s:?}: {}",
        rsmt::ffi::status::last_error()
    );
    status(
        unsafe { rsmt_load_model_from_memory(null(), 10, &mut 0) },
        S::NullArgument,
    );
    t.unchanged("damaged bundles");
    t.destroy();
}

#[test]
fn clip_frame_counts_outside_the_range_are_refused_before_any_pose_is_read() {
    let m = load();
    let info = model_info(m);
    let t = Twins::new(m, 18);
    let n = t.n;
    let clip = walk_clip(m);
    // One real pose behind a view that claims 2^32 - 1 of them: refused on the count alone
    // (reading them would walk off the buffer).
    let one = &clip[..n];
    let mut st = 0;
    for frames in [u32::MAX, 1 << 24, info.max_style_clip_frames + 1] {
        let view = RsmtClipView {
            frames,
            ..clip_view(one, n)
        };
        let msg = status(
            unsafe { rsmt_create_style(m, &view, &mut st) },
            S::InvalidArgument,
        );
        assert!(msg.contains("between"), "{msg}");
        status(
            unsafe { rsmt_set_style_clip(t.a, &view) },
            S::InvalidArgument,
        );
    }
    // Too few, and a rate that stretches a real clip beyond the range or squeezes it below.
    for (frames, fps) in [
        (info.min_style_clip_frames - 1, 30.0),
        (30, 1e-30),
        (30, 1e30),
    ] {
        let view = RsmtClipView {
            frames,
            fps,
            ..clip_view(&clip, n)
        };
        status(
            unsafe { rsmt_create_style(m, &view, &mut st) },
            S::InvalidArgument,
        );
    }
    assert_eq!(st, 0, "out written on error");
    t.unchanged("clip frame counts");
    t.destroy();
}
