//! What the timing examples share: a per-thread CPU clock and a steady re-targeting crowd.
#![allow(dead_code)] // each example uses part of it

use rsmt::batch::{BatchScratch, step_batch};
use rsmt::character::{Character, StepFlags};
use rsmt::error::Result;
use rsmt::nets::{Graph, GraphState, Sizes};
use rsmt::style::Style;

/// This thread's CPU time in seconds.
pub fn thread_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Steps `chars` (one model, each with a style) in batches for `frames` timed frames, each
/// re-targeted 2 m ahead over the longest transition whenever it arrives, so every timed
/// frame runs the step graph. Returns the µs per character-step of each steady frame, sorted
/// (the first two frames and those that run warm-ups are left out); `clock` is in seconds.
pub fn steady_step_times(
    chars: &mut [Character],
    frames: usize,
    clock: impl Fn() -> f64,
) -> Result<Vec<f64>> {
    let batch = chars.len();
    let model = chars[0].model().clone();
    let m = model.manifest();
    let n = m.pose_floats();
    let max_s = m.durations.max_frames as f32 / m.fps;
    let mut target = vec![0f32; n];
    let retarget = |c: &mut Character, target: &mut Vec<f32>| -> Result<()> {
        target.copy_from_slice(c.current_pose());
        target[2] += 2.0;
        c.set_target(target, None, None, max_s).map(|_| ())
    };
    for c in chars.iter_mut() {
        retarget(c, &mut target)?;
    }
    let mut scratch = BatchScratch::new();
    let mut outs = vec![0f32; n * batch];
    let mut flags = vec![StepFlags(0); batch];
    let mut times = Vec::with_capacity(frames);
    for f in 0..frames + 2 {
        let t = clock();
        {
            let mut refs: Vec<&mut Character> = chars.iter_mut().collect();
            step_batch(&mut scratch, &mut refs, &mut outs, n, &mut flags)?;
        }
        let dt = (clock() - t) * 1e6 / batch as f64;
        // The first frame after a target runs the 8 warm-up steps: not a steady-state step.
        if f >= 2 && f % (m.durations.max_frames as usize) != 0 {
            times.push(dt);
        }
        for c in chars.iter_mut() {
            if !c.is_in_transition() {
                retarget(c, &mut target)?;
            }
        }
    }
    times.sort_by(f64::total_cmp);
    Ok(times)
}

/// A state of the `step` graph `graph` prepared for `batch` rows: every input 0.01 but the
/// style caches, which are `style`'s (once, or once per row, as the plan takes them); run
/// once.
pub fn step_state(graph: &Graph, style: &Style, batch: usize) -> Result<(GraphState, Sizes)> {
    let sizes = Sizes {
        batch,
        frames: 0,
        style_frames: style.style_frames(),
    };
    let mut st = graph.spawn()?;
    st.prepare(&sizes)?;
    for i in 0..graph.inputs().len() {
        st.with_input_mut(i, |x| x.fill(0.01))?;
    }
    for (k, c) in style.caches().iter().enumerate() {
        st.with_input_mut(rsmt::nets::io::step::FILM_FIRST + k, |x| {
            for row in x.chunks_mut(c.len()) {
                row.copy_from_slice(c);
            }
        })?;
    }
    st.run_prepared()?;
    Ok((st, sizes))
}
