//! Feature vectors of docs/bundle.md §3.1 and §6 in f32; mirrors `training/rsmt_train/features.py`.
//!
//! Units: poses in metres (native convention, §6.1); everything else in model units (cm).
//! Canonical frame of a transition (§6.3): the character faces −X, its left is +Z.
//! Per-frame functions write into caller slices and never allocate.

use glam::{Quat, Vec3};

use crate::bundle::Manifest;
use crate::error::{Error, Result, check_finite};
use crate::geometry::{
    CanonicalFrame, canonical_yaw, facing_yaw, quat_apply, quat_inv, quat_mul, quat_normalize,
    quat_to_6d,
};
use crate::skeleton::Skeleton;

/// Frames of history a transition plans from (the context window).
pub const CONTEXT: usize = 10;
/// Warm-up steps over the context (frames 1..=8, docs/bundle.md §4.3).
pub const WARMUP: usize = CONTEXT - 2;

/// Largest magnitude of any value of an incoming pose: positions in metres (100 km from the
/// origin), quaternion components (normalised on use). Past it, velocities and root integration
/// overflow f32 while every input is still finite.
pub const POSE_LIMIT: f32 = 1.0e5;

/// Quaternions shorter than this are refused: they have no direction to normalise to.
pub const MIN_QUAT_NORM: f32 = 1.0e-3;

/// Checks poses coming in from a caller (native convention, whole `pose_floats`-float poses):
/// every value finite ([`Error::NotFinite`]) and within ±[`POSE_LIMIT`], and every quaternion
/// (the root's and each joint's) at least [`MIN_QUAT_NORM`] long ([`Error::InvalidArgument`]).
/// Other non-unit quaternions are accepted and normalised where they are used.
pub fn check_pose_values(what: &str, poses: &[f32], pose_floats: usize) -> Result<()> {
    check_within_limit(what, poses, "(metres for positions)")?;
    for (f, pose) in poses.chunks_exact(pose_floats).enumerate() {
        let quats = std::iter::once(3).chain((10..pose.len()).step_by(4));
        for at in quats {
            let q = &pose[at..at + 4];
            let norm = q.iter().map(|v| v * v).sum::<f32>().sqrt();
            if norm < MIN_QUAT_NORM {
                let whose = if at == 3 {
                    "the root rotation".to_string()
                } else {
                    format!("joint {}'s rotation", (at - 10) / 4)
                };
                return Err(Error::InvalidArgument(format!(
                    "{what}: pose {f}: {whose} (floats {}..{}) is a zero quaternion (length {norm:e})",
                    f * pose_floats + at,
                    f * pose_floats + at + 4
                )));
            }
        }
    }
    Ok(())
}

/// Every value finite and within ±[`POSE_LIMIT`], `units` naming them in the message.
pub fn check_within_limit(what: &str, values: &[f32], units: &str) -> Result<()> {
    check_finite(what, values)?;
    match values.iter().position(|v| v.abs() > POSE_LIMIT) {
        None => Ok(()),
        Some(i) => Err(Error::InvalidArgument(format!(
            "{what}[{i}] = {} is beyond ±{POSE_LIMIT:e} {units}",
            values[i]
        ))),
    }
}

/// Every size and constant the runtime derives from a manifest, plus its skeleton.
#[derive(Debug, Clone)]
pub struct Layout {
    /// Offsets in model units (cm).
    pub skel: Skeleton,
    /// Model units per metre (100).
    pub scale: f32,
    pub fps: f32,
    /// J, Jp.
    pub joints: usize,
    pub pos_joints: usize,
    /// `10 + 4·J` floats per pose.
    pub pose: usize,
    /// `3·Jp` (positions, velocities), `6·J` (6D rotations), `2·P` (phase), `6·Jp + 6·J` (state).
    pub pos: usize,
    pub rot: usize,
    pub phase: usize,
    pub state: usize,
    pub enc: usize,
    pub style: usize,
    pub hidden: usize,
    /// `2·enc`: the noise input.
    pub noise: usize,
    pub tta_max: u32,
    /// Transition durations, model frames.
    pub min_frames: u32,
    pub max_frames: u32,
    pub noise_std: f32,
    pub t_zero: f32,
    pub t_period: f32,
    /// Style clip lengths accepted, poses.
    pub style_min_frames: usize,
    pub style_max_frames: usize,
    /// `12·(J − 1)` style-encoder channels, `3·J` PAE channels.
    pub style_channels: usize,
    pub pae: usize,
}

impl Layout {
    /// From a validated manifest.
    pub fn new(m: &Manifest) -> Result<Layout> {
        let sk = &m.skeleton;
        let us = |v: &[u32]| v.iter().map(|&x| x as usize).collect::<Vec<_>>();
        let mirror: Vec<[usize; 2]> = sk
            .mirror
            .iter()
            .map(|p| [p[0] as usize, p[1] as usize])
            .collect();
        let skel = Skeleton::new(
            &sk.joints,
            &sk.parents,
            &sk.offsets,
            m.units.model_per_metre,
            &us(&sk.pos_joints),
            &us(&sk.foot_joints),
            &mirror,
            [sk.facing[0] as usize, sk.facing[1] as usize],
        )
        .and_then(|s| s.with_ik_joints(&us(&sk.ik_joints)))
        .map_err(|e| Error::BundleContract(format!("skeleton: {e}")))?;
        let j = skel.num_joints();
        let jp = skel.num_pos_joints();
        let d = &m.dims;
        if m.noise.t_period.partial_cmp(&m.noise.t_zero) != Some(std::cmp::Ordering::Greater) {
            return Err(Error::BundleContract(format!(
                "noise.t_period = {} must exceed noise.t_zero = {}",
                m.noise.t_period, m.noise.t_zero
            )));
        }
        if m.durations.min_frames == 0 || m.durations.min_frames > m.durations.max_frames {
            return Err(Error::BundleContract(format!(
                "durations [{}, {}] is not a valid range",
                m.durations.min_frames, m.durations.max_frames
            )));
        }
        Ok(Layout {
            scale: m.units.model_per_metre,
            fps: m.fps,
            joints: j,
            pos_joints: jp,
            pose: 10 + 4 * j,
            pos: 3 * jp,
            rot: 6 * j,
            phase: 2 * d.phase as usize,
            state: 6 * jp + 6 * j,
            enc: d.enc as usize,
            style: d.style as usize,
            hidden: d.hidden as usize,
            noise: 2 * d.enc as usize,
            tta_max: d.tta_max,
            min_frames: m.durations.min_frames,
            max_frames: m.durations.max_frames,
            noise_std: m.noise.std,
            t_zero: m.noise.t_zero,
            t_period: m.noise.t_period,
            style_min_frames: (m.style_clip.min_frames as usize).max(CONTEXT),
            style_max_frames: m.style_clip.max_frames as usize,
            style_channels: 12 * (j - 1),
            pae: 3 * j,
            skel,
        })
    }

    /// Seconds → model frames, rounded half up and clamped to the duration range (rollout.py
    /// `duration_frames`). Returns `(L, clamped)`. Zero, negative or non-finite is an error.
    pub fn duration_frames(&self, seconds: f32) -> Result<(u32, bool)> {
        if !seconds.is_finite() {
            return Err(Error::NotFinite(format!("duration = {seconds} s")));
        }
        if seconds <= 0.0 {
            return Err(Error::InvalidArgument(format!(
                "duration = {seconds} s must be positive"
            )));
        }
        let raw = (seconds as f64 * self.fps as f64 + 0.5).floor();
        let l = raw.clamp(self.min_frames as f64, self.max_frames as f64);
        Ok((l as u32, l != raw))
    }
}

// ---------------------------------------------------------------------------------------------
// poses (bundle.md §6.1)

/// One pose (`10 + 4·J`, metres) → world global positions (cm) and rotations (J each).
/// Quaternions are normalised first; joint 0's rotation becomes `root ⊗ local[0]`.
pub fn pose_to_global(skel: &Skeleton, pose: &[f32], gpos: &mut [Vec3], grot: &mut [Quat]) {
    let j = skel.num_joints();
    let s = skel.model_per_metre;
    let root_pos = Vec3::new(pose[0], pose[1], pose[2]);
    let root_rot = quat_normalize(Quat::from_xyzw(pose[3], pose[4], pose[5], pose[6]));
    let hips_rel = Vec3::new(pose[7], pose[8], pose[9]);
    for (k, g) in grot[..j].iter_mut().enumerate() {
        let o = 10 + 4 * k;
        *g = quat_normalize(Quat::from_xyzw(
            pose[o],
            pose[o + 1],
            pose[o + 2],
            pose[o + 3],
        ));
    }
    grot[0] = quat_mul(root_rot, grot[0]);
    gpos[0] = (root_pos + quat_apply(root_rot, hips_rel)) * s;
    // FK in place: grot[k] holds the local rotation until it is visited (parents come first).
    for k in 1..j {
        let p = skel.parents[k] as usize;
        gpos[k] = gpos[p] + quat_apply(grot[p], skel.offsets[k]);
        grot[k] = quat_mul(grot[p], grot[k]);
    }
}

/// World global positions (cm) and rotations → one pose (metres). Reads only the hip and the
/// facing joints' positions.
pub fn global_to_pose(skel: &Skeleton, gpos: &[Vec3], grot: &[Quat], out: &mut [f32]) {
    let j = skel.num_joints();
    let root_rot = facing_yaw(gpos[skel.facing[0]], gpos[skel.facing[1]]);
    let hip = gpos[0] / skel.model_per_metre;
    let root_pos = Vec3::new(hip.x, 0.0, hip.z);
    let inv = quat_inv(root_rot);
    let hips_rel = quat_apply(inv, hip - root_pos);
    out[0..3].copy_from_slice(&root_pos.to_array());
    out[3..7].copy_from_slice(&root_rot.to_array());
    out[7..10].copy_from_slice(&hips_rel.to_array());
    out[10..14].copy_from_slice(&quat_mul(inv, grot[0]).to_array());
    for k in 1..j {
        let p = skel.parents[k] as usize;
        let o = 10 + 4 * k;
        out[o..o + 4].copy_from_slice(&quat_mul(quat_inv(grot[p]), grot[k]).to_array());
    }
}

// ---------------------------------------------------------------------------------------------
// canonical frame (bundle.md §6.3) and sampler features (bundle.md §4)

/// The canonical frame of a transition from its reference frame's world globals (cm): yaw from
/// the facing joints, centre the hip's XZ. Positions stay in cm (`scale = 1`).
pub fn canonical_frame(skel: &Skeleton, gpos: &[Vec3]) -> CanonicalFrame {
    CanonicalFrame::from_facing(gpos[skel.facing[0]], gpos[skel.facing[1]], gpos[0], 1.0)
}

/// World globals of one frame → flat canonical `p` (`3·Jp`, pos joints in manifest order) and
/// `r6` (`6·J`, first two matrix rows).
pub fn pos_rot_features(
    skel: &Skeleton,
    frame: &CanonicalFrame,
    gpos: &[Vec3],
    grot: &[Quat],
    p: &mut [f32],
    r6: &mut [f32],
) {
    for (i, &j) in skel.pos_joints.iter().enumerate() {
        p[3 * i..3 * i + 3].copy_from_slice(&frame.to_canonical_pos(gpos[j]).to_array());
    }
    for j in 0..skel.num_joints() {
        r6[6 * j..6 * j + 6].copy_from_slice(&quat_to_6d(frame.to_canonical_rot(grot[j])));
    }
}

/// State `s = (p − p_hip, p − p_prev, r6)`: `6·Jp + 6·J` floats. `p` has the hip first.
pub fn state_features(p: &[f32], p_prev: &[f32], r6: &[f32], out: &mut [f32]) {
    let n = p.len();
    for i in 0..n {
        out[i] = p[i] - p[i % 3];
        out[n + i] = p[i] - p_prev[i];
    }
    out[2 * n..2 * n + r6.len()].copy_from_slice(r6);
}

// ---------------------------------------------------------------------------------------------
// per-frame aligned features (style encoder, PAE; bundle.md §6.4)

#[inline]
fn frame_yaw_centre(skel: &Skeleton, gpos: &[Vec3]) -> (Quat, Vec3) {
    let r = canonical_yaw(gpos[skel.facing[0]], gpos[skel.facing[1]]);
    (r, Vec3::new(gpos[0].x, 0.0, gpos[0].z))
}

/// Un-normalised style-encoder input for a clip of T frames of world globals (`T·J`, cm):
/// `12·(J−1) × (T−1)` floats, row-major, row `c·(J−1) + (j−1)`, column τ (§6.4).
pub fn style_features(skel: &Skeleton, gpos: &[Vec3], grot: &[Quat], out: &mut [f32]) {
    let j = skel.num_joints();
    let t = gpos.len() / j;
    let cols = t - 1;
    let jm = j - 1;
    for tau in 0..cols {
        let (a, b) = (tau * j, (tau + 1) * j);
        let (ra, _) = frame_yaw_centre(skel, &gpos[a..a + j]);
        let (rb, cb) = frame_yaw_centre(skel, &gpos[b..b + j]);
        for k in 1..j {
            let pos = quat_apply(rb, gpos[b + k] - cb);
            let vel = quat_apply(ra, gpos[b + k] - gpos[a + k]);
            let rot = quat_to_6d(quat_mul(rb, grot[b + k]));
            let mut put = |c: usize, v: f32| out[(c * jm + (k - 1)) * cols + tau] = v;
            for ax in 0..3 {
                put(ax, pos[ax]);
                put(3 + ax, vel[ax]);
            }
            for (c, v) in rot.iter().enumerate() {
                put(6 + c, *v);
            }
        }
    }
}

/// PAE / phase-graph feature: `d[t] = lp[t+1] − lp[t]` with `lp[t] = R_t (X[t] − (hip_x, 0, hip_z))`,
/// `(T−1) × 3·J`, channel `3j + axis`, for T frames of world globals (`T·J`, cm).
pub fn pae_features(skel: &Skeleton, gpos: &[Vec3], out: &mut [f32]) {
    let j = skel.num_joints();
    let t = gpos.len() / j;
    for f in 0..t - 1 {
        let (a, b) = (f * j, (f + 1) * j);
        let (ra, ca) = frame_yaw_centre(skel, &gpos[a..a + j]);
        let (rb, cb) = frame_yaw_centre(skel, &gpos[b..b + j]);
        for k in 0..j {
            let d = quat_apply(rb, gpos[b + k] - cb) - quat_apply(ra, gpos[a + k] - ca);
            out[f * 3 * j + 3 * k..f * 3 * j + 3 * k + 3].copy_from_slice(&d.to_array());
        }
    }
}

// ---------------------------------------------------------------------------------------------
// time to arrival and noise (bundle.md §6.5). Computed in f64 and rounded, as the reference.

/// `E_d(min(τ, tta_max))`: `out[2i] = sin(t / 10000^(2i/d))`, `out[2i+1] = cos(...)`, `d = out.len()`.
pub fn tta_embedding(tau: u32, tta_max: u32, out: &mut [f32]) {
    let t = tau.min(tta_max) as f64;
    let dim = out.len();
    for i in 0..dim / 2 {
        let freq = 1.0 / 10000f64.powf(2.0 * i as f64 / dim as f64);
        out[2 * i] = (t * freq).sin() as f32;
        out[2 * i + 1] = (t * freq).cos() as f32;
    }
}

/// [`tta_embedding`] of every `τ` up to `tta_max` for one width, computed once per model: the
/// step copies rows from it instead of evaluating `2·width` sines and cosines per character.
#[derive(Debug, Clone)]
pub struct TtaTable {
    width: usize,
    tta_max: u32,
    rows: Vec<f32>,
}

impl TtaTable {
    pub fn new(width: usize, tta_max: u32) -> TtaTable {
        let mut rows = vec![0.0; (tta_max as usize + 1) * width];
        for (tau, row) in rows.chunks_exact_mut(width.max(1)).enumerate() {
            tta_embedding(tau as u32, tta_max, row);
        }
        TtaTable {
            width,
            tta_max,
            rows,
        }
    }

    /// `E_d(min(τ, tta_max))`, `width` floats, equal to [`tta_embedding`]'s.
    pub fn row(&self, tau: u32) -> &[f32] {
        let t = tau.min(self.tta_max) as usize;
        &self.rows[t * self.width..(t + 1) * self.width]
    }
}

/// `λ(τ)`: 0 below `t_zero`, then `(τ − t_zero)/(t_period − t_zero)` up to 1 (f64).
pub fn noise_lambda(tau: u32, t_zero: f32, t_period: f32) -> f64 {
    let tau = tau as f64;
    let (z, p) = (t_zero as f64, t_period as f64);
    if tau < z {
        0.0
    } else {
        ((tau - z) / (p - z)).min(1.0)
    }
}

/// `noise = λ(τ)·ε`, the product in f64 (as the reference) rounded to f32.
pub fn scaled_noise(lambda: f64, eps: &[f32], out: &mut [f32]) {
    for (o, e) in out.iter_mut().zip(eps) {
        *o = (lambda * *e as f64) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tta_table_equals_the_embedding_and_saturates() {
        let t = TtaTable::new(6, 20);
        let mut e = [0f32; 6];
        for tau in [0u32, 1, 7, 20, 21, 500] {
            tta_embedding(tau, 20, &mut e);
            assert_eq!(t.row(tau), &e[..], "tau {tau}");
        }
        assert_ne!(t.row(3), t.row(4));
    }

    fn layout() -> Layout {
        let bytes = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/tiny.rsmt"
        ))
        .unwrap();
        let b = crate::bundle::Bundle::from_bytes(&bytes).unwrap();
        Layout::new(b.manifest()).unwrap()
    }

    fn walk() -> (Layout, Vec<f32>) {
        let bytes = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/tiny.rsmt"
        ))
        .unwrap();
        let b = crate::bundle::Bundle::from_bytes(&bytes).unwrap();
        let (_, p) = b.start_clip("walk").unwrap();
        (Layout::new(b.manifest()).unwrap(), p.to_vec())
    }

    #[test]
    fn sizes_follow_the_manifest() {
        let l = layout();
        assert_eq!(
            (
                l.joints,
                l.pos_joints,
                l.pose,
                l.state,
                l.style_channels,
                l.pae
            ),
            (23, 14, 102, 222, 264, 69)
        );
        assert_eq!(l.skel.ik_joints, vec![1, 2, 3, 5, 6, 7, 16, 17, 20, 21]);
    }

    #[test]
    fn durations_round_half_up_and_clamp() {
        let l = layout();
        assert_eq!(l.duration_frames(40.0 / 30.0).unwrap(), (40, false));
        assert_eq!(l.duration_frames(0.9).unwrap(), (27, false));
        assert_eq!(l.duration_frames(0.75).unwrap(), (23, false)); // 22.5 frames, half up
        assert_eq!(l.duration_frames(0.1).unwrap(), (10, true));
        assert_eq!(l.duration_frames(100.0).unwrap(), (80, true));
        assert_eq!(l.duration_frames(f32::MAX).unwrap(), (80, true));
        for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            assert!(l.duration_frames(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn pose_round_trips_through_globals() {
        let (l, poses) = walk();
        let j = l.joints;
        let (mut gp, mut gr) = (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]);
        let mut back = vec![0.0; l.pose];
        for pose in poses.chunks_exact(l.pose) {
            pose_to_global(&l.skel, pose, &mut gp, &mut gr);
            global_to_pose(&l.skel, &gp, &gr, &mut back);
            let (mut gp2, mut gr2) = (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]);
            pose_to_global(&l.skel, &back, &mut gp2, &mut gr2);
            for k in 0..j {
                assert!(
                    (gp[k] - gp2[k]).length() < 1e-3,
                    "joint {k}: {} vs {}",
                    gp[k],
                    gp2[k]
                );
                assert!(
                    gr[k].dot(gr2[k]).abs() > 1.0 - 1e-5,
                    "joint {k}: {} vs {}",
                    gr[k],
                    gr2[k]
                );
            }
        }
    }

    #[test]
    fn canonical_frame_faces_minus_x_with_left_on_plus_z() {
        let (l, poses) = walk();
        let j = l.joints;
        let (mut gp, mut gr) = (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]);
        pose_to_global(&l.skel, &poses[..l.pose], &mut gp, &mut gr);
        let f = canonical_frame(&l.skel, &gp);
        let left =
            f.to_canonical_pos(gp[l.skel.facing[0]]) - f.to_canonical_pos(gp[l.skel.facing[1]]);
        assert!(
            left.z > 0.0 && left.x.abs() < 1e-3 * left.length(),
            "left {left}"
        );
        let hip = f.to_canonical_pos(gp[0]);
        assert!(hip.x.abs() < 1e-4 && hip.z.abs() < 1e-4, "hip {hip}");
    }

    #[test]
    fn state_features_are_hip_relative_positions_velocities_rotations() {
        let p = [1.0, 2.0, 3.0, 5.0, 7.0, 11.0];
        let pp = [0.0, 2.0, 1.0, 5.0, 6.0, 10.0];
        let r6 = [9.0; 6];
        let mut out = [0.0; 18];
        state_features(&p, &pp, &r6, &mut out);
        assert_eq!(out[..6], [0.0, 0.0, 0.0, 4.0, 5.0, 8.0]);
        assert_eq!(out[6..12], [1.0, 0.0, 2.0, 0.0, 1.0, 1.0]);
        assert_eq!(out[12..], [9.0; 6]);
    }

    #[test]
    fn style_and_pae_features_are_yaw_and_translation_invariant() {
        let (l, poses) = walk();
        let j = l.joints;
        let t = poses.len() / l.pose;
        let globals = |dx: f32, yaw: f32| {
            let (mut gp, mut gr) = (vec![Vec3::ZERO; t * j], vec![Quat::IDENTITY; t * j]);
            let q = crate::geometry::yaw_quat(yaw);
            for (f, pose) in poses.chunks_exact(l.pose).enumerate() {
                let mut p = pose.to_vec();
                let rp = quat_apply(q, Vec3::new(p[0], p[1], p[2])) + Vec3::new(dx, 0.0, 0.0);
                p[0..3].copy_from_slice(&rp.to_array());
                let rr = quat_mul(q, Quat::from_xyzw(p[3], p[4], p[5], p[6]));
                p[3..7].copy_from_slice(&rr.to_array());
                pose_to_global(
                    &l.skel,
                    &p,
                    &mut gp[f * j..(f + 1) * j],
                    &mut gr[f * j..(f + 1) * j],
                );
            }
            (gp, gr)
        };
        let (a, ar) = globals(0.0, 0.0);
        let (b, br) = globals(3.0, 1.1);
        let n = l.style_channels * (t - 1);
        let (mut sa, mut sb) = (vec![0.0; n], vec![0.0; n]);
        style_features(&l.skel, &a, &ar, &mut sa);
        style_features(&l.skel, &b, &br, &mut sb);
        let err = sa
            .iter()
            .zip(&sb)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(err < 2e-3, "style features differ by {err}");
        let m = l.pae * (t - 1);
        let (mut pa, mut pb) = (vec![0.0; m], vec![0.0; m]);
        pae_features(&l.skel, &a, &mut pa);
        pae_features(&l.skel, &b, &mut pb);
        let err = pa
            .iter()
            .zip(&pb)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(err < 2e-3, "pae features differ by {err}");
    }

    #[test]
    fn tta_and_noise_schedule_match_the_formulas() {
        let mut e = [0.0f32; 8];
        tta_embedding(100, 85, &mut e);
        assert!(
            (e[0] - 85f32.sin()).abs() < 1e-6 && (e[1] - 85f32.cos()).abs() < 1e-6,
            "{e:?}"
        );
        let f = 1.0 / 10000f64.powf(2.0 / 8.0);
        assert!((e[2] as f64 - (85.0 * f).sin()).abs() < 1e-6, "{e:?}");
        assert_eq!(noise_lambda(4, 5.0, 30.0), 0.0);
        assert_eq!(noise_lambda(5, 5.0, 30.0), 0.0);
        assert!((noise_lambda(10, 5.0, 30.0) - 0.2).abs() < 1e-12);
        assert_eq!(noise_lambda(31, 5.0, 30.0), 1.0);
    }
}
