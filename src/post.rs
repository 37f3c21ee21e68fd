//! Output post-processing (docs/bundle.md §6.6); mirrors `rsmt_train/post.py`.
//!
//! Shapes the emitted pose only: the raw network state is what the sampler is fed back.
//! Inputs and outputs are in the transition's canonical frame, cm. No allocation per frame.

use glam::{Quat, Vec3};

use crate::geometry::{
    EPS32, normalize, quat_apply, quat_between, quat_mul, quat_normalize, sixd_from_slice,
    sixd_to_quat,
};
use crate::skeleton::Skeleton;

#[derive(Debug, Clone, Copy)]
struct IkJoint {
    j: usize,
    child: usize,
    /// `normalize(offset[child])` and its secondary axis.
    o: Vec3,
    a: Vec3,
}

/// Per-skeleton constants of the post-processing, computed once.
#[derive(Debug, Clone)]
pub struct Post {
    lengths: Vec<f32>,
    predicted: Vec<bool>,
    ik: Vec<IkJoint>,
}

/// Secondary axis of a bone direction: `o × ŷ` if `o` is closer to x̂ than to ŷ, else `o × x̂`.
pub fn secondary_axis(o: Vec3) -> Vec3 {
    let o = normalize(o);
    let r = if o.x.abs() > o.y.abs() {
        Vec3::Y
    } else {
        Vec3::X
    };
    normalize(o.cross(r))
}

impl Post {
    pub fn new(skel: &Skeleton) -> Post {
        let mut predicted = vec![false; skel.num_joints()];
        for &j in &skel.pos_joints {
            predicted[j] = true;
        }
        let ik = skel
            .ik_joints
            .iter()
            .map(|&j| {
                let child = skel.children[j][0];
                let off = skel.offsets[child];
                IkJoint {
                    j,
                    child,
                    o: normalize(off),
                    a: secondary_axis(off),
                }
            })
            .collect();
        Post {
            lengths: skel.bone_lengths(),
            predicted,
            ik,
        }
    }

    /// One frame: predicted pos-joint positions `p` (`3·Jp`) and 6D rotations `r6` (`6·J`) →
    /// global positions `x` and rotations `q` (J each), canonical cm.
    pub fn run(&self, skel: &Skeleton, p: &[f32], r6: &[f32], x: &mut [Vec3], q: &mut [Quat]) {
        let nj = skel.num_joints();
        for (j, qj) in q[..nj].iter_mut().enumerate() {
            *qj = sixd_to_quat(&sixd_from_slice(&r6[6 * j..]));
        }
        for (i, &j) in skel.pos_joints.iter().enumerate() {
            x[j] = Vec3::new(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
        }
        // 1. positions of the rotation-only joints by FK from their parents
        for j in 1..nj {
            if !self.predicted[j] {
                let pj = skel.parents[j] as usize;
                x[j] = x[pj] + quat_apply(q[pj], skel.offsets[j]);
            }
        }
        // 2. bone-length projection, root outwards
        for j in 1..nj {
            let pj = skel.parents[j] as usize;
            let d = x[j] - x[pj];
            let n = d.length().max(EPS32);
            x[j] = x[pj] + d / n * self.lengths[j];
        }
        // 3. swing/twist for limb joints
        for ik in &self.ik {
            let d = normalize(x[ik.child] - x[ik.j]);
            let swing = quat_between(ik.o, d);
            let t = quat_apply(swing, ik.a);
            let s = quat_apply(q[ik.j], ik.a);
            let s = s - s.dot(d) * d;
            q[ik.j] = quat_normalize(quat_mul(quat_between(t, s), swing));
        }
        // 4. final FK from the hip
        let hip = x[0];
        skel.fk_from_global(hip, &q[..nj], &mut x[..nj]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::quat_to_6d;

    #[test]
    fn a_rest_pose_comes_back_unchanged() {
        let skel = Skeleton::xsens23();
        let j = skel.num_joints();
        let rot = vec![Quat::IDENTITY; j];
        let mut gpos = vec![Vec3::ZERO; j];
        skel.fk_from_global(Vec3::new(1.0, 95.0, -2.0), &rot, &mut gpos);
        let p: Vec<f32> = skel
            .pos_joints
            .iter()
            .flat_map(|&k| gpos[k].to_array())
            .collect();
        let r6: Vec<f32> = rot.iter().flat_map(|q| quat_to_6d(*q)).collect();
        let (mut x, mut q) = (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]);
        Post::new(&skel).run(&skel, &p, &r6, &mut x, &mut q);
        for k in 0..j {
            assert!(
                (x[k] - gpos[k]).length() < 1e-4,
                "joint {k}: {} vs {}",
                x[k],
                gpos[k]
            );
            assert!(
                q[k].dot(Quat::IDENTITY).abs() > 1.0 - 1e-6,
                "joint {k}: {}",
                q[k]
            );
        }
    }

    #[test]
    fn bones_keep_their_rest_lengths_and_limbs_point_at_their_children() {
        let skel = Skeleton::xsens23();
        let j = skel.num_joints();
        // A bent, stretched prediction: pos joints displaced, rotations random-ish.
        let mut gpos = vec![Vec3::ZERO; j];
        let rot: Vec<Quat> = (0..j)
            .map(|k| quat_normalize(Quat::from_xyzw(0.1 * k as f32, 0.3, -0.2, 1.0)))
            .collect();
        skel.fk_from_global(Vec3::new(0.0, 90.0, 0.0), &rot, &mut gpos);
        let p: Vec<f32> = skel
            .pos_joints
            .iter()
            .enumerate()
            .flat_map(|(i, &k)| (gpos[k] + Vec3::splat(0.7 * i as f32)).to_array())
            .collect();
        let r6: Vec<f32> = rot.iter().flat_map(|q| quat_to_6d(*q)).collect();
        let (mut x, mut q) = (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]);
        let post = Post::new(&skel);
        post.run(&skel, &p, &r6, &mut x, &mut q);
        let lengths = skel.bone_lengths();
        for k in 1..j {
            let pk = skel.parents[k] as usize;
            let len = (x[k] - x[pk]).length();
            assert!(
                (len - lengths[k]).abs() < 1e-3,
                "bone {k}: {len} vs {}",
                lengths[k]
            );
        }
        for ik in &post.ik {
            let d = normalize(x[ik.child] - x[ik.j]);
            let want = normalize(quat_apply(q[ik.j], skel.offsets[ik.child]));
            assert!(d.dot(want) > 1.0 - 1e-5, "joint {}: {d} vs {want}", ik.j);
        }
    }
}
