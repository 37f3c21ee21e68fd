//! A crowd of 64 characters in S styles (64/S characters each, built-in styles of one T'):
//! the batched step's cost per character as the crowd's styles spread, one thread, this
//! thread's CPU time (median over the timed frames; warm-up frames excluded).
//!
//!     cargo run --profile bench --example mixed_styles -- BUNDLE.rsmt [frames]
mod common;

use std::sync::Arc;

use rsmt::character::{Character, Start};
use rsmt::model::Model;
use rsmt::style::Style;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .ok_or("usage: mixed_styles BUNDLE.rsmt [frames]")?;
    let frames: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(40);
    let model = Arc::new(Model::from_file(path)?);
    let m = model.manifest();
    let start = m.starts.first().ok_or("bundle has no start clip")?.clone();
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
        let times = common::steady_step_times(&mut chars, frames, common::thread_seconds)?;
        println!(
            "{spread:>2} styles x {:>2} characters: {:8.1} us per character-step (median)",
            batch / spread,
            times[times.len() / 2]
        );
    }
    Ok(())
}
