//! `rsmt`: bake stylized transitions to BVH or glTF (on the model's skeleton or your own
//! character) from the command line, draw a preview, describe a model bundle.
//!
//! ```text
//! rsmt bake --out t.bvh                      # embedded model, built-in start, 2 m ahead
//! rsmt bake --out t.bvh --preview t.png      # plus a picture (or t.gif, animated)
//! rsmt bake --out t.glb --rig hero.glb       # glTF: your character with the bake added
//! rsmt bake --out t.bvh --target-move 0,3,90 --then 1,2,-45 --style neutral
//! rsmt info [X.rsmt]
//! rsmt bench --bundle X.rsmt --json out.json   # step cost, roofline, allocations
//! ```
//!
//! Errors are one line on stderr naming the file, the frame and the fix; bad arguments exit
//! with code 2, other failures with 1.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use rsmt::nets::WeightFormat;

mod bake;
mod bench;
mod info;
mod motion;

use motion::Move;

/// Counts allocations for `rsmt bench` (allocations per step); otherwise the system allocator.
#[global_allocator]
static ALLOCATOR: bench::CountingAlloc = bench::CountingAlloc;

/// A one-line error and the exit code it gives.
#[derive(Debug)]
pub struct CliError {
    pub code: u8,
    pub msg: String,
}

impl CliError {
    /// A bad argument: exit code 2.
    pub fn usage(msg: impl Into<String>) -> CliError {
        CliError {
            code: 2,
            msg: msg.into(),
        }
    }
    /// Anything else: exit code 1.
    pub fn fail(msg: impl Into<String>) -> CliError {
        CliError {
            code: 1,
            msg: msg.into(),
        }
    }
}

#[derive(Parser, Debug)]
#[command(
    name = "rsmt",
    version,
    about = "Real-time stylized motion transitions: bake transitions to BVH or glTF, preview them, inspect models",
    propagate_version = true
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Generate a transition (or a chain of them) and write it as BVH or glTF, context included.
    Bake(BakeArgs),
    /// Describe a model bundle (the embedded one without an argument).
    Info(InfoArgs),
    /// Measure the step per character at batch 1-256 on one thread, the machine's roofline and
    /// the allocations per step, as JSON (benches/onnxruntime_peer.py adds onnxruntime's).
    Bench(bench::BenchArgs),
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// The .rsmt bundle; default: the model embedded in this build.
    pub bundle: Option<PathBuf>,
    /// How the networks hold their weight matrices in memory.
    #[arg(long, value_name = "f32|f16|bf16", default_value = "f32", value_parser = parse_weights)]
    pub weights: WeightFormat,
}

#[derive(Args, Debug)]
#[command(after_help = "\
Moves are in the character's own frame, from the start's last pose: DX metres to its left, DZ \
forward, a turn of YAW_DEG degrees (positive turns left). Without a target the character goes \
2 m ahead (0,2,0). Each --then plans a further transition from where the previous one arrived.

Examples:
  rsmt bake --out t.bvh --preview t.png
  rsmt bake --out t.bvh --target-move 0.5,2.5,90 --seconds 1.5 --then 0,2,-90 --preview t.gif
  rsmt bake --out t.glb --rig hero.glb --style old
  rsmt bake --bundle m.rsmt --start-clip walk.bvh --target-clip run.glb --target-frame 40 --out t.bvh")]
pub struct BakeArgs {
    /// Output file: .bvh (the model's skeleton, cm, +Y up), or .glb or .gltf (glTF 2.0, with a
    /// .bin beside a .gltf: the model's skeleton, or the --rig character with the bake added).
    #[arg(short, long, value_name = "FILE.bvh|FILE.glb|FILE.gltf")]
    pub out: PathBuf,

    /// Your character, a skinned .glb or .gltf: the bake is retargeted onto its skin's joints
    /// (Mixamo, UE Mannequin, Unity/Godot humanoid, Bandai Namco and 100STYLE names matched)
    /// and --out is this file with one animation added. The file itself is left as it is.
    #[arg(long, value_name = "FILE.glb")]
    pub rig: Option<PathBuf>,
    /// The skin of --rig (and of glTF clips) to use, by name, when the file has several.
    #[arg(long, value_name = "NAME")]
    pub skin: Option<String>,
    /// glTF on the model's skeleton without the generated body (bones only).
    #[arg(long, conflicts_with = "rig")]
    pub no_mesh: bool,

    /// Model bundle; default: the model embedded in this build.
    #[arg(long, value_name = "X.rsmt")]
    pub bundle: Option<PathBuf>,

    /// Built-in start clip (default: the model's first).
    #[arg(long, value_name = "NAME", conflicts_with = "start_clip")]
    pub start: Option<String>,
    /// Start from a clip: a BVH on the model's skeleton, or a glTF animation of a skinned
    /// character (read through its skin as --rig is): the 10 frames ending at --start-frame.
    #[arg(long, value_name = "FILE.bvh|FILE.glb", alias = "start-bvh")]
    pub start_clip: Option<PathBuf>,
    /// Last context frame in --start-clip (0-based; default: the file's last).
    #[arg(long, value_name = "N", requires = "start_clip")]
    pub start_frame: Option<usize>,

    /// Target pose from a clip, BVH or glTF as for --start-clip (frame --target-frame, and the
    /// frame before it for the target's motion).
    #[arg(
        long,
        value_name = "FILE.bvh|FILE.glb",
        conflicts_with = "target_move",
        alias = "target-bvh"
    )]
    pub target_clip: Option<PathBuf>,
    /// Target frame in --target-clip (0-based; default: the file's last).
    #[arg(long, value_name = "N", requires = "target_clip")]
    pub target_frame: Option<usize>,
    /// Target: the start's last pose moved DX metres left, DZ forward, turned YAW_DEG degrees.
    #[arg(long, value_name = "DX,DZ,YAW_DEG", allow_hyphen_values = true, value_parser = parse_move)]
    pub target_move: Option<Move>,

    /// Transition duration in seconds (default: 40 model frames).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub seconds: Option<f32>,

    /// Built-in style (default: the model's first).
    #[arg(long, value_name = "NAME", conflicts_with = "style_clip")]
    pub style: Option<String>,
    /// Style from a clip, BVH or glTF as for --start-clip (encoded once).
    #[arg(long, value_name = "FILE.bvh|FILE.glb", alias = "style-bvh")]
    pub style_clip: Option<PathBuf>,
    /// Frames of --style-clip to use, A:B = frames A to B−1 (either end may be omitted).
    #[arg(long, value_name = "A:B", requires = "style_clip", value_parser = parse_range)]
    pub style_frames: Option<FrameRange>,

    /// Random seed of the transition noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Noise scale: 1 samples the trained distribution, 0 gives the most likely motion.
    #[arg(
        long,
        value_name = "SCALE",
        default_value_t = 1.0,
        allow_negative_numbers = true
    )]
    pub noise: f32,
    /// How the networks hold their weight matrices: f32 (the default, the reference), or f16 or
    /// bf16 (half the memory and bandwidth; joints drift under 1 cm over 40 frames).
    #[arg(long, value_name = "f32|f16|bf16", default_value = "f32", value_parser = parse_weights)]
    pub weights: WeightFormat,
    /// Frame rate of the output (resampled; default: the model's).
    #[arg(long, value_name = "FPS", allow_negative_numbers = true)]
    pub fps: Option<f32>,

    /// Chain a further transition when the previous arrives: a move from the arrived pose, and
    /// optionally its duration. Repeatable.
    #[arg(long, value_name = "DX,DZ,YAW_DEG[,S]", allow_hyphen_values = true, value_parser = parse_then)]
    pub then: Vec<Then>,

    /// Also draw a preview: .png (side and top views) or .gif (animated).
    #[arg(long, value_name = "FILE.png|FILE.gif")]
    pub preview: Option<PathBuf>,
    /// Preview size in pixels (default 1200x760 for PNG, 900x570 for GIF).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    pub preview_size: Option<(u32, u32)>,
    /// Draw every k-th generated frame in the PNG (default: about 8 poses).
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u32).range(1..))]
    pub preview_every: Option<u32>,

    /// Print nothing but errors.
    #[arg(short, long)]
    pub quiet: bool,
}

/// One `--then`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Then {
    pub mv: Move,
    pub seconds: Option<f32>,
}

/// `--style-frames A:B`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRange {
    pub start: Option<usize>,
    pub end: Option<usize>,
}

fn numbers(s: &str, what: &str) -> Result<Vec<f32>, String> {
    s.split(',')
        .map(|t| {
            let t = t.trim();
            t.parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("`{t}` is not a number; expected {what}"))
        })
        .collect()
}

fn parse_move(s: &str) -> Result<Move, String> {
    let what = "DX,DZ,YAW_DEG (metres left, metres forward, degrees), e.g. 0,2,90";
    match numbers(s, what)?.as_slice() {
        &[dx, dz, yaw_deg] => Ok(Move { dx, dz, yaw_deg }),
        v => Err(format!("{} numbers given; expected three, {what}", v.len())),
    }
}

fn parse_then(s: &str) -> Result<Then, String> {
    let what = "DX,DZ,YAW_DEG or DX,DZ,YAW_DEG,SECONDS, e.g. 0,2,90,1.5";
    match numbers(s, what)?.as_slice() {
        &[dx, dz, yaw_deg] => Ok(Then {
            mv: Move { dx, dz, yaw_deg },
            seconds: None,
        }),
        &[dx, dz, yaw_deg, sec] => Ok(Then {
            mv: Move { dx, dz, yaw_deg },
            seconds: Some(sec),
        }),
        v => Err(format!("{} numbers given; expected {what}", v.len())),
    }
}

fn parse_range(s: &str) -> Result<FrameRange, String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| "expected A:B (frames A to B-1), e.g. 0:120".to_string())?;
    let num = |t: &str| -> Result<Option<usize>, String> {
        let t = t.trim();
        if t.is_empty() {
            Ok(None)
        } else {
            t.parse::<usize>()
                .map(Some)
                .map_err(|_| format!("`{t}` is not a frame number; expected A:B, e.g. 0:120"))
        }
    };
    let r = FrameRange {
        start: num(a)?,
        end: num(b)?,
    };
    if let (Some(a), Some(b)) = (r.start, r.end) {
        if b <= a {
            return Err(format!("{a}:{b} is empty; B must be greater than A"));
        }
    }
    Ok(r)
}

pub fn parse_weights(s: &str) -> Result<WeightFormat, String> {
    WeightFormat::from_name(s).ok_or_else(|| format!("`{s}`: expected f32, f16 or bf16"))
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| "expected WIDTHxHEIGHT in pixels, e.g. 1200x760".to_string())?;
    let p = |t: &str| {
        t.trim()
            .parse::<u32>()
            .map_err(|_| format!("`{t}` is not a pixel count; expected e.g. 1200x760"))
    };
    let (w, h) = (p(w)?, p(h)?);
    let (lo, hi) = (rsmt_cli::preview::MIN_SIZE, rsmt_cli::preview::MAX_SIZE);
    if !(lo..=hi).contains(&w) || !(lo..=hi).contains(&h) {
        return Err(format!(
            "{w}x{h} is out of range: each side {lo} to {hi} pixels"
        ));
    }
    Ok((w, h))
}

/// Clap's multi-line message as one line: the error and its details, a tip if any, and the
/// help command of the subcommand it is about.
fn clap_one_line(e: &clap::Error) -> String {
    let rendered = e.render().to_string();
    let mut parts: Vec<String> = Vec::new();
    let sub = std::env::args()
        .nth(1)
        .filter(|a| a == "bake" || a == "info" || a == "bench");
    let mut help = sub.map_or_else(|| "rsmt --help".to_string(), |s| format!("rsmt {s} --help"));
    for l in rendered.lines().map(str::trim).filter(|l| !l.is_empty()) {
        if let Some(u) = l.strip_prefix("Usage: ") {
            let words: Vec<&str> = u
                .split_whitespace()
                .take_while(|w| !w.starts_with(['[', '<', '-']))
                .collect();
            if !words.is_empty() {
                help = format!("{} --help", words.join(" "));
            }
            break;
        }
        if l.starts_with("For more information") {
            break;
        }
        let l = l.strip_prefix("error: ").unwrap_or(l);
        match parts.last_mut() {
            Some(last) if last.ends_with(':') => {
                last.push(' ');
                last.push_str(l);
            }
            _ => parts.push(l.to_string()),
        }
    }
    if parts.is_empty() {
        parts.push("bad arguments".into());
    }
    format!("{}; see `{help}`", parts.join("; "))
}

fn one_line(s: &str) -> String {
    s.split(['\n', '\r'])
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind::*;
            match e.kind() {
                DisplayHelp | DisplayVersion | DisplayHelpOnMissingArgumentOrSubcommand => e.exit(),
                _ => {
                    eprintln!("error: {}", one_line(&clap_one_line(&e)));
                    return ExitCode::from(2);
                }
            }
        }
    };
    let r = match cli.cmd {
        Cmd::Bake(a) => bake::run(&a),
        Cmd::Info(a) => info::run(&a),
        Cmd::Bench(a) => bench::run(&a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e.msg));
            ExitCode::from(e.code)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_moves_and_ranges() {
        assert_eq!(
            parse_move("0.5,-2,90").unwrap(),
            Move {
                dx: 0.5,
                dz: -2.0,
                yaw_deg: 90.0
            }
        );
        assert!(parse_move("1,2").is_err());
        assert!(parse_move("1,x,2").is_err());
        assert_eq!(parse_then("0,2,0,1.5").unwrap().seconds, Some(1.5));
        assert_eq!(
            parse_range("10:").unwrap(),
            FrameRange {
                start: Some(10),
                end: None
            }
        );
        assert!(parse_range("5:5").is_err());
        assert_eq!(parse_size("640x480").unwrap(), (640, 480));
        assert!(parse_size("10x10").is_err());
    }

    #[test]
    fn clap_definitions_are_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }
}
