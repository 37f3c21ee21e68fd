//! `rsmt info`: a model bundle's manifest in a few lines, and how long it takes to load.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rsmt::bundle::{Bundle, Manifest, OPTIONAL_GRAPHS, REQUIRED_GRAPHS};
use rsmt::model::{Model, ModelOptions, default_bundle_bytes, default_bundle_source};

use crate::motion::{read_input, show};
use crate::{CliError, InfoArgs};

/// The embedded default bundle when the build had no trained model.
pub const TINY_FIXTURE: &str = "tests/fixtures/tiny.rsmt";

/// A loaded model and where it came from.
pub struct Loaded {
    pub model: Arc<Model>,
    /// `"x.rsmt"` or `"embedded tests/fixtures/tiny.rsmt"`.
    pub source: String,
    pub bytes: usize,
    /// Parse, graph load, checks and dry run (not the file read).
    pub load_time: Duration,
    pub is_tiny_fixture: bool,
}

/// Loads a bundle file (`what` names the argument it came from), or the embedded model. A bad
/// file is a bad argument (exit code 2).
pub fn load(bundle: Option<&Path>, what: &str, options: ModelOptions) -> Result<Loaded, CliError> {
    match bundle {
        Some(path) => {
            let bytes = read_input(path, what)?;
            let t = Instant::now();
            let model = Model::from_bytes_with(&bytes, options).map_err(|e| {
                CliError::usage(format!("{}: not a usable model bundle: {e}", show(path)))
            })?;
            let load_time = t.elapsed();
            let is_tiny = is_random(model.manifest());
            Ok(Loaded {
                model: Arc::new(model),
                source: show(path),
                bytes: bytes.len(),
                load_time,
                is_tiny_fixture: is_tiny,
            })
        }
        None => {
            let bytes = default_bundle_bytes().ok_or_else(|| {
                CliError::usage(
                    "this build has no embedded model (built without models/default.rsmt and the test \
                     fixture, or with the `embed-default-model` feature off); pass --bundle X.rsmt",
                )
            })?;
            let src = default_bundle_source().unwrap_or("?");
            let t = Instant::now();
            let model = Model::from_bytes_with(bytes, options).map_err(|e| {
                CliError::fail(format!("the embedded model ({src}) does not load: {e}"))
            })?;
            let load_time = t.elapsed();
            Ok(Loaded {
                model: Arc::new(model),
                source: format!("embedded {src}"),
                bytes: bytes.len(),
                load_time,
                is_tiny_fixture: src == TINY_FIXTURE,
            })
        }
    }
}

/// Whether a manifest says its weights are random (the test fixtures).
fn is_random(m: &Manifest) -> bool {
    m.provenance.get("init").and_then(|v| v.as_str()) == Some("random")
}

/// The warning printed wherever the tiny fixture stands in for a trained model.
pub fn tiny_warning(l: &Loaded) -> Option<String> {
    if l.is_tiny_fixture && l.source.starts_with("embedded") {
        Some(format!(
            "the embedded model is the tiny random test fixture ({TINY_FIXTURE}: models/default.rsmt \
             was missing at build time), not a trained model: its motion is meaningless"
        ))
    } else if l.is_tiny_fixture {
        Some(format!(
            "{} has random weights (a test model), not a trained one: its motion is meaningless",
            l.source
        ))
    } else {
        None
    }
}

fn kb(n: usize) -> String {
    if n >= 1 << 20 {
        format!("{:.2} MB", n as f64 / 1e6)
    } else {
        format!("{:.1} kB", n as f64 / 1e3)
    }
}

/// Provenance as `key value, key value` for scalar fields, nested objects summarised.
fn provenance_line(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Object(m) if m.is_empty() => "(none)".into(),
        serde_json::Value::Object(m) => m
            .iter()
            .map(|(k, v)| match v {
                serde_json::Value::String(s) => format!("{k} {s}"),
                serde_json::Value::Object(o) if o.is_empty() => format!("{k} (none)"),
                serde_json::Value::Object(o) => format!("{k} ({} entries)", o.len()),
                serde_json::Value::Array(a) => format!("{k} ({} items)", a.len()),
                other => format!("{k} {other}"),
            })
            .collect::<Vec<_>>()
            .join(", "),
        other => other.to_string(),
    }
}

pub fn describe(l: &Loaded) -> String {
    use std::fmt::Write;
    let m = l.model.manifest();
    let b: &Bundle = l.model.bundle();
    let mut s = String::new();
    let fps = m.fps;
    let _ = writeln!(s, "model:      {} ({}, {})", m.name, l.source, kb(l.bytes));
    if let Some(w) = tiny_warning(l) {
        let _ = writeln!(s, "            NOTE: {w}");
    }
    let _ = writeln!(
        s,
        "loaded in:  {:.1} ms (parse, graph checks and dry run)",
        l.load_time.as_secs_f64() * 1e3
    );
    let _ = writeln!(
        s,
        "bundle:     format {}, {}; {}",
        b.format_version(),
        if b.verified() {
            "every tensor's SHA-256 checked at load"
        } else {
            "no digests (upgrade: python -m rsmt_train.bundle upgrade IN OUT)"
        },
        if b.rot_stats().is_some() {
            "joint rotation ranges (docs/bundle.md §5.1)"
        } else {
            "no joint rotation ranges"
        }
    );
    let compact = l.model.nets().compact();
    let _ = writeln!(
        s,
        "precision:  {} in the bundle; weights in memory {}{}",
        match m.precision {
            rsmt::bundle::Precision::F32 => "f32",
            rsmt::bundle::Precision::F16 => "f16",
        },
        l.model.options().weights,
        if compact.products > 0 {
            format!(
                " ({} products, {} as f32)",
                kb(compact.packed_bytes),
                kb(compact.f32_bytes)
            )
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        s,
        "fps:        {fps}; transitions {} to {} frames ({:.2} to {:.2} s); style clips {} to {} frames",
        m.durations.min_frames,
        m.durations.max_frames,
        m.durations.min_frames as f32 / fps,
        m.durations.max_frames as f32 / fps,
        m.style_clip.min_frames,
        m.style_clip.max_frames
    );
    let sk = &m.skeleton;
    let name = |j: u32| sk.joints.get(j as usize).map(String::as_str).unwrap_or("?");
    let _ = writeln!(
        s,
        "skeleton:   {} joints, {} predicted by position, facing {}/{}, {} model units per metre",
        m.joint_count(),
        m.pos_joint_count(),
        name(sk.facing[0]),
        name(sk.facing[1]),
        m.units.model_per_metre
    );
    let _ = writeln!(s, "joints:     {}", sk.joints.join(", "));
    let d = &m.dims;
    let _ = writeln!(
        s,
        "dims:       phase {}, latent {}, enc {}, style {}, hidden {}, tta_max {}; pose {} floats",
        d.phase,
        d.latent,
        d.enc,
        d.style,
        d.hidden,
        d.tta_max,
        m.pose_floats()
    );
    let _ = writeln!(
        s,
        "noise:      std {}, t_zero {}, t_period {}",
        m.noise.std, m.noise.t_zero, m.noise.t_period
    );
    let _ = writeln!(
        s,
        "styles:     {} ({})",
        if m.styles.is_empty() {
            "(none)".to_string()
        } else {
            m.styles.join(", ")
        },
        m.styles.len()
    );
    let starts: Vec<String> = b
        .starts()
        .map(|(n, c)| format!("{n} ({} frames, {:.2} s)", c.frames, c.frames as f32 / fps))
        .collect();
    let _ = writeln!(
        s,
        "starts:     {} ({})",
        if starts.is_empty() {
            "(none)".to_string()
        } else {
            starts.join(", ")
        },
        starts.len()
    );
    let mut graphs = Vec::new();
    let mut total = 0;
    for g in REQUIRED_GRAPHS.iter().chain(OPTIONAL_GRAPHS.iter()) {
        if let Some(bytes) = b.graph_bytes(g) {
            total += bytes.len();
            let opt = if OPTIONAL_GRAPHS.contains(g) {
                ", optional"
            } else {
                ""
            };
            graphs.push(format!("{g} {} B{opt}", bytes.len()));
        }
    }
    let _ = writeln!(
        s,
        "graphs:     {} (total {total} B = {})",
        graphs.join(", "),
        kb(total)
    );
    let _ = writeln!(
        s,
        "step plans: {}",
        if l.model.nets().step_shared.is_some() {
            "per-row, and shared-style (the style caches broadcast over characters of one style)"
        } else {
            "per-row only (this step graph cannot broadcast its style caches)"
        }
    );
    let _ = writeln!(s, "provenance: {}", provenance_line(&m.provenance));
    let _ = write!(s, "licence:    {}", m.licence);
    s
}

pub fn run(a: &InfoArgs) -> Result<(), CliError> {
    let options = ModelOptions { weights: a.weights };
    let l = load(a.bundle.as_deref(), "bundle", options)?;
    println!("{}", describe(&l));
    Ok(())
}
