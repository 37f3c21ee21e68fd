//! Rest-pose compensation ([`retarget`](super) module docs): the model posture a rig's rest
//! pose is taken to be in, and per matched bone the correction `C_k` from the model joint's
//! global rotation to the bone's.

use glam::{Quat, Vec3};

use crate::convention::pose_size;
use crate::error::{Error, Result};
use crate::geometry::{quat_apply, quat_between, quat_inv, quat_mul, quat_normalize};
use crate::skeleton::Skeleton;

use super::rig::Rig;

/// The model posture that a rig's rest pose is taken to be in ([`retarget`](super) module
/// docs, "rest-pose compensation"). It fixes each bone's roll about its own axis, which joint
/// positions alone cannot tell.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Reference {
    /// Whichever of the two below is nearer the rig's rest pose: the smaller mean angle between
    /// the model's and the rig's directions of the matched bones.
    #[default]
    Auto,
    /// [`RetargetOptions::upright`](super::RetargetOptions::upright): for rigs that rest
    /// standing in a T- or A-pose, as engines import humanoids.
    Upright,
    /// The model skeleton's rest pose (identity rotations): for rigs built from the model's own
    /// skeleton, such as its BVH imported into an engine.
    ModelRest,
}

/// The model in one posture: global rotations and positions (metres) in its root's frame.
struct Posture {
    rot: Vec<Quat>,
    pos: Vec<Vec3>,
}

impl Posture {
    /// The posture of local joint rotations `rot(j)`.
    fn new(model: &Skeleton, rot: impl Fn(usize) -> Quat) -> Posture {
        let j_n = model.num_joints();
        let model_per_metre = model.model_per_metre;
        let mut g = vec![Quat::IDENTITY; j_n];
        let mut p = vec![Vec3::ZERO; j_n];
        g[0] = rot(0);
        p[0] = model.offsets[0] / model_per_metre;
        for j in 1..j_n {
            let q = model.parents[j] as usize;
            g[j] = quat_mul(g[q], rot(j));
            p[j] = p[q] + quat_apply(g[q], model.offsets[j] / model_per_metre);
        }
        Posture { rot: g, pos: p }
    }

    /// The posture of a model pose's joint rotations (the upright pose). Errors: a pose of the
    /// wrong size, a non-finite float, a zero-length rotation.
    fn from_pose(model: &Skeleton, u: &[f32]) -> Result<Posture> {
        let j_n = model.num_joints();
        if u.len() != pose_size(j_n) {
            return Err(Error::WrongSize(format!(
                "retarget upright pose of {} floats, want {} (10 + 4 × {j_n} joints)",
                u.len(),
                pose_size(j_n)
            )));
        }
        if let Some(i) = u.iter().position(|x| !x.is_finite()) {
            return Err(Error::NotFinite(format!(
                "retarget upright pose float {i} = {}",
                u[i]
            )));
        }
        let raw = |j: usize| Quat::from_slice(&u[10 + 4 * j..14 + 4 * j]);
        let q = |j: usize| quat_normalize(raw(j));
        if (0..j_n).any(|j| raw(j).length() < 1e-6) {
            return Err(Error::InvalidArgument(
                "retarget upright pose has a zero-length rotation".into(),
            ));
        }
        Ok(Posture::new(model, q))
    }
}

/// Rest directions from each matched rig bone to its nearest matched descendants, against the
/// model's directions between the joints that drive them.
struct RestDirections<'a> {
    source: &'a [Option<usize>],
    rest_gpos: &'a [Vec3],
    /// Per rig bone: its nearest matched descendants (through unmatched bones) and their
    /// joints; empty for an unmatched bone.
    below: Vec<Vec<(usize, usize)>>,
}

impl<'a> RestDirections<'a> {
    fn new(rig: &Rig, source: &'a [Option<usize>], rest_gpos: &'a [Vec3]) -> RestDirections<'a> {
        let k_n = rig.num_bones();
        let mut rig_children = vec![Vec::new(); k_n];
        for b in 0..k_n {
            if let Some(p) = rig.parent(b) {
                rig_children[p].push(b);
            }
        }
        let below = (0..k_n)
            .map(|b| {
                let mut found = Vec::new();
                if source[b].is_some() {
                    let mut stack = rig_children[b].clone();
                    while let Some(c) = stack.pop() {
                        match source[c] {
                            Some(jc) => found.push((c, jc)),
                            None => stack.extend_from_slice(&rig_children[c]),
                        }
                    }
                }
                found
            })
            .collect();
        RestDirections {
            source,
            rest_gpos,
            below,
        }
    }

    /// Rest directions to matched bone `b`'s matched children: (the model's in `mpos`, the
    /// rig's); none for an unmatched bone, none of zero length.
    fn of(&self, b: usize, mpos: &[Vec3]) -> Vec<(Vec3, Vec3)> {
        let Some(j) = self.source[b] else {
            return Vec::new();
        };
        self.below[b]
            .iter()
            .map(|&(c, jc)| (mpos[jc] - mpos[j], self.rest_gpos[c] - self.rest_gpos[b]))
            .filter(|(dm, dr)| dm.length() > 1e-6 && dr.length() > 1e-6)
            .collect()
    }

    /// The mean angle (radians) between the model's directions in `mpos` and the rig's.
    fn mean_angle(&self, mpos: &[Vec3]) -> f64 {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for b in 0..self.below.len() {
            for (dm, dr) in self.of(b, mpos) {
                let c = dm.normalize().dot(dr.normalize()).clamp(-1.0, 1.0);
                sum += f64::from(c.acos());
                n += 1;
            }
        }
        if n == 0 { 0.0 } else { sum / n as f64 }
    }
}

/// The reference posture used and each rig bone's correction.
pub(super) struct Compensation {
    /// Per rig bone: `C_k` (identity for unmatched bones).
    pub(super) corr: Vec<Quat>,
    /// The reference used (never `Auto`).
    pub(super) reference: Reference,
}

impl Compensation {
    /// Picks the reference posture (`wanted`; `upright` the model's upright pose, if given)
    /// and computes the corrections of the bones `source` matches, from the rig's rest global
    /// rotations and positions. Errors: a malformed upright pose, [`Reference::Upright`]
    /// without one.
    pub(super) fn new(
        model: &Skeleton,
        rig: &Rig,
        source: &[Option<usize>],
        rest_grot: &[Quat],
        rest_gpos: &[Vec3],
        upright: Option<&[f32]>,
        wanted: Reference,
    ) -> Result<Compensation> {
        let dirs = RestDirections::new(rig, source, rest_gpos);
        let rest = Posture::new(model, |_| Quat::IDENTITY);
        let upright = upright.map(|u| Posture::from_pose(model, u)).transpose()?;
        let reference = choose_reference(wanted, upright.as_ref(), &rest, &dirs)?;
        let posture = match (reference, upright) {
            (Reference::Upright, Some(up)) => up,
            _ => rest,
        };
        Ok(Compensation {
            corr: corrections(rig, &dirs, &posture, rest_grot),
            reference,
        })
    }
}

/// The reference to use: `wanted`, or for [`Reference::Auto`] the posture nearer the rig's
/// rest pose (the model's rest pose when there is no upright one).
fn choose_reference(
    wanted: Reference,
    upright: Option<&Posture>,
    rest: &Posture,
    dirs: &RestDirections,
) -> Result<Reference> {
    Ok(match (wanted, upright) {
        (Reference::ModelRest, _) => Reference::ModelRest,
        (Reference::Upright, Some(_)) => Reference::Upright,
        (Reference::Upright, None) => {
            return Err(Error::InvalidArgument(
                "retarget reference Upright needs the model's upright pose (its bundle has \
                 no start clip)"
                    .into(),
            ));
        }
        (Reference::Auto, None) => Reference::ModelRest,
        (Reference::Auto, Some(up)) => {
            if dirs.mean_angle(&up.pos) < dirs.mean_angle(&rest.pos) {
                Reference::Upright
            } else {
                Reference::ModelRest
            }
        }
    })
}

/// Per rig bone, `C_k = P_j⁻¹ · A_k⁻¹ · R_k` ([`retarget`](super) module docs), walking the
/// rig parents first so that each bone's swing `A_k` starts from its nearest matched
/// ancestor's.
fn corrections(
    rig: &Rig,
    dirs: &RestDirections,
    posture: &Posture,
    rest_grot: &[Quat],
) -> Vec<Quat> {
    let k_n = rig.num_bones();
    let mut corr = vec![Quat::IDENTITY; k_n];
    let mut align = vec![Quat::IDENTITY; k_n];
    for &b in &rig.order {
        let inherited = {
            let mut a = rig.parent(b);
            loop {
                match a {
                    Some(x) if dirs.source[x].is_some() => break align[x],
                    Some(x) => a = rig.parent(x),
                    None => break Quat::IDENTITY,
                }
            }
        };
        let Some(j) = dirs.source[b] else {
            align[b] = inherited;
            continue;
        };
        // The model's directions carried by the ancestor's swing first, so that a bone
        // swings only by what differs from its parent (an arm raised to a T-pose takes its
        // forearm along, which then only straightens).
        let bone_dirs: Vec<(Vec3, Vec3)> = dirs
            .of(b, &posture.pos)
            .into_iter()
            .map(|(dm, dr)| (quat_apply(inherited, dm), dr))
            .collect();
        let swing = match bone_dirs.as_slice() {
            [] => Quat::IDENTITY,
            [(dm, dr)] => quat_between(*dm, *dr),
            _ if spans_a_plane(&bone_dirs) => best_rotation(&bone_dirs),
            [(dm, dr), ..] => quat_between(*dm, *dr),
        };
        let a = quat_normalize(quat_mul(swing, inherited));
        align[b] = a;
        corr[b] = quat_normalize(quat_mul(
            quat_inv(quat_mul(a, posture.rot[j])),
            rest_grot[b],
        ));
    }
    corr
}

/// Whether the model's directions in `dirs` (model, rig) are not all on one line, so that they
/// fix a whole rotation.
fn spans_a_plane(dirs: &[(Vec3, Vec3)]) -> bool {
    let first = dirs[0].0.normalize();
    dirs[1..]
        .iter()
        .any(|(dm, _)| first.cross(dm.normalize()).length() > 1e-3)
}

/// The rotation that best turns each model direction onto its rig direction (`dirs`: (model,
/// rig) pairs, compared as unit vectors): the least-squares rotation of Horn's quaternion
/// method, the dominant eigenvector of his 4×4 matrix (found by repeated squaring, in f64).
/// Exact when the rig's directions are the model's rotated; directions on one line leave the
/// turn about that line undetermined (callers check [`spans_a_plane`]).
fn best_rotation(dirs: &[(Vec3, Vec3)]) -> Quat {
    let mut s = glam::DMat3::ZERO;
    for (dm, dr) in dirs {
        let (m, r) = (dm.normalize().as_dvec3(), dr.normalize().as_dvec3());
        // s[a][b] = Σ m_a r_b (column b, row a)
        s += glam::DMat3::from_cols(m * r.x, m * r.y, m * r.z);
    }
    let e = |a: usize, b: usize| s.col(b)[a];
    let (xx, xy, xz) = (e(0, 0), e(0, 1), e(0, 2));
    let (yx, yy, yz) = (e(1, 0), e(1, 1), e(1, 2));
    let (zx, zy, zz) = (e(2, 0), e(2, 1), e(2, 2));
    // Horn's symmetric N over (w, x, y, z); its eigenvalues lie in [-n, n] for n unit pairs,
    // so N + n·I is positive semi-definite and its powers tend to the top eigenvector's.
    let n = glam::DMat4::from_cols_array_2d(&[
        [xx + yy + zz, yz - zy, zx - xz, xy - yx],
        [yz - zy, xx - yy - zz, xy + yx, zx + xz],
        [zx - xz, xy + yx, -xx + yy - zz, yz + zy],
        [xy - yx, zx + xz, yz + zy, -xx - yy + zz],
    ]);
    let mut p = n + glam::DMat4::IDENTITY * dirs.len() as f64;
    for _ in 0..48 {
        p = p * p;
        let top = (0..4)
            .map(|c| p.col(c).abs().max_element())
            .fold(0.0, f64::max);
        if top > 0.0 {
            p *= 1.0 / top;
        }
    }
    let v = (0..4)
        .map(|c| p.col(c))
        .max_by(|a, b| a.length_squared().total_cmp(&b.length_squared()))
        .unwrap()
        .normalize();
    quat_normalize(Quat::from_xyzw(
        v.y as f32, v.z as f32, v.w as f32, v.x as f32,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn best_rotation_recovers_a_turn() {
        let turn = Quat::from_euler(glam::EulerRot::YXZ, 0.7, -1.2, 2.9);
        // Two legs and a spine (coplanar), and the same with a non-coplanar third direction.
        for dirs in [
            [
                Vec3::X,
                Vec3::new(-0.3, -0.9, 0.0),
                Vec3::new(-0.3, 0.9, 0.0),
            ],
            [
                Vec3::Y,
                Vec3::new(0.1, -0.2, 0.8),
                Vec3::new(-0.5, 0.0, -0.1),
            ],
        ] {
            let pairs: Vec<(Vec3, Vec3)> = dirs.iter().map(|&d| (d, turn * d * 1.7)).collect();
            assert!(spans_a_plane(&pairs));
            let q = best_rotation(&pairs);
            assert!(q.dot(turn).abs() > 1.0 - 1e-6, "{q} for {turn}");
        }
        // Not an exact match: the least-squares turn lies between the two it would need.
        let a = Quat::from_rotation_y(0.2);
        let b = Quat::from_rotation_y(-0.2);
        let pairs = [(Vec3::X, a * Vec3::X), (Vec3::Z, b * Vec3::Z)];
        assert!(best_rotation(&pairs).abs_diff_eq(Quat::IDENTITY, 1e-5));
        assert!(!spans_a_plane(&[
            (Vec3::X, Vec3::Y),
            (Vec3::X * 2.0, Vec3::Y)
        ]));
    }
}
