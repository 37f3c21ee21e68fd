//! Retargeting through the C API: a rig that is the model's skeleton in other rest frames, at
//! 1.3 times its size, with extra bones (a root above the hips, a finger), described in the
//! Unity convention, drives a character whose world-space joint motion must equal, within
//! 1 mm (after dividing out the scale), that of a twin character on the model's own joints:
//! steps, batch steps, pushed frames, targets, style clips, root motion. Then the error paths,
//! and allocations: a retargeted step allocates no more than a plain one.
//!
//! The registries are process-wide, so the tests take one lock and run one at a time.

use std::ffi::{CString, c_char};
use std::ptr::null;

use glam::{Quat, Vec3};
use rsmt::convention::Convention;
use rsmt::features::pose_to_global;
use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::*;
use rsmt::ffi::model::*;
use rsmt::ffi::retarget::*;
use rsmt::ffi::style::*;
use rsmt::ffi::*;
use rsmt::geometry::quat_from_axis_angle;
use rsmt::skeleton::Skeleton;

#[path = "common/alloc.rs"]
mod alloc_count;
#[path = "common/ffi.rs"]
mod ffi_helpers;
use alloc_count::allocs;
use ffi_helpers::{fails, load_fixture as load, ok, serial, target_desc};

fn skeleton(m: RsmtModel) -> Skeleton {
    get_model(m).unwrap().skeleton().clone()
}

const SCALE: f32 = 1.3;
const CONV: Convention = Convention::Unity;

/// The test rig, native: names, parents, rest local rotations and offsets (rig lengths).
struct TestRig {
    names: Vec<CString>,
    parents: Vec<i32>,
    rot: Vec<Quat>,
    off: Vec<Vec3>,
    /// Rig bone of each model joint.
    bone: Vec<usize>,
}

/// A root bone at the origin (turned, so that the hips' local frame is not the root's), then
/// the model's joints in random rest frames at `SCALE`, then a finger under the left wrist.
fn test_rig(skel: &Skeleton) -> TestRig {
    let n = skel.num_joints();
    let mut seed = 12345u64;
    let mut f = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 40) as f32) / ((1u64 << 24) as f32) * 2.0 - 1.0
    };
    let root_rot = Quat::from_rotation_y(0.4);
    let frames: Vec<Quat> = (0..n)
        .map(|_| {
            let axis = Vec3::new(f(), f(), f()).normalize_or(Vec3::Y);
            quat_from_axis_angle(axis, f() * 3.0)
        })
        .collect();
    let mut names = vec![CString::new("root").unwrap()];
    let mut parents = vec![-1];
    let mut rot = vec![root_rot];
    let mut off = vec![Vec3::ZERO];
    for j in 0..n {
        let o = skel.offsets[j] / skel.model_per_metre * SCALE;
        names.push(CString::new(skel.names[j].as_str()).unwrap());
        match skel.parent(j) {
            None => {
                parents.push(0);
                rot.push(root_rot.inverse() * frames[0]);
                off.push(root_rot.inverse() * o);
            }
            Some(p) => {
                parents.push(p as i32 + 1);
                rot.push(frames[p].inverse() * frames[j]);
                off.push(frames[p].inverse() * o);
            }
        }
    }
    let wrist = skel.index("LeftWrist").unwrap();
    names.push(CString::new("LeftIndex1").unwrap());
    parents.push(wrist as i32 + 1);
    rot.push(Quat::from_rotation_x(0.3));
    off.push(Vec3::new(0.0, 0.08, 0.0));
    TestRig {
        names,
        parents,
        rot,
        off,
        bone: (1..=n).collect(),
    }
}

/// The rig's C descriptor in `CONV`; the vectors it points into are returned with it.
fn rig_desc(r: &TestRig) -> (RsmtRigDesc, Vec<*const c_char>, Vec<f32>, Vec<f32>) {
    let names: Vec<*const c_char> = r.names.iter().map(|c| c.as_ptr()).collect();
    let rot: Vec<f32> = r
        .rot
        .iter()
        .flat_map(|q| CONV.quat_to_engine(*q).to_array())
        .collect();
    let off: Vec<f32> = r
        .off
        .iter()
        .flat_map(|o| CONV.pos_to_engine(*o).to_array())
        .collect();
    let mut d = RsmtRigDesc {
        struct_size: std::mem::size_of::<RsmtRigDesc>() as u32,
        ..Default::default()
    };
    ok(unsafe { rsmt_rig_desc_default(&mut d) });
    d.convention = CONV as u32;
    d.bone_count = r.names.len() as u32;
    d.bone_names = names.as_ptr();
    d.parents = r.parents.as_ptr();
    d.rest_rotations = rot.as_ptr();
    d.rest_offsets = off.as_ptr();
    (d, names, rot, off)
}

fn create_retarget(m: RsmtModel, r: &TestRig) -> RsmtRetarget {
    let (d, _n, _r, _o) = rig_desc(r);
    let mut h = 0;
    ok(unsafe { rsmt_create_retarget(m, &d, &mut h) });
    h
}

/// World positions (native, metres) of a rig pose in `CONV`, by FK over the rig's rest
/// offsets, divided by the scale.
fn rig_world(r: &TestRig, hips: usize, pose: &[f32]) -> Vec<Vec3> {
    let mut p = pose.to_vec();
    CONV.pose_from_engine(&mut p).unwrap();
    let k = r.names.len();
    let (mut g, mut x) = (vec![Quat::IDENTITY; k], vec![Vec3::ZERO; k]);
    for b in 0..k {
        // parents come first in this rig
        let l = Quat::from_slice(&p[10 + 4 * b..]).normalize();
        let o = if b == hips {
            Vec3::from_slice(&p[7..10])
        } else {
            r.off[b]
        };
        if r.parents[b] < 0 {
            g[b] = l;
            x[b] = o;
        } else {
            let q = r.parents[b] as usize;
            g[b] = g[q] * l;
            x[b] = x[q] + g[q] * o;
        }
    }
    let root = Quat::from_slice(&p[3..7]);
    let rp = Vec3::from_slice(&p[0..3]);
    x.iter().map(|v| (rp + root * *v) / SCALE).collect()
}

fn model_world(skel: &Skeleton, pose: &[f32]) -> Vec<Vec3> {
    let n = skel.num_joints();
    let (mut gp, mut gr) = (vec![Vec3::ZERO; n], vec![Quat::IDENTITY; n]);
    pose_to_global(skel, pose, &mut gp, &mut gr);
    gp.iter().map(|v| *v / skel.model_per_metre).collect()
}

/// Largest distance (metres) between the model's joints and their rig bones.
fn world_gap(skel: &Skeleton, r: &TestRig, model_pose: &[f32], rig_pose: &[f32]) -> f32 {
    let a = model_world(skel, model_pose);
    let b = rig_world(r, r.bone[0], rig_pose);
    (0..skel.num_joints())
        .map(|j| (a[j] - b[r.bone[j]]).length())
        .fold(0.0, f32::max)
}

fn character(m: RsmtModel, conv: u32, rt: RsmtRetarget) -> RsmtCharacter {
    let mut d = RsmtCharacterDesc {
        struct_size: std::mem::size_of::<RsmtCharacterDesc>() as u32,
        ..Default::default()
    };
    ok(unsafe { rsmt_character_desc_default(&mut d) });
    d.seed = 7;
    d.convention = conv;
    d.retarget = rt;
    let mut c = 0;
    ok(unsafe { rsmt_create_character(m, &d, &mut c) });
    c
}

fn step(c: RsmtCharacter, n: usize) -> (Vec<f32>, u32) {
    let mut out = vec![0.0f32; n];
    let mut f = 0u32;
    ok(unsafe { rsmt_step(c, out.as_mut_ptr(), n, &mut f) });
    (out, f)
}

/// A native model pose → a rig pose in `CONV`.
fn to_rig(rt: RsmtRetarget, native_pose: &[f32], rig_floats: usize) -> Vec<f32> {
    let mut model_pose = native_pose.to_vec();
    CONV.pose_to_engine(&mut model_pose).unwrap();
    let mut out = vec![0.0; rig_floats];
    ok(unsafe {
        rsmt_retarget_to_rig(
            rt,
            CONV as u32,
            model_pose.as_ptr(),
            model_pose.len(),
            out.as_mut_ptr(),
            out.len(),
        )
    });
    out
}

fn info(rt: RsmtRetarget) -> RsmtRetargetInfo {
    let mut i = RsmtRetargetInfo {
        struct_size: std::mem::size_of::<RsmtRetargetInfo>() as u32,
        ..Default::default()
    };
    ok(unsafe { rsmt_get_retarget_info(rt, &mut i) });
    i
}

fn set_target(c: RsmtCharacter, target: &[f32], seconds: f32) {
    ok(unsafe { rsmt_set_target(c, &target_desc(target, seconds)) });
}

#[test]
fn a_rig_in_other_rest_frames_and_scale_moves_as_the_model_within_a_millimetre() {
    let _g = serial();
    ok(rsmt_destroy_all());
    let m = load();
    let skel = skeleton(m);
    let rig = test_rig(&skel);
    let rt = create_retarget(m, &rig);
    let ri = info(rt);
    let n = 10 + 4 * skel.num_joints();
    let nr = ri.pose_floats as usize;
    assert_eq!(ri.bone_count as usize, skel.num_joints() + 2);
    assert_eq!(nr, 10 + 4 * (skel.num_joints() + 2));
    assert_eq!(ri.matched_bones as usize, skel.num_joints());
    assert_eq!(ri.hips_bone, 1);
    assert!((ri.scale - SCALE).abs() < 1e-4, "{}", ri.scale);
    for (bone, want) in [(0u32, -1), (1, 0), (ri.bone_count - 1, -1), (5, 4)] {
        let mut j = 99;
        ok(unsafe { rsmt_get_retarget_bone_joint(rt, bone, &mut j) });
        assert_eq!(j, want, "bone {bone}");
    }

    let plain = character(m, RSMT_CONVENTION_NATIVE, 0);
    let rigged = character(m, CONV as u32, rt);
    // the handle may go: the character keeps the map
    let rt2 = create_retarget(m, &rig);
    ok(rsmt_destroy_retarget(rt));

    let (p0, _) = step(plain, n);
    let (r0, _) = step(rigged, nr);
    let gap0 = world_gap(&skel, &rig, &p0, &r0);
    assert!(gap0 < 1e-3, "at rest: {gap0} m");

    // the same target, 1.5 m ahead: in model joints for one, in the rig for the other
    let mut target = p0.clone();
    target[2] += 1.5;
    set_target(plain, &target, 1.0);
    set_target(rigged, &to_rig(rt2, &target, nr), 1.0);
    let mut worst = 0.0f32;
    let mut frames = 0;
    loop {
        let (p, fp) = step(plain, n);
        let (r, fr) = step(rigged, nr);
        assert_eq!(fp, fr);
        worst = worst.max(world_gap(&skel, &rig, &p, &r));
        // root motion is in the rig's scale
        let (mut dp, mut dr) = ([0.0f32; 3], [0.0f32; 4]);
        let (mut ep, mut er) = ([0.0f32; 3], [0.0f32; 4]);
        ok(unsafe { rsmt_get_root_motion(plain, dp.as_mut_ptr(), dr.as_mut_ptr()) });
        ok(unsafe { rsmt_get_root_motion(rigged, ep.as_mut_ptr(), er.as_mut_ptr()) });
        let want = CONV.pos_to_engine(Vec3::from_array(dp) * SCALE);
        assert!(
            (Vec3::from_array(ep) - want).length() < 1e-4,
            "{ep:?} {want:?} {dp:?}"
        );
        frames += 1;
        if fp & RSMT_FLAG_ARRIVED != 0 {
            break;
        }
        assert!(frames < 200);
    }
    assert!(worst < 1e-3, "transition: {worst} m");
    // it moved: the test compares motion, not two poses at rest
    let (p_end, _) = step(plain, n);
    assert!((p_end[2] - p0[2]).abs() > 0.1, "{} {}", p_end[2], p0[2]);

    // pushed frames come in from the rig
    let mut pushed = p_end.clone();
    pushed[0] += 0.2;
    ok(unsafe { rsmt_push_frame(plain, pushed.as_ptr(), n) });
    let pushed_rig = to_rig(rt2, &pushed, nr);
    ok(unsafe { rsmt_push_frame(rigged, pushed_rig.as_ptr(), nr) });
    let mut t2 = pushed.clone();
    t2[0] -= 1.0;
    set_target(plain, &t2, 0.8);
    set_target(rigged, &to_rig(rt2, &t2, nr), 0.8);

    // batch: both characters in one call (the rig's pose is longer; n_each fits both)
    let stride = nr.max(n);
    let mut worst = 0.0f32;
    for _ in 0..30 {
        let hs = [plain, rigged];
        let mut outs = vec![0.0f32; 2 * stride];
        let mut flags = [0u32; 2];
        ok(unsafe {
            rsmt_step_batch(
                hs.as_ptr(),
                2,
                outs.as_mut_ptr(),
                stride,
                flags.as_mut_ptr(),
                std::ptr::null_mut(),
            )
        });
        assert_eq!(flags[0], flags[1]);
        worst = worst.max(world_gap(
            &skel,
            &rig,
            &outs[..n],
            &outs[stride..stride + nr],
        ));
    }
    assert!(worst < 1e-3, "batch after pushed frames: {worst} m");

    // a style clip given in the rig: the same style as the clip in model joints
    let model = get_model(m).unwrap();
    let (frames, clip) = model.bundle().start_clip("walk").unwrap();
    let clip = clip.to_vec();
    let mut clip_rig = Vec::with_capacity(frames * nr);
    for p in clip.chunks_exact(n) {
        clip_rig.extend(to_rig(rt2, p, nr));
    }
    let view = |poses: &[f32], pf: usize, conv: u32, rt: RsmtRetarget| RsmtClipView {
        struct_size: std::mem::size_of::<RsmtClipView>() as u32,
        frames: frames as u32,
        pose_floats: pf as u32,
        fps: 30.0,
        poses: poses.as_ptr(),
        convention: conv,
        retarget: rt,
    };
    ok(unsafe { rsmt_set_style_clip(plain, &view(&clip, n, 0, 0)) });
    ok(unsafe { rsmt_set_style_clip(rigged, &view(&clip_rig, nr, CONV as u32, rt2)) });
    let mut st = 0;
    ok(unsafe { rsmt_create_style(m, &view(&clip_rig, nr, CONV as u32, rt2), &mut st) });
    let mut worst = 0.0f32;
    for _ in 0..10 {
        let (p, _) = step(plain, n);
        let (r, _) = step(rigged, nr);
        worst = worst.max(world_gap(&skel, &rig, &p, &r));
    }
    assert!(worst < 1e-3, "after a style clip: {worst} m");

    // a start history given in the rig
    let mut d = RsmtCharacterDesc {
        struct_size: std::mem::size_of::<RsmtCharacterDesc>() as u32,
        ..Default::default()
    };
    ok(unsafe { rsmt_character_desc_default(&mut d) });
    d.convention = CONV as u32;
    d.retarget = rt2;
    d.history = clip_rig.as_ptr();
    d.history_frames = frames as u32;
    d.pose_floats = nr as u32;
    let mut from_history = 0;
    ok(unsafe { rsmt_create_character(m, &d, &mut from_history) });
    let (h, _) = step(from_history, nr);
    let last = &clip[(frames - 1) * n..];
    assert!(world_gap(&skel, &rig, last, &h) < 1e-3);
    ok(rsmt_destroy_all());
}

#[test]
fn retarget_errors_leave_nothing_behind() {
    let _g = serial();
    ok(rsmt_destroy_all());
    let m = load();
    let m2 = load();
    let skel = skeleton(m);
    let rig = test_rig(&skel);
    let (good, names, rot, off) = rig_desc(&rig);
    let mut h: RsmtRetarget = 42;
    let create = |d: &RsmtRigDesc, h: &mut RsmtRetarget| unsafe { rsmt_create_retarget(m, d, h) };

    fails(
        unsafe { rsmt_create_retarget(m, null(), &mut h) },
        S::NullArgument,
    );
    fails(
        unsafe { rsmt_create_retarget(m, &good, std::ptr::null_mut()) },
        S::NullArgument,
    );
    let mut d = good;
    d.struct_size = 8;
    fails(create(&d, &mut h), S::WrongSize);
    let mut d = good;
    d.bone_count = 0;
    fails(create(&d, &mut h), S::InvalidArgument);
    let mut d = good;
    d.parents = null();
    fails(create(&d, &mut h), S::NullArgument);
    let mut d = good;
    d.convention = 9;
    fails(create(&d, &mut h), S::InvalidArgument);
    let mut bad_rot = rot.clone();
    bad_rot[5] = f32::NAN;
    let mut d = good;
    d.rest_rotations = bad_rot.as_ptr();
    fails(create(&d, &mut h), S::NotFinite);
    let mut bad_off = off.clone();
    bad_off[4] = f32::INFINITY;
    let mut d = good;
    d.rest_offsets = bad_off.as_ptr();
    fails(create(&d, &mut h), S::NotFinite);
    let mut d = good;
    d.scale = -1.0;
    fails(create(&d, &mut h), S::InvalidArgument);
    let mut d = good;
    d.scale = f32::NAN;
    fails(create(&d, &mut h), S::NotFinite);
    // a repeated name, a cycle
    let mut dup = names.clone();
    dup[3] = dup[2];
    let mut d = good;
    d.bone_names = dup.as_ptr();
    let e = fails(create(&d, &mut h), S::InvalidArgument);
    assert!(e.contains("not unique"), "{e}");
    let mut cyc = rig.parents.clone();
    cyc[0] = 1;
    let mut d = good;
    d.parents = cyc.as_ptr();
    let e = fails(create(&d, &mut h), S::InvalidArgument);
    assert!(e.contains("cycle"), "{e}");
    // no hips: every bone renamed
    let other: Vec<CString> = (0..names.len())
        .map(|i| CString::new(format!("bone{i}")).unwrap())
        .collect();
    let other_p: Vec<*const c_char> = other.iter().map(|c| c.as_ptr()).collect();
    let mut d = good;
    d.bone_names = other_p.as_ptr();
    let e = fails(create(&d, &mut h), S::InvalidArgument);
    assert!(e.contains("hips"), "{e}");
    // ... which an explicit pair fixes
    let pair = [c"Hips".as_ptr(), other_p[1]];
    d.pairs = pair.as_ptr();
    d.pair_count = 1;
    let mut fixed = 0;
    ok(create(&d, &mut fixed));
    assert_eq!(info(fixed).matched_bones, 1);
    let bad_pair = [c"NoSuchJoint".as_ptr(), other_p[1]];
    d.pairs = bad_pair.as_ptr();
    fails(create(&d, &mut h), S::InvalidArgument);
    d.pairs = null();
    fails(create(&d, &mut h), S::NullArgument);
    assert_eq!(h, 42, "out is unchanged on error");

    let rt = create_retarget(m, &rig);
    let nr = info(rt).pose_floats as usize;
    let n = 10 + 4 * skel.num_joints();
    // info and bone queries
    let mut i = RsmtRetargetInfo {
        struct_size: 4,
        ..Default::default()
    };
    fails(unsafe { rsmt_get_retarget_info(rt, &mut i) }, S::WrongSize);
    let mut j = 5;
    fails(
        unsafe { rsmt_get_retarget_bone_joint(rt, nr as u32, &mut j) },
        S::InvalidArgument,
    );
    fails(
        unsafe { rsmt_get_retarget_bone_joint(rt, 0, std::ptr::null_mut()) },
        S::NullArgument,
    );
    assert_eq!(j, 5);
    // conversions: sizes, NaN, NULL, convention
    let model_pose = {
        let mut p = vec![0.0f32; n];
        for k in 0..skel.num_joints() {
            p[13 + 4 * k] = 1.0;
        }
        p[6] = 1.0;
        p
    };
    let mut out = vec![7.0f32; nr];
    let conv = |src: &[f32], ns: usize, out: &mut [f32], no: usize, c: u32| unsafe {
        rsmt_retarget_to_rig(rt, c, src.as_ptr(), ns, out.as_mut_ptr(), no)
    };
    fails(conv(&model_pose, n - 4, &mut out, nr, 1), S::WrongSize);
    fails(conv(&model_pose, n, &mut out, nr - 4, 1), S::WrongSize);
    fails(conv(&model_pose, n, &mut out, nr, 7), S::InvalidArgument);
    let mut nan = model_pose.clone();
    nan[12] = f32::NAN;
    fails(conv(&nan, n, &mut out, nr, 1), S::NotFinite);
    fails(
        unsafe { rsmt_retarget_to_rig(rt, 1, null(), n, out.as_mut_ptr(), nr) },
        S::NullArgument,
    );
    assert!(out.iter().all(|&x| x == 7.0), "output unchanged on error");
    ok(conv(&model_pose, n, &mut out, nr, 1));
    let mut back = vec![0.0f32; n];
    ok(unsafe { rsmt_retarget_from_rig(rt, 1, out.as_ptr(), nr, back.as_mut_ptr(), n) });
    for (a, b) in back.iter().zip(&model_pose) {
        assert!((a - b).abs() < 1e-5);
    }
    fails(
        unsafe { rsmt_retarget_from_rig(rt, 1, out.as_ptr(), n, back.as_mut_ptr(), n) },
        S::WrongSize,
    );

    // a character: the retarget of another model; a stale one; a model-sized pose
    let rt_other = create_retarget(m2, &rig);
    let mut cd = RsmtCharacterDesc {
        struct_size: std::mem::size_of::<RsmtCharacterDesc>() as u32,
        ..Default::default()
    };
    ok(unsafe { rsmt_character_desc_default(&mut cd) });
    cd.retarget = rt_other;
    let mut c = 0;
    let e = fails(
        unsafe { rsmt_create_character(m, &cd, &mut c) },
        S::InvalidArgument,
    );
    assert!(e.contains("another model"), "{e}");
    let gone = create_retarget(m, &rig);
    ok(rsmt_destroy_retarget(gone));
    fails(rsmt_destroy_retarget(gone), S::StaleHandle);
    cd.retarget = gone;
    fails(
        unsafe { rsmt_create_character(m, &cd, &mut c) },
        S::StaleHandle,
    );
    cd.retarget = m; // a model handle
    fails(
        unsafe { rsmt_create_character(m, &cd, &mut c) },
        S::WrongHandleKind,
    );
    // a character built against ABI 1.0 (no retarget field) still works
    cd.retarget = 0;
    cd.struct_size = std::mem::offset_of!(RsmtCharacterDesc, retarget) as u32;
    ok(unsafe { rsmt_create_character(m, &cd, &mut c) });
    let (_, _) = step(c, n);
    ok(rsmt_destroy_character(c));
    // a rigged character rejects model-sized poses
    let rc = character(m, 1, rt);
    let mut f = 0u32;
    let mut small = vec![0.0f32; n];
    let e = fails(
        unsafe { rsmt_step(rc, small.as_mut_ptr(), n, &mut f) },
        S::WrongSize,
    );
    assert!(e.contains(&nr.to_string()), "{e}");
    fails(
        unsafe { rsmt_push_frame(rc, model_pose.as_ptr(), n) },
        S::WrongSize,
    );
    // a clip view with another model's retarget
    let clip = vec![0.0f32; nr * 12];
    let v = RsmtClipView {
        struct_size: std::mem::size_of::<RsmtClipView>() as u32,
        frames: 12,
        pose_floats: nr as u32,
        fps: 30.0,
        poses: clip.as_ptr(),
        convention: 1,
        retarget: rt_other,
    };
    let mut st = 0;
    fails(
        unsafe { rsmt_create_style(m, &v, &mut st) },
        S::InvalidArgument,
    );
    // destroy_all takes retarget maps too
    ok(rsmt_destroy_all());
    let mut i = RsmtRetargetInfo {
        struct_size: std::mem::size_of::<RsmtRetargetInfo>() as u32,
        ..Default::default()
    };
    fails(
        unsafe { rsmt_get_retarget_info(rt, &mut i) },
        S::StaleHandle,
    );
}

#[test]
fn a_retargeted_step_allocates_no_more_than_a_plain_one() {
    let _g = serial();
    ok(rsmt_destroy_all());
    let m = load();
    let skel = skeleton(m);
    let rig = test_rig(&skel);
    let rt = create_retarget(m, &rig);
    let n = 10 + 4 * skel.num_joints();
    let nr = info(rt).pose_floats as usize;
    let plain = character(m, RSMT_CONVENTION_NATIVE, 0);
    let rigged = character(m, CONV as u32, rt);
    let (p, _) = step(plain, n);
    let (mut r, _) = step(rigged, nr);
    let a0 = allocs();
    let mut f = 0;
    ok(unsafe { rsmt_step(rigged, r.as_mut_ptr(), nr, &mut f) });
    assert_eq!(allocs() - a0, 0, "a holding retargeted step allocated");
    let a0 = allocs();
    ok(unsafe { rsmt_push_frame(rigged, r.as_ptr(), nr) });
    assert_eq!(allocs() - a0, 0, "a retargeted push allocated");
    let mut target = p.clone();
    target[2] += 1.0;
    let target_rig = to_rig(rt, &target, nr);
    set_target(plain, &target, 2.0);
    let d = target_desc(&target_rig, 2.0);
    let a0 = allocs();
    ok(unsafe { rsmt_set_target(rigged, &d) });
    assert_eq!(allocs() - a0, 0, "a retargeted set_target allocated");
    let mut out = vec![0.0f32; n];
    for _ in 0..3 {
        ok(unsafe { rsmt_step(plain, out.as_mut_ptr(), n, &mut f) });
        ok(unsafe { rsmt_step(rigged, r.as_mut_ptr(), nr, &mut f) });
    }
    let a0 = allocs();
    ok(unsafe { rsmt_step(plain, out.as_mut_ptr(), n, &mut f) });
    let plain_allocs = allocs() - a0;
    let a0 = allocs();
    ok(unsafe { rsmt_step(rigged, r.as_mut_ptr(), nr, &mut f) });
    let rigged_allocs = allocs() - a0;
    assert!(
        rigged_allocs <= plain_allocs,
        "retargeted step {rigged_allocs} allocations, plain {plain_allocs}"
    );
    ok(rsmt_destroy_all());
}
