//! Styles: the eight caches of the `style` graph (docs/bundle.md §4.1), computed once per style
//! clip and shared (immutable, behind `Arc`) by any number of characters of one model.

use std::sync::{Arc, Weak};

use glam::{Quat, Vec3};

use crate::bundle::STYLE_OUTPUTS;
use crate::error::{Error, Result, check_finite};
use crate::features::{Layout, check_pose_values, pose_to_global, style_features};
use crate::geometry::{quat_normalize, quat_slerp};
use crate::model::Model;
use crate::nets::Sizes;

/// Built-in styles in use, so that characters of one model share one copy of each.
struct Shared {
    model: Weak<Model>,
    name: String,
    style: Weak<Style>,
}
static BUILTIN: parking_lot::Mutex<Vec<Shared>> = parking_lot::Mutex::new(Vec::new());

/// An encoded style. Gamma/beta hold `style` floats; keys/values `T' × style`, row-major.
#[derive(Debug)]
pub struct Style {
    name: Option<String>,
    style_frames: usize,
    caches: [Vec<f32>; 8],
    model: Weak<Model>,
}

impl Style {
    /// A built-in style of the bundle by name. While any user holds it, every call for the same
    /// model and name returns the same shared `Arc` (the caches are copied once).
    pub fn builtin(model: &Arc<Model>, name: &str) -> Result<Arc<Style>> {
        let mut shared = BUILTIN.lock();
        shared.retain(|e| e.style.strong_count() > 0 && e.model.strong_count() > 0);
        if let Some(s) = shared
            .iter()
            .find(|e| std::ptr::eq(e.model.as_ptr(), Arc::as_ptr(model)) && e.name == name)
            .and_then(|e| e.style.upgrade())
        {
            return Ok(s);
        }
        let cache = model.bundle().style_tensors(name).ok_or_else(|| {
            Error::InvalidArgument(format!(
                "no built-in style `{name}`; this model has {:?}",
                model.manifest().styles
            ))
        })?;
        let style = Arc::new(Style {
            name: Some(name.to_string()),
            style_frames: cache.style_frames,
            caches: cache.tensors.clone(),
            model: Arc::downgrade(model),
        });
        shared.push(Shared {
            model: Arc::downgrade(model),
            name: name.to_string(),
            style: Arc::downgrade(&style),
        });
        Ok(style)
    }

    /// Encodes a clip of poses (`frames × (10 + 4·J)` floats, native convention, metres) at
    /// `fps` into a style, running the `style` graph once. A clip at another frame rate is first
    /// resampled to the model's (lerp of positions, slerp of rotations). After resampling it must
    /// have between the manifest's `style_clip.min_frames` (at least 10) and `max_frames` poses.
    pub fn encode(model: &Arc<Model>, clip: &[f32], fps: f32) -> Result<Arc<Style>> {
        let layout = model.layout();
        let n = layout.pose;
        if clip.is_empty() || !clip.len().is_multiple_of(n) {
            return Err(Error::WrongSize(format!(
                "style clip: {} floats is not a whole number of {n}-float poses",
                clip.len()
            )));
        }
        check_pose_values("style clip", clip, n)?;
        if !(fps.is_finite() && fps > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "style clip fps = {fps} must be finite and positive"
            )));
        }
        let frames_in = clip.len() / n;
        let frames = clip_length(layout, frames_in, fps)?;
        let resampled;
        let poses = if frames == frames_in && (fps - layout.fps).abs() <= 1e-6 * layout.fps {
            clip
        } else {
            resampled = resample_poses(clip, n, fps, layout.fps, frames);
            &resampled[..]
        };
        let j = layout.joints;
        let mut gpos = vec![Vec3::ZERO; frames * j];
        let mut grot = vec![Quat::IDENTITY; frames * j];
        for (f, pose) in poses.chunks_exact(n).enumerate() {
            pose_to_global(
                &layout.skel,
                pose,
                &mut gpos[f * j..(f + 1) * j],
                &mut grot[f * j..(f + 1) * j],
            );
        }
        let cols = frames - 1;
        let mut x = vec![0.0f32; layout.style_channels * cols];
        style_features(&layout.skel, &gpos, &grot, &mut x);
        let graph = &model.nets().style;
        let mut state = graph.spawn()?;
        let sizes = Sizes {
            batch: 1,
            frames: cols,
            style_frames: 0,
        };
        state
            .run(&sizes, &[&x])
            .map_err(|e| e.context("encoding a style"))?;
        let style_frames = state
            .output_shape(crate::nets::io::style::FILM1_KEYS)?
            .get(1)
            .copied()
            .unwrap_or(0);
        let mut caches: [Vec<f32>; 8] = Default::default();
        for (i, c) in caches.iter_mut().enumerate() {
            let v = state.output(i)?;
            check_finite(STYLE_OUTPUTS[i], v)
                .map_err(|e| Error::Inference(format!("style graph output: {e}")))?;
            *c = v.to_vec();
        }
        Style::from_parts(model, None, style_frames, caches)
    }

    /// A style from its caches (for a restored state); checks every length.
    pub(crate) fn from_parts(
        model: &Arc<Model>,
        name: Option<String>,
        style_frames: usize,
        caches: [Vec<f32>; 8],
    ) -> Result<Arc<Style>> {
        let w = model.manifest().dims.style as usize;
        if style_frames == 0 {
            return Err(Error::InvalidArgument(
                "a style needs at least one key frame".into(),
            ));
        }
        for (i, c) in caches.iter().enumerate() {
            let want = if i % 4 < 2 { w } else { style_frames * w };
            if c.len() != want {
                return Err(Error::WrongSize(format!(
                    "style cache `{}` has {} floats, expected {want}",
                    STYLE_OUTPUTS[i],
                    c.len()
                )));
            }
            check_finite(STYLE_OUTPUTS[i], c)?;
        }
        Ok(Arc::new(Style {
            name,
            style_frames,
            caches,
            model: Arc::downgrade(model),
        }))
    }

    /// The built-in name, `None` for an encoded clip.
    pub fn name(&self) -> Option<&str> {
        self.name.as_deref()
    }
    /// T', the key/value frames.
    pub fn style_frames(&self) -> usize {
        self.style_frames
    }
    /// The eight caches in [`STYLE_OUTPUTS`] order.
    pub fn caches(&self) -> &[Vec<f32>; 8] {
        &self.caches
    }
    /// Whether this style was made for `model` (the same `Model`, or one with an identical manifest).
    pub fn is_for(&self, model: &Arc<Model>) -> bool {
        if std::ptr::eq(self.model.as_ptr(), Arc::as_ptr(model)) {
            return true;
        }
        self.model
            .upgrade()
            .is_some_and(|m| m.manifest() == model.manifest())
    }
}

/// The poses a clip of `frames_in` poses at `fps` has at the model's rate, or the error when
/// that is outside the model's range of style-clip lengths. It reads no pose, so a caller can
/// refuse an over-long clip before touching its buffer.
pub fn clip_length(layout: &Layout, frames_in: usize, fps: f32) -> Result<usize> {
    let frames = resampled_frames(frames_in, fps, layout.fps);
    if frames < layout.style_min_frames || frames > layout.style_max_frames {
        return Err(Error::InvalidArgument(format!(
            "style clip: {frames_in} poses at {fps} fps give {frames} poses at the model's {} fps; \
             between {} and {} are accepted",
            layout.fps, layout.style_min_frames, layout.style_max_frames
        )));
    }
    Ok(frames)
}

/// Poses after resampling `frames_in` poses from `from_fps` to `to_fps`: the model frames that
/// fall within the clip's time span (a frame within 1e-4 of the end counts).
pub fn resampled_frames(frames_in: usize, from_fps: f32, to_fps: f32) -> usize {
    if frames_in == 0 {
        return 0;
    }
    let span = (frames_in - 1) as f64 / from_fps as f64 * to_fps as f64;
    (span + 1e-4).floor().min(1e9) as usize + 1
}

/// Resamples poses (`n` floats each) to `frames` poses at `to_fps`: positions (root, hips offset)
/// lerp, rotations slerp (shorter path) between the two nearest input poses.
pub fn resample_poses(
    clip: &[f32],
    n: usize,
    from_fps: f32,
    to_fps: f32,
    frames: usize,
) -> Vec<f32> {
    let frames_in = clip.len() / n;
    let mut out = vec![0.0f32; frames * n];
    for (k, o) in out.chunks_exact_mut(n).enumerate() {
        let t = k as f64 * from_fps as f64 / to_fps as f64;
        let i = (t.floor() as usize).min(frames_in - 1);
        let f = if i + 1 >= frames_in {
            0.0
        } else {
            (t - i as f64).clamp(0.0, 1.0) as f32
        };
        let a = &clip[i * n..(i + 1) * n];
        let b = &clip[(i + 1).min(frames_in - 1) * n..][..n];
        lerp_pose(a, b, f, o);
    }
    out
}

/// Interpolates two poses: root position and hips offset lerp, every quaternion slerps.
pub fn lerp_pose(a: &[f32], b: &[f32], t: f32, out: &mut [f32]) {
    let n = a.len();
    for i in (0..3).chain(7..10) {
        out[i] = a[i] + (b[i] - a[i]) * t;
    }
    let q =
        |s: &[f32], o: usize| quat_normalize(Quat::from_xyzw(s[o], s[o + 1], s[o + 2], s[o + 3]));
    let mut o = 3;
    while o + 4 <= n {
        let r = quat_slerp(q(a, o), q(b, o), t);
        out[o..o + 4].copy_from_slice(&r.to_array());
        o = if o == 3 { 10 } else { o + 4 };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::model::test_fixture as model;

    #[test]
    fn resampling_keeps_the_time_span() {
        assert_eq!(resampled_frames(61, 60.0, 30.0), 31);
        assert_eq!(resampled_frames(30, 30.0, 30.0), 30);
        assert_eq!(resampled_frames(25, 24.0, 30.0), 31);
        let n = 14;
        let mut clip = vec![0.0f32; 3 * n];
        for (f, p) in clip.chunks_exact_mut(n).enumerate() {
            p[0] = f as f32;
            p[6] = 1.0;
            p[13] = 1.0;
        }
        let out = resample_poses(&clip, n, 1.0, 2.0, 5);
        let xs: Vec<f32> = out.chunks_exact(n).map(|p| p[0]).collect();
        assert_eq!(xs, vec![0.0, 0.5, 1.0, 1.5, 2.0]);
    }

    #[test]
    fn encoding_the_walk_clip_gives_finite_caches_of_the_declared_sizes() {
        let m = model();
        let (frames, poses) = m.bundle().start_clip("walk").unwrap();
        let s = Style::encode(&m, poses, m.manifest().fps).unwrap();
        assert_eq!(s.style_frames(), frames - 1 - 8);
        let w = m.manifest().dims.style as usize;
        assert_eq!(s.caches()[0].len(), w);
        assert_eq!(s.caches()[2].len(), s.style_frames() * w);
        assert!(s.is_for(&m) && s.name().is_none());
        // The same clip at double rate (every pose twice, interpolated) encodes nearly the same.
        let n = m.manifest().pose_floats();
        let fast = resample_poses(poses, n, 30.0, 60.0, resampled_frames(frames, 30.0, 60.0));
        let s2 = Style::encode(&m, &fast, 60.0).unwrap();
        assert_eq!(s2.style_frames(), s.style_frames());
        let err = s.caches()[0]
            .iter()
            .zip(&s2.caches()[0])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(
            err < 1e-3,
            "gamma differs by {err} after a 60 fps round trip"
        );
    }

    #[test]
    fn bad_clips_are_rejected_with_the_reason() {
        let m = model();
        let (_, poses) = m.bundle().start_clip("walk").unwrap();
        let n = m.manifest().pose_floats();
        let e = Style::encode(&m, &poses[..5 * n], 30.0).unwrap_err();
        assert!(e.to_string().contains("between"), "{e}");
        assert!(matches!(
            Style::encode(&m, &poses[..n * 10 + 1], 30.0),
            Err(Error::WrongSize(_))
        ));
        let mut bad = poses.to_vec();
        bad[17] = f32::NAN;
        assert!(matches!(
            Style::encode(&m, &bad, 30.0),
            Err(Error::NotFinite(_))
        ));
        assert!(Style::encode(&m, poses, 0.0).is_err());
        assert!(Style::builtin(&m, "nope").is_err());
        let b = Style::builtin(&m, "neutral").unwrap();
        assert_eq!(b.name(), Some("neutral"));
        assert!(
            Arc::ptr_eq(&b, &Style::builtin(&m, "neutral").unwrap()),
            "built-ins are shared"
        );
        assert_eq!(b.style_frames(), 111);
    }
}
