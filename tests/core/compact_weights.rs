//! Compact weights (`ModelOptions::weights`, docs/ARCHITECTURE.md §8): the shipped model with
//! f16 or bf16 weight matrices against the same model in f32, over 40-frame roll-outs.

use std::sync::Arc;

use rsmt::batch::{BatchScratch, step_batch};
use rsmt::character::{Character, Start};
use rsmt::features::{Layout, pose_to_global};
use rsmt::model::{Model, ModelOptions};
use rsmt::nets::WeightFormat;
use rsmt::style::Style;

const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.rsmt");
const FRAMES: usize = 40;

fn load(weights: WeightFormat) -> Arc<Model> {
    Arc::new(Model::from_file_with(SHIPPED, ModelOptions { weights }).expect("the shipped model"))
}

/// A character of `m` on its first start clip in `style`, sent `metres` ahead (and `side`
/// metres to its left) to arrive in `FRAMES` frames.
fn character(m: &Arc<Model>, style: &str, metres: f32, side: f32) -> Character {
    let start = m
        .bundle()
        .starts()
        .next()
        .expect("a start clip")
        .0
        .to_string();
    let mut ch = Character::new(m.clone(), Start::Builtin(&start), 7).unwrap();
    ch.set_style(Style::builtin(m, style).unwrap()).unwrap();
    let mut target = ch.current_pose().to_vec();
    target[0] += side;
    target[2] += metres;
    ch.set_target(&target, None, None, FRAMES as f32 / m.manifest().fps)
        .unwrap();
    ch
}

/// World joint positions (cm) of each pose of a roll-out.
fn joints(lay: &Layout, poses: &[f32]) -> Vec<glam::Vec3> {
    let j = lay.joints;
    let mut all = Vec::new();
    let (mut gpos, mut grot) = (vec![glam::Vec3::ZERO; j], vec![glam::Quat::IDENTITY; j]);
    for p in poses.chunks_exact(lay.pose) {
        pose_to_global(&lay.skel, p, &mut gpos, &mut grot);
        all.extend_from_slice(&gpos);
    }
    all
}

fn roll_out(m: &Arc<Model>, style: &str, metres: f32, side: f32) -> Vec<f32> {
    let mut ch = character(m, style, metres, side);
    let mut out = vec![0.0; ch.pose_floats()];
    let mut poses = Vec::new();
    for _ in 0..FRAMES {
        ch.step(&mut out).unwrap();
        poses.extend_from_slice(&out);
    }
    poses
}

#[test]
fn compact_weights_halve_the_weight_bytes() {
    let f32_model = load(WeightFormat::F32);
    assert_eq!(f32_model.nets().compact().products, 0);
    for format in [WeightFormat::F16, WeightFormat::Bf16] {
        let m = load(format);
        assert_eq!(m.options().weights, format);
        let c = m.nets().compact();
        // Every product of the step plans reads compact weights; a few small ones of the style
        // graph (a convolution, products over a middle axis) stay f32.
        assert!(c.products >= 40, "{format}: {c:?}");
        // Half, plus the zero padding of each product's last column block.
        assert!(
            c.packed_bytes as f64 <= 0.51 * c.f32_bytes as f64,
            "{format}: {c:?}"
        );
    }
}

/// The bounds: ≤ 1 cm (f16) and ≤ 2 cm (bf16: three fewer mantissa bits, 1.45 cm measured on
/// the default model) of joint position over a 40-frame roll-out against f32, here for three
/// styles and three targets (ahead, to the side, behind).
#[test]
fn compact_weights_drift_under_a_centimetre_over_forty_frames() {
    let reference = load(WeightFormat::F32);
    let lay = reference.layout();
    let styles: Vec<String> = reference
        .bundle()
        .styles()
        .map(|(n, _)| n.to_string())
        .take(3)
        .collect();
    assert!(!styles.is_empty());
    for format in [WeightFormat::F16, WeightFormat::Bf16] {
        let m = load(format);
        let mut worst = 0.0f32;
        for style in &styles {
            for (ahead, side) in [(2.5, 0.0), (0.5, 1.5), (-1.5, 0.5)] {
                let want = joints(&lay, &roll_out(&reference, style, ahead, side));
                let got = joints(&lay, &roll_out(&m, style, ahead, side));
                let d = want
                    .iter()
                    .zip(&got)
                    .map(|(a, b)| a.distance(*b))
                    .fold(0.0, f32::max);
                assert!(d.is_finite());
                worst = worst.max(d);
            }
        }
        eprintln!("{format}: worst joint drift over {FRAMES} frames {worst:.4} cm");
        let bound = if format == WeightFormat::Bf16 {
            2.0
        } else {
            1.0
        };
        assert!(
            worst <= bound,
            "{format}: drift {worst} cm, over {bound} cm"
        );
    }
}

/// A batch of compact-weight characters equals the same characters stepped one by one, within
/// the 1e-5 the header's DETERMINISM section allows across batch compositions.
#[test]
fn a_compact_weight_batch_equals_one_by_one() {
    let m = load(WeightFormat::Bf16);
    let styles: Vec<String> = m.bundle().styles().map(|(n, _)| n.to_string()).collect();
    let targets = [(2.0, 0.0), (1.0, 1.0), (-1.0, 0.3), (0.0, -2.0), (3.0, 0.5)];
    let make = || -> Vec<Character> {
        (0..7)
            .map(|i| {
                let (a, s) = targets[i % targets.len()];
                character(&m, &styles[i % 2], a, s)
            })
            .collect()
    };
    let (mut batch, mut single) = (make(), make());
    let n = batch[0].pose_floats();
    let mut scratch = BatchScratch::new();
    let mut out = vec![0.0; batch.len() * n];
    let mut flags = vec![Default::default(); batch.len()];
    let mut one = vec![0.0; n];
    let mut worst = 0.0f32;
    for _ in 0..FRAMES {
        let mut refs: Vec<&mut Character> = batch.iter_mut().collect();
        step_batch(&mut scratch, &mut refs, &mut out, n, &mut flags).unwrap();
        for (i, ch) in single.iter_mut().enumerate() {
            ch.step(&mut one).unwrap();
            for (a, b) in one.iter().zip(&out[i * n..(i + 1) * n]) {
                worst = worst.max((a - b).abs());
            }
        }
    }
    assert!(worst <= 1e-5, "batch against one by one: {worst}");
}
