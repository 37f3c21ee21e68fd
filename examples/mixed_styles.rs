//! A crowd of 64 characters in S styles (64/S characters each, built-in styles of one T'):
//! the batched step's cost per character as the crowd's styles spread, one thread, this
//! thread's CPU time (median over the timed frames; warm-up frames excluded).
//!
//!     cargo run --profile bench --example mixed_styles -- BUNDLE.rsmt [frames]
use std::sync::Arc;

use rsmt::batch::{BatchScratch, step_batch};
use rsmt::character::{Character, Start, StepFlags};
use rsmt::model::Model;
use rsmt::style::Style;

fn thread_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .ok_or("usage: mixed_styles BUNDLE.rsmt [frames]")?;
    let frames: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(40);
    let model = Arc::new(Model::from_file(path)?);
    let m = model.manifest();
    let start = m.starts.first().ok_or("bundle has no start clip")?.clone();
    let n = m.pose_floats();
    let max_s = m.durations.max_frames as f32 / m.fps;
    // Built-in styles of the first style's T' (a batch group has one T').
    let mut styles: Vec<Arc<Style>> = Vec::new();
    for name in &m.styles {
        let s = Style::builtin(&model, name)?;
        if styles
            .first()
            .is_none_or(|f| f.style_frames() == s.style_frames())
        {
            styles.push(s);
        }
    }
    let batch = 64;
    println!(
        "bundle {}, {batch} characters, {} built-in styles of T' {}",
        m.name,
        styles.len(),
        styles[0].style_frames()
    );
    for spread in [1usize, 2, 4, 8, 16] {
        if spread > styles.len() {
            break;
        }
        let mut chars: Vec<Character> = (0..batch)
            .map(|i| {
                let mut c = Character::new(model.clone(), Start::Builtin(&start), i as u64)?;
                c.set_style(styles[i % spread].clone())?;
                Ok(c)
            })
            .collect::<Result<_, rsmt::error::Error>>()?;
        let mut target = vec![0f32; n];
        let retarget =
            |c: &mut Character, target: &mut Vec<f32>| -> Result<(), rsmt::error::Error> {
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
            let t = thread_seconds();
            {
                let mut refs: Vec<&mut Character> = chars.iter_mut().collect();
                step_batch(&mut scratch, &mut refs, &mut outs, n, &mut flags)?;
            }
            let dt = (thread_seconds() - t) * 1e6 / batch as f64;
            // The first frame after a target runs the 8 warm-up steps: not a steady step.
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
        println!(
            "{spread:>2} styles x {:>2} characters: {:8.1} us per character-step (median)",
            batch / spread,
            times[times.len() / 2]
        );
    }
    Ok(())
}
