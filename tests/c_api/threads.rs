//! Worker threads as an engine runs them: threads that batch and then end, and long-lived pool
//! threads whose per-call scratch must not outlive the model it was built for. The heap bytes
//! live in the whole process are counted (tests/common/alloc.rs), so each test holds the
//! registries exclusively (tests/common/capi.rs) and runs alone.

use std::sync::mpsc;
use std::thread;

use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::*;
use rsmt::ffi::rsmt_destroy_all;

use crate::common::alloc::live_bytes as live;
use crate::common::capi::*;

/// Re-targets `chars` 1 m ahead and batch-steps them `frames` times (the networks run).
fn batch_frames(chars: &[u64], n: usize, frames: usize) {
    for &c in chars {
        let (now, _) = step(c, n);
        retarget(c, &moved(&now, 0.0, 1.0), 0.5);
    }
    let mut out = vec![0.0f32; chars.len() * n];
    let mut st = vec![S::Panic; chars.len()];
    for _ in 0..frames {
        ok(unsafe {
            rsmt_step_batch(
                chars.as_ptr(),
                chars.len(),
                out.as_mut_ptr(),
                n,
                std::ptr::null_mut(),
                st.as_mut_ptr(),
            )
        });
    }
}

#[test]
fn a_thread_that_batched_can_exit() {
    let _g = exclusive();
    let m = load();
    let n = model_info(m).pose_floats as usize;
    let chars: Vec<u64> = (0..3).map(|i| character(m, i, 0)).collect();
    for round in 0..3 {
        let cs = chars.clone();
        // Before the batch scratch left thread-local storage, this thread's exit aborted the
        // process (tract touched its own thread-locals while they were being destroyed).
        thread::spawn(move || batch_frames(&cs, n, 5))
            .join()
            .unwrap_or_else(|_| panic!("round {round}: the batching thread panicked"));
    }
    ok(rsmt_destroy_all());
}

/// A long-lived pool of worker threads batches characters; after `rsmt_destroy_all` the heap
/// is back where it was, however many threads batched, and ten reloads leave it flat.
#[test]
fn destroying_everything_frees_what_pool_threads_built() {
    let _g = exclusive();
    const WORKERS: usize = 3;
    let (done_tx, done_rx) = mpsc::channel::<()>();
    let mut senders = Vec::new();
    let mut handles = Vec::new();
    for _ in 0..WORKERS {
        let (tx, rx) = mpsc::channel::<(Vec<u64>, usize)>();
        let done = done_tx.clone();
        senders.push(tx);
        handles.push(thread::spawn(move || {
            for (chars, n) in rx {
                batch_frames(&chars, n, 3);
                done.send(()).unwrap();
            }
        }));
    }
    let cycle = |check: &mut dyn FnMut(isize, isize)| {
        let m = load();
        let n = model_info(m).pose_floats as usize;
        let before_batches = live();
        for (w, tx) in senders.iter().enumerate() {
            let chars: Vec<u64> = (0..4)
                .map(|i| character(m, (10 * w + i) as u64, 0))
                .collect();
            tx.send((chars, n)).unwrap();
        }
        // The calling thread batches too.
        let mine: Vec<u64> = (0..4).map(|i| character(m, 100 + i, 0)).collect();
        batch_frames(&mine, n, 3);
        for _ in 0..WORKERS {
            done_rx.recv().unwrap();
        }
        let loaded = live();
        ok(rsmt_destroy_all());
        check(loaded - before_batches, live());
    };
    // The first cycle settles what lives as long as the process (tract's op registry, the
    // threads' last-error strings).
    cycle(&mut |_, _| {});
    let baseline = live();
    for round in 0..10 {
        cycle(&mut |engines, after| {
            assert!(
                engines > 256 * 1024,
                "round {round}: characters and batch engines took only {engines} bytes"
            );
            assert!(
                after - baseline < 64 * 1024,
                "round {round}: {} bytes still allocated after rsmt_destroy_all (baseline {baseline})",
                after - baseline
            );
        });
    }
    drop(senders);
    for h in handles {
        h.join().unwrap();
    }
}

/// Destroying the model's last handle and its characters frees its batch engines at once, also
/// those built on another thread that is still alive.
#[test]
fn destroying_the_model_frees_its_batch_engines() {
    let _g = exclusive();
    let (job_tx, job_rx) = mpsc::channel::<(Vec<u64>, usize)>();
    let (done_tx, done_rx) = mpsc::channel::<()>();
    let worker = thread::spawn(move || {
        for (chars, n) in job_rx {
            batch_frames(&chars, n, 3);
            done_tx.send(()).unwrap();
        }
    });
    let on_worker = |m: u64| -> Vec<u64> {
        let n = model_info(m).pose_floats as usize;
        let chars: Vec<u64> = (0..4).map(|i| character(m, i, 0)).collect();
        job_tx.send((chars.clone(), n)).unwrap();
        done_rx.recv().unwrap();
        chars
    };
    // A first model settles what lives as long as the worker thread (tract's scratch).
    on_worker(load());
    ok(rsmt_destroy_all());
    let baseline = live();
    let m = load();
    for c in on_worker(m) {
        ok(rsmt_destroy_character(c));
    }
    ok(rsmt::ffi::model::rsmt_destroy_model(m));
    let after = live();
    drop(job_tx);
    worker.join().unwrap();
    assert!(
        after - baseline < 16 * 1024,
        "{} bytes still allocated after destroying the characters and the model",
        after - baseline
    );
}
