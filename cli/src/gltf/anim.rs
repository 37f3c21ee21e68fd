//! Animations: joint tracks written as one new glTF animation, and a file's animation sampled
//! back into model poses at a frame rate.

use std::sync::Arc;

use glam::{Quat, Vec3};
use gltf_json as json;
use json::validation::Checked::Valid;
use rsmt::convention::Convention;
use rsmt::geometry::{quat_fix_continuity, quat_normalize, quat_slerp};
use rsmt::model::Model;
use rsmt::pose_io::PoseIo;
use rsmt::retarget::RetargetMap;

use super::GltfError;
use super::asset::Asset;
use super::skin::SkinRig;

/// Per-frame local transforms of some nodes, frame-major, to be written as one animation.
#[derive(Clone, Debug, Default)]
pub struct Tracks {
    /// The animated nodes.
    pub nodes: Vec<usize>,
    /// Whether each node gets a translation channel (all get a rotation channel).
    pub translated: Vec<bool>,
    /// `frames × nodes` rotations and translations.
    pub rotations: Vec<Quat>,
    pub translations: Vec<Vec3>,
}

/// Adds `tracks` to `asset` as the animation `name`: linear channels, one key per frame at
/// `fps` frames per second from time 0, rotations made continuous (no sign flips between keys).
/// Returns the new animation's index.
pub fn add_animation(asset: &mut Asset, name: &str, fps: f32, tracks: &Tracks) -> usize {
    let n = tracks.nodes.len();
    let frames = tracks.rotations.len() / n.max(1);
    let times: Vec<f32> = (0..frames)
        .map(|f| (f as f64 / fps as f64) as f32)
        .collect();
    // Data: times, then per node its rotations and (when translated) its translations.
    let mut parts: Vec<(Vec<f32>, json::accessor::Type)> =
        vec![(times, json::accessor::Type::Scalar)];
    for (i, &translated) in tracks.translated.iter().enumerate() {
        let mut q: Vec<Quat> = (0..frames).map(|f| tracks.rotations[f * n + i]).collect();
        quat_fix_continuity(&mut q);
        parts.push((
            q.iter().flat_map(|q| q.to_array()).collect(),
            json::accessor::Type::Vec4,
        ));
        if translated {
            let t = (0..frames).flat_map(|f| tracks.translations[f * n + i].to_array());
            parts.push((t.collect(), json::accessor::Type::Vec3));
        }
    }
    let bytes: Vec<u8> = parts
        .iter()
        .flat_map(|(v, _)| v.iter().flat_map(|x| x.to_le_bytes()))
        .collect();
    let buffer = asset.push_buffer(bytes);
    let mut offset = 0;
    let mut accessors = Vec::with_capacity(parts.len());
    for (values, type_) in &parts {
        accessors.push(asset.push_f32_accessor(buffer, offset, values, *type_));
        offset += values.len() * 4;
    }
    let input = accessors[0];
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    let mut next = accessors[1..].iter();
    for (i, &translated) in tracks.translated.iter().enumerate() {
        let paths = if translated {
            &[
                json::animation::Property::Rotation,
                json::animation::Property::Translation,
            ][..]
        } else {
            &[json::animation::Property::Rotation][..]
        };
        for &path in paths {
            let Some(&output) = next.next() else { break };
            let sampler = json::Index::push(
                &mut samplers,
                json::animation::Sampler {
                    extensions: None,
                    extras: Default::default(),
                    input,
                    interpolation: Valid(json::animation::Interpolation::Linear),
                    output,
                },
            );
            channels.push(json::animation::Channel {
                sampler,
                target: json::animation::Target {
                    extensions: None,
                    extras: Default::default(),
                    node: json::Index::new(tracks.nodes[i] as u32),
                    path: Valid(path),
                },
                extensions: None,
                extras: Default::default(),
            });
        }
    }
    let index = asset.root.animations.len();
    asset.root.push(json::Animation {
        extensions: None,
        extras: Default::default(),
        channels,
        name: Some(name.to_string()),
        samplers,
    });
    index
}

/// The most frames a clip read from a file may have (an hour at 30 fps): a longer span is an
/// error, not an allocation.
const MAX_CLIP_FRAMES: usize = 108_000;

/// One channel of a file's animation, read and checked.
struct Channel {
    node: usize,
    property: ::gltf::animation::Property,
    step: bool,
    times: Vec<f32>,
    /// 3 or 4 floats per key.
    values: Vec<f32>,
}

impl Channel {
    fn width(&self) -> usize {
        self.values.len() / self.times.len()
    }

    /// The value at time `t` (clamped to the keys): linear (slerp for rotations) or step.
    fn sample(&self, t: f32, out: &mut [f32]) {
        let w = self.width();
        let k = self.times.partition_point(|&x| x <= t).max(1) - 1;
        let key = |i: usize| &self.values[i * w..(i + 1) * w];
        if self.step || k + 1 >= self.times.len() || t <= self.times[k] {
            out.copy_from_slice(key(k));
            return;
        }
        let f = (t - self.times[k]) / (self.times[k + 1] - self.times[k]);
        if w == 4 {
            let (a, b) = (Quat::from_slice(key(k)), Quat::from_slice(key(k + 1)));
            out.copy_from_slice(&quat_slerp(a, b, f).to_array());
        } else {
            for c in 0..w {
                out[c] = key(k)[c] + (key(k + 1)[c] - key(k)[c]) * f;
            }
        }
    }
}

fn accessor_error(a: &::gltf::Accessor, what: &str, problem: &str) -> GltfError {
    GltfError(format!(
        "accessor {} ({what}) {problem}; re-export the animation with plain float keys",
        a.index()
    ))
}

/// Reads one channel, checking its accessors' kinds: times scalar f32; translations and scales
/// VEC3 f32; rotations VEC4 f32 or normalized 8/16-bit integers. Sparse accessors and
/// cubic-spline samplers are refused.
fn read_channel(
    ch: &::gltf::animation::Channel,
    buffers: &[Vec<u8>],
    what: &str,
) -> Result<Option<Channel>, GltfError> {
    use ::gltf::accessor::{DataType, Dimensions};
    use ::gltf::animation::{Interpolation, Property};
    let property = ch.target().property();
    if property == Property::MorphTargetWeights {
        return Ok(None);
    }
    let sampler = ch.sampler();
    let step = match sampler.interpolation() {
        Interpolation::Linear => false,
        Interpolation::Step => true,
        Interpolation::CubicSpline => {
            return Err(GltfError(format!(
                "{what} is a cubic-spline curve, which is not supported; bake it with linear \
                 interpolation"
            )));
        }
    };
    let (input, output) = (sampler.input(), sampler.output());
    for (a, role) in [(&input, "key times"), (&output, "key values")] {
        let what = format!("{what} {role}");
        if a.sparse().is_some() {
            return Err(accessor_error(
                a,
                &what,
                "is sparse, which is not supported",
            ));
        }
        if a.count() == 0 {
            return Err(accessor_error(a, &what, "has no keys"));
        }
    }
    if input.data_type() != DataType::F32 || input.dimensions() != Dimensions::Scalar {
        return Err(accessor_error(
            &input,
            &format!("{what} key times"),
            "is not scalar float",
        ));
    }
    let float_vec = |dims| output.data_type() == DataType::F32 && output.dimensions() == dims;
    let ok = match property {
        Property::Rotation => {
            output.dimensions() == Dimensions::Vec4
                && (output.data_type() == DataType::F32
                    || (output.normalized()
                        && matches!(
                            output.data_type(),
                            DataType::I8 | DataType::U8 | DataType::I16 | DataType::U16
                        )))
        }
        _ => float_vec(Dimensions::Vec3),
    };
    if !ok {
        return Err(accessor_error(
            &output,
            &format!("{what} key values"),
            &format!(
                "holds {:?} {:?} values, not a supported {property:?} type",
                output.dimensions(),
                output.data_type()
            ),
        ));
    }
    if input.count() != output.count() {
        return Err(GltfError(format!(
            "{what}: {} key times but {} key values",
            input.count(),
            output.count()
        )));
    }
    let broken = |a: &::gltf::Accessor| {
        GltfError(format!(
            "broken buffer: accessor {} ({what}) reaches past the end of its buffer",
            a.index()
        ))
    };
    let reader = ch.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
    let times: Vec<f32> = match reader.read_inputs() {
        Some(it) => it.collect(),
        None => return Err(broken(&input)),
    };
    let values: Vec<f32> = match reader.read_outputs() {
        Some(::gltf::animation::util::ReadOutputs::Rotations(r)) => {
            r.into_f32().flatten().collect()
        }
        Some(::gltf::animation::util::ReadOutputs::Translations(t))
        | Some(::gltf::animation::util::ReadOutputs::Scales(t)) => t.flatten().collect(),
        _ => return Err(broken(&output)),
    };
    if times.len() != input.count()
        || values.len() != output.count() * output.dimensions().multiplicity()
    {
        return Err(broken(&output));
    }
    if !times.iter().chain(&values).all(|x| x.is_finite()) {
        return Err(GltfError(format!("{what} has non-finite keys")));
    }
    if property == Property::Rotation
        && values
            .chunks_exact(4)
            .any(|q| Quat::from_slice(q).length() < 1e-6)
    {
        return Err(GltfError(format!("{what} has a zero-length rotation key")));
    }
    if times.windows(2).any(|w| w[1] <= w[0]) {
        return Err(GltfError(format!("{what}: key times do not increase")));
    }
    Ok(Some(Channel {
        node: ch.target().node().index(),
        property,
        step,
        times,
        values,
    }))
}

/// A file's animation on one of its skins, sampled into model poses.
#[derive(Clone, Debug)]
pub struct Clip {
    /// The animation's name (or `animation N`).
    pub animation: String,
    /// Frames per second: the animation's key rate (the median step between keys).
    pub fps: f32,
    pub frames: usize,
    /// `frames × (10 + 4·J)` native model poses, metres.
    pub poses: Vec<f32>,
}

impl Clip {
    /// The first animation of `asset` that moves the joints of `rig`, sampled at its key rate
    /// from its first key to its last and put through `map` (the rig's) onto `model`.
    pub fn read(
        asset: &Asset,
        rig: &SkinRig,
        map: &RetargetMap,
        model: &Model,
    ) -> Result<Clip, GltfError> {
        let doc = asset.document()?;
        let joint_nodes: Vec<usize> = rig.joints.clone();
        let Some(anim) = doc.animations().find(|a| {
            a.channels()
                .any(|c| joint_nodes.contains(&c.target().node().index()))
        }) else {
            return Err(GltfError(format!(
                "the file has no animation of skin {}'s joints",
                rig.skin_name
            )));
        };
        let label = anim
            .name()
            .map_or_else(|| format!("animation {}", anim.index()), str::to_string);
        let mut channels = Vec::new();
        for (i, ch) in anim.channels().enumerate() {
            let what = format!("animation {label} channel {i}");
            if let Some(c) = read_channel(&ch, &asset.buffers, &what)? {
                if c.property == ::gltf::animation::Property::Scale && rig.is_in_skeleton(c.node) {
                    let rest = rig.rest_locals()[c.node].s;
                    if c.values
                        .iter()
                        .any(|&s| (s - rest).abs() > 1e-4 * rest.abs().max(1.0))
                    {
                        return Err(GltfError(format!(
                            "{what} animates the scale of {}, which is not supported",
                            rig.node_name(c.node)
                        )));
                    }
                    continue;
                }
                channels.push(c);
            }
        }
        let (t0, t1) = channels
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), c| {
                (a.min(c.times[0]), b.max(c.times[c.times.len() - 1]))
            });
        let mut steps: Vec<f32> = channels
            .iter()
            .flat_map(|c| c.times.windows(2).map(|w| w[1] - w[0]))
            .collect();
        steps.sort_by(f32::total_cmp);
        let fps = match steps.get(steps.len() / 2) {
            Some(&dt) if dt > 0.0 => 1.0 / dt,
            _ => {
                return Err(GltfError(format!(
                    "animation {label} has a single key: a clip needs frames"
                )));
            }
        };
        // Frames k/fps after the first key, up to the last one (within a tenth of a frame).
        let span = (t1 as f64 - t0 as f64) * fps as f64;
        if !(span < MAX_CLIP_FRAMES as f64) {
            return Err(GltfError(format!(
                "animation {label} spans {:.0} frames at its {fps} keys per second, more than \
                 the {MAX_CLIP_FRAMES} a clip may have",
                span + 1.0
            )));
        }
        let frames = (span + 0.1).floor() as usize + 1;
        let n = model.layout().pose;
        let mut poses = vec![0.0; frames * n];
        let rest = rig.rest_locals();
        let mut locals = rest.to_vec();
        let mut scratch = map.scratch();
        let mut v = [0.0f32; 4];
        for (f, pose) in poses.chunks_exact_mut(n).enumerate() {
            locals.copy_from_slice(rest);
            let t = t0 + f as f32 / fps;
            for c in &channels {
                let w = c.width();
                c.sample(t, &mut v[..w]);
                let l = &mut locals[c.node];
                match c.property {
                    ::gltf::animation::Property::Rotation => {
                        l.r = quat_normalize(Quat::from_slice(&v));
                    }
                    _ => l.t = Vec3::from_slice(&v[..3]),
                }
            }
            rig.model_pose(model, map, &locals, &mut scratch, pose)?;
        }
        if !poses.iter().all(|x| x.is_finite()) {
            return Err(GltfError(format!(
                "animation {label} moves the joints out of range (its poses overflow)"
            )));
        }
        Ok(Clip {
            animation: label,
            fps,
            frames,
            poses,
        })
    }
}

/// Model poses → the node tracks of `rig`'s joints through `map` (rig poses by the runtime's
/// pose conversion).
pub fn rig_tracks(
    rig: &SkinRig,
    map: &Arc<RetargetMap>,
    poses: &[f32],
    pose_floats: usize,
) -> Result<Tracks, GltfError> {
    let mut io = PoseIo::new(Convention::Native, Some(map.clone()));
    let k = rig.joints.len();
    let frames = poses.len() / pose_floats;
    let mut rig_pose = vec![0.0; map.rig_pose_floats()];
    let mut tracks = Tracks {
        nodes: rig.joints.clone(),
        translated: (0..k).map(|b| rig.translated(map, b)).collect(),
        rotations: vec![Quat::IDENTITY; frames * k],
        translations: vec![Vec3::ZERO; frames * k],
    };
    for (f, pose) in poses.chunks_exact(pose_floats).enumerate() {
        io.from_model(pose, &mut rig_pose)
            .map_err(|e| GltfError(e.to_string()))?;
        rig.node_locals(
            map,
            &rig_pose,
            &mut tracks.rotations[f * k..(f + 1) * k],
            &mut tracks.translations[f * k..(f + 1) * k],
        );
    }
    Ok(tracks)
}
