//! Step cost per character at several batch sizes, one thread.
//!
//!     cargo run --example step_time -- BUNDLE.rsmt [frames]
//!
//! Characters start from the bundle's first start clip and keep re-targeting to 80-frame
//! transitions, so every timed frame runs the step graph (warm-ups are excluded from the median).
use std::sync::Arc;
use std::time::Instant;

use rsmt::batch::{BatchScratch, step_batch};
use rsmt::character::{Character, Start, StepFlags};
use rsmt::model::Model;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or("usage: step_time BUNDLE.rsmt [frames]")?;
    let frames: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(60);
    let model = Arc::new(Model::from_file(path)?);
    let m = model.manifest();
    let start = m.starts.first().ok_or("bundle has no start clip")?.clone();
    let n = m.pose_floats();
    let max_s = m.durations.max_frames as f32 / m.fps;
    println!(
        "bundle {} ({}), pose {} floats, target {} s",
        m.name, path, n, max_s
    );
    for batch in [1usize, 16, 64] {
        let mut chars: Vec<Character> = (0..batch)
            .map(|i| Character::new(model.clone(), Start::Builtin(&start), i as u64))
            .collect::<Result<_, _>>()?;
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
            let t = Instant::now();
            {
                let mut refs: Vec<&mut Character> = chars.iter_mut().collect();
                step_batch(&mut scratch, &mut refs, &mut outs, n, &mut flags)?;
            }
            let dt = t.elapsed().as_secs_f64() * 1e6 / batch as f64;
            // the first frame after a target runs the 8 warm-up steps: not a steady-state step
            if f >= 2 && f % (m.durations.max_frames as usize) != 0 {
                times.push(dt);
            }
            for c in chars.iter_mut() {
                if !c.is_in_transition() {
                    retarget(c, &mut target)?;
                }
            }
        }
        times.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let med = times[times.len() / 2];
        let p90 = times[times.len() * 9 / 10];
        println!("batch {batch:>3}: {med:8.1} us per character-step (median), p90 {p90:8.1} us");
    }
    Ok(())
}
