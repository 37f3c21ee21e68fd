//! Threads: 8 threads × 64 characters share one model and one style. Each thread re-targets its
//! characters, steps them (alternately one by one and as one batch) for a fixed number of
//! frames, and creates, steps and destroys short-lived characters in between, all at once. Every
//! pose must equal the same schedule run on one thread within 1e-5 (the header's DETERMINISM),
//! and the run must finish (a watchdog fails the test on a deadlock).
//!
//! This is the harness that `.ci/extended tsan` runs under ThreadSanitizer.

mod capi;

use std::sync::mpsc;
use std::time::Duration;

use capi::*;
use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::*;
use rsmt::ffi::style::*;

const THREADS: usize = 8;
const PER_THREAD: usize = 64;
const FRAMES: usize = 24;

/// One thread's schedule; returns every pose of its characters, frame-major.
fn schedule(m: u64, style: u64, n: usize, thread: usize) -> Vec<f32> {
    let seed = |i: usize| (thread * PER_THREAD + i) as u64;
    let chars: Vec<u64> = (0..PER_THREAD)
        .map(|i| character(m, seed(i), style))
        .collect();
    let mut out = Vec::with_capacity(FRAMES * PER_THREAD * n);
    let mut batch = vec![0.0f32; PER_THREAD * n];
    let mut st = vec![S::Panic; PER_THREAD];
    for frame in 0..FRAMES {
        // Re-target at the start and twice mid-transition, each character its own way.
        if frame % 8 == 0 {
            for (i, &c) in chars.iter().enumerate() {
                let (now, _) = step(c, n);
                out.extend_from_slice(&now);
                let a = (i as f32 * 0.7 + frame as f32).sin();
                let goal = moved(&now, a, 1.0 + 0.02 * i as f32);
                retarget(c, &goal, 0.4 + 0.01 * (i % 30) as f32);
            }
        } else if frame % 2 == 0 {
            ok(unsafe {
                rsmt_step_batch(
                    chars.as_ptr(),
                    PER_THREAD,
                    batch.as_mut_ptr(),
                    n,
                    std::ptr::null_mut(),
                    st.as_mut_ptr(),
                )
            });
            assert!(st.iter().all(|&s| s == S::Ok));
            out.extend_from_slice(&batch);
        } else {
            for &c in &chars {
                out.extend_from_slice(&step(c, n).0);
            }
        }
        // Churn: a character created, stepped through a transition frame and destroyed.
        let tmp = character(m, 1000 + frame as u64, style);
        let (now, _) = step(tmp, n);
        retarget(tmp, &moved(&now, 0.0, 1.0), 0.5);
        step(tmp, n);
        ok(rsmt_destroy_character(tmp));
    }
    for c in chars {
        ok(rsmt_destroy_character(c));
    }
    out
}

#[test]
fn eight_threads_of_64_characters_equal_one_thread() {
    let m = load();
    let n = model_info(m).pose_floats as usize;
    let clip = walk_clip(m);
    let view = clip_view(&clip, n);
    let mut style = 0;
    ok(unsafe { rsmt_create_style(m, &view, &mut style) });

    let single: Vec<Vec<f32>> = (0..THREADS).map(|t| schedule(m, style, n, t)).collect();

    let (tx, rx) = mpsc::channel();
    let handles: Vec<_> = (0..THREADS)
        .map(|t| {
            let tx = tx.clone();
            std::thread::spawn(move || {
                let poses = schedule(m, style, n, t);
                tx.send(t).unwrap();
                poses
            })
        })
        .collect();
    for _ in 0..THREADS {
        rx.recv_timeout(Duration::from_secs(300))
            .expect("a thread did not finish in 300 s: deadlock?");
    }
    let mut worst = 0.0f32;
    for (t, h) in handles.into_iter().enumerate() {
        let multi = h.join().unwrap();
        assert_eq!(multi.len(), single[t].len());
        assert!(
            multi.iter().all(|v| v.is_finite()),
            "thread {t}: non-finite pose"
        );
        worst = worst.max(max_abs_diff(&multi, &single[t]));
    }
    println!("{THREADS} threads × {PER_THREAD} characters × {FRAMES} frames: max |Δ| {worst:e}");
    assert!(worst <= 1e-5, "threads vs one thread: {worst:e}");
    ok(rsmt_destroy_style(style));
}

#[test]
fn one_character_on_two_threads_is_busy_never_torn() {
    // The threading contract says one character must not be used by two threads at once; a
    // caller that breaks it gets RSMT_STATUS_BUSY for the loser, never a torn state.
    let m = load();
    let n = model_info(m).pose_floats as usize;
    let c = character(m, 5, 0);
    let twin = character(m, 5, 0);
    let (now, _) = step(c, n);
    step(twin, n);
    retarget(c, &moved(&now, 0.0, 2.0), 1.0);
    retarget(twin, &moved(&now, 0.0, 2.0), 1.0);
    let counts: Vec<(usize, usize)> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..2)
            .map(|_| {
                s.spawn(|| {
                    let (mut stepped, mut busy) = (0, 0);
                    let mut out = vec![0.0f32; n];
                    for _ in 0..15 {
                        match unsafe { rsmt_step(c, out.as_mut_ptr(), n, std::ptr::null_mut()) } {
                            S::Ok => stepped += 1,
                            S::Busy => busy += 1,
                            s => panic!("unexpected {s:?}"),
                        }
                    }
                    (stepped, busy)
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let stepped: usize = counts.iter().map(|c| c.0).sum();
    // The character advanced exactly once per successful step: its twin, stepped as often,
    // is in the same state.
    for _ in 0..stepped {
        step(twin, n);
    }
    assert!(saved(c) == saved(twin), "{counts:?}");
    for h in [c, twin] {
        ok(rsmt_destroy_character(h));
    }
}
