//! Where the shared-style step plan starts to pay for a group of characters that share one
//! style: both plans of the `step` graph alone at batch 1 to 16 (the first built-in style's
//! caches), for f32 and f16 weights. Medians of 25 runs, this thread's CPU time, over three
//! interleaved rounds (the median of the rounds). `batch.rs` picks the plan from this.
//!
//!     cargo run --profile bench --example plan_crossover -- BUNDLE.rsmt
mod common;

use rsmt::model::{Model, ModelOptions};
use rsmt::nets::{Graph, WeightFormat};
use rsmt::style::Style;
use std::sync::Arc;

/// Median µs of `runs` runs of `graph` at `batch` rows, every row on `style`'s caches.
fn time(graph: &Graph, style: &Style, batch: usize, runs: usize) -> rsmt::error::Result<f64> {
    let (mut st, sizes) = common::step_state(graph, style, batch)?;
    let mut t = Vec::with_capacity(runs);
    for _ in 0..runs {
        st.prepare(&sizes)?;
        let t0 = common::thread_seconds();
        st.run_prepared()?;
        t.push((common::thread_seconds() - t0) * 1e6);
    }
    t.sort_by(f64::total_cmp);
    Ok(t[runs / 2])
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: plan_crossover BUNDLE.rsmt")?;
    let batches: Vec<usize> = (1..=16).collect();
    for weights in [WeightFormat::F32, WeightFormat::F16] {
        let model = Arc::new(Model::from_file_with(&path, ModelOptions { weights })?);
        let name = model.manifest().styles.first().ok_or("no built-in style")?;
        let style = Style::builtin(&model, name)?;
        let nets = model.nets();
        let shared = nets.step_shared.as_ref().ok_or("no shared-style plan")?;
        // [batch][plan] → the medians of each round
        let mut rounds = vec![[Vec::new(), Vec::new()]; batches.len()];
        for _ in 0..3 {
            for (i, &b) in batches.iter().enumerate() {
                rounds[i][0].push(time(&nets.step, &style, b, 25)?);
                rounds[i][1].push(time(shared, &style, b, 25)?);
            }
        }
        println!("{weights} weights: µs per run (per-row plan, shared-style plan)");
        for (i, &b) in batches.iter().enumerate() {
            let med = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            let (p, s) = (med(&mut rounds[i][0]), med(&mut rounds[i][1]));
            println!(
                "  batch {b:>2}: {p:8.0} {s:8.0}  {}",
                if p < s { "per-row" } else { "shared" }
            );
        }
    }
    Ok(())
}
