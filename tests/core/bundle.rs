//! Bundle reader and network loading (docs/bundle.md).
//!
//! Negative tests build small synthetic bundles (valid except for one thing) with the
//! safetensors crate; their graphs are placeholder bytes, enough for `Bundle` (which does not
//! parse ONNX). Positive tests of the networks use tests/fixtures/tiny.rsmt and its reference
//! I/O tests/fixtures/graph_io.safetensors, and skip with a message when those are missing.

use std::collections::BTreeMap;
use std::path::PathBuf;

use rsmt::bundle::{Bundle, STYLE_OUTPUTS, sha256_hex};
use rsmt::error::Error;
use rsmt::model::Model;
use rsmt::nets::{Sizes, io};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use serde_json::{Value, json};

// ------------------------------------------------------------------------------------------
// Synthetic bundles: J = 3, Jp = 2, P = 2, enc = 4, style = 4, hidden = 4.

const J: usize = 3;
const JP: usize = 2;
const POSE: usize = 10 + 4 * J;
const TP: usize = 2; // style_frames of the built-in style

fn t(name: &str, shape: Value) -> Value {
    json!({"name": name, "dtype": "f32", "shape": shape})
}

fn film() -> Vec<Value> {
    let mut v = vec![];
    for p in ["film1", "film2"] {
        v.push(t(&format!("{p}_gamma"), json!(["batch", 4])));
        v.push(t(&format!("{p}_beta"), json!(["batch", 4])));
        v.push(t(&format!("{p}_keys"), json!(["batch", "style_frames", 4])));
        v.push(t(
            &format!("{p}_values"),
            json!(["batch", "style_frames", 4]),
        ));
    }
    v
}

fn manifest() -> Value {
    let mut style_out = film();
    for o in style_out.iter_mut() {
        // The trainer writes T' as an expression of frames.
        if o["shape"][1] == "style_frames" {
            o["shape"][1] = json!("frames - 8");
        }
    }
    let mut step_in = vec![
        t("pos", json!(["batch", 3 * JP])),
        t("vel", json!(["batch", 3 * JP])),
        t("rot", json!(["batch", 6 * J])),
        t("phase", json!(["batch", 4])),
        t("h", json!(["batch", 4])),
        t("c", json!(["batch", 4])),
        t("target_pos", json!(["batch", 3 * JP])),
        t("target_rot", json!(["batch", 6 * J])),
        t("target_latent", json!(["batch", 4])),
        t("tta_enc", json!(["batch", 4])),
        t("tta_style", json!(["batch", 4])),
        t("noise", json!(["batch", 8])),
    ];
    step_in.extend(film());
    json!({
        "name": "synthetic",
        "fps": 30.0,
        "units": {"model_per_metre": 100.0},
        "skeleton": {
            "joints": ["Hips", "Left", "Right"],
            "parents": [-1, 0, 0],
            "offsets": [[0.0, 0.9, 0.0], [0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]],
            "pos_joints": [0, 1],
            "foot_joints": [1, 2],
            "mirror": [[1, 2]],
            "facing": [1, 2]
        },
        "dims": {"joints": J, "pos_joints": JP, "phase": 2, "latent": 4, "enc": 4, "style": 4,
                 "hidden": 4, "tta_max": 85},
        "durations": {"min_frames": 10, "max_frames": 80},
        "noise": {"std": 0.5, "t_zero": 5, "t_period": 30},
        "style_clip": {"min_frames": 10, "max_frames": 600},
        "graphs": {
            "style": {"inputs": [t("clip", json!(["batch", 12 * (J - 1), "frames"]))], "outputs": style_out},
            "target": {"inputs": [t("target", json!(["batch", 6 * JP + 6 * J]))],
                       "outputs": [t("target_latent", json!(["batch", 4]))]},
            "step": {"inputs": step_in, "outputs": [
                t("pos_next", json!(["batch", 3 * JP])), t("vel_next", json!(["batch", 3 * JP])),
                t("rot_next", json!(["batch", 6 * J])), t("phase_next", json!(["batch", 4])),
                t("h_next", json!(["batch", 4])), t("c_next", json!(["batch", 4]))]},
            "phase": {"inputs": [t("context", json!(["batch", 9, 3 * J]))],
                      "outputs": [t("phase", json!(["batch", 4]))]}
        },
        "styles": ["neutral"],
        "starts": ["stand"],
        "precision": "f32",
        "provenance": {"init": "random", "seed": 0},
        "licence": "test data"
    })
}

type Tensors = BTreeMap<String, (Dtype, Vec<usize>, Vec<u8>)>;

fn f32_tensor(shape: &[usize], f: impl Fn(usize) -> f32) -> (Dtype, Vec<usize>, Vec<u8>) {
    let n: usize = shape.iter().product();
    let bytes = (0..n).flat_map(|i| f(i).to_le_bytes()).collect();
    (Dtype::F32, shape.to_vec(), bytes)
}

fn tensors() -> Tensors {
    let mut m = Tensors::new();
    for g in ["style", "target", "step", "phase"] {
        m.insert(format!("graph.{g}"), (Dtype::U8, vec![3], vec![1, 2, 3]));
    }
    m.insert("stats.pos_mean".into(), f32_tensor(&[JP, 3], |i| i as f32));
    m.insert(
        "stats.pos_std".into(),
        f32_tensor(&[JP, 3], |i| 1.0 + i as f32),
    );
    for o in STYLE_OUTPUTS {
        let shape: Vec<usize> = if o.ends_with("keys") || o.ends_with("values") {
            vec![1, TP, 4]
        } else {
            vec![1, 4]
        };
        m.insert(
            format!("style.neutral.{o}"),
            f32_tensor(&shape, |i| 0.25 * i as f32),
        );
    }
    m.insert(
        "start.stand".into(),
        f32_tensor(&[10, POSE], |i| i as f32 * 0.5),
    );
    m
}

fn build_with(
    manifest: &Value,
    tensors: &Tensors,
    meta: Option<BTreeMap<String, String>>,
) -> Vec<u8> {
    let meta = meta.unwrap_or_else(|| {
        BTreeMap::from([
            ("rsmt.format".to_string(), "1".to_string()),
            ("rsmt.manifest".to_string(), manifest.to_string()),
        ])
    });
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(k, (dt, shape, data))| {
            (
                k.clone(),
                TensorView::new(*dt, shape.clone(), data).unwrap(),
            )
        })
        .collect();
    safetensors::serialize(views, Some(meta.into_iter().collect())).unwrap()
}

fn build(manifest: &Value, tensors: &Tensors) -> Vec<u8> {
    build_with(manifest, tensors, None)
}

fn valid() -> Vec<u8> {
    build(&manifest(), &tensors())
}

#[track_caller]
fn expect_err(bytes: &[u8], want: fn(&Error) -> bool, needle: &str) {
    match Bundle::from_bytes(bytes) {
        Ok(_) => panic!("expected an error containing {needle:?}, got Ok"),
        Err(e) => {
            assert!(want(&e), "wrong error kind: {e:?}");
            assert!(
                e.to_string().contains(needle),
                "message {:?} lacks {needle:?}",
                e.to_string()
            );
        }
    }
}

fn is_format(e: &Error) -> bool {
    matches!(e, Error::BundleFormat(_))
}
fn is_contract(e: &Error) -> bool {
    matches!(e, Error::BundleContract(_))
}

fn with_manifest(edit: impl FnOnce(&mut Value)) -> Vec<u8> {
    let mut m = manifest();
    edit(&mut m);
    build(&m, &tensors())
}

fn with_tensors(edit: impl FnOnce(&mut Tensors)) -> Vec<u8> {
    let mut t = tensors();
    edit(&mut t);
    build(&manifest(), &t)
}

#[test]
fn synthetic_bundle_parses_and_copies_its_data() {
    let b = Bundle::from_bytes(&valid()).unwrap();
    let m = b.manifest();
    assert_eq!(m.joint_count(), J);
    assert_eq!(m.pose_floats(), POSE);
    assert_eq!(m.state_features(), 6 * JP + 6 * J);
    assert_eq!(m.style_frames_for(48), Some(40));
    assert_eq!(b.graph_bytes("step"), Some(&[1u8, 2, 3][..]));
    assert_eq!(b.graph_bytes("pae"), None);
    let s = b.style_tensors("neutral").unwrap();
    assert_eq!(s.style_frames, TP);
    assert_eq!(s.get("film1_keys").unwrap().len(), TP * 4);
    assert_eq!(s.get("film2_values").unwrap()[3], 0.75);
    let (frames, poses) = b.start_clip("stand").unwrap();
    assert_eq!((frames, poses.len()), (10, 10 * POSE));
    assert_eq!(poses[7], 3.5);
    assert_eq!(b.stats().pos_std[5], 6.0);
    assert!(b.style_tensors("nope").is_none() && b.start_clip("nope").is_none());
    assert_eq!(b.styles().count(), 1);
}

#[test]
fn unaligned_input_bytes_are_fine() {
    let bytes = valid();
    let mut shifted = vec![0u8; bytes.len() + 1];
    shifted[1..].copy_from_slice(&bytes);
    let b = Bundle::from_bytes(&shifted[1..]).unwrap();
    assert_eq!(b.start_clip("stand").unwrap().1[7], 3.5);
}

#[test]
fn truncated_files_are_format_errors() {
    let bytes = valid();
    expect_err(&[], is_format, "shorter than");
    expect_err(&bytes[..5], is_format, "shorter than");
    expect_err(&bytes[..100], is_format, "truncated");
    // Every cut, header or data, is an error and never a panic.
    let step = (bytes.len() / 300).max(1);
    for n in (0..bytes.len()).step_by(step) {
        assert!(
            Bundle::from_bytes(&bytes[..n]).is_err(),
            "cut at {n} accepted"
        );
    }
}

#[test]
fn trailing_garbage_is_a_format_error() {
    let mut bytes = valid();
    bytes.extend_from_slice(b"garbage");
    expect_err(&bytes, is_format, "safetensors");
}

#[test]
fn huge_header_is_rejected_before_allocation() {
    let mut bytes = valid();
    bytes[..8].copy_from_slice(&(1u64 << 40).to_le_bytes());
    expect_err(&bytes, is_format, "exceeds");
    bytes[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    expect_err(&bytes, is_format, "exceeds");
}

#[test]
fn format_version_and_metadata() {
    let m = manifest();
    let meta = |f: &str| {
        Some(BTreeMap::from([
            ("rsmt.format".to_string(), f.to_string()),
            ("rsmt.manifest".to_string(), m.to_string()),
        ]))
    };
    let b = build_with(&m, &tensors(), meta("3"));
    expect_err(&b, |e| matches!(e, Error::VersionMismatch(_)), "format `3`");
    for f in ["0", "01", "2.0", " 2", ""] {
        let b = build_with(&m, &tensors(), meta(f));
        expect_err(&b, |e| matches!(e, Error::VersionMismatch(_)), "format `");
    }
    let b = build_with(
        &m,
        &tensors(),
        Some(BTreeMap::from([("rsmt.manifest".into(), m.to_string())])),
    );
    expect_err(&b, is_format, "rsmt.format");
    let b = build_with(
        &m,
        &tensors(),
        Some(BTreeMap::from([("rsmt.format".into(), "1".into())])),
    );
    expect_err(&b, is_format, "rsmt.manifest");
    let mut extra = meta("1").unwrap();
    extra.insert("format".into(), "pt".into());
    expect_err(
        &build_with(&m, &tensors(), Some(extra)),
        is_contract,
        "`format`",
    );
    // No metadata at all.
    let views: Vec<(String, TensorView<'_>)> = vec![];
    let b = safetensors::serialize(views, None).unwrap();
    expect_err(&b, is_format, "rsmt.format");
}

#[test]
fn bad_json_and_missing_keys() {
    let meta = |s: &str| {
        Some(BTreeMap::from([
            ("rsmt.format".to_string(), "1".to_string()),
            ("rsmt.manifest".to_string(), s.to_string()),
        ]))
    };
    expect_err(
        &build_with(&manifest(), &tensors(), meta("{not json")),
        is_format,
        "rsmt.manifest",
    );
    expect_err(
        &build_with(&manifest(), &tensors(), meta("[]")),
        is_format,
        "rsmt.manifest",
    );
    for key in [
        "fps",
        "skeleton",
        "dims",
        "graphs",
        "licence",
        "provenance",
        "style_clip",
    ] {
        let b = with_manifest(|m| {
            m.as_object_mut().unwrap().remove(key);
        });
        expect_err(&b, is_format, key);
    }
    let b = with_manifest(|m| {
        m["dims"].as_object_mut().unwrap().remove("hidden");
    });
    expect_err(&b, is_format, "hidden");
    // Wrong JSON types and absurd numbers.
    expect_err(
        &with_manifest(|m| m["fps"] = json!("thirty")),
        is_format,
        "rsmt.manifest",
    );
    expect_err(
        &with_manifest(|m| m["dims"]["hidden"] = json!(-4)),
        is_format,
        "rsmt.manifest",
    );
    expect_err(
        &with_manifest(|m| m["dims"]["hidden"] = json!(1e12)),
        is_format,
        "rsmt.manifest",
    );
    expect_err(
        &with_manifest(|m| m["precision"] = json!("f64")),
        is_format,
        "rsmt.manifest",
    );
    // Unknown keys are ignored.
    assert!(Bundle::from_bytes(&with_manifest(|m| m["future"] = json!({"x": 1}))).is_ok());
}

#[test]
fn absurd_values_are_rejected() {
    expect_err(
        &with_manifest(|m| m["fps"] = json!(0.0)),
        is_contract,
        "fps",
    );
    expect_err(
        &with_manifest(|m| m["fps"] = json!(1e9)),
        is_contract,
        "fps",
    );
    expect_err(
        &with_manifest(|m| m["dims"]["hidden"] = json!(4_000_000_000u32)),
        is_contract,
        "dims.hidden",
    );
    expect_err(
        &with_manifest(|m| m["units"]["model_per_metre"] = json!(-1.0)),
        is_contract,
        "model_per_metre",
    );
    expect_err(
        &with_manifest(|m| m["durations"]["min_frames"] = json!(90)),
        is_contract,
        "durations",
    );
    expect_err(
        &with_manifest(|m| m["noise"]["t_period"] = json!(2)),
        is_contract,
        "t_period",
    );
    expect_err(
        &with_manifest(|m| m["style_clip"]["min_frames"] = json!(3)),
        is_contract,
        "style_clip",
    );
    expect_err(
        &with_manifest(|m| m["skeleton"]["offsets"][1][0] = json!(1e30)),
        is_contract,
        "offsets[1]",
    );
}

#[test]
fn skeleton_rules() {
    expect_err(
        &with_manifest(|m| m["skeleton"]["parents"] = json!([-1, 0, 2])),
        is_contract,
        "parents[2]",
    );
    expect_err(
        &with_manifest(|m| m["skeleton"]["parents"] = json!([0, 0, 0])),
        is_contract,
        "parents[0]",
    );
    expect_err(
        &with_manifest(|m| m["skeleton"]["parents"] = json!([-1, 0])),
        is_contract,
        "parents",
    );
    expect_err(
        &with_manifest(|m| m["skeleton"]["offsets"] = json!([[0, 0, 0]])),
        is_contract,
        "offsets",
    );
    expect_err(
        &with_manifest(|m| m["dims"]["joints"] = json!(4)),
        is_contract,
        "dims.joints",
    );
    expect_err(
        &with_manifest(|m| m["skeleton"]["pos_joints"] = json!([1, 0])),
        is_contract,
        "start with joint 0",
    );
    expect_err(
        &with_manifest(|m| m["skeleton"]["pos_joints"] = json!([0, 7])),
        is_contract,
        "pos_joints",
    );
    expect_err(
        &with_manifest(|m| m["skeleton"]["foot_joints"] = json!([3])),
        is_contract,
        "foot_joints",
    );
    expect_err(
        &with_manifest(|m| m["skeleton"]["facing"] = json!([1, 1])),
        is_contract,
        "facing",
    );
    expect_err(
        &with_manifest(|m| m["skeleton"]["joints"][2] = json!("Left")),
        is_contract,
        "twice",
    );
    expect_err(
        &with_manifest(|m| m["skeleton"]["ik_joints"] = json!([0])),
        is_contract,
        "ik_joints",
    );
    expect_err(
        &with_manifest(|m| m["skeleton"]["joints"] = json!([])),
        is_contract,
        "joints",
    );
}

#[test]
fn graph_declarations_must_match_the_dims() {
    expect_err(
        &with_manifest(|m| m["graphs"]["step"]["inputs"][0]["shape"] = json!(["batch", 5])),
        is_contract,
        "`pos` has shape (batch, 5), expected (batch, 6)",
    );
    expect_err(
        &with_manifest(|m| m["graphs"]["step"]["inputs"][0]["shape"] = json!([1, 6])),
        is_contract,
        "`pos`",
    );
    expect_err(
        &with_manifest(|m| m["graphs"]["target"]["inputs"][0]["dtype"] = json!("f16")),
        is_contract,
        "dtype",
    );
    expect_err(
        &with_manifest(|m| m["graphs"]["step"]["inputs"][1]["name"] = json!("velocity")),
        is_contract,
        "velocity",
    );
    expect_err(
        &with_manifest(|m| {
            m["graphs"].as_object_mut().unwrap().remove("phase");
        }),
        is_contract,
        "phase",
    );
    expect_err(
        &with_manifest(|m| m["graphs"]["bogus"] = m["graphs"]["phase"].clone()),
        is_contract,
        "unknown graph",
    );
    // Order may differ from the doc's (the runtime binds by name).
    let b = with_manifest(|m| {
        let ins = m["graphs"]["step"]["inputs"].as_array_mut().unwrap();
        ins.swap(0, 1);
    });
    assert!(Bundle::from_bytes(&b).is_ok());
}

#[test]
fn tensor_rules() {
    expect_err(
        &with_tensors(|t| drop(t.remove("graph.step"))),
        is_contract,
        "graph.step",
    );
    expect_err(
        &with_tensors(|t| drop(t.insert("graph.pae".into(), (Dtype::U8, vec![1], vec![0])))),
        is_contract,
        "graph.pae",
    );
    expect_err(
        &with_tensors(|t| drop(t.insert("graph.step".into(), (Dtype::U8, vec![0], vec![])))),
        is_contract,
        "empty",
    );
    expect_err(
        &with_tensors(|t| drop(t.insert("graph.step".into(), f32_tensor(&[2], |_| 0.0)))),
        is_contract,
        "U8",
    );
    expect_err(
        &with_tensors(|t| drop(t.insert("stats.pos_mean".into(), f32_tensor(&[3, 3], |_| 0.0)))),
        is_contract,
        "stats.pos_mean",
    );
    expect_err(
        &with_tensors(|t| drop(t.insert("stats.pos_std".into(), f32_tensor(&[JP, 3], |_| 0.0)))),
        is_contract,
        "floored",
    );
    expect_err(
        &with_tensors(|t| {
            drop(t.insert("stats.pos_mean".into(), f32_tensor(&[JP, 3], |_| f32::NAN)))
        }),
        is_contract,
        "not finite",
    );
    expect_err(
        &with_tensors(|t| drop(t.insert("start.stand".into(), f32_tensor(&[9, POSE], |_| 0.0)))),
        is_contract,
        "9 poses",
    );
    expect_err(
        &with_tensors(|t| {
            drop(t.insert("start.stand".into(), f32_tensor(&[10, POSE + 1], |_| 0.0)))
        }),
        is_contract,
        "10 + 4·J",
    );
    expect_err(
        &with_tensors(|t| {
            t.insert(
                "start.stand".into(),
                (Dtype::F16, vec![10, POSE], vec![0; 10 * POSE * 2]),
            );
        }),
        is_contract,
        "F32",
    );
    expect_err(
        &with_tensors(|t| {
            drop(t.insert(
                "style.neutral.film1_gamma".into(),
                f32_tensor(&[1, 5], |_| 0.0),
            ))
        }),
        is_contract,
        "style.neutral.film1_gamma",
    );
    expect_err(
        &with_tensors(|t| {
            drop(t.insert(
                "style.neutral.film2_keys".into(),
                f32_tensor(&[1, TP + 1, 4], |_| 0.0),
            ))
        }),
        is_contract,
        "film2_keys",
    );
    expect_err(
        &with_tensors(|t| {
            drop(t.insert(
                "style.neutral.film1_keys".into(),
                f32_tensor(&[2, TP, 4], |_| 0.0),
            ))
        }),
        is_contract,
        "film1_keys",
    );
    expect_err(
        &with_tensors(|t| drop(t.remove("style.neutral.film2_beta"))),
        is_contract,
        "film2_beta",
    );
    expect_err(
        &with_tensors(|t| {
            drop(t.insert(
                "style.other.film1_beta".into(),
                f32_tensor(&[1, 4], |_| 0.0),
            ))
        }),
        is_contract,
        "not listed",
    );
    expect_err(
        &with_tensors(|t| drop(t.insert("junk".into(), f32_tensor(&[1], |_| 0.0)))),
        is_contract,
        "`junk`",
    );
}

#[test]
fn builtin_names_follow_the_pattern() {
    for bad in ["Neutral", "", "-walk", "a b", "walk.fast", "é"] {
        let b = with_manifest(|m| m["styles"] = json!([bad]));
        expect_err(&b, is_contract, "must match");
    }
    expect_err(
        &with_manifest(|m| m["starts"] = json!(["stand", "stand"])),
        is_contract,
        "twice",
    );
    expect_err(
        &with_manifest(|m| m["starts"] = json!(["stand", "run"])),
        is_contract,
        "start.run",
    );
}

#[test]
fn corrupted_bytes_never_panic() {
    let bytes = valid();
    let mut rng = 0x2545_F491_4F6C_DD1Du64;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    for _ in 0..3000 {
        let mut b = bytes.clone();
        for _ in 0..(1 + next() % 4) {
            let i = (next() as usize) % b.len();
            b[i] = next() as u8;
        }
        let _ = Bundle::from_bytes(&b);
    }
    // Garbage ONNX bytes: a typed error from the network loader, not a panic.
    match Model::from_bytes(&bytes) {
        Err(Error::BundleFormat(m)) => assert!(m.contains("graph `"), "{m}"),
        other => panic!("expected a BundleFormat error, got {other:?}"),
    }
}

#[test]
fn from_file_errors_name_the_path() {
    let e = Bundle::from_file("/nonexistent/x.rsmt").unwrap_err();
    assert!(
        matches!(e, Error::Io(_)) && e.to_string().contains("/nonexistent/x.rsmt"),
        "{e}"
    );
}

// ------------------------------------------------------------------------------------------
// Format 2 (docs/bundle.md §1.1, §5.1, §2): digests, rotation ranges, f16 style caches.

/// `rsmt.digests` for `tensors`: every name and the SHA-256 of its bytes.
fn digests_json(tensors: &Tensors) -> String {
    let m: BTreeMap<&str, String> = tensors
        .iter()
        .map(|(k, (_, _, data))| (k.as_str(), sha256_hex(data)))
        .collect();
    serde_json::to_string(&m).unwrap()
}

fn meta_v2(manifest: &str, digests: &str) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("rsmt.format".to_string(), "2".to_string()),
        ("rsmt.manifest".to_string(), manifest.to_string()),
        ("rsmt.digests".to_string(), digests.to_string()),
    ])
}

/// A format-2 bundle of `tensors` with their true digests.
fn build_v2(manifest: &Value, tensors: &Tensors) -> Vec<u8> {
    build_with(
        manifest,
        tensors,
        Some(meta_v2(&manifest.to_string(), &digests_json(tensors))),
    )
}

/// Rotation ranges for the synthetic skeleton: identity means, ranges 0.5, 1, 0 rad.
fn rot_tensors(t: &mut Tensors) {
    t.insert(
        "stats.rot_mean".into(),
        f32_tensor(&[J, 4], |i| if i % 4 == 3 { 1.0 } else { 0.0 }),
    );
    t.insert(
        "stats.rot_range".into(),
        f32_tensor(&[J], |i| [0.5, 1.0, 0.0][i]),
    );
}

fn v2_with_tensors(edit: impl FnOnce(&mut Tensors)) -> Vec<u8> {
    let mut t = tensors();
    rot_tensors(&mut t);
    edit(&mut t);
    build_v2(&manifest(), &t)
}

/// The fixture's tensors and metadata, for re-serialising it.
fn fixture_parts() -> Option<(Tensors, BTreeMap<String, String>)> {
    let bytes = std::fs::read(fixture("tiny.rsmt")?).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let tensors = st
        .tensors()
        .into_iter()
        .map(|(k, v)| (k, (v.dtype(), v.shape().to_vec(), v.data().to_vec())))
        .collect();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let meta = meta.metadata().clone().unwrap().into_iter().collect();
    Some((tensors, meta))
}

/// Where tensor `name`'s bytes lie in a safetensors file.
fn payload_range(bytes: &[u8], name: &str) -> std::ops::Range<usize> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let h: Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let o = &h[name]["data_offsets"];
    let (a, b) = (
        o[0].as_u64().unwrap() as usize,
        o[1].as_u64().unwrap() as usize,
    );
    8 + n + a..8 + n + b
}

#[track_caller]
fn expect_corrupt(bytes: &[u8], tensor: &str) {
    let needle = format!(
        "tensor `{tensor}` is corrupt: its SHA-256 does not match rsmt.digests (the file was damaged or edited after export)"
    );
    expect_err(bytes, is_format, &needle);
}

#[test]
fn fixture_is_format_2_verified_with_rotation_ranges() {
    let Some(path) = fixture("tiny.rsmt") else {
        return;
    };
    let b = Bundle::from_file(&path).unwrap();
    assert_eq!(b.format_version(), 2);
    assert!(b.verified());
    let j = b.manifest().joint_count();
    let r = b.rot_stats().expect("the fixture has rotation ranges");
    assert_eq!(
        (r.mean.len(), r.range.len(), r.joint_count()),
        (4 * j, j, j)
    );
    // They were computed from the fixture's own start clip: every frame of it is within range.
    let (frames, poses) = b.start_clip("walk").unwrap();
    let pf = b.manifest().pose_floats();
    for f in 0..frames {
        for k in 0..j {
            let q = &poses[f * pf + 10 + 4 * k..f * pf + 14 + 4 * k];
            let a = r.angle_from_mean(k, [q[0], q[1], q[2], q[3]]).unwrap();
            assert!(
                a <= r.range[k] + 1e-3,
                "frame {f} joint {k}: {a} > {}",
                r.range[k]
            );
        }
    }
    assert!(
        r.range.iter().any(|&x| x > 0.1),
        "plausible ranges: {:?}",
        r.range
    );
}

#[test]
fn ff_bytes_in_the_step_graph_fail_the_load_naming_it() {
    let Some(path) = fixture("tiny.rsmt") else {
        return;
    };
    let mut bytes = std::fs::read(path).unwrap();
    let r = payload_range(&bytes, "graph.step");
    let at = r.start + r.len() / 2;
    bytes[at..at + 64].fill(0xFF);
    expect_corrupt(&bytes, "graph.step");
    // The model loader reports the same (it never reaches the ONNX parser).
    match Model::from_bytes(&bytes) {
        Err(Error::BundleFormat(m)) => assert!(m.contains("`graph.step` is corrupt"), "{m}"),
        other => panic!("expected BundleFormat, got {other:?}"),
    }
}

#[test]
fn a_flipped_byte_in_any_tensor_is_caught_and_named() {
    let Some(path) = fixture("tiny.rsmt") else {
        return;
    };
    let bytes = std::fs::read(path).unwrap();
    let (tensors, _) = fixture_parts().unwrap();
    assert!(tensors.keys().any(|k| k.starts_with("style.")));
    for name in tensors.keys() {
        let r = payload_range(&bytes, name);
        for at in [r.start, r.start + r.len() / 2, r.end - 1] {
            let mut b = bytes.clone();
            b[at] ^= 0x01;
            expect_corrupt(&b, name);
        }
    }
    // A style value changed to another finite value: nothing but the digest could tell.
    let mut b = bytes.clone();
    let r = payload_range(&b, "style.neutral.film1_keys");
    let v = f32::from_le_bytes(b[r.start..r.start + 4].try_into().unwrap());
    b[r.start..r.start + 4].copy_from_slice(&(v + 0.5).to_le_bytes());
    expect_corrupt(&b, "style.neutral.film1_keys");
}

#[test]
fn format_1_rebuilt_from_the_fixture_loads_unverified() {
    let Some((mut ft, meta)) = fixture_parts() else {
        return;
    };
    let v2 = Bundle::from_file(fixture("tiny.rsmt").unwrap()).unwrap();
    let man: Value = serde_json::from_str(&meta["rsmt.manifest"]).unwrap();
    let rot: Tensors = ["stats.rot_mean", "stats.rot_range"]
        .into_iter()
        .map(|k| (k.to_string(), ft.remove(k).unwrap()))
        .collect();
    let v1 = build(&man, &ft);
    let b = Bundle::from_bytes(&v1).unwrap();
    assert_eq!(b.format_version(), 1);
    assert!(!b.verified());
    assert!(b.rot_stats().is_none());
    assert_eq!(b.graph_bytes("step"), v2.graph_bytes("step"));
    assert_eq!(b.style_tensors("neutral"), v2.style_tensors("neutral"));
    assert_eq!(b.start_clip("walk"), v2.start_clip("walk"));
    assert_eq!(b.stats(), v2.stats());
    assert_eq!(b.manifest(), v2.manifest());
    // Format 1 has no digests entry and no rotation ranges.
    let mut with_digests = meta.clone();
    with_digests.insert("rsmt.format".into(), "1".into());
    expect_err(
        &build_with(&man, &ft, Some(with_digests)),
        is_contract,
        "`rsmt.digests`",
    );
    let mut all = ft.clone();
    all.extend(rot);
    expect_err(&build(&man, &all), is_contract, "need bundle format 2");
    // Format 1 reads its style caches as F32 only.
    let mut t = tensors();
    for o in STYLE_OUTPUTS {
        let (_, shape, data) = &t[&format!("style.neutral.{o}")];
        let half: Vec<u8> = data
            .chunks_exact(4)
            .flat_map(|c| {
                half::f16::from_f32(f32::from_le_bytes(c.try_into().unwrap())).to_le_bytes()
            })
            .collect();
        let shape = shape.clone();
        t.insert(format!("style.neutral.{o}"), (Dtype::F16, shape, half));
    }
    expect_err(&build(&manifest(), &t), is_contract, "must be F32, got F16");
}

#[test]
fn format_2_without_digests_is_refused() {
    let Some((tensors, mut meta)) = fixture_parts() else {
        return;
    };
    let man: Value = serde_json::from_str(&meta["rsmt.manifest"]).unwrap();
    meta.remove("rsmt.digests");
    expect_err(
        &build_with(&man, &tensors, Some(meta)),
        is_format,
        "needs the metadata entry `rsmt.digests`",
    );
    // Synthetic ones too, with and without rotation ranges.
    let m = manifest_text_v2_without_digests();
    expect_err(&m, is_format, "rsmt.digests");
}

fn manifest_text_v2_without_digests() -> Vec<u8> {
    let m = manifest();
    build_with(
        &m,
        &tensors(),
        Some(BTreeMap::from([
            ("rsmt.format".to_string(), "2".to_string()),
            ("rsmt.manifest".to_string(), m.to_string()),
        ])),
    )
}

#[test]
fn digests_must_name_exactly_the_tensors() {
    let m = manifest();
    let t = tensors();
    let mut d: BTreeMap<String, String> = serde_json::from_str(&digests_json(&t)).unwrap();
    let with = |d: &BTreeMap<String, String>| {
        build_with(
            &m,
            &t,
            Some(meta_v2(&m.to_string(), &serde_json::to_string(d).unwrap())),
        )
    };
    assert!(Bundle::from_bytes(&with(&d)).unwrap().verified());
    // A digest for a tensor the file does not have.
    let mut extra = d.clone();
    extra.insert("graph.pae".into(), sha256_hex(b"nothing"));
    expect_err(
        &with(&extra),
        is_format,
        "rsmt.digests names tensor `graph.pae`, which the bundle does not have",
    );
    // A tensor without a digest.
    let mut missing = d.clone();
    missing.remove("stats.pos_std");
    expect_err(
        &with(&missing),
        is_format,
        "tensor `stats.pos_std` has no entry in rsmt.digests",
    );
    // Malformed digests: upper case, short, not hex; digests not a JSON object of strings.
    for bad in [
        sha256_hex(&[1, 2, 3]).to_uppercase(),
        "abc".to_string(),
        "g".repeat(64),
    ] {
        d.insert("graph.step".into(), bad);
        expect_err(&with(&d), is_format, "not a lowercase hex SHA-256");
    }
    for bad in ["[]", "{\"graph.step\": 3}", "not json"] {
        expect_err(
            &build_with(&m, &t, Some(meta_v2(&m.to_string(), bad))),
            is_format,
            "rsmt.digests is not a JSON object",
        );
    }
    // A correct digest of other bytes.
    let mut other = serde_json::from_str::<BTreeMap<String, String>>(&digests_json(&t)).unwrap();
    other.insert("start.stand".into(), sha256_hex(b"other"));
    expect_corrupt(&with(&other), "start.stand");
}

#[test]
fn rotation_range_rules() {
    let b = Bundle::from_bytes(&v2_with_tensors(|_| {})).unwrap();
    let r = b.rot_stats().unwrap();
    assert_eq!(r.range, vec![0.5, 1.0, 0.0]);
    assert_eq!(r.mean_of(2), Some([0.0, 0.0, 0.0, 1.0]));
    // Without them, format 2 is fine.
    let plain = Bundle::from_bytes(&build_v2(&manifest(), &tensors())).unwrap();
    assert!(plain.verified() && plain.rot_stats().is_none());
    // Both or neither.
    for k in ["stats.rot_mean", "stats.rot_range"] {
        expect_err(
            &v2_with_tensors(|t| drop(t.remove(k))),
            is_contract,
            "both rotation-range tensors or neither",
        );
    }
    let set = |k: &'static str, v: (Dtype, Vec<usize>, Vec<u8>)| {
        v2_with_tensors(move |t| drop(t.insert(k.into(), v)))
    };
    let unit = |i: usize| if i % 4 == 3 { 1.0 } else { 0.0 };
    expect_err(
        &set("stats.rot_mean", f32_tensor(&[J + 1, 4], unit)),
        is_contract,
        "stats.rot_mean",
    );
    expect_err(
        &set("stats.rot_mean", f32_tensor(&[J, 3], unit)),
        is_contract,
        "stats.rot_mean",
    );
    expect_err(
        &set("stats.rot_range", f32_tensor(&[J, 1], |_| 0.1)),
        is_contract,
        "stats.rot_range",
    );
    expect_err(
        &set("stats.rot_mean", f32_tensor(&[J, 4], |i| 1.01 * unit(i))),
        is_contract,
        "unit quaternions",
    );
    expect_err(
        &set("stats.rot_mean", f32_tensor(&[J, 4], |_| 0.0)),
        is_contract,
        "unit quaternions",
    );
    // Within the tolerance is accepted.
    assert!(
        Bundle::from_bytes(&set(
            "stats.rot_mean",
            f32_tensor(&[J, 4], |i| 1.0009 * unit(i))
        ))
        .is_ok()
    );
    expect_err(
        &set(
            "stats.rot_mean",
            f32_tensor(&[J, 4], |i| if i == 5 { f32::NAN } else { unit(i) }),
        ),
        is_contract,
        "not finite",
    );
    for bad in [-0.01, std::f32::consts::PI + 1e-3, f32::INFINITY] {
        let v = f32_tensor(&[J], move |i| if i == 1 { bad } else { 0.2 });
        let want = if bad.is_finite() {
            "outside [0, π]"
        } else {
            "not finite"
        };
        expect_err(&set("stats.rot_range", v), is_contract, want);
    }
    assert!(
        Bundle::from_bytes(&set(
            "stats.rot_range",
            f32_tensor(&[J], |_| std::f32::consts::PI)
        ))
        .is_ok()
    );
    expect_err(
        &set("stats.rot_range", (Dtype::F16, vec![J], vec![0; 2 * J])),
        is_contract,
        "must be F32",
    );
}

#[test]
fn f16_style_caches_are_widened_in_format_2() {
    let mut want = Vec::new();
    let b = v2_with_tensors(|t| {
        for o in STYLE_OUTPUTS {
            let key = format!("style.neutral.{o}");
            let (_, shape, data) = t[&key].clone();
            let vals: Vec<f32> = data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap()) + 0.001)
                .collect();
            let half: Vec<half::f16> = vals.iter().map(|&v| half::f16::from_f32(v)).collect();
            want.push(half.iter().map(|h| h.to_f32()).collect::<Vec<f32>>());
            let bytes = half.iter().flat_map(|h| h.to_le_bytes()).collect();
            t.insert(key, (Dtype::F16, shape, bytes));
        }
    });
    let bundle = Bundle::from_bytes(&b).unwrap();
    let s = bundle.style_tensors("neutral").unwrap();
    for (i, o) in STYLE_OUTPUTS.iter().enumerate() {
        assert_eq!(s.get(o).unwrap(), &want[i][..], "{o}");
    }
    assert_eq!(s.style_frames, TP);
    // An f16 infinity is refused like an f32 one; other tensors stay F32 only.
    let inf = half::f16::INFINITY.to_le_bytes();
    expect_err(
        &v2_with_tensors(|t| {
            t.insert(
                "style.neutral.film1_beta".into(),
                (Dtype::F16, vec![1, 4], [inf; 4].concat()),
            );
        }),
        is_contract,
        "not finite",
    );
    expect_err(
        &v2_with_tensors(|t| {
            t.insert(
                "start.stand".into(),
                (Dtype::F16, vec![10, POSE], vec![0; 10 * POSE * 2]),
            );
        }),
        is_contract,
        "must be F32, got F16",
    );
    expect_err(
        &v2_with_tensors(|t| {
            t.insert(
                "style.neutral.film1_beta".into(),
                (Dtype::BF16, vec![1, 4], vec![0; 8]),
            );
        }),
        is_contract,
        "must be F32 or F16",
    );
}

#[test]
fn format_2_corruption_is_caught_before_any_other_rule() {
    // A NaN written over a start clip after export is damage, reported as such (not as a
    // non-finite pose), in the synthetic bundle as in the fixture.
    let b = v2_with_tensors(|_| {});
    let mut bad = b.clone();
    let r = payload_range(&bad, "start.stand");
    bad[r.start..r.start + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    expect_corrupt(&bad, "start.stand");
    // Any change to a tensor byte is refused as corrupt. (The header, manifest included, has no
    // digest: a change there must only never panic.)
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let mut rng = 0x9E37_79B9_7F4A_7C15u64;
    for _ in 0..500 {
        let mut c = b.clone();
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        let i = (rng as usize) % c.len();
        c[i] = c[i].wrapping_add(1 + ((rng >> 32) as u8 % 255));
        match Bundle::from_bytes(&c) {
            Err(Error::BundleFormat(m)) if i >= 8 + n => assert!(m.contains("is corrupt"), "{m}"),
            Ok(_) if i >= 8 + n => panic!("tensor byte {i} changed and accepted"),
            _ => {}
        }
    }
}

// ------------------------------------------------------------------------------------------
// The tiny fixture: real graphs.

fn fixture(name: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    if p.is_file() {
        Some(p)
    } else {
        eprintln!("SKIPPED: {} does not exist", p.display());
        None
    }
}

#[test]
fn tiny_fixture_loads_and_dry_runs() {
    let Some(path) = fixture("tiny.rsmt") else {
        return;
    };
    let bundle = Bundle::from_file(&path).unwrap();
    let m = bundle.manifest();
    assert_eq!(m.pose_floats(), 10 + 4 * m.joint_count());
    for name in &m.styles {
        let s = bundle.style_tensors(name).unwrap();
        assert!(s.style_frames >= 1);
    }
    for name in &m.starts {
        let (frames, poses) = bundle.start_clip(name).unwrap();
        assert!(frames >= 10 && poses.len() == frames * m.pose_floats());
    }
    let model = Model::from_bundle(bundle).unwrap(); // builds and dry-runs every graph
    model.nets().dry_run(model.manifest()).unwrap();
}

fn read_io(st: &SafeTensors<'_>, key: &str) -> (Vec<usize>, Vec<f32>) {
    let v = st
        .tensor(key)
        .unwrap_or_else(|_| panic!("graph_io lacks {key}"));
    assert_eq!(v.dtype(), Dtype::F32);
    let data = v
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    (v.shape().to_vec(), data)
}

#[track_caller]
fn assert_close(what: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-4 + 1e-4 * w.abs(),
            "{what}[{i}]: got {g}, expected {w}"
        );
    }
}

/// Every graph at batch 3 against the reference I/O from onnxruntime, and each row again at
/// batch 1 (batching must not change a row beyond 1e-5).
#[test]
fn graphs_match_reference_io_batched_and_alone() {
    let (Some(bundle), Some(io_path)) = (fixture("tiny.rsmt"), fixture("graph_io.safetensors"))
    else {
        return;
    };
    let model = Model::from_file(&bundle).unwrap();
    let bytes = std::fs::read(io_path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let nets = model.nets();
    let mut graphs = vec![
        ("style", &nets.style),
        ("target", &nets.target),
        ("step", &nets.step),
        ("phase", &nets.phase),
    ];
    if let Some(p) = nets.pae.as_ref() {
        graphs.push(("pae", p));
    }
    for (name, g) in graphs {
        let inputs: Vec<(Vec<usize>, Vec<f32>)> = g
            .inputs()
            .iter()
            .map(|d| read_io(&st, &format!("{name}.in.{}", d.name)))
            .collect();
        let batch = inputs[0].0[0];
        let mut sizes = Sizes::batch(batch);
        if name == "style" {
            sizes.frames = inputs[0].0[2];
        }
        if name == "step" {
            sizes.style_frames = inputs[io::step::FILM_FIRST + 2].0[1];
        }
        let mut state = g.spawn().unwrap();
        let refs: Vec<&[f32]> = inputs.iter().map(|(_, d)| d.as_slice()).collect();
        state.run(&sizes, &refs).unwrap();
        let outs: Vec<Vec<f32>> = (0..g.outputs().len())
            .map(|i| state.output(i).unwrap().to_vec())
            .collect();
        for (i, d) in g.outputs().iter().enumerate() {
            let (shape, want) = read_io(&st, &format!("{name}.out.{}", d.name));
            assert_eq!(
                state.output_shape(i).unwrap(),
                &shape[..],
                "{name}.{}",
                d.name
            );
            assert_close(&format!("{name}.{}", d.name), &outs[i], &want);
        }
        // Row by row at batch 1, on a reused state (exercises input-tensor reuse).
        let mut one = g.spawn().unwrap();
        let mut s1 = sizes;
        s1.batch = 1;
        for r in 0..batch {
            let rows: Vec<&[f32]> = inputs
                .iter()
                .map(|(_, d)| {
                    let n = d.len() / batch;
                    &d[r * n..(r + 1) * n]
                })
                .collect();
            let mut bufs: Vec<Vec<f32>> = (0..g.outputs().len())
                .map(|i| vec![0.0; g.output_len(i, &s1).unwrap_or(outs[i].len() / batch)])
                .collect();
            let mut outs1: Vec<&mut [f32]> = bufs.iter_mut().map(|b| b.as_mut_slice()).collect();
            one.run_into(&s1, &rows, &mut outs1).unwrap();
            for (i, b) in bufs.iter().enumerate() {
                let n = outs[i].len() / batch;
                for (k, (x, y)) in b.iter().zip(&outs[i][r * n..(r + 1) * n]).enumerate() {
                    assert!(
                        (x - y).abs() <= 1e-5 * (1.0 + y.abs()),
                        "{name} out {i} row {r}[{k}]: {x} vs {y}"
                    );
                }
            }
        }
    }
}

#[test]
fn graph_state_rejects_wrong_sizes() {
    let Some(bundle) = fixture("tiny.rsmt") else {
        return;
    };
    let model = Model::from_file(&bundle).unwrap();
    let g = &model.nets().target;
    let mut st = g.spawn().unwrap();
    let n = g.input_len(0, &Sizes::batch(2)).unwrap();
    let data = vec![0.0f32; n];
    assert!(matches!(
        st.run(&Sizes::batch(2), &[&data[..n - 1]]),
        Err(Error::WrongSize(_))
    ));
    assert!(matches!(
        st.run(&Sizes::batch(0), &[&data[..0]]),
        Err(Error::InvalidArgument(_))
    ));
    assert!(matches!(
        st.run(&Sizes::batch(2), &[]),
        Err(Error::InvalidArgument(_))
    ));
    assert!(st.output(0).is_err());
    st.run(&Sizes::batch(2), &[&data]).unwrap();
    assert_eq!(
        st.output_shape(0).unwrap(),
        &[2, model.manifest().dims.enc as usize][..]
    );
    // The same state serves any batch size, after failures too.
    let n5 = g.input_len(0, &Sizes::batch(5)).unwrap();
    st.run(&Sizes::batch(5), &[&vec![0.5f32; n5]]).unwrap();
    assert_eq!(st.output_shape(0).unwrap()[0], 5);
    st.run(&Sizes::batch(1), &[&data[..n / 2]]).unwrap();
    assert_eq!(st.output_shape(0).unwrap()[0], 1);
    let mut small = [0.0f32; 3];
    assert!(matches!(
        st.run_into(&Sizes::batch(2), &[&data], &mut [&mut small[..]]),
        Err(Error::WrongSize(_))
    ));
}

// ------------------------------------------------------------------------------------------
// The model part of the C API, called directly. One test, because rsmt_destroy_all clears the
// process-wide registries; no other test of this binary (tests/core) uses them.

mod c_api {
    use super::fixture;
    use rsmt::ffi::model::*;
    use rsmt::ffi::status::{RsmtStatus as S, rsmt_last_error, rsmt_status_string};
    use rsmt::ffi::{
        RSMT_ABI_VERSION, RsmtModel, rsmt_abi_version, rsmt_destroy_all, rsmt_version_string,
    };
    use std::ffi::{CStr, CString, c_char};

    fn last_error() -> String {
        let mut needed = 0usize;
        let s = unsafe { rsmt_last_error(std::ptr::null_mut(), 0, &mut needed) };
        assert_eq!(s, S::BufferTooSmall);
        let mut buf = vec![0u8; needed];
        let s = unsafe { rsmt_last_error(buf.as_mut_ptr() as *mut c_char, needed, &mut needed) };
        assert_eq!(s, S::Ok);
        CStr::from_bytes_until_nul(&buf)
            .unwrap()
            .to_str()
            .unwrap()
            .to_string()
    }

    fn name_of(
        f: unsafe extern "C" fn(RsmtModel, u32, *mut c_char, usize, *mut usize) -> S,
        m: RsmtModel,
        i: u32,
    ) -> Result<String, S> {
        let mut needed = 0usize;
        let s = unsafe { f(m, i, std::ptr::null_mut(), 0, &mut needed) };
        if s != S::BufferTooSmall {
            return Err(s);
        }
        let mut buf = vec![0u8; needed];
        let s = unsafe { f(m, i, buf.as_mut_ptr() as *mut c_char, needed, &mut needed) };
        assert_eq!(s, S::Ok);
        assert_eq!(buf[needed - 1], 0);
        Ok(String::from_utf8(buf[..needed - 1].to_vec()).unwrap())
    }

    fn info(m: RsmtModel) -> Result<RsmtModelInfo, S> {
        let mut i = RsmtModelInfo {
            struct_size: std::mem::size_of::<RsmtModelInfo>() as u32,
            ..Default::default()
        };
        match unsafe { rsmt_get_model_info(m, &mut i) } {
            S::Ok => Ok(i),
            s => Err(s),
        }
    }

    #[test]
    fn model_lifecycle_and_queries() {
        assert_eq!(rsmt_abi_version(), RSMT_ABI_VERSION);
        assert!(
            unsafe { CStr::from_ptr(rsmt_version_string()) }
                .to_str()
                .unwrap()
                .contains("tract")
        );
        assert!(!rsmt_status_string(S::BundleFormat as u32).is_null());

        // Argument errors, no fixture needed; out-params untouched.
        let mut out: RsmtModel = 77;
        assert_eq!(
            unsafe { rsmt_load_model(std::ptr::null(), &mut out) },
            S::NullArgument
        );
        assert!(last_error().contains("`path`"));
        let p = CString::new("/nonexistent.rsmt").unwrap();
        assert_eq!(
            unsafe { rsmt_load_model(p.as_ptr(), std::ptr::null_mut()) },
            S::NullArgument
        );
        assert_eq!(unsafe { rsmt_load_model(p.as_ptr(), &mut out) }, S::Io);
        assert!(last_error().contains("/nonexistent.rsmt"));
        let garbage = [0u8; 64];
        assert_eq!(
            unsafe { rsmt_load_model_from_memory(garbage.as_ptr(), garbage.len(), &mut out) },
            S::BundleFormat
        );
        assert_eq!(
            unsafe { rsmt_load_model_from_memory(std::ptr::null(), 10, &mut out) },
            S::NullArgument
        );
        // A misaligned out-pointer.
        let mut raw = [0u64; 2];
        let misaligned = unsafe { (raw.as_mut_ptr() as *mut u8).add(1) } as *mut RsmtModel;
        assert_eq!(
            unsafe { rsmt_load_model(p.as_ptr(), misaligned) },
            S::InvalidArgument
        );
        assert_eq!(out, 77);
        assert_eq!(info(0).unwrap_err(), S::NullHandle);
        assert_eq!(info(0x0100_0001_0000_0063).unwrap_err(), S::StaleHandle);
        // A character-kind value that no character has: stale, not the wrong kind.
        assert_eq!(info(0x0300_0001_0000_0000).unwrap_err(), S::StaleHandle);
        assert_eq!(rsmt_destroy_model(0), S::Ok);
        assert_eq!(rsmt_destroy_model(0x0100_0001_0000_0063), S::StaleHandle);

        let Some(path) = fixture("tiny.rsmt") else {
            return;
        };
        let cpath = CString::new(path.to_str().unwrap()).unwrap();
        let mut a: RsmtModel = 0;
        assert_eq!(
            unsafe { rsmt_load_model(cpath.as_ptr(), &mut a) },
            S::Ok,
            "{}",
            last_error()
        );
        let bytes = std::fs::read(&path).unwrap();
        let mut b: RsmtModel = 0;
        assert_eq!(
            unsafe { rsmt_load_model_from_memory(bytes.as_ptr(), bytes.len(), &mut b) },
            S::Ok
        );
        assert!(a != 0 && b != 0 && a != b);

        let ia = info(a).unwrap();
        let man = rsmt::bundle::Bundle::from_bytes(&bytes)
            .unwrap()
            .manifest()
            .clone();
        assert_eq!(ia.joint_count as usize, man.joint_count());
        assert_eq!(ia.pose_floats, 10 + 4 * ia.joint_count);
        assert_eq!(ia.pos_joint_count as usize, man.pos_joint_count());
        assert_eq!(ia.fps, man.fps);
        assert_eq!(
            (ia.min_duration_frames, ia.max_duration_frames),
            (man.durations.min_frames, man.durations.max_frames)
        );
        assert_eq!(ia.style_count as usize, man.styles.len());
        assert_eq!(ia.start_count as usize, man.starts.len());
        assert_eq!(ia.has_pae, man.graphs.contains_key("pae") as u32);
        assert_eq!(info(b).unwrap(), ia);
        // struct_size: too small is rejected, larger is fine (only known fields written).
        let mut small = RsmtModelInfo {
            struct_size: 8,
            ..Default::default()
        };
        assert_eq!(unsafe { rsmt_get_model_info(a, &mut small) }, S::WrongSize);
        assert_eq!(small.joint_count, 0);
        assert_eq!(
            unsafe { rsmt_get_model_info(a, std::ptr::null_mut()) },
            S::NullArgument
        );

        for j in 0..ia.joint_count {
            assert_eq!(
                name_of(rsmt_get_model_joint_name, a, j).unwrap(),
                man.skeleton.joints[j as usize]
            );
        }
        assert_eq!(
            name_of(rsmt_get_model_joint_name, a, ia.joint_count).unwrap_err(),
            S::InvalidArgument
        );
        for s in 0..ia.style_count {
            assert_eq!(
                name_of(rsmt_get_model_style_name, a, s).unwrap(),
                man.styles[s as usize]
            );
        }
        for s in 0..ia.start_count {
            assert_eq!(
                name_of(rsmt_get_model_start_name, a, s).unwrap(),
                man.starts[s as usize]
            );
        }
        // A short buffer: truncated, NUL-terminated, BUFFER_TOO_SMALL with the size needed.
        let mut buf = [0x55u8; 3];
        let mut needed = 0usize;
        let s = unsafe {
            rsmt_get_model_joint_name(a, 0, buf.as_mut_ptr() as *mut c_char, 3, &mut needed)
        };
        assert_eq!(s, S::BufferTooSmall);
        assert_eq!(needed, man.skeleton.joints[0].len() + 1);
        assert_eq!(
            &buf,
            &[
                man.skeleton.joints[0].as_bytes()[0],
                man.skeleton.joints[0].as_bytes()[1],
                0
            ]
        );
        let mut needed = 0usize;
        let mut nbuf = [0u8; 256];
        assert_eq!(
            unsafe {
                rsmt_get_model_licence(a, nbuf.as_mut_ptr() as *mut c_char, 256, &mut needed)
            },
            S::Ok
        );
        assert_eq!(&nbuf[..needed - 1], man.licence.as_bytes());
        assert_eq!(
            unsafe { rsmt_get_model_name(a, nbuf.as_mut_ptr() as *mut c_char, 256, &mut needed) },
            S::Ok
        );
        assert_eq!(&nbuf[..needed - 1], man.name.as_bytes());
        let mut parents = vec![0i32; man.joint_count()];
        assert_eq!(
            unsafe { rsmt_get_model_joint_parents(a, parents.as_mut_ptr(), 1, &mut needed) },
            S::BufferTooSmall
        );
        assert_eq!(needed, man.joint_count());
        assert_eq!(
            unsafe {
                rsmt_get_model_joint_parents(a, parents.as_mut_ptr(), parents.len(), &mut needed)
            },
            S::Ok
        );
        assert_eq!(parents, man.skeleton.parents);

        // A holder keeps a destroyed model alive; its handle is stale at once.
        let held = get_model(a).unwrap();
        assert_eq!(rsmt_destroy_model(a), S::Ok);
        assert_eq!(info(a).unwrap_err(), S::StaleHandle);
        assert_eq!(rsmt_destroy_model(a), S::StaleHandle);
        assert!(last_error().contains("stale model handle"));
        assert_eq!(held.manifest().joint_count(), man.joint_count());
        drop(held);

        // The embedded default model (models/default.rsmt, or the fixture where it is absent).
        let mut d: RsmtModel = 0;
        let s = unsafe { rsmt_load_default_model(&mut d) };
        if rsmt::model::default_bundle_bytes().is_some() {
            assert_eq!(s, S::Ok, "{}", last_error());
            assert!(info(d).is_ok());
        } else {
            assert_eq!(s, S::Unsupported);
            assert_eq!(d, 0);
        }

        assert_eq!(rsmt_destroy_all(), S::Ok);
        assert_eq!(info(b).unwrap_err(), S::StaleHandle);
        assert!(d == 0 || info(d).is_err());
        assert!(MODELS.is_empty());
    }
}

// ------------------------------------------------------------------------------------------
// Allocations in a steady-state run, counted per thread (tests run in parallel).

#[test]
fn steady_state_step_allocations() {
    let Some(path) = fixture("tiny.rsmt") else {
        return;
    };
    let model = Model::from_file(&path).unwrap();
    let g = &model.nets().step;
    let sf = model
        .bundle()
        .style_tensors(&model.manifest().styles[0])
        .unwrap()
        .style_frames;
    for batch in [1usize, 16] {
        let sizes = Sizes {
            batch,
            frames: 0,
            style_frames: sf,
        };
        let data: Vec<Vec<f32>> = (0..g.inputs().len())
            .map(|i| vec![0.01; g.input_len(i, &sizes).unwrap()])
            .collect();
        let refs: Vec<&[f32]> = data.iter().map(Vec::as_slice).collect();
        let mut st = g.spawn().unwrap();
        // Warm-up: allocates the input tensors (tract settles after its second run).
        st.run(&sizes, &refs).unwrap();
        st.run(&sizes, &refs).unwrap();
        let runs: Vec<(usize, usize)> = (0..3)
            .map(|_| crate::common::alloc::measure(|| st.run(&sizes, &refs).unwrap()))
            .collect();
        eprintln!(
            "step graph, batch {batch}: allocations per run (count, bytes) = {runs:?} (tract's, plus 1 of rsmt's)"
        );
        // Steady state: input tensors are reused, so runs cost the same every time.
        assert!(runs.windows(2).all(|w| w[0].0 == w[1].0), "{runs:?}");
    }
}
