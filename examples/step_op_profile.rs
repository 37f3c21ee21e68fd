//! Where the `step` graph's time goes in tract, by op kind and by node: the graph alone (no
//! rsmt code around it) with the first built-in style's caches (at batch 1 for the shared-style
//! plan, on every row for `--per-row`) and the other inputs at 0.01; this thread's CPU time
//! summed over 20 runs after a warm-up.
//!
//!     cargo run --profile bench --example step_op_profile -- BUNDLE.rsmt [BATCH] [--per-row]
//!         [--weights f32|f16|bf16]
mod common;

use rsmt::model::{Model, ModelOptions};
use rsmt::nets::WeightFormat;
use rsmt::style::Style;
use std::collections::HashMap;
use std::sync::Arc;

fn minor_faults() -> i64 {
    // SAFETY: `ru` is a valid, writable rusage.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut ru) };
    ru.ru_minflt
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .first()
        .ok_or("usage: step_op_profile BUNDLE.rsmt [BATCH] [--per-row]")?;
    let batch: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(64);
    let per_row = args.iter().any(|a| a == "--per-row");
    let weights = match args.iter().position(|a| a == "--weights") {
        Some(i) => args
            .get(i + 1)
            .and_then(|s| WeightFormat::from_name(s))
            .ok_or("--weights takes f32, f16 or bf16")?,
        None => WeightFormat::F32,
    };
    let model = Arc::new(Model::from_file_with(path, ModelOptions { weights })?);
    let name = model.manifest().styles.first().ok_or("no built-in style")?;
    let style = Style::builtin(&model, name)?;
    let tp = style.style_frames();
    let nets = model.nets();
    let step = match (&nets.step_shared, per_row) {
        (Some(g), false) => g,
        _ => &nets.step,
    };
    let (mut st, sizes) = common::step_state(step, &style, batch)?;
    let runs = 20;
    let mut by_op: HashMap<String, (f64, usize)> = HashMap::new();
    let mut by_node: HashMap<String, (String, f64)> = HashMap::new();
    let mut total = 0.0;
    let faults0 = minor_faults();
    for _ in 0..runs {
        st.prepare(&sizes)?;
        let t0 = common::thread_seconds();
        st.run_prepared_profiled(common::thread_seconds, |op, node, shape, s| {
            let e = by_op.entry(op.to_string()).or_default();
            e.0 += s;
            e.1 += 1;
            by_node
                .entry(node.to_string())
                .or_insert_with(|| (format!("{op} {shape:?}"), 0.0))
                .1 += s;
        })?;
        total += common::thread_seconds() - t0;
    }
    let faults = (minor_faults() - faults0) / runs as i64;
    let us = |s: f64| s * 1e6 / runs as f64;
    println!(
        "{} plan, batch {batch}, T' {tp}: {:.0} us per run, {:.1} us per character",
        if std::ptr::eq(step, &nets.step) {
            "per-row"
        } else {
            "shared-style"
        },
        us(total),
        us(total) / batch as f64
    );
    println!("{faults} minor page faults per run");
    let mut ops: Vec<_> = by_op.into_iter().collect();
    ops.sort_by(|a, b| b.1.0.total_cmp(&a.1.0));
    println!("{:>10} {:>6} {:>6}  op", "us/run", "share", "nodes");
    for (op, (s, n)) in &ops {
        println!(
            "{:10.1} {:5.1}% {:6}  {op}",
            us(*s),
            100.0 * s / total,
            n / runs
        );
    }
    let mut nodes: Vec<_> = by_node.into_iter().collect();
    nodes.sort_by(|a, b| b.1.1.total_cmp(&a.1.1));
    println!("\nslowest nodes:");
    for (node, (op, s)) in nodes.iter().take(
        std::env::var("RSMT_PROFILE_NODES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(40),
    ) {
        println!(
            "{:10.1} {:5.1}%  {op:<28} {node}",
            us(*s),
            100.0 * s / total
        );
    }
    Ok(())
}
