//! Reader for the `.rsmt` bundle, formats 2 and 1 (docs/bundle.md is the contract).
//!
//! [`Bundle::from_bytes`] parses and validates everything the format states that can be checked
//! without running the networks; `nets::Nets` then checks each ONNX graph against the manifest
//! and dry-runs it. The bundle owns copies of all data, so the input bytes can be dropped.
//! Format 2 adds a SHA-256 per tensor (`rsmt.digests`, all checked before anything else is read),
//! optional joint rotation ranges ([`RotStats`]) and f16 style caches (widened to f32 here).
//! Tensor data in a safetensors file may be unaligned: f32 values are copied out with
//! `f32::from_le_bytes`. No input makes this module panic; every failure is a typed [`Error`].

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;

use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::error::{Error, Result};

/// The newest bundle format this build reads (`rsmt.format`), the one the trainer writes.
pub const FORMAT_VERSION: u32 = 2;
/// The oldest bundle format this build still reads: format 1 has no digests, no rotation
/// ranges and F32 style caches only.
pub const MIN_FORMAT_VERSION: u32 = 1;
/// How far from 1 the norm of a `stats.rot_mean` quaternion may be.
pub const ROT_UNIT_TOLERANCE: f32 = 1e-3;

/// The eight outputs of the `style` graph, in this canonical order: a built-in style stores one
/// tensor per name (`style.<name>.<output>`) and the `step` graph takes the same names as inputs.
pub const STYLE_OUTPUTS: [&str; 8] = [
    "film1_gamma",
    "film1_beta",
    "film1_keys",
    "film1_values",
    "film2_gamma",
    "film2_beta",
    "film2_keys",
    "film2_values",
];

/// Graphs a bundle must carry, and the optional one.
pub const REQUIRED_GRAPHS: [&str; 4] = ["style", "target", "step", "phase"];
pub const OPTIONAL_GRAPHS: [&str; 1] = ["pae"];

/// Poses the `phase` graph reads (9 displacements of the last 10 context frames).
pub const PHASE_CONTEXT_STEPS: usize = 9;
/// Window length of the `pae` graph, frames.
pub const PAE_WINDOW: usize = 61;
/// Minimum poses in a start clip and in a style clip.
pub const MIN_CONTEXT_FRAMES: usize = 10;

// Sanity limits: anything above is rejected as absurd (a corrupt or hostile file), not allocated.
const MAX_HEADER_BYTES: usize = 64 << 20;
const MAX_JOINTS: usize = 1024;
const MAX_DIM: u64 = 1 << 16;
const MAX_FRAMES: u64 = 1 << 20;
const MAX_NAME_LEN: usize = 128;
const MAX_JOINT_NAME_LEN: usize = 256;
const MAX_OFFSET_M: f32 = 1.0e3;

// ---------------------------------------------------------------------------------------------
// Manifest schema (docs/bundle.md §3). Unknown keys are ignored; missing keys are errors.

/// The parsed `rsmt.manifest`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Short model name.
    pub name: String,
    /// Model frame rate, frames per second.
    pub fps: f32,
    pub units: Units,
    pub skeleton: SkeletonDesc,
    pub dims: Dims,
    /// Transition durations the sampler was trained on, model frames.
    pub durations: Durations,
    pub noise: Noise,
    /// Style clip lengths accepted by `style`, poses.
    pub style_clip: StyleClip,
    /// Every graph present, keyed by name (`style`, `target`, `step`, `phase`, optional `pae`).
    pub graphs: BTreeMap<String, GraphDesc>,
    /// Built-in styles, in display order.
    pub styles: Vec<String>,
    /// Built-in start clips.
    pub starts: Vec<String>,
    /// Storage of the graph initializers.
    pub precision: Precision,
    /// Free-form provenance (data, config, seed, steps, losses, commit, ...).
    pub provenance: serde_json::Value,
    pub licence: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Units {
    /// Model units per metre: the networks work in centimetres, so 100.
    pub model_per_metre: f32,
}

/// The skeleton (docs/bundle.md §3). Indices are joint indices in bundle order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkeletonDesc {
    /// J joint names; joint 0 is the hips.
    pub joints: Vec<String>,
    /// Parent per joint, `parents[0] = -1`, `parents[j] < j`.
    pub parents: Vec<i32>,
    /// Rest offset of each joint from its parent, metres, native axes; `offsets[0]` is the
    /// hips' rest position above the root.
    pub offsets: Vec<[f32; 3]>,
    /// The Jp joints whose positions the networks predict; starts with 0.
    pub pos_joints: Vec<u32>,
    /// Ankles and toes.
    pub foot_joints: Vec<u32>,
    /// Left/right joint pairs.
    pub mirror: Vec<[u32; 2]>,
    /// `[left, right]` joints whose difference gives the facing.
    pub facing: [u32; 2],
    /// Optional (not in docs/bundle.md v1, written by the trainer): joints with exactly one
    /// child that the post-processing's swing/twist fix applies to.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ik_joints: Vec<u32>,
}

/// Network dimensions (docs/bundle.md §3).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dims {
    pub joints: u32,
    pub pos_joints: u32,
    /// Phase channels P.
    pub phase: u32,
    pub latent: u32,
    /// State/target/offset encoder width.
    pub enc: u32,
    /// FiLM width.
    pub style: u32,
    /// LSTM hidden size.
    pub hidden: u32,
    /// Optional; informational (T' comes from the style graph's outputs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub style_kernel_frames: Option<u32>,
    /// The time-to-arrival embedding saturates here, frames.
    pub tta_max: u32,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Durations {
    pub min_frames: u32,
    pub max_frames: u32,
}

/// Sampler noise schedule (docs/bundle.md §6.5), times in model frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Noise {
    pub std: f32,
    pub t_zero: f32,
    pub t_period: f32,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StyleClip {
    pub min_frames: u32,
    pub max_frames: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Precision {
    #[serde(rename = "f32")]
    F32,
    #[serde(rename = "f16")]
    F16,
}

/// A graph's declared inputs and outputs, in ONNX order.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct GraphDesc {
    pub inputs: Vec<TensorDesc>,
    pub outputs: Vec<TensorDesc>,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TensorDesc {
    pub name: String,
    /// Always `"f32"` (formats 1 and 2).
    pub dtype: String,
    pub shape: Vec<Dim>,
}

/// One dimension of a declared shape: a fixed size or a symbol (`batch`, `frames`, `style_frames`).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Dim {
    Fixed(u64),
    Symbol(String),
}

impl Dim {
    pub fn sym(s: &str) -> Dim {
        Dim::Symbol(s.to_string())
    }
    pub fn is_symbol(&self, s: &str) -> bool {
        matches!(self, Dim::Symbol(x) if x == s)
    }
}

impl std::fmt::Display for Dim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Dim::Fixed(n) => write!(f, "{n}"),
            Dim::Symbol(s) => write!(f, "{s}"),
        }
    }
}

/// Formats a shape as `(batch, 42)`.
pub fn shape_string(shape: &[Dim]) -> String {
    let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    format!("({})", parts.join(", "))
}

impl Manifest {
    /// Joints J.
    pub fn joint_count(&self) -> usize {
        self.skeleton.joints.len()
    }
    /// Position-predicted joints Jp.
    pub fn pos_joint_count(&self) -> usize {
        self.skeleton.pos_joints.len()
    }
    /// Floats per pose: `10 + 4·J` (docs/bundle.md §6.1).
    pub fn pose_floats(&self) -> usize {
        10 + 4 * self.joint_count()
    }
    /// State / target features: `6·Jp + 6·J`.
    pub fn state_features(&self) -> usize {
        6 * self.pos_joint_count() + 6 * self.joint_count()
    }
    /// Offset / decoder features: `3·Jp + 6·J`.
    pub fn offset_features(&self) -> usize {
        3 * self.pos_joint_count() + 6 * self.joint_count()
    }
    /// Style-encoder channels: `12·(J − 1)`.
    pub fn style_channels(&self) -> usize {
        12 * self.joint_count().saturating_sub(1)
    }
    /// Phase vector length: `2·P`.
    pub fn phase_features(&self) -> usize {
        2 * self.dims.phase as usize
    }
    /// PAE channels: `3·J`.
    pub fn pae_channels(&self) -> usize {
        3 * self.joint_count()
    }

    /// T' (film keys/values frames) for a style clip of `frames` columns (`poses − 1`), when the
    /// manifest declares it as `frames - K`; `None` if declared only as `style_frames` (run the
    /// style graph and read the output shape) or when the clip is too short.
    pub fn style_frames_for(&self, frames: usize) -> Option<usize> {
        let g = self.graphs.get("style")?;
        let keys = g.outputs.iter().find(|o| o.name == "film1_keys")?;
        let k = style_frames_offset(keys.shape.get(1)?)?;
        frames.checked_sub(k).filter(|&t| t >= 1)
    }

    /// The I/O every graph must declare (docs/bundle.md §4), derived from `dims`, in the
    /// canonical order of the doc's tables. `graph` is one of the graph names.
    pub fn expected_graph(&self, graph: &str) -> Option<GraphDesc> {
        let d = &self.dims;
        let j = self.joint_count() as u64;
        let jp = self.pos_joint_count() as u64;
        let b = || Dim::sym("batch");
        let f = |n: u64| Dim::Fixed(n);
        let t = |name: &str, shape: Vec<Dim>| TensorDesc {
            name: name.to_string(),
            dtype: "f32".to_string(),
            shape,
        };
        let (style, enc, hidden, phase) = (
            d.style as u64,
            d.enc as u64,
            d.hidden as u64,
            2 * d.phase as u64,
        );
        let film = |prefix: &str| -> Vec<TensorDesc> {
            vec![
                t(&format!("{prefix}_gamma"), vec![b(), f(style)]),
                t(&format!("{prefix}_beta"), vec![b(), f(style)]),
                t(
                    &format!("{prefix}_keys"),
                    vec![b(), Dim::sym("style_frames"), f(style)],
                ),
                t(
                    &format!("{prefix}_values"),
                    vec![b(), Dim::sym("style_frames"), f(style)],
                ),
            ]
        };
        let films = || {
            let mut v = film("film1");
            v.extend(film("film2"));
            v
        };
        Some(match graph {
            "style" => GraphDesc {
                inputs: vec![t(
                    "clip",
                    vec![b(), f(12 * (j.saturating_sub(1))), Dim::sym("frames")],
                )],
                outputs: films(),
            },
            "target" => GraphDesc {
                inputs: vec![t("target", vec![b(), f(6 * jp + 6 * j)])],
                outputs: vec![t("target_latent", vec![b(), f(enc)])],
            },
            "step" => {
                let mut inputs = vec![
                    t("pos", vec![b(), f(3 * jp)]),
                    t("vel", vec![b(), f(3 * jp)]),
                    t("rot", vec![b(), f(6 * j)]),
                    t("phase", vec![b(), f(phase)]),
                    t("h", vec![b(), f(hidden)]),
                    t("c", vec![b(), f(hidden)]),
                    t("target_pos", vec![b(), f(3 * jp)]),
                    t("target_rot", vec![b(), f(6 * j)]),
                    t("target_latent", vec![b(), f(enc)]),
                    t("tta_enc", vec![b(), f(enc)]),
                    t("tta_style", vec![b(), f(style)]),
                    t("noise", vec![b(), f(2 * enc)]),
                ];
                inputs.extend(films());
                GraphDesc {
                    inputs,
                    outputs: vec![
                        t("pos_next", vec![b(), f(3 * jp)]),
                        t("vel_next", vec![b(), f(3 * jp)]),
                        t("rot_next", vec![b(), f(6 * j)]),
                        t("phase_next", vec![b(), f(phase)]),
                        t("h_next", vec![b(), f(hidden)]),
                        t("c_next", vec![b(), f(hidden)]),
                    ],
                }
            }
            "phase" => GraphDesc {
                inputs: vec![t(
                    "context",
                    vec![b(), f(PHASE_CONTEXT_STEPS as u64), f(3 * j)],
                )],
                outputs: vec![t("phase", vec![b(), f(phase)])],
            },
            "pae" => GraphDesc {
                inputs: vec![t("window", vec![b(), f(3 * j), f(PAE_WINDOW as u64)])],
                outputs: vec![
                    t("phase", vec![b(), f(phase)]),
                    t("amplitude", vec![b(), f(d.phase as u64)]),
                    t("frequency", vec![b(), f(d.phase as u64)]),
                ],
            },
            _ => return None,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Owned bundle contents.

/// A built-in style: the eight `style` graph outputs at batch 1, in [`STYLE_OUTPUTS`] order
/// (f32 here; format 2 may store them as f16, widened at load).
/// Gamma/beta are `style` floats; keys/values are `style_frames × style` floats, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct StyleCache {
    /// T' of the keys/values.
    pub style_frames: usize,
    pub tensors: [Vec<f32>; 8],
}

impl StyleCache {
    /// The tensor of one `style` output by name (`film1_gamma`, ...).
    pub fn get(&self, output: &str) -> Option<&[f32]> {
        STYLE_OUTPUTS
            .iter()
            .position(|o| *o == output)
            .map(|i| self.tensors[i].as_slice())
    }
}

/// A built-in start clip: `frames` poses of `10 + 4·J` floats, native convention, bundle fps.
#[derive(Debug, Clone, PartialEq)]
pub struct StartClip {
    pub frames: usize,
    pub poses: Vec<f32>,
}

/// L2P statistics (docs/bundle.md §5): `(Jp, 3)` each, joint-major, centimetres.
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    pub pos_mean: Vec<f32>,
    pub pos_std: Vec<f32>,
}

/// Joint rotation ranges (docs/bundle.md §5.1; format 2, optional): over every frame of the
/// training split, each joint's mean local rotation and the largest angle any frame's local
/// rotation of that joint makes with it. Local rotations are those of the pose layout (§6.1):
/// joint 0 relative to the root, the others relative to their parent. A local rotation `q` of
/// joint `j` is within the training range when [`RotStats::angle_from_mean`]`(j, q) <= range[j]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RotStats {
    /// `(J, 4)`: the mean local rotation of each joint, unit quaternions `x, y, z, w` (native
    /// convention, `w >= 0`).
    pub mean: Vec<f32>,
    /// `(J,)`: the largest angle, radians in `[0, π]`, between a training frame's local rotation
    /// of the joint and `mean`: `2·acos(min(1, |q·mean|))`.
    pub range: Vec<f32>,
}

impl RotStats {
    /// Joints J.
    pub fn joint_count(&self) -> usize {
        self.range.len()
    }

    /// The mean local rotation of `joint`, `[x, y, z, w]`.
    pub fn mean_of(&self, joint: usize) -> Option<[f32; 4]> {
        let at = joint.checked_mul(4)?;
        let m = self.mean.get(at..at.checked_add(4)?)?;
        Some([m[0], m[1], m[2], m[3]])
    }

    /// The angle in radians between a local rotation `q` (`[x, y, z, w]`) of `joint` and its
    /// mean, both normalised: `2·acos(min(1, |q̂·mean̂|))`, in `[0, π]`; compare it with
    /// `range[joint]`. A zero or non-finite `q` gives π. `None` for a joint out of range.
    pub fn angle_from_mean(&self, joint: usize, q: [f32; 4]) -> Option<f32> {
        let m = self.mean_of(joint)?;
        let norm = |v: &[f32; 4]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
        let n = norm(&q) * norm(&m);
        if !(n.is_finite() && n > 0.0) {
            return Some(std::f32::consts::PI);
        }
        let dot: f32 = q.iter().zip(&m).map(|(a, b)| a * b).sum::<f32>() / n;
        Some(2.0 * dot.abs().min(1.0).acos())
    }
}

/// A validated bundle. Immutable once built.
#[derive(Debug, Clone)]
pub struct Bundle {
    manifest: Manifest,
    graphs: BTreeMap<String, Vec<u8>>,
    styles: Vec<StyleCache>,
    starts: Vec<StartClip>,
    stats: Stats,
    format_version: u32,
    rot_stats: Option<RotStats>,
}

/// The parts [`Bundle::collect`] reads from the tensors.
struct Contents {
    graphs: BTreeMap<String, Vec<u8>>,
    styles: Vec<StyleCache>,
    starts: Vec<StartClip>,
    stats: Stats,
    rot_stats: Option<RotStats>,
}

fn format_err(msg: impl Into<String>) -> Error {
    Error::BundleFormat(msg.into())
}
fn contract(msg: impl Into<String>) -> Error {
    Error::BundleContract(msg.into())
}

/// At most 64 characters of a name from the file, for messages.
fn short(s: &str) -> String {
    s.chars().take(64).collect()
}

/// The lowercase hex SHA-256 of `data`: the form of every `rsmt.digests` entry (a tensor's
/// bytes as stored in the file).
pub fn sha256_hex(data: &[u8]) -> String {
    use std::fmt::Write;
    Sha256::digest(data)
        .iter()
        .fold(String::with_capacity(64), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}

/// `[a-z0-9][a-z0-9_-]*`, at most [`MAX_NAME_LEN`] bytes.
pub fn is_valid_name(name: &str) -> bool {
    let b = name.as_bytes();
    !b.is_empty()
        && b.len() <= MAX_NAME_LEN
        && (b[0].is_ascii_lowercase() || b[0].is_ascii_digit())
        && b.iter()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == b'_' || *c == b'-')
}

impl Bundle {
    /// Reads and validates a bundle file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Bundle> {
        let path = path.as_ref();
        let bytes = std::fs::read(path)
            .map_err(|e| Error::Io(format!("reading {}: {e}", path.display())))?;
        Bundle::from_bytes(&bytes).map_err(|e| e.context(path.display()))
    }

    /// Parses and validates a bundle held in memory. Copies what it keeps.
    pub fn from_bytes(bytes: &[u8]) -> Result<Bundle> {
        // Check the header length ourselves first, for a clearer message than safetensors'.
        let Some(prefix) = bytes.get(..8) else {
            return Err(format_err(format!(
                "not a bundle: {} bytes is shorter than the 8-byte safetensors header length",
                bytes.len()
            )));
        };
        let mut n = [0u8; 8];
        n.copy_from_slice(prefix);
        let header_len = u64::from_le_bytes(n);
        if header_len > MAX_HEADER_BYTES as u64 {
            return Err(format_err(format!(
                "safetensors header of {header_len} bytes exceeds the {MAX_HEADER_BYTES}-byte limit \
                 (corrupt or not a bundle)"
            )));
        }
        if header_len > (bytes.len() - 8) as u64 {
            return Err(format_err(format!(
                "truncated: the safetensors header says {header_len} bytes, only {} follow",
                bytes.len() - 8
            )));
        }
        let file = SafeTensors::deserialize(bytes)
            .map_err(|e| format_err(format!("not a valid safetensors file: {e}")))?;
        // deserialize() does not hand back the metadata; read_metadata is cheap (header only).
        let (_, meta) = SafeTensors::read_metadata(bytes)
            .map_err(|e| format_err(format!("not a valid safetensors file: {e}")))?;
        let md = meta.metadata().clone().unwrap_or_default();
        let (format_version, manifest, digests) = parse_metadata(&md)?;
        // Integrity first: a damaged tensor is reported as damage, not as whatever rule its
        // garbage happens to break.
        if let Some(digests) = &digests {
            check_digests(&file, digests)?;
        }
        validate_manifest(&manifest)?;
        let c = Self::collect(&manifest, &file, format_version)?;
        Ok(Bundle {
            manifest,
            graphs: c.graphs,
            styles: c.styles,
            starts: c.starts,
            stats: c.stats,
            format_version,
            rot_stats: c.rot_stats,
        })
    }

    fn collect(m: &Manifest, file: &SafeTensors<'_>, version: u32) -> Result<Contents> {
        let present: BTreeSet<String> = file.names().into_iter().map(str::to_string).collect();
        let mut expected: BTreeSet<String> = BTreeSet::new();

        // Graphs: exactly those the manifest lists.
        let mut graphs = BTreeMap::new();
        for name in m.graphs.keys() {
            let key = format!("graph.{name}");
            let v = file.tensor(&key).map_err(|_| {
                contract(format!(
                    "manifest lists graph `{name}` but tensor `{key}` is missing"
                ))
            })?;
            if v.dtype() != Dtype::U8 || v.shape().len() != 1 {
                return Err(contract(format!(
                    "`{key}` must be a 1-D U8 tensor (ONNX bytes), got {:?} {:?}",
                    v.dtype(),
                    v.shape()
                )));
            }
            if v.data().is_empty() {
                return Err(contract(format!("`{key}` is empty")));
            }
            graphs.insert(name.clone(), v.data().to_vec());
            expected.insert(key);
        }
        for name in REQUIRED_GRAPHS.iter().chain(OPTIONAL_GRAPHS.iter()) {
            let key = format!("graph.{name}");
            if present.contains(&key) && !m.graphs.contains_key(*name) {
                return Err(contract(format!(
                    "tensor `{key}` is present but `graphs` in the manifest does not list `{name}`"
                )));
            }
        }

        // Statistics (read_f32 has rejected NaN/Inf already).
        let jp = m.pos_joint_count();
        let pos_mean = read_f32(file, "stats.pos_mean", &[jp, 3], false)?;
        let pos_std = read_f32(file, "stats.pos_std", &[jp, 3], false)?;
        if let Some((i, v)) = pos_std.iter().enumerate().find(|(_, v)| **v < 0.999e-3) {
            return Err(contract(format!(
                "stats.pos_std[{i}] = {v}: the standard deviation is floored at 1e-3"
            )));
        }
        expected.insert("stats.pos_mean".into());
        expected.insert("stats.pos_std".into());
        let rot_stats = read_rot_stats(file, &present, m.joint_count(), version)?;
        if rot_stats.is_some() {
            expected.extend(ROT_STATS_TENSORS.iter().map(|k| k.to_string()));
        }

        // Built-in styles: shapes from the style graph's outputs at batch 1.
        // Canonical shapes (T' as `style_frames`), not the declared ones (`frames - 8`).
        let style_graph = m
            .expected_graph("style")
            .ok_or_else(|| contract("the manifest's `graphs` lacks the required graph `style`"))?;
        let mut styles = Vec::with_capacity(m.styles.len());
        for name in &m.styles {
            let mut style_frames: Option<usize> = None;
            let mut tensors: [Vec<f32>; 8] = Default::default();
            for (i, out) in STYLE_OUTPUTS.iter().enumerate() {
                let key = format!("style.{name}.{out}");
                let desc = style_graph
                    .outputs
                    .iter()
                    .find(|o| o.name == *out)
                    .ok_or_else(|| {
                        contract(format!("the style graph declares no output `{out}`"))
                    })?;
                let v = file.tensor(&key).map_err(|_| {
                    contract(format!(
                        "manifest lists style `{name}` but tensor `{key}` is missing"
                    ))
                })?;
                // Resolve the shape: batch = 1, style_frames from the tensor (must agree).
                let shape = v.shape();
                if shape.len() != desc.shape.len() {
                    return Err(contract(format!(
                        "`{key}` has shape {shape:?}, expected {} at batch 1",
                        shape_string(&desc.shape)
                    )));
                }
                let mut want = Vec::with_capacity(shape.len());
                for (k, d) in desc.shape.iter().enumerate() {
                    want.push(match d {
                        Dim::Fixed(n) => *n as usize,
                        Dim::Symbol(s) if s == "batch" => 1,
                        Dim::Symbol(s) if s == "style_frames" => {
                            let t = shape[k];
                            match style_frames {
                                None if t >= 1 && (t as u64) <= MAX_FRAMES => {
                                    style_frames = Some(t);
                                    t
                                }
                                None => {
                                    return Err(contract(format!(
                                        "`{key}`: style_frames = {t} is out of range 1..={MAX_FRAMES}"
                                    )));
                                }
                                Some(sf) => sf,
                            }
                        }
                        Dim::Symbol(s) => {
                            return Err(contract(format!(
                                "style output `{out}` uses symbol `{s}`; only batch and style_frames are allowed"
                            )));
                        }
                    });
                }
                // Format 2 may store style caches as F16 (widened to f32 here).
                tensors[i] = read_f32(file, &key, &want, version >= 2)?;
                expected.insert(key);
            }
            let style_frames = style_frames.ok_or_else(|| {
                contract(format!("style `{name}`: no output has a style_frames axis"))
            })?;
            styles.push(StyleCache {
                style_frames,
                tensors,
            });
        }

        // Start clips: (T, 10 + 4J), T >= 10.
        let pf = m.pose_floats();
        let mut starts = Vec::with_capacity(m.starts.len());
        for name in &m.starts {
            let key = format!("start.{name}");
            let v = file.tensor(&key).map_err(|_| {
                contract(format!(
                    "manifest lists start `{name}` but tensor `{key}` is missing"
                ))
            })?;
            let shape = v.shape();
            if shape.len() != 2 || shape[1] != pf {
                return Err(contract(format!(
                    "`{key}` has shape {shape:?}, expected (T, {pf}) = (T, 10 + 4·J)"
                )));
            }
            let t = shape[0];
            if t < MIN_CONTEXT_FRAMES || t as u64 > MAX_FRAMES {
                return Err(contract(format!(
                    "`{key}` has {t} poses, expected {MIN_CONTEXT_FRAMES}..={MAX_FRAMES}"
                )));
            }
            let poses = read_f32(file, &key, &[t, pf], false)?;
            starts.push(StartClip { frames: t, poses });
            expected.insert(key);
        }

        // Nothing unlisted.
        let extra: Vec<&String> = present.difference(&expected).collect();
        if !extra.is_empty() {
            return Err(contract(format!(
                "tensors not listed by the manifest: {}",
                extra
                    .iter()
                    .map(|s| format!("`{s}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        Ok(Contents {
            graphs,
            styles,
            starts,
            stats: Stats { pos_mean, pos_std },
            rot_stats,
        })
    }

    /// The validated manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The ONNX bytes of a graph (`style`, `target`, `step`, `phase`, `pae`), if present.
    pub fn graph_bytes(&self, name: &str) -> Option<&[u8]> {
        self.graphs.get(name).map(Vec::as_slice)
    }

    /// A built-in style by name.
    pub fn style_tensors(&self, name: &str) -> Option<&StyleCache> {
        let i = self.manifest.styles.iter().position(|s| s == name)?;
        self.styles.get(i)
    }

    /// Built-in styles in manifest (display) order, paired with their names.
    pub fn styles(&self) -> impl Iterator<Item = (&str, &StyleCache)> {
        self.manifest
            .styles
            .iter()
            .map(String::as_str)
            .zip(self.styles.iter())
    }

    /// A built-in start clip by name: `(frames, poses)`, poses `frames × (10 + 4·J)` floats.
    pub fn start_clip(&self, name: &str) -> Option<(usize, &[f32])> {
        let i = self.manifest.starts.iter().position(|s| s == name)?;
        self.starts.get(i).map(|c| (c.frames, c.poses.as_slice()))
    }

    /// The model standing upright, facing +Z in its root's frame (native, `10 + 4·J` floats):
    /// the last frame of its `stand` start clip, else of its first start clip. Retargeting
    /// matches rigs that rest in a T- or A-pose against it ([`crate::retarget::Reference`]).
    pub fn upright_pose(&self) -> Option<&[f32]> {
        let (frames, poses) = self
            .start_clip("stand")
            .or_else(|| self.starts.first().map(|c| (c.frames, c.poses.as_slice())))?;
        let n = poses.len().checked_div(frames)?;
        poses.get(poses.len() - n..)
    }

    /// Built-in start clips in manifest order, paired with their names.
    pub fn starts(&self) -> impl Iterator<Item = (&str, &StartClip)> {
        self.manifest
            .starts
            .iter()
            .map(String::as_str)
            .zip(self.starts.iter())
    }

    /// L2P statistics.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// The bundle's format version (`rsmt.format`): 1 or 2 ([`MIN_FORMAT_VERSION`]..=[`FORMAT_VERSION`]).
    pub fn format_version(&self) -> u32 {
        self.format_version
    }

    /// Whether every tensor was checked against a SHA-256 digest at load (`rsmt.digests`):
    /// true for format 2, where the check is mandatory and a mismatch fails the load; false for
    /// format 1, which has no digests, so damage to a tensor's bytes can go unnoticed.
    pub fn verified(&self) -> bool {
        self.format_version >= 2
    }

    /// The joint rotation ranges (docs/bundle.md §5.1), when the bundle has them (format 2,
    /// optional): the reference for "out of the training range" poses.
    pub fn rot_stats(&self) -> Option<&RotStats> {
        self.rot_stats.as_ref()
    }
}

/// The two optional rotation-range tensors (format 2): both or neither.
const ROT_STATS_TENSORS: [&str; 2] = ["stats.rot_mean", "stats.rot_range"];

/// `stats.rot_mean` (J, 4) unit quaternions and `stats.rot_range` (J,) in [0, π], both or
/// neither, format 2 only (docs/bundle.md §5.1).
fn read_rot_stats(
    file: &SafeTensors<'_>,
    present: &BTreeSet<String>,
    j: usize,
    version: u32,
) -> Result<Option<RotStats>> {
    let [mean_key, range_key] = ROT_STATS_TENSORS;
    match (present.contains(mean_key), present.contains(range_key)) {
        (false, false) => return Ok(None),
        (true, true) => {}
        (has_mean, _) => {
            let (here, missing) = if has_mean {
                (mean_key, range_key)
            } else {
                (range_key, mean_key)
            };
            return Err(contract(format!(
                "`{here}` comes with `{missing}`: a bundle has both rotation-range tensors or neither"
            )));
        }
    }
    if version < 2 {
        return Err(contract(format!(
            "`{mean_key}` and `{range_key}` need bundle format 2 (this bundle is format {version})"
        )));
    }
    let mean = read_f32(file, mean_key, &[j, 4], false)?;
    let range = read_f32(file, range_key, &[j], false)?;
    for (i, q) in mean.chunks_exact(4).enumerate() {
        let n = q.iter().map(|x| x * x).sum::<f32>().sqrt();
        if (n - 1.0).abs() > ROT_UNIT_TOLERANCE {
            return Err(contract(format!(
                "`{mean_key}` joint {i} has norm {n}: the means are unit quaternions (within {ROT_UNIT_TOLERANCE})"
            )));
        }
    }
    if let Some((i, r)) = range
        .iter()
        .enumerate()
        .find(|(_, r)| !(0.0..=std::f32::consts::PI).contains(*r))
    {
        return Err(contract(format!(
            "`{range_key}`[{i}] = {r} is outside [0, π]: it is an angle between rotations"
        )));
    }
    Ok(Some(RotStats { mean, range }))
}

/// Format 2: every tensor has an `rsmt.digests` entry, every entry names a tensor, and each
/// tensor's bytes hash to it. Every failure is [`Error::BundleFormat`] naming the tensor.
fn check_digests(file: &SafeTensors<'_>, digests: &BTreeMap<String, String>) -> Result<()> {
    let mut names = file.names();
    names.sort();
    for name in &names {
        if !digests.contains_key(*name) {
            return Err(format_err(format!(
                "tensor `{}` has no entry in rsmt.digests (format 2 lists every tensor's SHA-256)",
                short(name)
            )));
        }
    }
    for (name, hex) in digests {
        let Ok(v) = file.tensor(name) else {
            return Err(format_err(format!(
                "rsmt.digests names tensor `{}`, which the bundle does not have",
                short(name)
            )));
        };
        if hex.len() != 64 || !hex.bytes().all(|c| matches!(c, b'0'..=b'9' | b'a'..=b'f')) {
            return Err(format_err(format!(
                "rsmt.digests entry for `{}` is not a lowercase hex SHA-256 (64 characters 0-9a-f)",
                short(name)
            )));
        }
        if sha256_hex(v.data()) != *hex {
            return Err(format_err(format!(
                "tensor `{}` is corrupt: its SHA-256 does not match rsmt.digests \
                 (the file was damaged or edited after export)",
                short(name)
            )));
        }
    }
    Ok(())
}

/// Copies an F32 tensor of exactly `shape` out of the file (or, with `allow_f16`, an F16 one,
/// widened), checking every value is finite.
fn read_f32(
    file: &SafeTensors<'_>,
    key: &str,
    shape: &[usize],
    allow_f16: bool,
) -> Result<Vec<f32>> {
    let v = file
        .tensor(key)
        .map_err(|_| contract(format!("tensor `{key}` is missing")))?;
    let width = match v.dtype() {
        Dtype::F32 => 4,
        Dtype::F16 if allow_f16 => 2,
        other => {
            return Err(contract(format!(
                "`{key}` must be F32{}, got {other:?}",
                if allow_f16 { " or F16" } else { "" }
            )));
        }
    };
    if v.shape() != shape {
        return Err(contract(format!(
            "`{key}` has shape {:?}, expected {shape:?}",
            v.shape()
        )));
    }
    let data = v.data();
    // safetensors validated len == prod(shape) * width; check again rather than trust it.
    let n = shape.iter().try_fold(1usize, |a, &b| a.checked_mul(b));
    if n.and_then(|n| n.checked_mul(width)) != Some(data.len()) {
        return Err(format_err(format!(
            "`{key}`: data length {} does not match its shape",
            data.len()
        )));
    }
    let out: Vec<f32> = if width == 4 {
        data.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    } else {
        data.chunks_exact(2)
            .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect()
    };
    if let Some(i) = out.iter().position(|x| !x.is_finite()) {
        return Err(contract(format!("`{key}`[{i}] = {} is not finite", out[i])));
    }
    Ok(out)
}

/// The format version, the manifest and (format 2) the digests of `__metadata__`.
#[allow(clippy::type_complexity)]
fn parse_metadata(
    md: &HashMap<String, String>,
) -> Result<(u32, Manifest, Option<BTreeMap<String, String>>)> {
    let format = md.get("rsmt.format").ok_or_else(|| {
        format_err("not an rsmt bundle: the safetensors metadata has no `rsmt.format` entry")
    })?;
    let version = match format.as_str() {
        "1" => 1,
        "2" => 2,
        _ => {
            return Err(Error::VersionMismatch(format!(
                "bundle format `{}`, this build reads formats {MIN_FORMAT_VERSION} to {FORMAT_VERSION}",
                format.chars().take(32).collect::<String>()
            )));
        }
    };
    let json = md
        .get("rsmt.manifest")
        .ok_or_else(|| format_err("the safetensors metadata has no `rsmt.manifest` entry"))?;
    let allowed: &[&str] = if version >= 2 {
        &["rsmt.format", "rsmt.manifest", "rsmt.digests"]
    } else {
        &["rsmt.format", "rsmt.manifest"]
    };
    let mut extra: Vec<&String> = md
        .keys()
        .filter(|k| !allowed.contains(&k.as_str()))
        .collect();
    if !extra.is_empty() {
        extra.sort();
        return Err(contract(format!(
            "unexpected metadata entries (format {version} has only {}): {}",
            allowed.join(", "),
            extra
                .iter()
                .map(|s| format!("`{}`", short(s)))
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let digests = if version >= 2 {
        let text = md.get("rsmt.digests").ok_or_else(|| {
            format_err(
                "format 2 needs the metadata entry `rsmt.digests` (a SHA-256 per tensor); it is missing",
            )
        })?;
        Some(
            serde_json::from_str::<BTreeMap<String, String>>(text).map_err(|e| {
                format_err(format!(
                    "rsmt.digests is not a JSON object of tensor names to SHA-256 digests: {e}"
                ))
            })?,
        )
    } else {
        None
    };
    let manifest = serde_json::from_str::<Manifest>(json)
        .map_err(|e| format_err(format!("rsmt.manifest is not a valid manifest: {e}")))?;
    Ok((version, manifest, digests))
}

/// Checks every rule of docs/bundle.md §3 and §4 that the manifest alone decides.
pub fn validate_manifest(m: &Manifest) -> Result<()> {
    let fin = |what: &str, v: f32, lo: f32, hi: f32| -> Result<()> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(())
        } else {
            Err(contract(format!(
                "{what} = {v} is out of range [{lo}, {hi}]"
            )))
        }
    };
    if m.name.is_empty() || m.name.len() > 256 || m.name.contains('\0') {
        return Err(contract("`name` must be 1..=256 bytes without NUL"));
    }
    if !(m.fps.is_finite() && m.fps > 0.0 && m.fps <= 1000.0) {
        return Err(contract(format!(
            "fps = {} is out of range (0, 1000]",
            m.fps
        )));
    }
    if !(m.units.model_per_metre.is_finite()
        && m.units.model_per_metre > 0.0
        && m.units.model_per_metre <= 1.0e4)
    {
        return Err(contract(format!(
            "units.model_per_metre = {} is out of range (0, 1e4]",
            m.units.model_per_metre
        )));
    }

    // Skeleton.
    let sk = &m.skeleton;
    let j = sk.joints.len();
    if j == 0 || j > MAX_JOINTS {
        return Err(contract(format!(
            "skeleton has {j} joints, expected 1..={MAX_JOINTS}"
        )));
    }
    if m.dims.joints as usize != j {
        return Err(contract(format!(
            "dims.joints = {} but skeleton.joints has {j} names",
            m.dims.joints
        )));
    }
    let mut seen = BTreeSet::new();
    for (i, name) in sk.joints.iter().enumerate() {
        if name.is_empty() || name.len() > MAX_JOINT_NAME_LEN || name.contains('\0') {
            return Err(contract(format!(
                "joint {i}: names must be 1..={MAX_JOINT_NAME_LEN} bytes without NUL"
            )));
        }
        if !seen.insert(name.as_str()) {
            return Err(contract(format!("joint name `{name}` appears twice")));
        }
    }
    if sk.parents.len() != j {
        return Err(contract(format!(
            "skeleton.parents has {} entries, expected {j}",
            sk.parents.len()
        )));
    }
    if sk.parents[0] != -1 {
        return Err(contract(format!(
            "skeleton.parents[0] = {}, expected -1",
            sk.parents[0]
        )));
    }
    for (i, &p) in sk.parents.iter().enumerate().skip(1) {
        if p < 0 || p as usize >= i {
            return Err(contract(format!(
                "skeleton.parents[{i}] = {p}: parents must satisfy 0 <= parents[j] < j"
            )));
        }
    }
    if sk.offsets.len() != j {
        return Err(contract(format!(
            "skeleton.offsets has {} entries, expected {j}",
            sk.offsets.len()
        )));
    }
    for (i, o) in sk.offsets.iter().enumerate() {
        for &x in o {
            fin(
                &format!("skeleton.offsets[{i}]"),
                x,
                -MAX_OFFSET_M,
                MAX_OFFSET_M,
            )?;
        }
    }
    let jp = sk.pos_joints.len();
    if jp == 0 || sk.pos_joints[0] != 0 {
        return Err(contract(
            "skeleton.pos_joints must be non-empty and start with joint 0 (the hips)",
        ));
    }
    if m.dims.pos_joints as usize != jp {
        return Err(contract(format!(
            "dims.pos_joints = {} but skeleton.pos_joints has {jp} entries",
            m.dims.pos_joints
        )));
    }
    let in_range = |what: &str, idx: &[u32]| -> Result<()> {
        match idx.iter().find(|&&x| x as usize >= j) {
            Some(x) => Err(contract(format!(
                "{what} has joint index {x}, but there are {j} joints"
            ))),
            None => Ok(()),
        }
    };
    in_range("skeleton.pos_joints", &sk.pos_joints)?;
    let unique: BTreeSet<u32> = sk.pos_joints.iter().copied().collect();
    if unique.len() != jp {
        return Err(contract("skeleton.pos_joints lists a joint twice"));
    }
    in_range("skeleton.foot_joints", &sk.foot_joints)?;
    let mirror: Vec<u32> = sk.mirror.iter().flatten().copied().collect();
    in_range("skeleton.mirror", &mirror)?;
    in_range("skeleton.facing", &sk.facing)?;
    in_range("skeleton.ik_joints", &sk.ik_joints)?;
    for &k in &sk.ik_joints {
        let children = sk.parents.iter().filter(|&&p| p == k as i32).count();
        if children != 1 {
            return Err(contract(format!(
                "skeleton.ik_joints lists joint {k}, which has {children} children (needs exactly 1)"
            )));
        }
    }
    if sk.facing[0] == sk.facing[1] {
        return Err(contract("skeleton.facing must name two different joints"));
    }

    // Dims.
    let d = &m.dims;
    for (what, v) in [
        ("dims.phase", d.phase),
        ("dims.latent", d.latent),
        ("dims.enc", d.enc),
        ("dims.style", d.style),
        ("dims.hidden", d.hidden),
        ("dims.tta_max", d.tta_max),
    ] {
        if v == 0 || v as u64 > MAX_DIM {
            return Err(contract(format!(
                "{what} = {v} is out of range 1..={MAX_DIM}"
            )));
        }
    }
    if let Some(k) = d.style_kernel_frames
        && k as u64 > MAX_FRAMES
    {
        return Err(contract(format!(
            "dims.style_kernel_frames = {k} is absurd"
        )));
    }
    let dur = &m.durations;
    if dur.min_frames == 0 || dur.min_frames > dur.max_frames || dur.max_frames as u64 > MAX_FRAMES
    {
        return Err(contract(format!(
            "durations {}..{} frames: need 1 <= min_frames <= max_frames <= {MAX_FRAMES}",
            dur.min_frames, dur.max_frames
        )));
    }
    fin("noise.std", m.noise.std, 0.0, 1.0e3)?;
    fin("noise.t_zero", m.noise.t_zero, 0.0, MAX_FRAMES as f32)?;
    fin("noise.t_period", m.noise.t_period, 0.0, MAX_FRAMES as f32)?;
    if m.noise.t_period <= m.noise.t_zero {
        return Err(contract(format!(
            "noise.t_period = {} must exceed noise.t_zero = {}",
            m.noise.t_period, m.noise.t_zero
        )));
    }
    let clip = &m.style_clip;
    if (clip.min_frames as usize) < MIN_CONTEXT_FRAMES
        || clip.min_frames > clip.max_frames
        || clip.max_frames as u64 > MAX_FRAMES
    {
        return Err(contract(format!(
            "style_clip {}..{} frames: need {MIN_CONTEXT_FRAMES} <= min_frames <= max_frames <= {MAX_FRAMES}",
            clip.min_frames, clip.max_frames
        )));
    }

    // Graphs: the required four, optionally pae, each matching the doc's I/O.
    for g in REQUIRED_GRAPHS {
        if !m.graphs.contains_key(g) {
            return Err(contract(format!(
                "the manifest's `graphs` lacks the required graph `{g}`"
            )));
        }
    }
    for (name, desc) in &m.graphs {
        let expected = m.expected_graph(name).ok_or_else(|| {
            contract(format!(
                "unknown graph `{}` in `graphs` (the format has style, target, step, phase, pae)",
                name.chars().take(64).collect::<String>()
            ))
        })?;
        check_graph_desc(name, desc, &expected)?;
    }

    // Built-in names.
    for (kind, names) in [("style", &m.styles), ("start", &m.starts)] {
        let mut seen = BTreeSet::new();
        for n in names {
            if !is_valid_name(n) {
                return Err(contract(format!(
                    "{kind} name `{}` must match [a-z0-9][a-z0-9_-]* (at most {MAX_NAME_LEN} bytes)",
                    n.chars().take(64).collect::<String>()
                )));
            }
            if !seen.insert(n) {
                return Err(contract(format!("{kind} name `{n}` appears twice")));
            }
        }
    }
    if m.licence.contains('\0') || m.licence.len() > 4096 {
        return Err(contract("`licence` must be at most 4096 bytes without NUL"));
    }
    Ok(())
}

/// A declared shape against the doc's: equal, except that the doc's `style_frames` (T') may be
/// declared as the symbol itself or as an expression of `frames` (`"frames - 8"`).
fn shape_matches(got: &[Dim], want: &[Dim]) -> bool {
    got.len() == want.len()
        && got.iter().zip(want).all(|(g, w)| match (g, w) {
            (Dim::Symbol(g), Dim::Symbol(w)) if w == "style_frames" => {
                g == "style_frames" || (g.contains("frames") && g.len() <= 64)
            }
            _ => g == w,
        })
}

/// The constant K of a declared T' of the form `frames - K`, if it has that form.
pub fn style_frames_offset(declared: &Dim) -> Option<usize> {
    let Dim::Symbol(s) = declared else {
        return None;
    };
    let rest = s
        .trim()
        .strip_prefix("frames")?
        .trim_start()
        .strip_prefix('-')?
        .trim();
    rest.parse().ok()
}

/// Checks a declared graph against the doc's I/O: same set of names, each with dtype f32 and
/// the expected shape. The order may differ from the doc's (the runtime binds by name).
fn check_graph_desc(graph: &str, got: &GraphDesc, want: &GraphDesc) -> Result<()> {
    for (side, got, want) in [
        ("input", &got.inputs, &want.inputs),
        ("output", &got.outputs, &want.outputs),
    ] {
        let got_names: BTreeSet<&str> = got.iter().map(|t| t.name.as_str()).collect();
        if got_names.len() != got.len() {
            return Err(contract(format!(
                "graph `{graph}` declares an {side} name twice"
            )));
        }
        let want_names: BTreeSet<&str> = want.iter().map(|t| t.name.as_str()).collect();
        if got_names != want_names {
            let missing: Vec<&&str> = want_names.difference(&got_names).collect();
            let unexpected: Vec<&&str> = got_names.difference(&want_names).collect();
            return Err(contract(format!(
                "graph `{graph}` {side}s: missing {missing:?}, unexpected {unexpected:?}"
            )));
        }
        for w in want {
            let Some(g) = got.iter().find(|t| t.name == w.name) else {
                continue;
            };
            if g.dtype != "f32" {
                return Err(contract(format!(
                    "graph `{graph}` {side} `{}` has dtype `{}`, expected `f32`",
                    w.name, g.dtype
                )));
            }
            if !shape_matches(&g.shape, &w.shape) {
                return Err(contract(format!(
                    "graph `{graph}` {side} `{}` has shape {}, expected {} from dims",
                    w.name,
                    shape_string(&g.shape),
                    shape_string(&w.shape)
                )));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundle_digests_are_lowercase_hex_sha256() {
        // FIPS 180-2 test vectors.
        assert_eq!(
            sha256_hex(b""),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn bundle_rot_stats_angle_from_mean() {
        let h = std::f32::consts::FRAC_1_SQRT_2;
        // Joint 0: identity; joint 1: 90° about y.
        let r = RotStats {
            mean: vec![0.0, 0.0, 0.0, 1.0, 0.0, h, 0.0, h],
            range: vec![0.5, 1.0],
        };
        assert_eq!(r.joint_count(), 2);
        let close = |a: Option<f32>, want: f32| {
            let a = a.unwrap();
            assert!((a - want).abs() < 1e-3, "{a} vs {want}");
        };
        close(r.angle_from_mean(0, [0.0, 0.0, 0.0, 1.0]), 0.0);
        // Either sign of a quaternion is the same rotation; the length does not matter.
        close(r.angle_from_mean(0, [0.0, 0.0, 0.0, -3.0]), 0.0);
        // 1 rad about x.
        let (s, c) = (0.5f32.sin(), 0.5f32.cos());
        close(r.angle_from_mean(0, [s, 0.0, 0.0, c]), 1.0);
        close(
            r.angle_from_mean(1, [0.0, 0.0, 0.0, 1.0]),
            std::f32::consts::FRAC_PI_2,
        );
        close(r.angle_from_mean(1, [0.0, -h, 0.0, -h]), 0.0);
        // The opposite rotation, 180° away: π.
        close(
            r.angle_from_mean(0, [1.0, 0.0, 0.0, 0.0]),
            std::f32::consts::PI,
        );
        // Degenerate input is as far as it gets; a joint out of range has no angle.
        assert_eq!(r.angle_from_mean(0, [0.0; 4]), Some(std::f32::consts::PI));
        assert_eq!(
            r.angle_from_mean(0, [f32::NAN, 0.0, 0.0, 1.0]),
            Some(std::f32::consts::PI)
        );
        assert_eq!(r.angle_from_mean(2, [0.0, 0.0, 0.0, 1.0]), None);
        assert_eq!(r.angle_from_mean(usize::MAX, [0.0, 0.0, 0.0, 1.0]), None);
        assert_eq!(r.mean_of(1), Some([0.0, h, 0.0, h]));
    }
}
