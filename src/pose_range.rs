//! The joint rotations a model was trained on, to flag poses outside them.
//!
//! A bundle (format 2) may carry, per joint, the mean of its local rotation over the training
//! frames and the largest angle any training frame's rotation made with that mean
//! (`stats.rot_mean`, `stats.rot_range`, docs/bundle.md). A pose is outside the range when some
//! joint's local rotation is farther from its mean than that angle plus [`MARGIN`]: no training
//! frame came that close to it, which is how broken poses show (knees bent backwards, a head
//! turned round).

use glam::Quat;

use crate::error::{Error, Result};

/// Angle past a joint's training range before a pose counts as outside it, radians (15°).
pub const MARGIN: f32 = 0.2618;

#[derive(Debug, Clone)]
pub struct PoseRange {
    /// Per joint: the mean local rotation (unit) and the largest training angle from it plus
    /// [`MARGIN`], as the cosine of half that angle (compared against `|dot|`).
    mean: Vec<Quat>,
    cos_half_limit: Vec<f32>,
}

impl PoseRange {
    /// From `mean` (`4·J` floats, x y z w) and `range` (J angles, radians in [0, π]).
    pub fn new(mean: &[f32], range: &[f32]) -> Result<PoseRange> {
        if mean.len() != 4 * range.len() {
            return Err(Error::BundleFormat(format!(
                "rotation ranges: {} mean floats for {} joints",
                mean.len(),
                range.len()
            )));
        }
        let mean = mean
            .chunks_exact(4)
            .map(|q| Quat::from_slice(q).normalize())
            .collect();
        let cos_half_limit = range
            .iter()
            .map(|&a| {
                let limit = (a + MARGIN).min(std::f32::consts::PI);
                (0.5 * limit).cos()
            })
            .collect();
        Ok(PoseRange {
            mean,
            cos_half_limit,
        })
    }

    /// The first joint of a native pose (`10 + 4·J` floats) whose local rotation is outside its
    /// range, and its angle from the mean in radians.
    pub fn outside(&self, pose: &[f32]) -> Option<(usize, f32)> {
        for (j, (m, &lim)) in self.mean.iter().zip(&self.cos_half_limit).enumerate() {
            let q = Quat::from_slice(&pose[10 + 4 * j..14 + 4 * j]);
            let len = q.length();
            let d = (m.dot(q) / len).abs();
            if d < lim {
                return Some((j, 2.0 * d.min(1.0).acos()));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_joint_past_its_range_and_margin_is_outside() {
        // Two joints: the first may turn 30° from identity, the second 90° from a 40° bend.
        let bend = Quat::from_rotation_x(40f32.to_radians());
        let mean = [0.0, 0.0, 0.0, 1.0, bend.x, bend.y, bend.z, bend.w];
        let r = PoseRange::new(&mean, &[30f32.to_radians(), 90f32.to_radians()]).unwrap();
        let pose = |a: Quat, b: Quat| {
            let mut p = vec![0.0; 18];
            p[10..14].copy_from_slice(&a.to_array());
            p[14..18].copy_from_slice(&b.to_array());
            p
        };
        let within = Quat::from_rotation_y(40f32.to_radians()); // 30° + 15° margin
        assert_eq!(r.outside(&pose(within, bend)), None);
        let past = Quat::from_rotation_y(50f32.to_radians());
        let (j, a) = r.outside(&pose(past, bend)).unwrap();
        assert_eq!(j, 0);
        assert!((a.to_degrees() - 50.0).abs() < 1e-3);
        // Sign and length do not matter.
        let scaled = [
            -2.0 * within.x,
            -2.0 * within.y,
            -2.0 * within.z,
            -2.0 * within.w,
        ];
        assert_eq!(r.outside(&pose(Quat::from_slice(&scaled), bend)), None);
        let far = bend * Quat::from_rotation_x(110f32.to_radians());
        assert_eq!(r.outside(&pose(Quat::IDENTITY, far)).map(|o| o.0), Some(1));
        assert!(PoseRange::new(&mean[..4], &[0.1, 0.2]).is_err());
    }
}
