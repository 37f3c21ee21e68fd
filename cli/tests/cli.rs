//! The `rsmt` binary end to end on the tiny fixture bundle: bakes parsed back with bvh.rs,
//! previews decoded, `info`, and one-line errors with exit code 2 for bad arguments.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rsmt_cli::bvh::Bvh;

const BIN: &str = env!("CARGO_BIN_EXE_rsmt");
const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/tiny.rsmt");

/// A fresh folder for one test.
fn dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(args: &[&str], cwd: &Path) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("runs the rsmt binary")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A bake on the fixture; panics with its stderr when it fails.
fn bake(cwd: &Path, args: &[&str]) -> Output {
    let mut all = vec!["bake", "--bundle", FIXTURE];
    all.extend_from_slice(args);
    let o = run(&all, cwd);
    assert!(
        o.status.success(),
        "rsmt {all:?} failed: {}",
        text(&o.stderr)
    );
    o
}

fn check_bvh(path: &Path, frames: usize) -> Bvh {
    let b = Bvh::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(b.num_frames, frames, "{}", path.display());
    assert_eq!(b.num_joints(), 23);
    assert_eq!(b.names[0], "Hips");
    assert!(b.rotations.iter().all(|q| q.is_finite()));
    assert!(b.positions.iter().all(|p| p.is_finite()));
    // the hips stay at a plausible height (cm) and the file has a frame rate
    assert!(b.root_positions().iter().all(|p| p.y.abs() < 1000.0));
    assert!(b.fps() > 0.0);
    b
}

#[test]
fn bake_writes_a_bvh_and_a_one_line_summary() {
    let d = dir("bake");
    let o = bake(&d, &["--out", "t.bvh"]);
    let out = text(&o.stdout);
    assert_eq!(out.lines().count(), 1, "one-line summary, got {out:?}");
    assert!(
        out.contains("50 frames") && out.contains("arrival error") && out.contains(" cm"),
        "{out}"
    );
    // the fixture bundle says it is a random test model
    assert!(text(&o.stderr).contains("random"), "{}", text(&o.stderr));
    let b = check_bvh(&d.join("t.bvh"), 50);
    assert!((b.fps() - 30.0).abs() < 1e-3);
}

#[test]
fn bake_chains_resamples_and_reads_its_own_bvh() {
    let d = dir("chain");
    bake(
        &d,
        &[
            "--out",
            "a.bvh",
            "--target-move",
            "-0.5,2,90",
            "--seconds",
            "1",
            "--then",
            "0,1.5,-45,0.5",
            "--then",
            "1,1,0",
            "--seed",
            "7",
            "--noise",
            "0",
        ],
    );
    // 10 context + 30 + 15 + 30
    check_bvh(&d.join("a.bvh"), 85);
    bake(&d, &["--out", "b.bvh", "--fps", "60"]);
    // 50 frames at 30 fps span 49/30 s: 99 frames at 60 fps
    let b = check_bvh(&d.join("b.bvh"), 99);
    assert!((b.fps() - 60.0).abs() < 1e-2);
    // the baked file as start, target and style
    bake(
        &d,
        &[
            "--out",
            "c.bvh",
            "--start-bvh",
            "a.bvh",
            "--start-frame",
            "20",
            "--target-bvh",
            "a.bvh",
            "--target-frame",
            "60",
            "--style-bvh",
            "a.bvh",
            "--style-frames",
            "0:40",
            "--seconds",
            "0.5",
        ],
    );
    check_bvh(&d.join("c.bvh"), 25);
    // a 60 fps start is resampled to the model's 30 fps
    bake(
        &d,
        &[
            "--out",
            "e.bvh",
            "--start-bvh",
            "b.bvh",
            "--start-frame",
            "30",
        ],
    );
    check_bvh(&d.join("e.bvh"), 50);
}

#[test]
fn bake_is_deterministic_for_a_seed() {
    let d = dir("seed");
    bake(&d, &["--out", "a.bvh", "--seed", "3"]);
    bake(&d, &["--out", "b.bvh", "--seed", "3"]);
    bake(&d, &["--out", "c.bvh", "--seed", "4"]);
    let r = |f: &str| std::fs::read(d.join(f)).unwrap();
    assert_eq!(r("a.bvh"), r("b.bvh"));
    assert_ne!(r("a.bvh"), r("c.bvh"));
}

#[test]
fn png_preview_has_the_size_and_is_not_blank() {
    let d = dir("png");
    let o = bake(&d, &["--out", "t.bvh", "--preview", "t.png"]);
    assert!(text(&o.stdout).contains("t.png"));
    let pm = tiny_skia::Pixmap::load_png(d.join("t.png")).unwrap();
    assert_eq!((pm.width(), pm.height()), (1200, 760));
    let mut colours = HashSet::new();
    let mut ink = 0usize;
    for p in pm.pixels() {
        assert_eq!(p.alpha(), 255, "opaque");
        colours.insert((p.red(), p.green(), p.blue()));
        if (p.red(), p.green(), p.blue()) != (255, 255, 255) {
            ink += 1;
        }
    }
    assert!(colours.len() >= 20, "only {} colours", colours.len());
    let frac = ink as f64 / (pm.width() * pm.height()) as f64;
    assert!(
        frac > 0.02 && frac < 0.6,
        "{:.3} of the pixels are drawn",
        frac
    );
    // the grey context, a generated (purple to green) and the red target are all there
    let has = |f: &dyn Fn(u8, u8, u8) -> bool| colours.iter().any(|&(r, g, b)| f(r, g, b));
    assert!(has(&|r, g, b| r > 200 && g < 90 && b < 90), "red target");
    assert!(
        has(&|r, g, b| g > 150 && r < 140 && b < 140),
        "green late frames"
    );
    assert!(
        has(&|r, g, b| r == g && g == b && (120..170).contains(&r)),
        "grey context"
    );

    bake(
        &d,
        &[
            "--out",
            "t.bvh",
            "--preview",
            "s.png",
            "--preview-size",
            "640x400",
            "--preview-every",
            "1",
        ],
    );
    let pm = tiny_skia::Pixmap::load_png(d.join("s.png")).unwrap();
    assert_eq!((pm.width(), pm.height()), (640, 400));
}

#[test]
fn gif_preview_animates_every_frame() {
    let d = dir("gif");
    bake(&d, &["--out", "t.bvh", "--preview", "t.gif"]);
    let f = std::fs::File::open(d.join("t.gif")).unwrap();
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(f).unwrap();
    assert_eq!((dec.width(), dec.height()), (900, 570));
    let mut frames = 0;
    let mut colours = HashSet::new();
    while let Some(fr) = dec.read_next_frame().unwrap() {
        if frames == 0 {
            for px in fr.buffer.chunks_exact(4) {
                colours.insert((px[0], px[1], px[2]));
            }
        }
        frames += 1;
    }
    assert_eq!(frames, 50);
    assert!(colours.len() >= 10, "{} colours", colours.len());
}

#[test]
fn info_describes_the_bundle() {
    let d = dir("info");
    let o = run(&["info", FIXTURE], &d);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    for want in [
        "tiny-random",
        "23 joints",
        "LeftKnee",
        "styles:     neutral",
        "walk",
        "fps:        30",
        "graphs:",
        "step ",
        "licence:",
        "loaded in:",
        "random",
        "step plans: per-row, and shared-style",
        "bundle:     format 2, every tensor's SHA-256 checked at load; joint rotation ranges",
    ] {
        assert!(out.contains(want), "`{want}` missing from:\n{out}");
    }
    assert!(out.contains("weights in memory f32\n"), "{out}");
    let o = run(&["info", "--weights", "bf16", FIXTURE], &d);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(out.contains("weights in memory bf16 ("), "{out}");
    bad(
        &d,
        &["info", "--weights", "f8", FIXTURE],
        &["f8", "f32, f16 or bf16"],
    );
    // the embedded model (the fixture, or a trained default when one was built in)
    let o = run(&["info"], &d);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(out.contains("embedded") && out.contains("styles:"), "{out}");
    if out.contains("tests/fixtures/tiny.rsmt") {
        assert!(out.contains("tiny random test fixture"), "{out}");
    }
}

/// The error of a run that must fail with a one-line message and code 2.
fn bad(cwd: &Path, args: &[&str], needles: &[&str]) {
    let o = run(args, cwd);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "rsmt {args:?}: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.starts_with("note: ")).collect();
    assert_eq!(
        lines.len(),
        1,
        "rsmt {args:?}: one line expected, got {err:?}"
    );
    assert!(lines[0].starts_with("error: "), "{err}");
    for n in needles {
        assert!(
            lines[0].contains(n),
            "rsmt {args:?}: `{n}` missing from {err:?}"
        );
    }
}

#[test]
fn bad_arguments_give_one_line_and_exit_code_2() {
    let d = dir("errors");
    bake(&d, &["--out", "t.bvh"]); // 50 frames to use as input
    let b = ["bake", "--bundle", FIXTURE, "--out", "o.bvh"];
    let with = |extra: &[&'static str]| -> Vec<&'static str> {
        b.iter().copied().chain(extra.iter().copied()).collect()
    };
    bad(
        &d,
        &with(&["--start-clip", "missing.bvh"]),
        &["missing.bvh", "no such file", "--start-clip"],
    );
    bad(
        &d,
        &with(&["--start-bvh", "t.bvh", "--start-frame", "900"]),
        &[
            "t.bvh: frame 900 is out of range (the file has 50 frames); pass --start-frame between 9 and 49",
        ],
    );
    bad(
        &d,
        &with(&["--start-bvh", "t.bvh", "--start-frame", "3"]),
        &["frame 3", "between 9 and 49"],
    );
    bad(
        &d,
        &with(&["--target-bvh", "t.bvh", "--target-frame", "50"]),
        &["frame 50", "--target-frame between 0 and 49"],
    );
    bad(
        &d,
        &with(&["--style", "sneaky"]),
        &["unknown style `sneaky`", "neutral", "--style"],
    );
    bad(
        &d,
        &with(&["--start", "run"]),
        &["unknown start `run`", "walk"],
    );
    bad(
        &d,
        &with(&["--seconds", "-1"]),
        &["--seconds -1", "positive", "0.33 to 2.67 s"],
    );
    bad(&d, &with(&["--seconds", "0"]), &["--seconds 0", "positive"]);
    bad(&d, &with(&["--then", "0,1,0,-2"]), &["-2", "positive"]);
    bad(&d, &with(&["--seconds", "soon"]), &["soon", "--seconds"]);
    bad(
        &d,
        &with(&["--target-move", "1,2"]),
        &["--target-move", "three"],
    );
    bad(
        &d,
        &with(&["--style-bvh", "t.bvh", "--style-frames", "0:4"]),
        &["t.bvh", "0:4", "--style-frames"],
    );
    bad(
        &d,
        &with(&["--style-bvh", "t.bvh", "--style-frames", "10:80"]),
        &["out of range", "50 frames"],
    );
    bad(&d, &with(&["--noise", "-0.5"]), &["--noise"]);
    bad(
        &d,
        &with(&["--preview", "t.jpg"]),
        &["t.jpg", ".png", ".gif"],
    );
    bad(&d, &with(&["--start-bvh", FIXTURE]), &["tiny.rsmt", "BVH"]);
    bad(
        &d,
        &["bake", "--bundle", "nothing.rsmt", "--out", "o.bvh"],
        &["nothing.rsmt", "no such file"],
    );
    bad(
        &d,
        &["bake", "--bundle", "t.bvh", "--out", "o.bvh"],
        &["t.bvh", "bundle"],
    );
    bad(
        &d,
        &["bake", "--bundle", FIXTURE, "--out", "no/such/dir/o.bvh"],
        &["no/such/dir", "does not exist"],
    );
    bad(&d, &["bake", "--bundle", FIXTURE], &["--out"]);
    bad(
        &d,
        &["bake", "--out", "o.bvh", "--start-frame", "3"],
        &["--start-clip"],
    );
    bad(
        &d,
        &["bake", "--out", "o.bvh", "--frobnicate"],
        &["--frobnicate", "rsmt bake --help"],
    );
    bad(
        &d,
        &["info", "nothing.rsmt"],
        &["nothing.rsmt", "no such file"],
    );
    assert!(!d.join("o.bvh").exists(), "no output on bad arguments");
}
