//! `rsmt bake`: one transition (or a chain) from a start to a target, written as BVH or glTF
//! (on the model's skeleton, or retargeted onto the user's character), with an optional
//! preview picture.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rsmt::character::{Character, Start, StepFlags};
use rsmt::features::{CONTEXT, Layout};
use rsmt::model::Model;
use rsmt::style::{Style, resample_poses, resampled_frames};
use rsmt_cli::preview::{self, FrameKind, Options, Scene};

use crate::info::{self, Loaded};
use rsmt_cli::gltf;

use crate::motion::{Clip, Move, apply_move, hip_of, read_input, show};
use crate::{BakeArgs, CliError};

/// Frames of the default transition.
const DEFAULT_FRAMES: f32 = 40.0;
/// Bakes at least this long get a progress bar (when stderr is a terminal).
const PROGRESS_MIN_FRAMES: u64 = 120;

enum PreviewKind {
    Png,
    Gif,
}

fn check_out_dir(path: &Path, option: &str) -> Result<(), CliError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            return Err(CliError::usage(format!(
                "{}: the folder {} does not exist; create it or pass another {option}",
                show(path),
                show(dir)
            )));
        }
    }
    if path.is_dir() {
        return Err(CliError::usage(format!(
            "{}: is a folder; pass a file name to {option}",
            show(path)
        )));
    }
    Ok(())
}

fn preview_kind(path: &Path) -> Result<PreviewKind, CliError> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("png") => Ok(PreviewKind::Png),
        Some("gif") => Ok(PreviewKind::Gif),
        _ => Err(CliError::usage(format!(
            "{}: the preview must be a .png (still) or .gif (animation) file; pass --preview out.png or out.gif",
            show(path)
        ))),
    }
}

/// A duration from `option`: positive and finite; clamped into the model's range with a warning.
fn check_seconds(s: f32, option: &str, lay: &Layout, quiet: bool) -> Result<(), CliError> {
    let range = format!(
        "this model takes {:.2} to {:.2} s ({} to {} frames at {} fps)",
        lay.min_frames as f32 / lay.fps,
        lay.max_frames as f32 / lay.fps,
        lay.min_frames,
        lay.max_frames,
        lay.fps
    );
    if !s.is_finite() || s <= 0.0 {
        return Err(CliError::usage(format!(
            "{option} {s}: a transition must last a positive time; {range}"
        )));
    }
    match lay.duration_frames(s) {
        Ok((l, true)) if !quiet => {
            eprintln!(
                "warning: {option} {s} is outside the trained range ({range}); clamped to {l} frames"
            );
        }
        Ok(_) => {}
        Err(e) => return Err(CliError::usage(format!("{option} {s}: {e}; {range}"))),
    }
    Ok(())
}

fn unknown(what: &str, name: &str, have: &[String], option: &str, alt: &str) -> CliError {
    let list = if have.is_empty() {
        "(none)".to_string()
    } else {
        have.join(", ")
    };
    CliError::usage(format!(
        "unknown {what} `{name}`; this model's {what}s are: {list}; pass one with {option}{alt}"
    ))
}

/// The 10 context poses (and a label for them).
fn start_context(a: &BakeArgs, l: &Loaded, lay: &Layout) -> Result<(Vec<f32>, String), CliError> {
    let n = lay.pose;
    if let Some(path) = &a.start_clip {
        let clip = Clip::read(path, &l.model, a.skin.as_deref(), "--start-clip")?;
        let lo = clip.first_end(lay, CONTEXT);
        let end = clip.check_frame(a.start_frame, lo, "--start-frame")?;
        return Ok((
            clip.window(lay, end, CONTEXT),
            format!("{} frame {end}", clip.path),
        ));
    }
    let m = l.model.manifest();
    let name = match &a.start {
        Some(s) => s.clone(),
        None => m.starts.first().cloned().ok_or_else(|| {
            CliError::usage("this model has no built-in start clip; pass --start-clip FILE.bvh")
        })?,
    };
    let (frames, poses) = l.model.bundle().start_clip(&name).ok_or_else(|| {
        unknown(
            "start",
            &name,
            &m.starts,
            "--start",
            ", or --start-clip FILE.bvh",
        )
    })?;
    if frames < CONTEXT {
        return Err(CliError::fail(format!(
            "built-in start `{name}` has {frames} frames, fewer than {CONTEXT}"
        )));
    }
    Ok((
        poses[(frames - CONTEXT) * n..frames * n].to_vec(),
        format!("start `{name}`"),
    ))
}

fn pick_style(
    a: &BakeArgs,
    l: &Loaded,
    lay: &Layout,
) -> Result<(Option<Arc<Style>>, String), CliError> {
    let model = &l.model;
    let m = model.manifest();
    if let Some(path) = &a.style_clip {
        let clip = Clip::read(path, model, a.skin.as_deref(), "--style-clip")?;
        let total = clip.frames();
        let r = a.style_frames.unwrap_or(crate::FrameRange {
            start: None,
            end: None,
        });
        let (s, e) = (r.start.unwrap_or(0), r.end.unwrap_or(total));
        if s >= total || e > total || e <= s {
            return Err(CliError::usage(format!(
                "{}: frames {s}:{e} are out of range (the file has {total} frames); pass --style-frames A:B \
                 with 0 <= A < B <= {total}",
                show(path)
            )));
        }
        let frames = resampled_frames(e - s, clip.fps(), lay.fps);
        if frames < lay.style_min_frames || frames > lay.style_max_frames {
            return Err(CliError::usage(format!(
                "{}: frames {s}:{e} give {frames} frames at the model's {} fps; a style clip needs {} to {}; \
                 pass a {} --style-frames range",
                show(path),
                lay.fps,
                lay.style_min_frames,
                lay.style_max_frames,
                if frames < lay.style_min_frames {
                    "longer"
                } else {
                    "shorter"
                }
            )));
        }
        let mut poses = vec![0.0; (e - s) * lay.pose];
        for (k, p) in poses.chunks_exact_mut(lay.pose).enumerate() {
            clip.pose(lay, s + k, p);
        }
        let style = Style::encode(model, &poses, clip.fps()).map_err(|e| {
            CliError::usage(format!(
                "{}: frames {s}:{e} cannot be encoded as a style: {e}",
                show(path)
            ))
        })?;
        return Ok((Some(style), format!("{}[{s}:{e}]", show(path))));
    }
    let name = match &a.style {
        Some(s) => s.clone(),
        None => match m.styles.first() {
            Some(s) => s.clone(),
            None => return Ok((None, "none".into())),
        },
    };
    if !m.styles.contains(&name) {
        return Err(unknown(
            "style",
            &name,
            &m.styles,
            "--style",
            ", or --style-clip FILE.bvh",
        ));
    }
    let style =
        Style::builtin(model, &name).map_err(|e| CliError::fail(format!("style `{name}`: {e}")))?;
    Ok((Some(style), name))
}

/// The first target and the pose before it.
fn first_target(
    a: &BakeArgs,
    l: &Loaded,
    lay: &Layout,
    context: &[f32],
) -> Result<(Vec<f32>, Option<Vec<f32>>, String), CliError> {
    let n = lay.pose;
    let (prev, last) = (
        &context[(CONTEXT - 2) * n..(CONTEXT - 1) * n],
        &context[(CONTEXT - 1) * n..],
    );
    if let Some(path) = &a.target_clip {
        let clip = Clip::read(path, &l.model, a.skin.as_deref(), "--target-clip")?;
        let f = clip.check_frame(a.target_frame, 0, "--target-frame")?;
        let mut t = vec![0.0; n];
        clip.pose(lay, f, &mut t);
        let before = f as f64 - clip.ratio(lay);
        let tp = (before >= -1e-6).then(|| {
            let mut p = vec![0.0; n];
            clip.pose_at(lay, before.max(0.0), &mut p);
            p
        });
        return Ok((t, tp, format!("{} frame {f}", clip.path)));
    }
    let mv = a.target_move.unwrap_or(Move::AHEAD_2M);
    let (mut t, mut tp) = (vec![0.0; n], vec![0.0; n]);
    apply_move(last, mv, last, &mut t);
    apply_move(last, mv, prev, &mut tp);
    Ok((t, Some(tp), describe_move(mv)))
}

/// "1.5 m ahead, 0.5 m left, turn 90 deg".
fn describe_move(m: Move) -> String {
    let mut parts = Vec::new();
    if m.dz != 0.0 {
        parts.push(format!(
            "{} m {}",
            m.dz.abs(),
            if m.dz > 0.0 { "ahead" } else { "back" }
        ));
    }
    if m.dx != 0.0 {
        parts.push(format!(
            "{} m {}",
            m.dx.abs(),
            if m.dx > 0.0 { "left" } else { "right" }
        ));
    }
    if m.yaw_deg != 0.0 {
        parts.push(format!(
            "turn {} deg {}",
            m.yaw_deg.abs(),
            if m.yaw_deg > 0.0 { "left" } else { "right" }
        ));
    }
    if parts.is_empty() {
        "the start's last pose".into()
    } else {
        parts.join(", ")
    }
}

struct Arrival {
    frame: usize,
    target: Vec<f32>,
    err_cm: f32,
}

fn lib_err(what: &str) -> impl Fn(rsmt::error::Error) -> CliError + '_ {
    move |e| CliError::fail(format!("{what}: {e}"))
}

/// The `--rig` character, matched to the model, and checks that the bake can be written onto
/// it: a glTF `--out` that is not the `--rig` file itself.
fn read_character(a: &BakeArgs, model: &Model) -> Result<Option<gltf::Character>, CliError> {
    let Some(rig) = &a.rig else { return Ok(None) };
    if !gltf::is_gltf(&a.out) {
        return Err(CliError::usage(format!(
            "--rig bakes onto a glTF character: pass --out FILE.glb (or .gltf), not {}",
            show(&a.out)
        )));
    }
    read_input(rig, "--rig")?;
    if let (Ok(x), Ok(y)) = (rig.canonicalize(), a.out.canonicalize()) {
        if x == y {
            return Err(CliError::usage(format!(
                "--out {} is the --rig file: the character is never overwritten; write the bake \
                 to another file",
                show(&a.out)
            )));
        }
    }
    gltf::Character::read(rig, a.skin.as_deref(), model)
        .map(Some)
        .map_err(|e| CliError::usage(format!("{} (--rig): {e}", show(rig))))
}

pub fn run(a: &BakeArgs) -> Result<(), CliError> {
    // Checks that need no model.
    check_out_dir(&a.out, "--out")?;
    let pkind = match &a.preview {
        Some(p) => {
            check_out_dir(p, "--preview")?;
            Some(preview_kind(p)?)
        }
        None => None,
    };
    if !(a.noise.is_finite() && a.noise >= 0.0) {
        return Err(CliError::usage(format!(
            "--noise {}: the noise scale must be 0 or more (0 = most likely motion, 1 = trained spread)",
            a.noise
        )));
    }
    if let Some(f) = a.fps {
        if !(f.is_finite() && f > 0.0 && f <= 1000.0) {
            return Err(CliError::usage(format!(
                "--fps {f}: the output frame rate must be between 0 and 1000"
            )));
        }
    }

    let options = rsmt::model::ModelOptions { weights: a.weights };
    let loaded = info::load(a.bundle.as_deref(), "--bundle", options)?;
    if !a.quiet {
        if let Some(w) = info::tiny_warning(&loaded) {
            eprintln!("note: {w}");
        }
    }
    let model = loaded.model.clone();
    let lay = model.layout();
    let n = lay.pose;
    let character = read_character(a, &model)?;

    let seconds = a.seconds.unwrap_or(DEFAULT_FRAMES / lay.fps);
    check_seconds(seconds, "--seconds", &lay, a.quiet)?;
    for t in &a.then {
        if let Some(s) = t.seconds {
            check_seconds(s, "--then seconds", &lay, a.quiet)?;
        }
    }
    let (context, start_label) = start_context(a, &loaded, &lay)?;
    let (style, style_label) = pick_style(a, &loaded, &lay)?;
    let (target0, target0_prev, target_label) = first_target(a, &loaded, &lay, &context)?;

    let mut ch = Character::new(model.clone(), Start::History(&context), a.seed)
        .map_err(lib_err("start"))?;
    ch.set_noise_scale(a.noise)
        .map_err(|e| CliError::usage(format!("--noise: {e}")))?;
    if let Some(s) = style {
        ch.set_style(s).map_err(lib_err("style"))?;
    }

    // Frames to generate, for the progress bar.
    let legs = 1 + a.then.len();
    let leg_seconds: Vec<f32> = std::iter::once(seconds)
        .chain(a.then.iter().map(|t| t.seconds.unwrap_or(seconds)))
        .collect();
    let leg_frames: Vec<u32> = leg_seconds
        .iter()
        .map(|&s| lay.duration_frames(s).map(|(l, _)| l).unwrap_or(1))
        .collect();
    let total: u64 = leg_frames.iter().map(|&l| l as u64).sum();
    let pb = if !a.quiet && total >= PROGRESS_MIN_FRAMES {
        let pb = ProgressBar::new(total);
        pb.set_style(
            ProgressStyle::with_template(
                "{msg} {bar:40.cyan/blue} {pos}/{len} frames ({per_sec}, eta {eta})",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        pb.set_message("baking");
        pb
    } else {
        ProgressBar::hidden()
    };

    let mut poses = context.clone();
    let mut kinds = vec![FrameKind::Context; CONTEXT];
    let mut arrivals: Vec<Arrival> = Vec::new();
    let mut out = vec![0.0f32; n];
    let t0 = Instant::now();
    for leg in 0..legs {
        let (target, target_prev) = if leg == 0 {
            (target0.clone(), target0_prev.clone())
        } else {
            let mv = a.then[leg - 1].mv;
            let m = poses.len() / n;
            let (last, prev) = (&poses[(m - 1) * n..m * n], &poses[(m - 2) * n..(m - 1) * n]);
            let (mut t, mut tp) = (vec![0.0; n], vec![0.0; n]);
            apply_move(last, mv, last, &mut t);
            apply_move(last, mv, prev, &mut tp);
            (t, Some(tp))
        };
        let what = if leg == 0 {
            "--seconds".to_string()
        } else {
            format!("--then #{leg}")
        };
        ch.set_target(&target, target_prev.as_deref(), None, leg_seconds[leg])
            .map_err(|e| CliError::usage(format!("{what}: the target is not usable: {e}")))?;
        let limit = leg_frames[leg] as usize + 2;
        let mut steps = 0;
        loop {
            let f: StepFlags = ch.step(&mut out).map_err(|e| {
                CliError::fail(format!("generating frame {}: {e}", poses.len() / n))
            })?;
            poses.extend_from_slice(&out);
            kinds.push(FrameKind::Transition);
            pb.inc(1);
            steps += 1;
            if f.contains(StepFlags::ARRIVED) {
                break;
            }
            if steps > limit || f.contains(StepFlags::HOLDING) {
                return Err(CliError::fail(format!(
                    "transition {} did not arrive after {steps} frames",
                    leg + 1
                )));
            }
        }
        let err_cm = (hip_of(&out) - hip_of(&target)).length() * 100.0;
        arrivals.push(Arrival {
            frame: poses.len() / n - 1,
            target,
            err_cm,
        });
    }
    pb.finish_and_clear();
    let bake_time = t0.elapsed();
    let frames = poses.len() / n;
    let generated = frames - CONTEXT;

    // BVH or glTF, resampled to --fps.
    let out_fps = a.fps.unwrap_or(lay.fps);
    let out_poses = if (out_fps - lay.fps).abs() > 1e-6 {
        let m = resampled_frames(frames, lay.fps, out_fps);
        resample_poses(&poses, n, lay.fps, out_fps, m)
    } else {
        poses.clone()
    };
    let out_frames = out_poses.len() / n;
    let mut onto = String::new();
    if gltf::is_gltf(&a.out) {
        let cannot = |e: gltf::GltfError| {
            CliError::fail(format!("{}: cannot write the glTF: {e}", show(&a.out)))
        };
        let asset = match &character {
            Some(c) => {
                onto = format!(
                    " onto {} skin {} ({} of {} joints driven)",
                    a.rig.as_deref().map(show).unwrap_or_default(),
                    c.rig.skin_name,
                    c.map.matched_bones(),
                    c.rig.joints.len()
                );
                c.bake(&out_poses, out_fps).map_err(cannot)?
            }
            None => gltf::native_bake(&model, &out_poses, out_fps, !a.no_mesh),
        };
        asset.write(&a.out).map_err(cannot)?;
    } else {
        let text = rsmt_cli::bvh::poses_to_bvh(&lay.skel, &out_poses, out_fps as f64)
            .map_err(|e| CliError::fail(format!("{}: cannot write the BVH: {e}", show(&a.out))))?;
        std::fs::write(&a.out, text)
            .map_err(|e| CliError::fail(format!("{}: cannot write it: {e}", show(&a.out))))?;
    }

    let errs: Vec<String> = arrivals
        .iter()
        .map(|r| format!("{:.1}", r.err_cm))
        .collect();
    let err_text = if errs.len() == 1 {
        format!("hip arrival error {} cm", errs[0])
    } else {
        format!("hip arrival errors {} cm", errs.join(", "))
    };

    // Preview.
    let mut preview_note = String::new();
    if let (Some(path), Some(kind)) = (&a.preview, pkind) {
        let m = model.manifest();
        let mut scene = Scene::from_poses(&lay.skel, &poses, &kinds, lay.fps);
        for r in &arrivals {
            scene.add_target(&lay.skel, &r.target, Some(r.frame));
        }
        let tiny = if loaded.is_tiny_fixture {
            " [random test model]"
        } else {
            ""
        };
        scene.title = format!("rsmt bake: {}{tiny}", m.name);
        scene.subtitle = format!(
            "style {style_label}; {err_text}; {frames} frames at {} fps: {CONTEXT} context + {generated} \
             generated; from {start_label} to {target_label}{}; seed {}, noise {}",
            lay.fps,
            if a.then.is_empty() {
                String::new()
            } else {
                format!(" then {} more", a.then.len())
            },
            a.seed,
            a.noise
        );
        let mut opts = match kind {
            PreviewKind::Png => Options::PNG_DEFAULT,
            PreviewKind::Gif => Options::GIF_DEFAULT,
        };
        if let Some((w, h)) = a.preview_size {
            opts.width = w;
            opts.height = h;
        }
        opts.every = a.preview_every.map(|k| k as usize);
        let bytes = match kind {
            PreviewKind::Png => preview::render_png(&scene, &opts),
            PreviewKind::Gif => {
                let pb = if !a.quiet && frames as u64 >= PROGRESS_MIN_FRAMES {
                    let pb = ProgressBar::new(frames as u64);
                    pb.set_style(
                        ProgressStyle::with_template("{msg} {bar:40.cyan/blue} {pos}/{len} frames")
                            .unwrap_or_else(|_| ProgressStyle::default_bar()),
                    );
                    pb.set_message("drawing");
                    pb
                } else {
                    ProgressBar::hidden()
                };
                let r = preview::render_gif_with_progress(&scene, &opts, &mut |done, total| {
                    pb.set_length(total as u64);
                    pb.set_position(done as u64);
                });
                pb.finish_and_clear();
                r
            }
        }
        .map_err(|e| CliError::fail(format!("{}: cannot draw the preview: {e}", show(path))))?;
        std::fs::write(path, bytes)
            .map_err(|e| CliError::fail(format!("{}: cannot write it: {e}", show(path))))?;
        preview_note = format!("; preview {}", show(path));
    }

    if !a.quiet {
        let resampled = if out_frames != frames {
            format!(" (resampled from {frames} at {} fps)", lay.fps)
        } else {
            String::new()
        };
        println!(
            "{}: {out_frames} frames at {out_fps} fps{resampled}, {CONTEXT} context + {generated} generated in {} transition{} \
             ({:.2} s), {} joints{onto}, style {style_label}; {err_text}{preview_note}",
            show(&a.out),
            legs,
            if legs == 1 { "" } else { "s" },
            bake_time.as_secs_f64(),
            lay.joints,
        );
    }
    Ok(())
}
