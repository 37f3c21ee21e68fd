//! Motion plumbing of the CLI: clips (BVH files on the model's skeleton, glTF animations of a
//! skinned character) to runtime poses, frame windows at the model's frame rate, and rigid moves
//! of poses in the character's own frame.

use std::path::Path;

use glam::{Quat, Vec3};
use rsmt::features::{Layout, global_to_pose};
use rsmt::geometry::{quat_apply, quat_mul, quat_normalize, yaw_quat};
use rsmt::model::Model;
use rsmt::style::lerp_pose;
use rsmt_cli::bvh::Bvh;
use rsmt_cli::gltf;

use crate::CliError;

/// A clip: a BVH file mapped onto the model's skeleton, or a glTF animation as model poses.
pub struct Clip {
    pub path: String,
    source: Source,
}

enum Source {
    Bvh {
        bvh: Bvh,
        /// Model joint → BVH joint.
        map: Vec<usize>,
        /// File units → model units (cm).
        unit: f32,
    },
    Gltf(gltf::Clip),
}

/// A displayable file name.
pub fn show(path: &Path) -> String {
    path.display().to_string()
}

/// Reads an input file, with one-line errors naming it (exit code 2: a bad argument).
pub fn read_input(path: &Path, what: &str) -> Result<Vec<u8>, CliError> {
    match std::fs::read(path) {
        Ok(b) => Ok(b),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(CliError::usage(format!(
            "{}: no such file; check the {what} path",
            show(path)
        ))),
        Err(e) => Err(CliError::usage(format!(
            "{}: cannot read it: {e}",
            show(path)
        ))),
    }
}

impl Clip {
    /// Reads a clip for `option`: a `.glb` or `.gltf` file through its skin (`skin`, or its
    /// only one) matched to the model as `--rig` is, anything else as BVH.
    pub fn read(
        path: &Path,
        model: &Model,
        skin: Option<&str>,
        option: &str,
    ) -> Result<Clip, CliError> {
        if !gltf::is_gltf(path) {
            return Clip::read_bvh(path, model.layout(), option);
        }
        read_input(path, option)?;
        let name = show(path);
        let clip = gltf::Character::read(path, skin, model)
            .and_then(|c| c.clip(model))
            .map_err(|e| CliError::usage(format!("{name}: {e}")))?;
        Ok(Clip {
            path: format!("{name} ({})", clip.animation),
            source: Source::Gltf(clip),
        })
    }

    /// Reads a BVH and maps the model's joints onto its joints by name: every model joint must
    /// be there, under a BVH ancestor that is its model parent (extra joints in between are
    /// fine). Positions in metres are recognised from the bone lengths and scaled to cm.
    fn read_bvh(path: &Path, lay: &Layout, option: &str) -> Result<Clip, CliError> {
        let bytes = read_input(path, option)?;
        let name = show(path);
        let bvh = Bvh::from_bytes(&bytes)
            .map_err(|e| CliError::usage(format!("{name}: not a readable BVH file: {e}")))?;
        if bvh.num_frames == 0 {
            return Err(CliError::usage(format!("{name}: the file has no frames")));
        }
        let skel = &lay.skel;
        let mut map = Vec::with_capacity(skel.num_joints());
        for (j, jn) in skel.names.iter().enumerate() {
            let Some(b) = bvh.index(jn) else {
                let missing: Vec<&str> = skel
                    .names
                    .iter()
                    .filter(|n| bvh.index(n).is_none())
                    .map(String::as_str)
                    .collect();
                return Err(CliError::usage(format!(
                    "{name}: not on the model's skeleton: joint{} {} missing (the model has {} joints: {}); \
                     pass a BVH written by `rsmt bake` or retargeted to this skeleton",
                    if missing.len() > 1 { "s" } else { "" },
                    missing.join(", "),
                    skel.num_joints(),
                    skel.names.join(", ")
                )));
            };
            if let Some(p) = skel.parent(j) {
                let want = map[p];
                let mut a = bvh.parents[b];
                while a >= 0 && a as usize != want {
                    a = bvh.parents[a as usize];
                }
                if a < 0 {
                    return Err(CliError::usage(format!(
                        "{name}: not on the model's skeleton: joint {jn} is not below {} in the file's hierarchy",
                        skel.names[p]
                    )));
                }
            }
            map.push(b);
        }
        // Units: compare the summed bone lengths with the model's (cm).
        let model_len: f32 = skel.offsets.iter().skip(1).map(|o| o.length()).sum();
        let file_len: f32 = map.iter().skip(1).map(|&b| bvh.offsets[b].length()).sum();
        let ratio = if file_len > 0.0 {
            model_len / file_len
        } else {
            1.0
        };
        let unit = if (30.0..300.0).contains(&ratio) {
            100.0
        } else {
            1.0
        };
        Ok(Clip {
            path: name,
            source: Source::Bvh { bvh, map, unit },
        })
    }

    pub fn frames(&self) -> usize {
        match &self.source {
            Source::Bvh { bvh, .. } => bvh.num_frames,
            Source::Gltf(c) => c.frames,
        }
    }

    pub fn fps(&self) -> f32 {
        match &self.source {
            Source::Bvh { bvh, .. } => bvh.fps() as f32,
            Source::Gltf(c) => c.fps,
        }
    }

    /// The pose of one file frame, native convention, metres.
    pub fn pose(&self, lay: &Layout, frame: usize, out: &mut [f32]) {
        match &self.source {
            Source::Bvh { bvh, map, unit } => {
                let nb = bvh.num_joints();
                let mut bpos = vec![Vec3::ZERO; nb];
                let mut brot = vec![Quat::IDENTITY; nb];
                bvh.fk(frame, &mut bpos, &mut brot);
                let gpos: Vec<Vec3> = map.iter().map(|&b| bpos[b] * unit).collect();
                let grot: Vec<Quat> = map.iter().map(|&b| quat_normalize(brot[b])).collect();
                global_to_pose(&lay.skel, &gpos, &grot, out);
            }
            Source::Gltf(c) => out.copy_from_slice(&c.poses[frame * lay.pose..][..lay.pose]),
        }
    }

    /// The pose at a fractional file frame (positions lerp, rotations slerp).
    pub fn pose_at(&self, lay: &Layout, t: f64, out: &mut [f32]) {
        let last = self.frames() - 1;
        let t = t.clamp(0.0, last as f64);
        let i = (t.floor() as usize).min(last);
        let f = (t - i as f64) as f32;
        self.pose(lay, i, out);
        if f > 1e-6 && i < last {
            let mut b = vec![0.0; out.len()];
            self.pose(lay, i + 1, &mut b);
            let a = out.to_vec();
            lerp_pose(&a, &b, f, out);
        }
    }

    /// File frames per model frame.
    pub fn ratio(&self, lay: &Layout) -> f64 {
        let fps = match &self.source {
            Source::Bvh { bvh, .. } => bvh.fps(),
            Source::Gltf(c) => c.fps as f64,
        };
        fps / lay.fps as f64
    }

    /// `count` poses at the model's frame rate ending at file frame `end`
    /// (`frames × (10 + 4·J)` floats, oldest first).
    pub fn window(&self, lay: &Layout, end: usize, count: usize) -> Vec<f32> {
        let r = self.ratio(lay);
        let mut out = vec![0.0; count * lay.pose];
        for (k, p) in out.chunks_exact_mut(lay.pose).enumerate() {
            self.pose_at(lay, end as f64 - (count - 1 - k) as f64 * r, p);
        }
        out
    }

    /// The earliest file frame that has `count − 1` model frames before it.
    pub fn first_end(&self, lay: &Layout, count: usize) -> usize {
        ((count - 1) as f64 * self.ratio(lay) - 1e-6)
            .ceil()
            .max(0.0) as usize
    }

    /// Checks `frame` (default: the last) is in `lo..frames`; the error names the option to fix.
    pub fn check_frame(
        &self,
        frame: Option<usize>,
        lo: usize,
        option: &str,
    ) -> Result<usize, CliError> {
        let n = self.frames();
        let f = frame.unwrap_or(n - 1);
        if lo > n - 1 {
            return Err(CliError::usage(format!(
                "{}: the file has {n} frame{} at {:.4} fps, too few: {option} needs at least {} frames",
                self.path,
                if n == 1 { "" } else { "s" },
                self.fps(),
                lo + 1
            )));
        }
        if f < lo || f >= n {
            return Err(CliError::usage(format!(
                "{}: frame {f} is out of range (the file has {n} frames); pass {option} between {lo} and {}",
                self.path,
                n - 1
            )));
        }
        Ok(f)
    }
}

/// A move in the character's own frame: `dx` metres to its left, `dz` forward, a turn of
/// `yaw_deg` degrees (positive turns left, counter-clockwise seen from above).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Move {
    pub dx: f32,
    pub dz: f32,
    pub yaw_deg: f32,
}

impl Move {
    pub const AHEAD_2M: Move = Move {
        dx: 0.0,
        dz: 2.0,
        yaw_deg: 0.0,
    };
}

/// `(root position, root rotation)` of a pose.
pub fn root_of(pose: &[f32]) -> (Vec3, Quat) {
    (
        Vec3::new(pose[0], pose[1], pose[2]),
        quat_normalize(Quat::from_xyzw(pose[3], pose[4], pose[5], pose[6])),
    )
}

/// The hips' world position of a pose, metres.
pub fn hip_of(pose: &[f32]) -> Vec3 {
    let (p, r) = root_of(pose);
    p + quat_apply(r, Vec3::new(pose[7], pose[8], pose[9]))
}

/// The rigid motion that takes `base`'s root by `m` (in `base`'s own frame), applied to `pose`:
/// `x ↦ c + R_base·(dx, 0, dz) + Y(yaw)·(x − c)` with `c` the base root; rotations turn by `Y(yaw)`.
pub fn apply_move(base: &[f32], m: Move, pose: &[f32], out: &mut [f32]) {
    out.copy_from_slice(pose);
    let (c, r) = root_of(base);
    let shift = quat_apply(r, Vec3::new(m.dx, 0.0, m.dz));
    let turn = yaw_quat(m.yaw_deg.to_radians());
    let (p, q) = root_of(pose);
    let np = c + shift + quat_apply(turn, p - c);
    let nq = quat_normalize(quat_mul(turn, q));
    out[0..3].copy_from_slice(&np.to_array());
    out[3..7].copy_from_slice(&nq.to_array());
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(j: usize, pos: [f32; 3], yaw: f32) -> Vec<f32> {
        let mut p = vec![0.0; 10 + 4 * j];
        p[0..3].copy_from_slice(&pos);
        p[3..7].copy_from_slice(&yaw_quat(yaw).to_array());
        p[7..10].copy_from_slice(&[0.0, 0.9, 0.0]);
        for k in 0..j {
            p[10 + 4 * k + 3] = 1.0;
        }
        p
    }

    #[test]
    fn moves_are_in_the_characters_frame() {
        // facing +X (yaw +90°: +Z turns onto +X); 2 m forward lands 2 m along +X
        let base = pose(2, [1.0, 0.0, 1.0], std::f32::consts::FRAC_PI_2);
        let mut out = base.clone();
        apply_move(&base, Move::AHEAD_2M, &base, &mut out);
        assert!((Vec3::new(out[0], out[1], out[2]) - Vec3::new(3.0, 0.0, 1.0)).length() < 1e-5);
        // 1 m to the left of a character facing +X is −Z
        apply_move(
            &base,
            Move {
                dx: 1.0,
                dz: 0.0,
                yaw_deg: 90.0,
            },
            &base,
            &mut out,
        );
        assert!((Vec3::new(out[0], out[1], out[2]) - Vec3::new(1.0, 0.0, 0.0)).length() < 1e-5);
        // and it turned left: now facing −Z
        let (_, q) = root_of(&out);
        assert!((quat_apply(q, Vec3::Z) - Vec3::new(0.0, 0.0, -1.0)).length() < 1e-5);
        // a pose behind the base moves rigidly with it
        let prev = pose(2, [0.9, 0.0, 1.0], std::f32::consts::FRAC_PI_2);
        apply_move(
            &base,
            Move {
                dx: 0.0,
                dz: 0.0,
                yaw_deg: 90.0,
            },
            &prev,
            &mut out,
        );
        assert!((Vec3::new(out[0], out[1], out[2]) - Vec3::new(1.0, 0.0, 1.1)).length() < 1e-5);
        assert!((hip_of(&out) - Vec3::new(1.0, 0.9, 1.1)).length() < 1e-5);
    }
}
