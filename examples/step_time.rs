//! Step cost per character at several batch sizes, one thread.
//!
//!     cargo run --example step_time -- BUNDLE.rsmt [frames]
//!
//! Characters start from the bundle's first start clip and keep re-targeting to 80-frame
//! transitions, so every timed frame runs the step graph (warm-ups are excluded from the median).
mod common;

use std::sync::Arc;
use std::time::Instant;

use rsmt::character::{Character, Start};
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
    let t0 = Instant::now();
    for batch in [1usize, 16, 64] {
        let mut chars: Vec<Character> = (0..batch)
            .map(|i| Character::new(model.clone(), Start::Builtin(&start), i as u64))
            .collect::<Result<_, _>>()?;
        let times = common::steady_step_times(&mut chars, frames, || t0.elapsed().as_secs_f64())?;
        let med = times[times.len() / 2];
        let p90 = times[times.len() * 9 / 10];
        println!("batch {batch:>3}: {med:8.1} us per character-step (median), p90 {p90:8.1} us");
    }
    Ok(())
}
