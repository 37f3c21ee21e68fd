//! Batch stepping that the host schedules, against the serial batch calls: `rsmt::job::BatchJob`
//! (the Rust API) and `rsmt_prepare_step_job` / `rsmt_prepare_advance_job` / `rsmt_run_job_part`
//! / `rsmt_finish_job` (the C API) give the bits of `step_batch` / `advance_batch` and
//! `rsmt_step_batch` / `rsmt_advance_batch`, at batch 1, 7, 64 and 256, with the parts run on
//! 1 to 4 std threads in a shuffled order; crowds of mixed styles (two style lengths), holding
//! characters and re-targets mid-way. Also: every misuse is an error that changes nothing, a
//! panic in a part is caught and reported, and a steady step allocates nothing in rsmt's own
//! code. `.ci/extended tsan` runs this module under ThreadSanitizer. The C API tests hold the
//! registries (tests/common/capi.rs): shared, and exclusively where a step's allocations are
//! counted (`rsmt_step_batch` takes its engines from the process-wide pool).

use std::ptr::{null, null_mut};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use rsmt::batch::{BatchScratch, prepare_batch, step_batch};
use rsmt::character::{Character, Start, StepFlags};
use rsmt::clock::{ClockScratch, advance_batch};
use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::*;
use rsmt::ffi::clock::rsmt_advance_batch;
use rsmt::ffi::job::*;
use rsmt::ffi::style::*;
use rsmt::job::BatchJob;
use rsmt::model::Model;
use rsmt::style::Style;

use crate::common::alloc;
use crate::common::capi::*;

/// A permutation of `0..n` from `seed` (xorshift; no dependency).
fn shuffled(n: usize, seed: u64) -> Vec<usize> {
    let mut v: Vec<usize> = (0..n).collect();
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    for i in (1..n).rev() {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        v.swap(i, (x % (i as u64 + 1)) as usize);
    }
    v
}

/// Calls `run(i)` for every part `i` in `0..parts` on `workers` std threads, in an order
/// shuffled by `seed`, and returns when all have returned: a job system's parallel-for.
fn parallel_for(parts: usize, workers: usize, seed: u64, run: &(dyn Fn(usize) + Sync)) {
    let order = shuffled(parts, seed);
    let next = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    if k >= parts {
                        break;
                    }
                    run(order[k]);
                }
            });
        }
    });
}

fn model() -> Arc<Model> {
    Arc::new(Model::from_bytes(TINY).unwrap())
}

/// Three styles of one T' (the walk clip with its root travel scaled) and one of a shorter T',
/// so that a crowd has two groups and several styles in each.
fn styles(m: &Arc<Model>) -> Vec<Arc<Style>> {
    let (_, walk) = m.bundle().start_clip("walk").unwrap();
    let n = m.manifest().pose_floats();
    let frames = (walk.len() / n).min(40);
    let clip = |len: usize, k: usize| {
        let mut c = walk[..len * n].to_vec();
        for f in c.chunks_mut(n) {
            for x in &mut f[..3] {
                *x *= 1.0 + 0.5 * k as f32;
            }
        }
        Style::encode(m, &c, m.manifest().fps).unwrap()
    };
    let mut s: Vec<Arc<Style>> = (0..3).map(|k| clip(frames, k)).collect();
    let short = clip(frames - 8, 3);
    assert_ne!(
        short.style_frames(),
        s[0].style_frames(),
        "two style lengths"
    );
    s.push(short);
    s
}

/// Character `i` of a crowd: its seed, style and target; every fifth one holds.
fn crowd(m: &Arc<Model>, styles: &[Arc<Style>], count: usize) -> Vec<Character> {
    (0..count)
        .map(|i| {
            let mut c = Character::new(m.clone(), Start::Builtin("walk"), i as u64).unwrap();
            // Mostly the first style (shared-style runs), some of the others.
            let s = match i % 8 {
                0..4 => 0,
                4 | 5 => 1,
                6 => 2,
                _ => 3,
            };
            c.set_style(styles[s].clone()).unwrap();
            if i % 5 != 4 {
                let mut t = c.current_pose().to_vec();
                t[0] += 0.1 * (i % 7) as f32;
                t[2] += 1.0 + 0.01 * i as f32;
                c.set_target(&t, None, None, 0.6 + 0.05 * (i % 11) as f32)
                    .unwrap();
            }
            c
        })
        .collect()
}

/// What happens to the crowd before frame `f` (the same on every copy): re-targets mid-way,
/// a pushed frame, a change of style.
fn drive(chars: &mut [Option<Character>], styles: &[Arc<Style>], f: usize) {
    for (i, c) in chars.iter_mut().enumerate() {
        let c = c.as_mut().expect("every character is back");
        if f % 6 == 3 && i % 3 == f % 3 {
            let mut t = c.current_pose().to_vec();
            t[0] -= 0.3;
            t[2] += 0.8;
            c.set_target(&t, None, Some([0.0, 0.0, 0.5]), 0.5).unwrap();
        }
        if f == 5 && i == 2 {
            let p = c.current_pose().to_vec();
            c.push_frame(&p).unwrap();
        }
        if f == 8 && i % 8 == 6 {
            c.set_style(styles[1].clone()).unwrap();
        }
    }
}

/// Bits of poses and flags.
fn bits(outs: &[f32], flags: &[StepFlags]) -> (Vec<u32>, Vec<u32>) {
    (
        outs.iter().map(|x| x.to_bits()).collect(),
        flags.iter().map(|f| f.bits()).collect(),
    )
}

/// One frame of `chars` through `job` on `workers` threads: a step, or an advance by `dt`.
/// Returns the poses (stride `n`), flags and part count.
fn job_frame(
    job: &BatchJob<Character>,
    chars: &mut [Option<Character>],
    dt: Option<f32>,
    workers: usize,
    seed: u64,
) -> (Vec<f32>, Vec<StepFlags>, usize) {
    let n = chars[0].as_ref().unwrap().pose_floats();
    let items = chars.iter_mut().map(|c| c.take().unwrap()).enumerate();
    let parts = match dt {
        None => job.prepare_step(items, n).unwrap(),
        Some(dt) => job.prepare_advance(items, dt, n).unwrap(),
    };
    parallel_for(parts, workers, seed, &|i| job.run_part(i).unwrap());
    let mut outs = vec![0.0; chars.len() * n];
    let mut flags = vec![StepFlags::NONE; chars.len()];
    job.finish(|i, c, r| {
        let (pose, f) = r.unwrap();
        outs[i * n..(i + 1) * n].copy_from_slice(pose);
        flags[i] = f;
        chars[i] = Some(c);
    })
    .unwrap();
    (outs, flags, parts)
}

/// The serial calls on `chars`: `step_batch` (after `prepare_batch` when `prepare`) or
/// `advance_batch`.
fn serial_frame(
    scratch: &mut BatchScratch,
    clocks: &mut ClockScratch,
    chars: &mut [Option<Character>],
    dt: Option<f32>,
    prepare: bool,
) -> (Vec<f32>, Vec<StepFlags>) {
    let n = chars[0].as_ref().unwrap().pose_floats();
    let mut refs: Vec<&mut Character> = chars.iter_mut().map(|c| c.as_mut().unwrap()).collect();
    let mut outs = vec![0.0; refs.len() * n];
    let mut flags = vec![StepFlags::NONE; refs.len()];
    match dt {
        None => {
            if prepare {
                prepare_batch(scratch, &mut refs).unwrap();
            }
            step_batch(scratch, &mut refs, &mut outs, n, &mut flags).unwrap()
        }
        Some(dt) => {
            advance_batch(scratch, clocks, &mut refs, dt, &mut outs, n, &mut flags).unwrap()
        }
    }
    (outs, flags)
}

const DTS: [f32; 6] = [1.0 / 60.0, 1.0 / 30.0, 0.0, 0.07, 1.0 / 144.0, 1.0 / 20.0];

/// The job's parts on 1-4 threads against the serial calls, bit for bit, over `frames` frames
/// of steps or advances; returns the part counts seen.
fn parallel_equals_serial(count: usize, advance: bool, frames: usize) -> Vec<usize> {
    let m = model();
    let st = styles(&m);
    let wrap = |v: Vec<Character>| v.into_iter().map(Some).collect::<Vec<_>>();
    let mut serial = wrap(crowd(&m, &st, count));
    let mut prepared = wrap(crowd(&m, &st, count));
    let mut jobs: Vec<Vec<Option<Character>>> =
        (0..4).map(|_| wrap(crowd(&m, &st, count))).collect();
    let job_objs: Vec<BatchJob<Character>> = (0..4).map(|_| BatchJob::new()).collect();
    let (mut scratch, mut clocks) = (BatchScratch::new(), ClockScratch::new());
    let (mut scratch2, mut clocks2) = (BatchScratch::new(), ClockScratch::new());
    let mut seen = Vec::new();
    for f in 0..frames {
        let dt = advance.then(|| DTS[f % DTS.len()]);
        drive(&mut serial, &st, f);
        let want = serial_frame(&mut scratch, &mut clocks, &mut serial, dt, false);
        let want = bits(&want.0, &want.1);
        if !advance {
            drive(&mut prepared, &st, f);
            let got = serial_frame(&mut scratch2, &mut clocks2, &mut prepared, dt, true);
            assert!(
                bits(&got.0, &got.1) == want,
                "batch {count} frame {f}: prepare_batch then step_batch is not step_batch alone"
            );
        }
        for (w, (chars, job)) in jobs.iter_mut().zip(&job_objs).enumerate() {
            drive(chars, &st, f);
            let (outs, flags, parts) = job_frame(job, chars, dt, w + 1, (f * 7 + w) as u64);
            seen.push(parts);
            assert!(
                bits(&outs, &flags) == want,
                "batch {count}, frame {f}, {} worker(s), {parts} parts: not the serial bits",
                w + 1
            );
        }
    }
    let _ = clocks2;
    seen
}

#[test]
fn parallel_steps_equal_serial_steps_bit_for_bit() {
    for (count, frames) in [(1, 10), (7, 14), (64, 12), (256, 8)] {
        let seen = parallel_equals_serial(count, false, frames);
        let most = *seen.iter().max().unwrap();
        match count {
            1 => assert_eq!(most, 1),
            7 => assert!(
                most >= 2,
                "batch 7 re-targets in parts of their own: {seen:?}"
            ),
            64 => assert!(most >= 3, "{seen:?}"),
            _ => assert!(most >= 5, "{seen:?}"),
        }
        println!("batch {count}: parts per frame {seen:?}");
    }
}

#[test]
fn parallel_advances_equal_serial_advances_bit_for_bit() {
    for (count, frames) in [(1, 12), (7, 14), (64, 12), (256, 7)] {
        let seen = parallel_equals_serial(count, true, frames);
        println!("batch {count}: parts per frame {seen:?}");
    }
}

// --- the C API ---------------------------------------------------------------------------

/// The poses (stride `n`), flags, statuses and status of one batch call or finished job.
type Frame = (Vec<f32>, Vec<u32>, Vec<S>, S);

fn new_job() -> u64 {
    let mut j = 0;
    ok(unsafe { rsmt_create_batch_job(&mut j) });
    j
}

/// `rsmt_step_batch`, or `rsmt_advance_batch` by `dt`.
fn c_serial(chars: &[u64], n: usize, dt: Option<f32>) -> Frame {
    let (mut poses, mut flags, mut st) = (
        vec![-7.0f32; chars.len() * n],
        vec![99u32; chars.len()],
        vec![S::Panic; chars.len()],
    );
    let s = unsafe {
        match dt {
            None => rsmt_step_batch(
                chars.as_ptr(),
                chars.len(),
                poses.as_mut_ptr(),
                n,
                flags.as_mut_ptr(),
                st.as_mut_ptr(),
            ),
            Some(dt) => rsmt_advance_batch(
                chars.as_ptr(),
                chars.len(),
                dt,
                poses.as_mut_ptr(),
                n,
                flags.as_mut_ptr(),
                st.as_mut_ptr(),
            ),
        }
    };
    (poses, flags, st, s)
}

/// The same call through `job`: prepare, the parts on `workers` threads in a shuffled order
/// (each asserting OK), finish. Returns the frame and the part count.
fn c_job(
    job: u64,
    chars: &[u64],
    n: usize,
    dt: Option<f32>,
    workers: usize,
    seed: u64,
) -> (Frame, u32) {
    let mut parts = 0u32;
    ok(unsafe {
        match dt {
            None => rsmt_prepare_step_job(job, chars.as_ptr(), chars.len(), n, &mut parts),
            Some(dt) => {
                rsmt_prepare_advance_job(job, chars.as_ptr(), chars.len(), dt, n, &mut parts)
            }
        }
    });
    parallel_for(parts as usize, workers, seed, &|i| {
        ok(rsmt_run_job_part(job, i as u32))
    });
    (c_finish(job, chars.len(), n), parts)
}

fn c_finish(job: u64, count: usize, n: usize) -> Frame {
    let (mut poses, mut flags, mut st) = (
        vec![-7.0f32; count * n],
        vec![99u32; count],
        vec![S::Panic; count],
    );
    let s =
        unsafe { rsmt_finish_job(job, poses.as_mut_ptr(), flags.as_mut_ptr(), st.as_mut_ptr()) };
    (poses, flags, st, s)
}

fn frame_bits(f: &Frame) -> (Vec<u32>, &[u32], &[S], S) {
    (f.0.iter().map(|x| x.to_bits()).collect(), &f.1, &f.2, f.3)
}

/// A crowd through the C API: styles of two lengths (the built-in one, the walk clip scaled,
/// a shorter clip), a third of it in the Unity convention, every fifth character holding.
fn c_crowd(m: u64, styles: &[u64], count: usize) -> Vec<u64> {
    (0..count)
        .map(|i| {
            let mut d = RsmtCharacterDesc::default();
            ok(unsafe { rsmt_character_desc_default(&mut d) });
            d.seed = i as u64;
            d.style = styles[[0, 0, 1, 0, 2, 1, 0, 1][i % 8]];
            d.convention = if i % 3 == 1 {
                RSMT_CONVENTION_UNITY
            } else {
                RSMT_CONVENTION_NATIVE
            };
            let mut c = 0;
            ok(unsafe { rsmt_create_character(m, &d, &mut c) });
            if i % 5 != 4 {
                let now = c_pose(c);
                retarget(
                    c,
                    &moved(&now, 0.05 * (i % 7) as f32, 1.0),
                    0.6 + 0.05 * (i % 9) as f32,
                );
            }
            c
        })
        .collect()
}

fn c_pose(c: u64) -> Vec<f32> {
    let n = model_info_of(c);
    let mut p = vec![0.0f32; n];
    ok(unsafe { rsmt_get_pose(c, p.as_mut_ptr(), n) });
    p
}

fn model_info_of(_c: u64) -> usize {
    102 // the fixture's pose floats (its 23 joints); `tiny_styles` checks it
}

/// The built-in style, the walk clip with its root travel doubled, and a shorter clip.
fn tiny_styles(m: u64) -> Vec<u64> {
    let n = model_info(m).pose_floats as usize;
    assert_eq!(n, model_info_of(0));
    let walk = walk_clip(m);
    let mut far = walk.clone();
    for f in far.chunks_mut(n) {
        f[0] *= 2.0;
        f[2] *= 2.0;
    }
    let short = walk[..(walk.len() / n - 8) * n].to_vec();
    let mut out = vec![builtin_style(m)];
    for clip in [far, short] {
        let mut s = 0;
        ok(unsafe { rsmt_create_style(m, &clip_view(&clip, n), &mut s) });
        out.push(s);
    }
    out
}

/// Re-targets a third of the crowd on some frames (the same on both copies).
fn c_drive(chars: &[u64], f: usize) {
    if f % 5 != 2 {
        return;
    }
    for (i, &c) in chars.iter().enumerate().filter(|(i, _)| i % 3 == f % 3) {
        let now = c_pose(c);
        retarget(c, &moved(&now, -0.2, 0.7 + 0.01 * i as f32), 0.5);
    }
}

#[test]
fn c_jobs_equal_the_batch_calls_bit_for_bit() {
    let _registries = shared();
    let m = load();
    let styles = tiny_styles(m);
    let n = model_info_of(0);
    let job = new_job();
    for (count, frames) in [(1usize, 8usize), (7, 12), (64, 10), (256, 6)] {
        let serial = c_crowd(m, &styles, count);
        let parallel = c_crowd(m, &styles, count);
        let mut most = 0;
        for f in 0..frames {
            c_drive(&serial, f);
            c_drive(&parallel, f);
            // Steps, then advances by uneven engine times.
            let dt = (f % 2 == 1).then(|| [1.0 / 60.0, 0.05, 1.0 / 30.0][f % 3]);
            let want = c_serial(&serial, n, dt);
            ok(want.3);
            let workers = 1 + f % 4;
            let (got, parts) = c_job(job, &parallel, n, dt, workers, f as u64);
            most = most.max(parts);
            assert!(
                frame_bits(&got) == frame_bits(&want),
                "batch {count}, frame {f}, {workers} worker(s), {parts} parts: not the bits of the batch call"
            );
        }
        assert!(
            most >= if count >= 64 { 2 } else { 1 },
            "batch {count}: {most} parts at most"
        );
        for c in serial.into_iter().chain(parallel) {
            ok(rsmt_destroy_character(c));
        }
    }
    ok(rsmt_destroy_batch_job(job));
}

#[test]
fn job_misuse_is_an_error_that_changes_nothing() {
    let _registries = shared();
    let m = load();
    let style = builtin_style(m);
    let n = model_info_of(0);
    let chars: Vec<u64> = (0..3).map(|i| character(m, i, style)).collect();
    for &c in &chars {
        retarget(c, &moved(&c_pose(c), 0.0, 1.0), 1.0);
    }
    let job = new_job();
    let mut parts = 0u32;
    // Not prepared.
    status(rsmt_run_job_part(job, 0), S::InvalidArgument);
    let unprepared = c_finish(job, 3, n);
    status(unprepared.3, S::InvalidArgument);
    assert!(unprepared.0.iter().all(|&x| x == -7.0) && unprepared.1.iter().all(|&f| f == 99));
    // Bad arguments: nothing locked.
    let prep = |chars: &[u64], parts: *mut u32| unsafe {
        rsmt_prepare_step_job(job, chars.as_ptr(), chars.len(), n, parts)
    };
    status(prep(&chars, null_mut()), S::NullArgument);
    status(
        unsafe { rsmt_prepare_step_job(job, null(), 2, n, &mut parts) },
        S::NullArgument,
    );
    status(
        unsafe { rsmt_prepare_step_job(job, chars.as_ptr(), 3, usize::MAX, &mut parts) },
        S::InvalidArgument,
    );
    status(
        unsafe { rsmt_prepare_step_job(chars[0], chars.as_ptr(), 3, n, &mut parts) },
        S::WrongHandleKind,
    );
    status(
        unsafe { rsmt_prepare_advance_job(job, chars.as_ptr(), 3, f32::NAN, n, &mut parts) },
        S::NotFinite,
    );
    status(
        unsafe { rsmt_prepare_advance_job(job, chars.as_ptr(), 3, -1.0, n, &mut parts) },
        S::InvalidArgument,
    );
    ok(unsafe { rsmt_step(chars[0], vec![0.0; n].as_mut_ptr(), n, null_mut()) });

    // Prepared (one steady character, two starting: two parts): the characters are busy for
    // everything else; a second prepare is refused.
    ok(prep(&chars, &mut parts));
    assert_eq!(parts, 2);
    status(
        unsafe { rsmt_step(chars[1], vec![0.0; n].as_mut_ptr(), n, null_mut()) },
        S::Busy,
    );
    status(prep(&chars, &mut parts), S::InvalidArgument);
    status(rsmt_run_job_part(job, 2), S::InvalidArgument);
    ok(rsmt_run_job_part(job, 0));
    // Finish before every part ran: refused, nothing written, still prepared.
    let early = c_finish(job, 3, n);
    status(early.3, S::InvalidArgument);
    assert!(early.0.iter().all(|&x| x == -7.0) && early.2.iter().all(|&s| s == S::Panic));
    // A character destroyed while the job holds it is stepped and written.
    ok(rsmt_destroy_character(chars[2]));
    ok(rsmt_run_job_part(job, 1));
    status(rsmt_run_job_part(job, 1), S::InvalidArgument); // twice
    status(
        unsafe { rsmt_finish_job(job, null_mut(), null_mut(), null_mut()) },
        S::NullArgument,
    );
    let done = c_finish(job, 3, n);
    ok(done.3);
    assert_eq!(done.2, [S::Ok; 3]);
    assert!(done.1.iter().all(|&f| f & RSMT_FLAG_IN_TRANSITION != 0));
    assert!(done.0.iter().all(|x| x.is_finite()));
    status(rsmt_destroy_character(chars[2]), S::StaleHandle);
    // Unlocked: usable again.
    ok(unsafe { rsmt_step(chars[1], vec![0.0; n].as_mut_ptr(), n, null_mut()) });

    // Per-character failures, reported at finish as rsmt_step_batch reports them.
    let mixed = [chars[0], chars[2], chars[0], chars[1]];
    ok(prep(&mixed, &mut parts));
    for i in 0..parts {
        ok(rsmt_run_job_part(job, i));
    }
    let r = c_finish(job, 4, n);
    status(r.3, S::Partial);
    assert_eq!(r.2, [S::Ok, S::StaleHandle, S::InvalidArgument, S::Ok]);
    assert_eq!((r.1[1], r.1[2]), (0, 0));
    assert!(
        r.0[n..3 * n].iter().all(|&x| x == -7.0),
        "failed characters' floats untouched"
    );
    let want = c_serial(&[chars[0], chars[2], chars[0], chars[1]], n, None);
    assert_eq!(want.2, [S::Ok, S::StaleHandle, S::InvalidArgument, S::Ok]);
    let small = unsafe { rsmt_prepare_step_job(job, chars.as_ptr(), 2, n - 1, &mut parts) };
    ok(small);
    assert_eq!(parts, 0, "no character fits n_each");
    let r = c_finish(job, 2, n - 1);
    status(r.3, S::WrongSize);
    assert_eq!(r.2, [S::WrongSize; 2]);

    // An empty batch has no parts; destroying a prepared job releases its characters.
    ok(unsafe { rsmt_prepare_step_job(job, null(), 0, n, &mut parts) });
    assert_eq!(parts, 0);
    ok(unsafe { rsmt_finish_job(job, null_mut(), null_mut(), null_mut()) });
    ok(prep(&chars[..2], &mut parts));
    ok(rsmt_destroy_batch_job(job));
    status(rsmt_run_job_part(job, 0), S::StaleHandle);
    ok(unsafe { rsmt_step(chars[0], vec![0.0; n].as_mut_ptr(), n, null_mut()) });
    ok(rsmt_destroy_batch_job(0));
    for &c in &chars[..2] {
        ok(rsmt_destroy_character(c));
    }
}

/// A steady frame through a job allocates what `rsmt_step_batch` of a twin crowd allocates
/// (tract's own allocations inside the same runs; rsmt's own code allocates nothing there, as
/// tests/c_api/ffi.rs holds), and a frame of holding characters nothing at all. The parts run on
/// this thread, whose allocations the counter counts.
#[test]
fn a_steady_job_frame_allocates_nothing_in_rsmt() {
    let _registries = exclusive();
    let m = load();
    let style = builtin_style(m);
    let n = model_info_of(0);
    let make = || -> Vec<u64> {
        (0..70)
            .map(|i| {
                let c = character(m, i, style);
                retarget(c, &moved(&c_pose(c), 0.0, 2.0), 2.5);
                c
            })
            .collect()
    };
    let (serial, parallel) = (make(), make());
    let job = new_job();
    let mut poses = vec![0.0f32; 70 * n];
    let mut st = vec![S::Ok; 70];
    let mut parts = 0u32;
    let mut frame = |chars: &[u64], job_: bool, parts: &mut u32| -> usize {
        let a0 = alloc::allocs();
        unsafe {
            if job_ {
                ok(rsmt_prepare_step_job(
                    job,
                    chars.as_ptr(),
                    chars.len(),
                    n,
                    parts,
                ));
                for i in 0..*parts {
                    ok(rsmt_run_job_part(job, i));
                }
                ok(rsmt_finish_job(
                    job,
                    poses.as_mut_ptr(),
                    null_mut(),
                    st.as_mut_ptr(),
                ));
            } else {
                ok(rsmt_step_batch(
                    chars.as_ptr(),
                    chars.len(),
                    poses.as_mut_ptr(),
                    n,
                    null_mut(),
                    st.as_mut_ptr(),
                ));
            }
        }
        alloc::allocs() - a0
    };
    for _ in 0..3 {
        frame(&serial, false, &mut parts);
        frame(&parallel, true, &mut parts);
    }
    let (a, b) = (
        frame(&serial, false, &mut parts),
        frame(&parallel, true, &mut parts),
    );
    assert_eq!(parts, 2);
    assert_eq!(
        b, a,
        "a job frame made {b} allocations, rsmt_step_batch {a}"
    );
    // Holding characters: no network run, nothing allocated.
    let idle: Vec<u64> = (0..5).map(|i| character(m, 100 + i, style)).collect();
    frame(&idle, true, &mut parts);
    assert_eq!(
        frame(&idle, true, &mut parts),
        0,
        "a job frame of holding characters allocated"
    );
    ok(rsmt_destroy_batch_job(job));
    for c in serial.into_iter().chain(parallel).chain(idle) {
        ok(rsmt_destroy_character(c));
    }
}

/// When no character is due more than one frame, `advance_batch` steps the model frames that
/// `step_batch` gives the characters due (the header's DETERMINISM): the newest model frame of
/// each advanced character against the step of its twin, bit for bit, with holding characters,
/// re-targets mid-way and mixed styles.
#[test]
fn an_advance_of_one_frame_steps_the_bits_of_step_batch() {
    let m = model();
    let st = styles(&m);
    let fps = m.manifest().fps;
    let wrap = |v: Vec<Character>| v.into_iter().map(Some).collect::<Vec<_>>();
    let (mut stepped, mut advanced) = (wrap(crowd(&m, &st, 70)), wrap(crowd(&m, &st, 70)));
    let (mut scratch, mut clocks) = (BatchScratch::new(), ClockScratch::new());
    let (mut scratch2, mut clocks2) = (BatchScratch::new(), ClockScratch::new());
    for f in 0..12 {
        drive(&mut stepped, &st, f);
        drive(&mut advanced, &st, f);
        let (want, _) = serial_frame(&mut scratch, &mut clocks, &mut stepped, None, false);
        serial_frame(
            &mut scratch2,
            &mut clocks2,
            &mut advanced,
            Some(1.0 / fps),
            false,
        );
        let n = m.manifest().pose_floats();
        for (i, c) in advanced.iter().enumerate() {
            let got: Vec<u32> = c
                .as_ref()
                .unwrap()
                .current_pose()
                .iter()
                .map(|x| x.to_bits())
                .collect();
            let want: Vec<u32> = want[i * n..(i + 1) * n]
                .iter()
                .map(|x| x.to_bits())
                .collect();
            assert_eq!(got, want, "frame {f}, character {i}");
        }
    }
    let _ = (clocks, clocks2);
}
