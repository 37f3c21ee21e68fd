//! The `step` graph alone in tract (no rsmt code around it), per character, at batch 1, 16 and
//! 64, with the built-in style's key/value length T' and with T' = 1: how much of the step the
//! per-character style attention costs. Times are this thread's CPU time (median of 15 runs).
//!
//!     cargo run --profile bench --example step_graph_time -- BUNDLE.rsmt
mod common;

use rsmt::model::Model;
use rsmt::nets::Sizes;
use rsmt::style::Style;
use std::sync::Arc;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: step_graph_time BUNDLE.rsmt")?;
    let model = Arc::new(Model::from_file(&path)?);
    let name = model.manifest().styles.first().ok_or("no built-in style")?;
    let tp_style = Style::builtin(&model, name)?.style_frames();
    let step = &model.nets().step;
    for batch in [1usize, 16, 64] {
        for tp in [tp_style, 1] {
            let sizes = Sizes {
                batch,
                frames: 0,
                style_frames: tp,
            };
            let data = (0..step.inputs().len())
                .map(|i| Ok(vec![0.01f32; step.input_len(i, &sizes)?]))
                .collect::<rsmt::error::Result<Vec<_>>>()?;
            let refs: Vec<&[f32]> = data.iter().map(Vec::as_slice).collect();
            let mut st = step.spawn()?;
            st.run(&sizes, &refs)?;
            let mut t = Vec::new();
            for _ in 0..15 {
                // Inputs are written beforehand, as the batch does in steady state.
                st.prepare(&sizes)?;
                let t0 = common::thread_seconds();
                st.run_prepared()?;
                t.push((common::thread_seconds() - t0) * 1e6 / batch as f64);
            }
            t.sort_by(f64::total_cmp);
            println!(
                "batch {batch:>3}, T' {tp:>4}: {:8.1} us per character (tract run only)",
                t[t.len() / 2]
            );
        }
    }
    Ok(())
}
