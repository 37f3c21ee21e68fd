//! The model's joint hierarchy and forward kinematics, mirroring `training/rsmt_train/skeleton.py`.
//!
//! Joint 0 is the hips and `parents[j] < j`. Offsets are stored in **model units** (cm for the
//! shipped models: `model = metres · model_per_metre`); the bundle manifest stores metres. Axes are
//! native (right-handed, +Y up, +Z front, +X left). Rotations are x, y, z, w quaternions.
//! The FK functions write into caller slices and never allocate.

use glam::{Quat, Vec3};

use crate::geometry::{quat_apply, quat_inv, quat_mul};

/// A validated skeleton. Construct it with [`Skeleton::new`]; the derived fields
/// (`rot_joints`, `one_child_joints`, `children`) are filled in there.
#[derive(Clone, Debug, PartialEq)]
pub struct Skeleton {
    /// Joint names, unique, in bundle order.
    pub names: Vec<String>,
    /// Parent per joint; `-1` for the hips (joint 0), otherwise `0 <= parents[j] < j`.
    pub parents: Vec<i32>,
    /// Rest offset of each joint from its parent, model units; `offsets[0]` is the hips' rest
    /// position above the root.
    pub offsets: Vec<Vec3>,
    /// Model units per metre (100: the networks work in cm).
    pub model_per_metre: f32,
    /// Joints whose positions the networks predict, manifest order, starting with 0.
    pub pos_joints: Vec<usize>,
    /// The other joints, ascending: their positions are rebuilt by FK (bundle.md §6.6 step 1).
    pub rot_joints: Vec<usize>,
    /// Ankles and toes.
    pub foot_joints: Vec<usize>,
    /// Left/right pairs.
    pub mirror: Vec<[usize; 2]>,
    /// `[left, right]` joints whose difference gives the facing (bundle.md §6.2).
    pub facing: [usize; 2],
    /// Joints other than the hips with exactly one child, ascending (swing/twist fix, §6.5).
    pub one_child_joints: Vec<usize>,
    /// Children of each joint, ascending.
    pub children: Vec<Vec<usize>>,
    /// Limb joints whose rotation post-processing re-derives by swing/twist from their only child
    /// (manifest `ik_joints`, optional, default empty; bundle.md §6.6). Set by [`Skeleton::with_ik_joints`].
    pub ik_joints: Vec<usize>,
}

impl Skeleton {
    /// Build and validate a skeleton. `offsets_m` are in metres (as in the manifest) and are
    /// stored as `offsets_m · model_per_metre` (product in f64, rounded to f32).
    #[allow(clippy::too_many_arguments)]
    pub fn new<S: AsRef<str>>(
        names: &[S],
        parents: &[i32],
        offsets_m: &[[f32; 3]],
        model_per_metre: f32,
        pos_joints: &[usize],
        foot_joints: &[usize],
        mirror: &[[usize; 2]],
        facing: [usize; 2],
    ) -> Result<Skeleton, String> {
        let n = names.len();
        if n < 2 {
            return Err(format!("a skeleton needs at least 2 joints, got {n}"));
        }
        let names: Vec<String> = names.iter().map(|s| s.as_ref().to_owned()).collect();
        for (j, name) in names.iter().enumerate() {
            if name.is_empty() {
                return Err(format!("joint {j} has an empty name"));
            }
            if names[..j].contains(name) {
                return Err(format!("joint name {name:?} is not unique"));
            }
        }
        if parents.len() != n {
            return Err(format!("{} parents for {n} joints", parents.len()));
        }
        if parents[0] != -1 {
            return Err(format!(
                "parents[0] must be -1 (joint 0 is the root), got {}",
                parents[0]
            ));
        }
        for (j, &p) in parents.iter().enumerate().skip(1) {
            if p < 0 || p as usize >= j {
                return Err(format!("parents[{j}] = {p}: need 0 <= parents[j] < j"));
            }
        }
        if offsets_m.len() != n {
            return Err(format!("{} offsets for {n} joints", offsets_m.len()));
        }
        if !(model_per_metre.is_finite() && model_per_metre > 0.0) {
            return Err(format!(
                "model_per_metre must be finite and positive, got {model_per_metre}"
            ));
        }
        let mut offsets = Vec::with_capacity(n);
        for (j, o) in offsets_m.iter().enumerate() {
            if !o.iter().all(|x| x.is_finite()) {
                return Err(format!("offset of joint {j} is not finite: {o:?}"));
            }
            let s = model_per_metre as f64;
            offsets.push(Vec3::new(
                (o[0] as f64 * s) as f32,
                (o[1] as f64 * s) as f32,
                (o[2] as f64 * s) as f32,
            ));
        }
        let check = |what: &str, j: usize| -> Result<(), String> {
            if j >= n {
                Err(format!("{what} joint {j} out of range (J = {n})"))
            } else {
                Ok(())
            }
        };
        if pos_joints.first() != Some(&0) {
            return Err("pos_joints must start with joint 0 (the hips)".into());
        }
        let mut is_pos = vec![false; n];
        for &j in pos_joints {
            check("pos", j)?;
            if is_pos[j] {
                return Err(format!("pos joint {j} listed twice"));
            }
            is_pos[j] = true;
        }
        for &j in foot_joints {
            check("foot", j)?;
        }
        let mut paired = vec![false; n];
        for &[a, b] in mirror {
            check("mirror", a)?;
            check("mirror", b)?;
            if a == b || paired[a] || paired[b] {
                return Err(format!(
                    "mirror pair [{a}, {b}]: joints must be distinct and in one pair only"
                ));
            }
            paired[a] = true;
            paired[b] = true;
        }
        check("facing", facing[0])?;
        check("facing", facing[1])?;
        if facing[0] == facing[1] {
            return Err("facing joints must differ".into());
        }
        let mut children = vec![Vec::new(); n];
        for (j, &p) in parents.iter().enumerate().skip(1) {
            children[p as usize].push(j);
        }
        let rot_joints = (0..n).filter(|&j| !is_pos[j]).collect();
        let one_child_joints = (1..n).filter(|&j| children[j].len() == 1).collect();
        Ok(Skeleton {
            names,
            parents: parents.to_vec(),
            offsets,
            model_per_metre,
            pos_joints: pos_joints.to_vec(),
            rot_joints,
            foot_joints: foot_joints.to_vec(),
            mirror: mirror.to_vec(),
            facing,
            one_child_joints,
            children,
            ik_joints: Vec::new(),
        })
    }

    /// Set `ik_joints` (manifest order); each must have exactly one child (skeleton.py check).
    pub fn with_ik_joints(mut self, ik_joints: &[usize]) -> Result<Skeleton, String> {
        for (i, &j) in ik_joints.iter().enumerate() {
            if j >= self.num_joints() {
                return Err(format!(
                    "ik joint {j} out of range (J = {})",
                    self.num_joints()
                ));
            }
            if self.children[j].len() != 1 {
                return Err(format!(
                    "ik joint {} must have exactly one child",
                    self.names[j]
                ));
            }
            if ik_joints[..i].contains(&j) {
                return Err(format!("ik joint {j} listed twice"));
            }
        }
        self.ik_joints = ik_joints.to_vec();
        Ok(self)
    }

    #[inline]
    pub fn num_joints(&self) -> usize {
        self.names.len()
    }

    #[inline]
    pub fn num_pos_joints(&self) -> usize {
        self.pos_joints.len()
    }

    /// Index of a joint by name.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Parent of `j`, `None` for the hips.
    #[inline]
    pub fn parent(&self, j: usize) -> Option<usize> {
        let p = self.parents[j];
        (p >= 0).then_some(p as usize)
    }

    /// `m[j]` = the mirror partner of `j` (itself when unpaired).
    pub fn mirror_map(&self) -> Vec<usize> {
        let mut m: Vec<usize> = (0..self.num_joints()).collect();
        for &[a, b] in &self.mirror {
            m[a] = b;
            m[b] = a;
        }
        m
    }

    /// Rest bone lengths `|offsets[j]|`, model units (`[0]` is the hips' rest height).
    pub fn bone_lengths(&self) -> Vec<f32> {
        self.offsets.iter().map(|o| o.length()).collect()
    }

    #[inline]
    fn check_len(&self, what: &str, len: usize) {
        assert_eq!(
            len,
            self.num_joints(),
            "{what}: expected {} joints, got {len}",
            self.num_joints()
        );
    }

    /// Forward kinematics from local rotations: `grot[0] = local[0]`,
    /// `grot[j] = grot[p] ⊗ local[j]`, `gpos[j] = gpos[p] + grot[p] · offsets[j]`, `gpos[0] = hip_pos`.
    /// `hip_pos` in model units. Panics if a slice is not J long.
    pub fn fk(&self, hip_pos: Vec3, local_rot: &[Quat], gpos: &mut [Vec3], grot: &mut [Quat]) {
        self.check_len("fk local_rot", local_rot.len());
        self.check_len("fk gpos", gpos.len());
        self.check_len("fk grot", grot.len());
        gpos[0] = hip_pos;
        grot[0] = local_rot[0];
        for j in 1..self.num_joints() {
            let p = self.parents[j] as usize;
            grot[j] = quat_mul(grot[p], local_rot[j]);
            gpos[j] = gpos[p] + quat_apply(grot[p], self.offsets[j]);
        }
    }

    /// Positions from global rotations and the hip position (bundle.md §6.6 steps 1 and 4):
    /// `gpos[j] = gpos[p] + global_rot[p] · offsets[j]`. Panics if a slice is not J long.
    pub fn fk_from_global(&self, hip_pos: Vec3, global_rot: &[Quat], gpos: &mut [Vec3]) {
        self.check_len("fk_from_global global_rot", global_rot.len());
        self.check_len("fk_from_global gpos", gpos.len());
        gpos[0] = hip_pos;
        for j in 1..self.num_joints() {
            let p = self.parents[j] as usize;
            gpos[j] = gpos[p] + quat_apply(global_rot[p], self.offsets[j]);
        }
    }

    /// Local rotations from global ones: `local[0] = global[0]`,
    /// `local[j] = global[p]⁻¹ ⊗ global[j]`. Panics if a slice is not J long.
    pub fn global_to_local(&self, global_rot: &[Quat], local_rot: &mut [Quat]) {
        self.check_len("global_to_local global_rot", global_rot.len());
        self.check_len("global_to_local local_rot", local_rot.len());
        local_rot[0] = global_rot[0];
        for j in 1..self.num_joints() {
            let p = self.parents[j] as usize;
            local_rot[j] = quat_mul(quat_inv(global_rot[p]), global_rot[j]);
        }
    }

    /// Global rotations from local ones (the rotation half of [`Skeleton::fk`]).
    pub fn local_to_global(&self, local_rot: &[Quat], global_rot: &mut [Quat]) {
        self.check_len("local_to_global local_rot", local_rot.len());
        self.check_len("local_to_global global_rot", global_rot.len());
        global_rot[0] = local_rot[0];
        for j in 1..self.num_joints() {
            let p = self.parents[j] as usize;
            global_rot[j] = quat_mul(global_rot[p], local_rot[j]);
        }
    }

    /// The 23-joint 100STYLE skeleton of skeleton.py `xsens23()` (offsets given there in cm),
    /// with `model_per_metre = 100` and its ik joints. For tests and examples.
    pub fn xsens23() -> Skeleton {
        let names = [
            "Hips",
            "LeftHip",
            "LeftKnee",
            "LeftAnkle",
            "LeftToe",
            "RightHip",
            "RightKnee",
            "RightAnkle",
            "RightToe",
            "Chest",
            "Chest2",
            "Chest3",
            "Chest4",
            "Neck",
            "Head",
            "LeftCollar",
            "LeftShoulder",
            "LeftElbow",
            "LeftWrist",
            "RightCollar",
            "RightShoulder",
            "RightElbow",
            "RightWrist",
        ];
        let parents = [
            -1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 13, 12, 15, 16, 17, 12, 19, 20, 21,
        ];
        let cm: [[f32; 3]; 23] = [
            [0., 95., 0.],
            [10., 0., 0.],
            [0., -45., 0.],
            [0., -42., 0.],
            [0., -5., 14.],
            [-10., 0., 0.],
            [0., -45., 0.],
            [0., -42., 0.],
            [0., -5., 14.],
            [0., 10., 0.],
            [0., 10., 0.],
            [0., 10., 0.],
            [0., 10., 0.],
            [0., 12., 0.],
            [0., 10., 0.],
            [4., 8., 0.],
            [14., 0., 0.],
            [28., 0., 0.],
            [25., 0., 0.],
            [-4., 8., 0.],
            [-14., 0., 0.],
            [-28., 0., 0.],
            [-25., 0., 0.],
        ];
        let m = cm.map(|o| o.map(|x| x / 100.0));
        let mirror = [
            [1, 5],
            [2, 6],
            [3, 7],
            [4, 8],
            [15, 19],
            [16, 20],
            [17, 21],
            [18, 22],
        ];
        Skeleton::new(
            &names,
            &parents,
            &m,
            100.0,
            &[0, 2, 3, 4, 6, 7, 8, 14, 16, 17, 18, 20, 21, 22],
            &[3, 4, 7, 8],
            &mirror,
            [1, 5],
        )
        .and_then(|s| s.with_ik_joints(&[1, 2, 3, 5, 6, 7, 16, 17, 20, 21]))
        .expect("xsens23 is valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{quat_normalize, yaw_quat};
    use std::f32::consts::FRAC_PI_2;

    fn close_v(a: Vec3, b: Vec3, tol: f32) -> bool {
        (a - b).abs().max_element() <= tol
    }
    fn close_q(a: Quat, b: Quat, tol: f32) -> bool {
        (a - b).length().min((a + b).length()) <= tol
    }

    struct Lcg(u64);
    impl Lcg {
        fn f(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32) / ((1u64 << 24) as f32) * 2.0 - 1.0
        }
        fn quat(&mut self) -> Quat {
            quat_normalize(Quat::from_xyzw(
                self.f(),
                self.f(),
                self.f(),
                self.f() + 2.0,
            ))
        }
    }

    #[test]
    fn derived_fields() {
        let s = Skeleton::xsens23();
        assert_eq!(s.num_joints(), 23);
        assert_eq!(s.offsets[0], Vec3::new(0.0, 95.0, 0.0));
        assert_eq!(s.offsets[16], Vec3::new(14.0, 0.0, 0.0));
        assert_eq!(s.rot_joints, vec![1, 5, 9, 10, 11, 12, 13, 15, 19]); // bundle.md §6.6 step 1
        assert_eq!(
            s.one_child_joints,
            vec![1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 15, 16, 17, 19, 20, 21]
        );
        assert_eq!(s.children[12], vec![13, 15, 19]);
        assert_eq!(s.ik_joints, vec![1, 2, 3, 5, 6, 7, 16, 17, 20, 21]);
        assert!(s.clone().with_ik_joints(&[12]).is_err()); // three children
        assert!(s.clone().with_ik_joints(&[4]).is_err()); // a leaf
        assert!(s.clone().with_ik_joints(&[1, 1]).is_err());
        assert_eq!(s.index("LeftWrist"), Some(18));
        assert_eq!(s.parent(0), None);
        assert_eq!(s.parent(13), Some(12));
        let m = s.mirror_map();
        assert_eq!((m[1], m[5], m[0], m[14]), (5, 1, 0, 14));
    }

    #[test]
    fn validation() {
        let n = ["a", "b", "c"];
        let o = [[0.0; 3]; 3];
        let ok = |names: &[&str], parents: &[i32], pos: &[usize], mirror: &[[usize; 2]], facing| {
            Skeleton::new(
                names,
                parents,
                &o[..names.len()],
                100.0,
                pos,
                &[],
                mirror,
                facing,
            )
        };
        assert!(ok(&n, &[-1, 0, 1], &[0], &[], [1, 2]).is_ok());
        assert!(ok(&n, &[0, 0, 1], &[0], &[], [1, 2]).is_err());
        assert!(ok(&n, &[-1, 2, 1], &[0], &[], [1, 2]).is_err()); // parents[j] < j
        assert!(ok(&n, &[-1, 0, -1], &[0], &[], [1, 2]).is_err());
        assert!(ok(&n, &[-1, 0], &[0], &[], [1, 2]).is_err());
        assert!(ok(&["a", "b", "a"], &[-1, 0, 1], &[0], &[], [1, 2]).is_err());
        assert!(ok(&n, &[-1, 0, 1], &[1], &[], [1, 2]).is_err());
        assert!(ok(&n, &[-1, 0, 1], &[0, 0], &[], [1, 2]).is_err());
        assert!(ok(&n, &[-1, 0, 1], &[0, 3], &[], [1, 2]).is_err());
        assert!(ok(&n, &[-1, 0, 1], &[0], &[[1, 1]], [1, 2]).is_err());
        assert!(ok(&n, &[-1, 0, 1], &[0], &[[1, 2], [2, 0]], [1, 2]).is_err());
        assert!(ok(&n, &[-1, 0, 1], &[0], &[], [1, 1]).is_err());
        assert!(ok(&n, &[-1, 0, 1], &[0], &[], [1, 3]).is_err());
        assert!(Skeleton::new(&n, &[-1, 0, 1], &o, 0.0, &[0], &[], &[], [1, 2]).is_err());
        let bad = [[0.0, f32::NAN, 0.0], [0.0; 3], [0.0; 3]];
        assert!(Skeleton::new(&n, &[-1, 0, 1], &bad, 100.0, &[0], &[], &[], [1, 2]).is_err());
    }

    #[test]
    fn fk_hand_computed() {
        let s = Skeleton::xsens23();
        let j = s.num_joints();
        let mut local = vec![Quat::IDENTITY; j];
        let (mut gp, mut gr) = (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]);
        s.fk(Vec3::new(0.0, 95.0, 0.0), &local, &mut gp, &mut gr);
        // rest pose: left ankle at (10, 95 − 45 − 42, 0), left wrist at x = 4 + 14 + 28 + 25
        assert!(close_v(gp[3], Vec3::new(10.0, 8.0, 0.0), 1e-5));
        assert!(close_v(
            gp[18],
            Vec3::new(71.0, 95.0 + 40.0 + 8.0, 0.0),
            1e-4
        ));
        // turn the hips +90° about Y: the left hip goes from +X to −Z
        local[0] = yaw_quat(FRAC_PI_2);
        s.fk(Vec3::ZERO, &local, &mut gp, &mut gr);
        assert!(close_v(gp[1], Vec3::new(0.0, 0.0, -10.0), 1e-5));
        assert!(close_q(gr[18], local[0], 1e-6));
    }

    #[test]
    fn fk_consistency() {
        let s = Skeleton::xsens23();
        let j = s.num_joints();
        let mut rng = Lcg(7);
        for _ in 0..50 {
            let local: Vec<Quat> = (0..j).map(|_| rng.quat()).collect();
            let hip = Vec3::new(rng.f(), rng.f() + 1.0, rng.f()) * 50.0;
            let (mut gp, mut gr) = (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]);
            s.fk(hip, &local, &mut gp, &mut gr);
            let mut gp2 = vec![Vec3::ZERO; j];
            s.fk_from_global(hip, &gr, &mut gp2);
            let mut gr2 = vec![Quat::IDENTITY; j];
            s.local_to_global(&local, &mut gr2);
            let mut back = vec![Quat::IDENTITY; j];
            s.global_to_local(&gr, &mut back);
            for k in 0..j {
                assert!(close_v(gp[k], gp2[k], 1e-4));
                assert_eq!(gr[k], gr2[k]);
                assert!(close_q(back[k], local[k], 1e-5));
                if let Some(p) = s.parent(k) {
                    // bone lengths are preserved
                    assert!(((gp[k] - gp[p]).length() - s.offsets[k].length()).abs() < 1e-4);
                }
            }
        }
    }
}
