//! The four coordinate conventions (src/convention.rs): round trips, the front axis, the
//! character's left, and consistency of the basis change between positions and rotations.

use glam::{Quat, Vec3};
use rsmt::convention::{Convention, pose_size};
use rsmt::geometry::{quat_apply, quat_mul, quat_normalize, yaw_quat};
use rsmt::skeleton::Skeleton;

struct Lcg(u64);
impl Lcg {
    fn f(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32) / ((1u64 << 24) as f32) * 2.0 - 1.0
    }
    fn vec3(&mut self) -> Vec3 {
        Vec3::new(self.f(), self.f(), self.f())
    }
    fn quat(&mut self) -> Quat {
        quat_normalize(Quat::from_xyzw(
            self.f(),
            self.f(),
            self.f(),
            self.f() + 1.5,
        ))
    }
}

fn close_v(a: Vec3, b: Vec3, tol: f32) -> bool {
    (a - b).abs().max_element() <= tol
}
fn close_q(a: Quat, b: Quat, tol: f32) -> bool {
    (a - b).length().min((a + b).length()) <= tol
}

/// A pose (bundle.md §6.1) with the root at `root`, facing yaw `yaw`, random local rotations.
fn make_pose(rng: &mut Lcg, j: usize, root: Vec3, yaw: f32) -> Vec<f32> {
    let mut p = Vec::with_capacity(pose_size(j));
    p.extend_from_slice(&root.to_array());
    p.extend_from_slice(&yaw_quat(yaw).to_array());
    p.extend_from_slice(&[0.0, 0.95, 0.0]);
    for _ in 0..j {
        let q = quat_normalize(Quat::IDENTITY.lerp(rng.quat(), 0.08));
        p.extend_from_slice(&q.to_array());
    }
    p
}

/// Global joint positions of a pose in whatever space it is expressed in, given the rest
/// offsets in that same space (FK with the math of `rsmt::geometry`, as the runtime does).
fn fk_pose(pose: &[f32], parents: &[i32], offsets: &[Vec3]) -> Vec<Vec3> {
    let j = parents.len();
    let v = |i: usize| Vec3::new(pose[i], pose[i + 1], pose[i + 2]);
    let q = |i: usize| Quat::from_xyzw(pose[i], pose[i + 1], pose[i + 2], pose[i + 3]);
    let root_rot = q(3);
    let mut gpos = vec![Vec3::ZERO; j];
    let mut grot = vec![Quat::IDENTITY; j];
    gpos[0] = v(0) + quat_apply(root_rot, v(7));
    grot[0] = quat_mul(root_rot, q(10));
    for k in 1..j {
        let p = parents[k] as usize;
        grot[k] = quat_mul(grot[p], q(10 + 4 * k));
        gpos[k] = gpos[p] + quat_apply(grot[p], offsets[k]);
    }
    gpos
}

#[test]
fn enum_values_and_names() {
    for (i, c) in Convention::ALL.into_iter().enumerate() {
        assert_eq!(c as u32, i as u32);
        assert_eq!(Convention::from_u32(i as u32), Some(c));
        assert_eq!(Convention::from_name(c.name()), Some(c));
    }
    assert_eq!(Convention::from_u32(4), None);
    assert_eq!(Convention::from_name("Unity"), None);
    assert_eq!(std::mem::size_of::<Convention>(), 4);
}

#[test]
fn spec_formulas() {
    let p = Vec3::new(1.0, 2.0, 3.0);
    let q = Quat::from_xyzw(0.1, 0.2, 0.3, 0.9);
    assert_eq!(Convention::Native.pos_to_engine(p), p);
    assert_eq!(Convention::Godot.pos_to_engine(p), p);
    assert_eq!(Convention::Godot.quat_to_engine(q), q);
    assert_eq!(
        Convention::Unity.pos_to_engine(p),
        Vec3::new(-1.0, 2.0, 3.0)
    );
    assert_eq!(
        Convention::Unity.quat_to_engine(q),
        Quat::from_xyzw(0.1, -0.2, -0.3, 0.9)
    );
    assert_eq!(
        Convention::Unreal.pos_to_engine(p),
        Vec3::new(300.0, -100.0, 200.0)
    );
    assert_eq!(
        Convention::Unreal.quat_to_engine(q),
        Quat::from_xyzw(-0.3, 0.1, -0.2, 0.9)
    );
}

#[test]
fn round_trips_are_identity() {
    let mut rng = Lcg(11);
    for c in Convention::ALL {
        for _ in 0..300 {
            let p = rng.vec3() * 3.0;
            let q = rng.quat();
            assert!(
                close_v(c.pos_from_engine(c.pos_to_engine(p)), p, 1e-6),
                "{c:?}"
            );
            assert!(
                close_v(
                    c.pos_to_engine(c.pos_from_engine(p)),
                    p,
                    1e-6 * c.units_per_metre()
                ),
                "{c:?}"
            );
            assert!(
                close_q(c.quat_from_engine(c.quat_to_engine(q)), q, 1e-7),
                "{c:?}"
            );
            assert!(
                close_q(c.quat_to_engine(c.quat_from_engine(q)), q, 1e-7),
                "{c:?}"
            );
        }
        // whole poses, several frames at once
        let j = 23;
        let mut poses = Vec::new();
        for f in 0..4 {
            poses.extend(make_pose(
                &mut rng,
                j,
                Vec3::new(0.3, 0.0, 0.1 * f as f32),
                0.7,
            ));
        }
        let orig = poses.clone();
        c.poses_to_engine(&mut poses, j).unwrap();
        if c != Convention::Native && c != Convention::Godot {
            assert!(
                poses.iter().zip(&orig).any(|(a, b)| a != b),
                "{c:?} changed nothing"
            );
        }
        c.poses_from_engine(&mut poses, j).unwrap();
        for (a, b) in poses.iter().zip(&orig) {
            assert!((a - b).abs() <= 1e-6, "{c:?}: {a} vs {b}");
        }
        let mut one = orig[..pose_size(j)].to_vec();
        c.pose_to_engine(&mut one).unwrap();
        c.pose_from_engine(&mut one).unwrap();
        for (a, b) in one.iter().zip(&orig) {
            assert!((a - b).abs() <= 1e-6);
        }
    }
}

#[test]
fn bad_pose_lengths_are_errors() {
    for c in Convention::ALL {
        let mut short = vec![0.0f32; 9];
        assert!(c.pose_to_engine(&mut short).is_err());
        let mut odd = vec![0.0f32; 10 + 4 * 23 + 1];
        assert!(c.pose_from_engine(&mut odd).is_err());
        let mut two = vec![0.0f32; 2 * pose_size(23)];
        assert!(c.poses_to_engine(&mut two, 22).is_err());
        assert!(c.poses_to_engine(&mut two, 23).is_ok());
        assert!(c.poses_to_engine(&mut [], 23).is_ok());
    }
}

#[test]
fn walking_forward_moves_along_the_engine_front() {
    let mut rng = Lcg(12);
    let expected_front = |c: Convention| match c {
        Convention::Native | Convention::Godot | Convention::Unity => Vec3::Z,
        Convention::Unreal => Vec3::X,
    };
    for c in Convention::ALL {
        assert_eq!(c.engine_axes().0, expected_front(c));
        // native: facing +Z (root yaw identity), walking 1.2 m/s at 30 fps along +Z
        let mut prev: Option<Vec3> = None;
        for f in 0..30 {
            let mut pose = make_pose(&mut rng, 23, Vec3::new(0.0, 0.0, 0.04 * f as f32), 0.0);
            c.pose_to_engine(&mut pose).unwrap();
            let root = Vec3::new(pose[0], pose[1], pose[2]);
            if let Some(p) = prev {
                let step = (root - p) / c.units_per_metre();
                assert!(
                    close_v(step, expected_front(c) * 0.04, 1e-6),
                    "{c:?}: step {step:?}"
                );
            }
            prev = Some(root);
            // the root rotation (identity yaw) maps the engine's front onto itself
            let rr = Quat::from_xyzw(pose[3], pose[4], pose[5], pose[6]);
            assert!(close_v(
                quat_apply(rr, expected_front(c)),
                expected_front(c),
                1e-6
            ));
        }
        // turned by a yaw, the front the root rotation gives is the converted walking direction
        let yaw = 1.1;
        let dir = quat_apply(yaw_quat(yaw), Vec3::Z);
        let mut pose = make_pose(&mut rng, 23, Vec3::ZERO, yaw);
        c.pose_to_engine(&mut pose).unwrap();
        let rr = Quat::from_xyzw(pose[3], pose[4], pose[5], pose[6]);
        assert!(
            close_v(
                quat_apply(rr, expected_front(c)),
                c.dir_to_engine(dir),
                1e-6
            ),
            "{c:?}"
        );
    }
}

#[test]
fn left_hand_stays_on_the_left() {
    let skel = Skeleton::xsens23();
    let lw = skel.index("LeftWrist").unwrap();
    let rw = skel.index("RightWrist").unwrap();
    let offsets_m: Vec<Vec3> = skel
        .offsets
        .iter()
        .map(|o| *o / skel.model_per_metre)
        .collect();
    // engine "left" = −right: unity −X, unreal −Y, godot/native +X
    let expected_left = |c: Convention| match c {
        Convention::Native | Convention::Godot => Vec3::X,
        Convention::Unity => Vec3::NEG_X,
        Convention::Unreal => Vec3::NEG_Y,
    };
    let mut rng = Lcg(13);
    for c in Convention::ALL {
        let (front, up, right) = c.engine_axes();
        assert_eq!(-right, expected_left(c));
        // handedness: native/godot right-handed (left = up × front), unity/unreal left-handed
        // (left = front × up, the cross product evaluated with the same formula)
        let right_handed = matches!(c, Convention::Native | Convention::Godot);
        let left = if right_handed {
            up.cross(front)
        } else {
            front.cross(up)
        };
        assert_eq!(left, expected_left(c), "{c:?}");

        for yaw in [0.0f32, 0.9, -2.5] {
            let native = make_pose(&mut rng, skel.num_joints(), Vec3::new(1.5, 0.0, -2.0), yaw);
            let gn = fk_pose(&native, &skel.parents, &offsets_m);
            let mut eng = native.clone();
            c.pose_to_engine(&mut eng).unwrap();
            let eng_offsets: Vec<Vec3> = offsets_m.iter().map(|&o| c.pos_to_engine(o)).collect();
            let ge = fk_pose(&eng, &skel.parents, &eng_offsets);
            // FK in engine space = converted native FK (the basis change is consistent)
            for k in 0..skel.num_joints() {
                assert!(
                    close_v(ge[k], c.pos_to_engine(gn[k]), 1e-5 * c.units_per_metre()),
                    "{c:?} joint {k}"
                );
            }
            // the character's left in the engine: the root rotation applied to the engine's left axis
            let root_rot = Quat::from_xyzw(eng[3], eng[4], eng[5], eng[6]);
            let char_left = quat_apply(root_rot, expected_left(c));
            let root = Vec3::new(eng[0], eng[1], eng[2]);
            assert!(
                (ge[lw] - root).dot(char_left) > 0.3 * c.units_per_metre(),
                "{c:?} yaw {yaw}"
            );
            assert!(
                (ge[rw] - root).dot(char_left) < -0.3 * c.units_per_metre(),
                "{c:?} yaw {yaw}"
            );
            if yaw == 0.0 {
                // facing the engine's front, the left hand is on the engine's fixed left side
                assert!((ge[lw] - root).dot(expected_left(c)) > 0.3 * c.units_per_metre());
            }
        }
    }
}

#[test]
fn rotation_and_vector_conversions_commute() {
    let mut rng = Lcg(14);
    for c in Convention::ALL {
        for _ in 0..300 {
            let q = rng.quat();
            let v = rng.vec3() * 2.0;
            let qe = c.quat_to_engine(q);
            // R' v' = (R v)'
            assert!(close_v(
                quat_apply(qe, c.pos_to_engine(v)),
                c.pos_to_engine(quat_apply(q, v)),
                1e-4
            ));
            assert!(close_v(
                quat_apply(qe, c.dir_to_engine(v)),
                c.dir_to_engine(quat_apply(q, v)),
                1e-6
            ));
            // composition is preserved: (a b)' = a' b'
            let r = rng.quat();
            assert!(close_q(
                c.quat_to_engine(quat_mul(q, r)),
                quat_mul(qe, c.quat_to_engine(r)),
                1e-6
            ));
            // the inverse direction too
            let ve = rng.vec3();
            assert!(close_v(
                quat_apply(c.quat_from_engine(q), c.dir_from_engine(ve)),
                c.dir_from_engine(quat_apply(q, ve)),
                1e-6
            ));
        }
        // a native turn to the character's left (+90° yaw: front +Z → left +X) turns the
        // engine's front towards the engine's left
        let (front, _, right) = c.engine_axes();
        let turned = quat_apply(
            c.quat_to_engine(yaw_quat(std::f32::consts::FRAC_PI_2)),
            front,
        );
        assert!(close_v(turned, -right, 1e-6), "{c:?}: {turned:?}");
    }
}
