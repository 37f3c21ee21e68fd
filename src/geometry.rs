//! Rotation math in f32 on glam, mirroring `training/rsmt_train/geometry.py` function by function
//! (same formulas, same branch choices) so that the runtime reproduces the Python roll-out.
//!
//! Conventions:
//! - quaternions are glam `Quat`s, components **x, y, z, w**, Hamilton product, right-handed,
//!   active rotations; `quat_mul(a, b)` applies `b` first, then `a`;
//! - rotation matrices are [`Mat3Rows`], `m[row][col]` (not glam's column-major `Mat3`);
//! - 6D rotation = the first two **rows** of the matrix, `[R00 R01 R02 R10 R11 R12]` (bundle.md §4);
//! - +Y is up; yaw is a rotation about +Y.
//!
//! Euler conversions work in f64 internally (as the Python does) since they only serve BVH I/O.

use glam::{Quat, Vec3};

/// f32 machine epsilon, the floor the reference uses in a few places.
pub const EPS32: f32 = 1.192_092_9e-7;
/// Norm floor of `normalize` (geometry.py `normalize(eps=1e-12)`).
pub const NORM_EPS: f32 = 1e-12;

/// A 3×3 rotation matrix stored by rows: `m[row][col]`.
pub type Mat3Rows = [[f32; 3]; 3];
/// A 6D rotation: the first two rows of the matrix.
pub type Sixd = [f32; 6];

// ---------------------------------------------------------------------------------------------
// vectors and quaternions

/// `v / max(|v|, 1e-12)`.
#[inline]
pub fn normalize(v: Vec3) -> Vec3 {
    v / v.length().max(NORM_EPS)
}

/// `q / max(|q|, 1e-12)` over the four components.
#[inline]
pub fn quat_normalize(q: Quat) -> Quat {
    let n = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        .sqrt()
        .max(NORM_EPS);
    Quat::from_xyzw(q.x / n, q.y / n, q.z / n, q.w / n)
}

/// Hamilton product `a ⊗ b` (apply `b`, then `a`), written out as in geometry.py.
#[inline]
pub fn quat_mul(a: Quat, b: Quat) -> Quat {
    Quat::from_xyzw(
        a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
        a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
        a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
        a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
    )
}

/// Conjugate `(-x, -y, -z, w)`.
#[inline]
pub fn quat_conj(q: Quat) -> Quat {
    Quat::from_xyzw(-q.x, -q.y, -q.z, q.w)
}

/// Inverse of a unit quaternion (its conjugate).
#[inline]
pub fn quat_inv(q: Quat) -> Quat {
    quat_conj(q)
}

/// Rotate `v` by the unit quaternion `q`: `t = 2 qv × v; v + w t + qv × t`.
#[inline]
pub fn quat_apply(q: Quat, v: Vec3) -> Vec3 {
    let qv = Vec3::new(q.x, q.y, q.z);
    let t = 2.0 * qv.cross(v);
    v + q.w * t + qv.cross(t)
}

/// Rotation by `angle` radians about `axis` (normalised here).
#[inline]
pub fn quat_from_axis_angle(axis: Vec3, angle: f32) -> Quat {
    let a = normalize(axis);
    let half = 0.5 * angle;
    let s = half.sin();
    Quat::from_xyzw(a.x * s, a.y * s, a.z * s, half.cos())
}

/// Rotation by `angle` radians about +Y.
#[inline]
pub fn yaw_quat(angle: f32) -> Quat {
    quat_from_axis_angle(Vec3::Y, angle)
}

/// Yaw rotating the XZ projection of `direction` onto the XZ direction `onto`
/// (angles measured from +Z towards +X with `atan2(x, z)`).
#[inline]
pub fn yaw_to_align(direction: Vec3, onto: Vec3) -> Quat {
    let a = direction.x.atan2(direction.z);
    let b = onto.x.atan2(onto.z);
    yaw_quat(b - a)
}

/// Shortest-arc unit quaternion rotating direction `u` onto direction `v`.
///
/// Antiparallel inputs (`1 + u·v < 1e-7`) get a half turn about `normalize(u × X)`, or
/// `normalize(u × Y)` when `|u × X| < 1e-6`, as geometry.py. f32 addition: `u·v < 0` with
/// `|u × v| < 1e-6` also counts as antiparallel, since in f32 `1 + u·v` of exactly opposite unit
/// vectors can round to 1.2e-7 and would give the identity (geometry.py in f64 takes the
/// half-turn branch there too: its threshold is an angle of 4.5e-4 rad from antiparallel).
pub fn quat_between(u: Vec3, v: Vec3) -> Quat {
    let u = normalize(u);
    let v = normalize(v);
    let d = u.dot(v);
    let axis = u.cross(v);
    let q = if 1.0 + d < 1e-7 || (d < 0.0 && axis.length() < 1e-6) {
        let mut ortho = u.cross(Vec3::X);
        if ortho.length() < 1e-6 {
            ortho = u.cross(Vec3::Y);
        }
        let o = normalize(ortho);
        Quat::from_xyzw(o.x, o.y, o.z, 0.0)
    } else {
        Quat::from_xyzw(axis.x, axis.y, axis.z, 1.0 + d)
    };
    quat_normalize(q)
}

/// Spherical interpolation along the shorter path; linear (then normalised) when `|a·b| > 0.9995`.
pub fn quat_slerp(a: Quat, b: Quat, t: f32) -> Quat {
    let mut d = a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w;
    let b = if d < 0.0 { -b } else { b };
    d = d.abs();
    let (wa, wb) = if d > 0.9995 {
        (1.0 - t, t)
    } else {
        let theta = d.clamp(-1.0, 1.0).acos();
        let s = theta.sin();
        (((1.0 - t) * theta).sin() / s, (t * theta).sin() / s)
    };
    quat_normalize(Quat::from_xyzw(
        wa * a.x + wb * b.x,
        wa * a.y + wb * b.y,
        wa * a.z + wb * b.z,
        wa * a.w + wb * b.w,
    ))
}

/// Flip signs so consecutive quaternions have a non-negative dot product (in place).
pub fn quat_fix_continuity(q: &mut [Quat]) {
    for t in 1..q.len() {
        if q[t].dot(q[t - 1]) < 0.0 {
            q[t] = -q[t];
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Euler angles (BVH channel order)

/// A rotation axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Axis {
    X = 0,
    Y = 1,
    Z = 2,
}

impl Axis {
    #[inline]
    pub fn index(self) -> usize {
        self as usize
    }
    pub fn letter(self) -> char {
        ['X', 'Y', 'Z'][self as usize]
    }
    fn unit_f64(self) -> [f64; 3] {
        let mut a = [0.0; 3];
        a[self as usize] = 1.0;
        a
    }
}

/// Three distinct axes naming the columns of an Euler triple; the rotation composes in this
/// order, `q = q_ch1 ⊗ q_ch2 ⊗ q_ch3` (how BVH rotation channels compose).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct EulerOrder([Axis; 3]);

impl EulerOrder {
    pub const XYZ: EulerOrder = EulerOrder([Axis::X, Axis::Y, Axis::Z]);
    pub const XZY: EulerOrder = EulerOrder([Axis::X, Axis::Z, Axis::Y]);
    pub const YXZ: EulerOrder = EulerOrder([Axis::Y, Axis::X, Axis::Z]);
    pub const YZX: EulerOrder = EulerOrder([Axis::Y, Axis::Z, Axis::X]);
    pub const ZXY: EulerOrder = EulerOrder([Axis::Z, Axis::X, Axis::Y]);
    pub const ZYX: EulerOrder = EulerOrder([Axis::Z, Axis::Y, Axis::X]);
    pub const ALL: [EulerOrder; 6] = [
        Self::XYZ,
        Self::XZY,
        Self::YXZ,
        Self::YZX,
        Self::ZXY,
        Self::ZYX,
    ];

    /// `None` unless the three axes are distinct.
    pub fn new(axes: [Axis; 3]) -> Option<EulerOrder> {
        let (a, b, c) = (axes[0], axes[1], axes[2]);
        (a != b && b != c && a != c).then_some(EulerOrder(axes))
    }

    /// Parse `"ZXY"` etc. (case-insensitive).
    pub fn parse(s: &str) -> Option<EulerOrder> {
        let mut axes = [Axis::X; 3];
        let mut n = 0;
        for ch in s.chars() {
            if n == 3 {
                return None;
            }
            axes[n] = match ch.to_ascii_uppercase() {
                'X' => Axis::X,
                'Y' => Axis::Y,
                'Z' => Axis::Z,
                _ => return None,
            };
            n += 1;
        }
        if n != 3 {
            return None;
        }
        EulerOrder::new(axes)
    }

    pub fn axes(self) -> [Axis; 3] {
        self.0
    }
}

impl std::fmt::Display for EulerOrder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for a in self.0 {
            write!(f, "{}", a.letter())?;
        }
        Ok(())
    }
}

type Q64 = [f64; 4];

fn q64_mul(a: Q64, b: Q64) -> Q64 {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

/// Compose rotations about `axes[i]` by `angles[i]` in order, `q = q_0 ⊗ q_1 ⊗ …` (any number of
/// axes, as BVH channels compose). Computed in f64, rounded to f32 at the end.
/// Uses the shorter of the two slices.
pub fn quat_from_axis_sequence_f64(axes: &[Axis], angles: &[f64], degrees: bool) -> Quat {
    let mut q: Q64 = [0.0, 0.0, 0.0, 1.0];
    for (ax, &angle) in axes.iter().zip(angles) {
        let a = if degrees { angle.to_radians() } else { angle };
        let half = 0.5 * a;
        let s = half.sin();
        let u = ax.unit_f64();
        q = q64_mul(q, [u[0] * s, u[1] * s, u[2] * s, half.cos()]);
    }
    Quat::from_xyzw(q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32)
}

/// Euler angles (one per axis of `order`, in `order`'s column order) to a quaternion, composed
/// in channel order (geometry.py `quat_from_euler`). Computed in f64, rounded to f32 at the end.
pub fn quat_from_euler_f64(angles: [f64; 3], order: EulerOrder, degrees: bool) -> Quat {
    quat_from_axis_sequence_f64(&order.0, &angles, degrees)
}

/// [`quat_from_euler_f64`] for f32 angles.
pub fn quat_from_euler(angles: Vec3, order: EulerOrder, degrees: bool) -> Quat {
    quat_from_euler_f64(
        [angles.x as f64, angles.y as f64, angles.z as f64],
        order,
        degrees,
    )
}

/// Inverse of [`quat_from_euler_f64`] through the rotation matrix, in f64: for
/// `R = R_i(a) R_j(b) R_k(c)` with `p` the permutation parity,
/// `b = atan2(p·m[i][k], hypot(m[i][i], m[i][j]))`, `a = atan2(-p·m[j][k], m[k][k])`,
/// `c = atan2(-p·m[i][j], m[i][i])`; in gimbal lock (`hypot(m[i][i], m[i][j]) < 1e-6`)
/// `a = atan2(p·m[k][j], m[j][j])`, `c = 0`.
///
/// Deviation from geometry.py (`b = asin(p·m[i][k])`, lock at `|sin b| > 1 − 1e-9`): an f32
/// quaternion carries ~1e-7 noise, which that test cannot see near ±90°, giving 0.01° errors and
/// garbage a, c. The quaternion is also normalised in f64 first. Only BVH I/O uses Euler angles, so the roll-out is unaffected.
pub fn quat_to_euler_f64(q: Quat, order: EulerOrder, degrees: bool) -> [f64; 3] {
    // normalised in f64 so the matrix is orthogonal to f64 precision (f32 norm error would be
    // amplified by 1/cos b near the lock)
    let (x, y, z, w) = (q.x as f64, q.y as f64, q.z as f64, q.w as f64);
    let n = (x * x + y * y + z * z + w * w).sqrt().max(1e-300);
    let (x, y, z, w) = (x / n, y / n, z / n, w / n);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let (xy, xz, yz) = (x * y, x * z, y * z);
    let (wx, wy, wz) = (w * x, w * y, w * z);
    let m = [
        [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)],
        [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)],
        [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)],
    ];
    let [i, j, k] = order.0.map(Axis::index);
    let parity = if matches!((i, j, k), (0, 1, 2) | (1, 2, 0) | (2, 0, 1)) {
        1.0
    } else {
        -1.0
    };
    let cb = m[i][i].hypot(m[i][j]);
    let b = (parity * m[i][k]).atan2(cb);
    let (a, c) = if cb < 1e-6 {
        ((parity * m[k][j]).atan2(m[j][j]), 0.0)
    } else {
        (
            (-parity * m[j][k]).atan2(m[k][k]),
            (-parity * m[i][j]).atan2(m[i][i]),
        )
    };
    if degrees {
        [a.to_degrees(), b.to_degrees(), c.to_degrees()]
    } else {
        [a, b, c]
    }
}

/// [`quat_to_euler_f64`] rounded to f32.
pub fn quat_to_euler(q: Quat, order: EulerOrder, degrees: bool) -> Vec3 {
    let e = quat_to_euler_f64(q, order, degrees);
    Vec3::new(e[0] as f32, e[1] as f32, e[2] as f32)
}

// ---------------------------------------------------------------------------------------------
// matrices and 6D

/// Rotation matrix (rows) of a unit quaternion.
pub fn quat_to_matrix(q: Quat) -> Mat3Rows {
    let (x, y, z, w) = (q.x, q.y, q.z, q.w);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let (xy, xz, yz) = (x * y, x * z, y * z);
    let (wx, wy, wz) = (w * x, w * y, w * z);
    [
        [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)],
        [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)],
        [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)],
    ]
}

/// Rotation matrix (rows) to a unit quaternion with `w >= 0`.
///
/// Candidates `t = [tx, ty, tz, tw]` (`tw = 1 + m00 + m11 + m22`, ...); the first largest is used,
/// with `s = 0.5 / sqrt(max(t, 1e-30))`, then the result is normalised and sign-fixed (geometry.py).
pub fn matrix_to_quat(m: &Mat3Rows) -> Quat {
    let [[m00, m01, m02], [m10, m11, m12], [m20, m21, m22]] = *m;
    let tw = 1.0 + m00 + m11 + m22;
    let tx = 1.0 + m00 - m11 - m22;
    let ty = 1.0 - m00 + m11 - m22;
    let tz = 1.0 - m00 - m11 + m22;
    // numpy argmax over [tx, ty, tz, tw]: the first maximum wins.
    let cands = [tx, ty, tz, tw];
    let mut best = 0;
    for (k, &c) in cands.iter().enumerate().skip(1) {
        if c > cands[best] {
            best = k;
        }
    }
    let s = 0.5 / cands[best].max(1e-30).sqrt();
    let q = match best {
        0 => Quat::from_xyzw(0.25 / s, (m01 + m10) * s, (m02 + m20) * s, (m21 - m12) * s),
        1 => Quat::from_xyzw((m01 + m10) * s, 0.25 / s, (m12 + m21) * s, (m02 - m20) * s),
        2 => Quat::from_xyzw((m02 + m20) * s, (m12 + m21) * s, 0.25 / s, (m10 - m01) * s),
        _ => Quat::from_xyzw((m21 - m12) * s, (m02 - m20) * s, (m10 - m01) * s, 0.25 / s),
    };
    let q = quat_normalize(q);
    if q.w < 0.0 { -q } else { q }
}

/// The first two rows, flattened.
#[inline]
pub fn matrix_to_6d(m: &Mat3Rows) -> Sixd {
    [m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2]]
}

/// Gram–Schmidt on the two rows (bundle.md §6.6): `b1 = n(a1)`, `b2 = n(a2 − (b1·a2) b1)`,
/// `b3 = b1 × b2`, stacked as rows.
pub fn sixd_to_matrix(r6: &Sixd) -> Mat3Rows {
    let a1 = Vec3::new(r6[0], r6[1], r6[2]);
    let a2 = Vec3::new(r6[3], r6[4], r6[5]);
    let b1 = normalize(a1);
    let b2 = normalize(a2 - b1.dot(a2) * b1);
    let b3 = b1.cross(b2);
    [b1.to_array(), b2.to_array(), b3.to_array()]
}

#[inline]
pub fn quat_to_6d(q: Quat) -> Sixd {
    matrix_to_6d(&quat_to_matrix(q))
}

#[inline]
pub fn sixd_to_quat(r6: &Sixd) -> Quat {
    matrix_to_quat(&sixd_to_matrix(r6))
}

/// Re-orthonormalise a 6D rotation (Gram–Schmidt of the rows).
#[inline]
pub fn sixd_orthonormalize(r6: &Sixd) -> Sixd {
    matrix_to_6d(&sixd_to_matrix(r6))
}

/// Read one 6D rotation from a flat slice (`s.len() >= 6`).
#[inline]
pub fn sixd_from_slice(s: &[f32]) -> Sixd {
    [s[0], s[1], s[2], s[3], s[4], s[5]]
}

// ---------------------------------------------------------------------------------------------
// facing and the canonical frame (bundle.md §6.2, §6.3)

/// Yaw mapping +Z onto the facing `normalize((l − r) × ŷ)` (bundle.md §6.2), from the world
/// positions of the `facing` joints (left, right). Any length unit. Mirrors features.py
/// `facing_yaw`: `yaw_to_align(+Z, (l − r) × ŷ)`. Degenerate input (l − r vertical) gives identity.
#[inline]
pub fn facing_yaw(left: Vec3, right: Vec3) -> Quat {
    yaw_to_align(Vec3::Z, (left - right).cross(Vec3::Y))
}

/// Yaw mapping the backward vector `(r − l) × ŷ` onto +X, so the character faces −X and its left
/// is +Z (bundle.md §6.3; features.py `CanonicalFrame.from_frame`).
#[inline]
pub fn canonical_yaw(left: Vec3, right: Vec3) -> Quat {
    yaw_to_align((right - left).cross(Vec3::Y), Vec3::X)
}

/// The canonical frame of a transition: `x' = R (x − c) · scale`, `q' = R ⊗ q`.
///
/// `yaw` maps world to canonical; `centre` is `(x, 0, z)` in the input's length unit; `scale`
/// converts that unit to the canonical one (100 for world metres → canonical cm, 1 if the input
/// is already in cm as in features.py).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CanonicalFrame {
    pub yaw: Quat,
    pub centre: Vec3,
    pub scale: f32,
}

impl Default for CanonicalFrame {
    fn default() -> Self {
        CanonicalFrame {
            yaw: Quat::IDENTITY,
            centre: Vec3::ZERO,
            scale: 1.0,
        }
    }
}

impl CanonicalFrame {
    /// From the reference frame's facing joints (`left`, `right`) and hip position, all in the
    /// same world unit; the centre is the hip's XZ.
    pub fn from_facing(left: Vec3, right: Vec3, hip: Vec3, scale: f32) -> CanonicalFrame {
        CanonicalFrame {
            yaw: canonical_yaw(left, right),
            centre: Vec3::new(hip.x, 0.0, hip.z),
            scale,
        }
    }

    /// World position → canonical: `R (x − c) · scale`.
    #[inline]
    pub fn to_canonical_pos(&self, x: Vec3) -> Vec3 {
        quat_apply(self.yaw, x - self.centre) * self.scale
    }

    /// World rotation → canonical: `R ⊗ q`.
    #[inline]
    pub fn to_canonical_rot(&self, q: Quat) -> Quat {
        quat_mul(self.yaw, q)
    }

    /// World displacement (a difference of positions) → canonical: `R d · scale`.
    #[inline]
    pub fn to_canonical_vec(&self, d: Vec3) -> Vec3 {
        quat_apply(self.yaw, d) * self.scale
    }

    /// Canonical position → world: `R⁻¹ x' / scale + c`.
    #[inline]
    pub fn from_canonical_pos(&self, x: Vec3) -> Vec3 {
        quat_apply(quat_inv(self.yaw), x) / self.scale + self.centre
    }

    /// Canonical rotation → world: `R⁻¹ ⊗ q'`.
    #[inline]
    pub fn from_canonical_rot(&self, q: Quat) -> Quat {
        quat_mul(quat_inv(self.yaw), q)
    }
}

// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::{FRAC_PI_2, PI};

    /// Tiny deterministic LCG (Numerical Recipes constants) for property tests.
    struct Lcg(u64);
    impl Lcg {
        fn next_f32(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32) / ((1u64 << 24) as f32)
        }
        fn range(&mut self, lo: f32, hi: f32) -> f32 {
            lo + (hi - lo) * self.next_f32()
        }
        fn vec3(&mut self) -> Vec3 {
            Vec3::new(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            )
        }
        fn quat(&mut self) -> Quat {
            loop {
                let q = Quat::from_xyzw(
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                );
                if q.length() > 0.1 {
                    return quat_normalize(q);
                }
            }
        }
    }

    fn close_v(a: Vec3, b: Vec3, tol: f32) -> bool {
        (a - b).abs().max_element() <= tol
    }
    fn close_q(a: Quat, b: Quat, tol: f32) -> bool {
        let d = (a - b).length().min((a + b).length());
        d <= tol
    }
    fn close_m(a: &Mat3Rows, b: &Mat3Rows, tol: f32) -> bool {
        (0..3).all(|r| (0..3).all(|c| (a[r][c] - b[r][c]).abs() <= tol))
    }

    #[test]
    fn mul_apply_match_glam() {
        let mut rng = Lcg(1);
        for _ in 0..300 {
            let (a, b, v) = (rng.quat(), rng.quat(), rng.vec3());
            assert!(close_q(quat_mul(a, b), a * b, 1e-6));
            assert!(close_v(quat_apply(a, v), a * v, 1e-6));
            assert!(close_q(quat_mul(a, quat_inv(a)), Quat::IDENTITY, 1e-6));
            // composition: (a ⊗ b) v = a (b v)
            assert!(close_v(
                quat_apply(quat_mul(a, b), v),
                quat_apply(a, quat_apply(b, v)),
                1e-5
            ));
        }
    }

    #[test]
    fn hand_computed() {
        // +90° about +Y maps +Z to +X and +X to −Z (right-handed).
        let q = yaw_quat(FRAC_PI_2);
        assert!(close_v(quat_apply(q, Vec3::Z), Vec3::X, 1e-6));
        assert!(close_v(quat_apply(q, Vec3::X), -Vec3::Z, 1e-6));
        let h = std::f32::consts::FRAC_1_SQRT_2;
        assert!(close_q(q, Quat::from_xyzw(0.0, h, 0.0, h), 1e-7));
        // its matrix by rows
        let m = quat_to_matrix(q);
        assert!(close_m(
            &m,
            &[[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]],
            1e-6
        ));
        assert_eq!(quat_to_6d(Quat::IDENTITY), [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        // 90° about +X in degrees: Euler "XYZ" (90, 0, 0)
        let qx = quat_from_euler(Vec3::new(90.0, 0.0, 0.0), EulerOrder::XYZ, true);
        assert!(close_v(quat_apply(qx, Vec3::Y), Vec3::Z, 1e-6));
        // channel order composes left to right: ZXY (a, b, c) = Rz(a) Rx(b) Ry(c)
        let e = quat_from_euler(Vec3::new(30.0, 40.0, 50.0), EulerOrder::ZXY, true);
        let expect = quat_mul(
            quat_mul(
                quat_from_axis_angle(Vec3::Z, 30f32.to_radians()),
                quat_from_axis_angle(Vec3::X, 40f32.to_radians()),
            ),
            quat_from_axis_angle(Vec3::Y, 50f32.to_radians()),
        );
        assert!(close_q(e, expect, 1e-6));
        // yaw_to_align: +Z onto +X is +90°
        assert!(close_q(yaw_to_align(Vec3::Z, Vec3::X), q, 1e-6));
        assert!(close_q(
            yaw_to_align(Vec3::new(0.0, 5.0, 2.0), Vec3::new(-3.0, 1.0, 0.0)),
            yaw_quat(-FRAC_PI_2),
            1e-6
        ));
    }

    #[test]
    fn matrix_and_6d_round_trips() {
        let mut rng = Lcg(2);
        for _ in 0..500 {
            let q = rng.quat();
            let m = quat_to_matrix(q);
            let q2 = matrix_to_quat(&m);
            assert!(q2.w >= 0.0);
            assert!(close_q(q, q2, 2e-6), "{q:?} {q2:?}");
            let r6 = quat_to_6d(q);
            assert!(close_q(sixd_to_quat(&r6), q, 2e-6));
            let o = sixd_orthonormalize(&r6);
            for i in 0..6 {
                assert!((o[i] - r6[i]).abs() < 1e-6);
            }
            // Gram–Schmidt on rows of a perturbed 6D keeps row 0's direction
            let mut p = r6;
            for x in p.iter_mut() {
                *x = *x * 1.7 + 0.05 * rng.range(-1.0, 1.0);
            }
            let mp = sixd_to_matrix(&p);
            let a1 = normalize(Vec3::new(p[0], p[1], p[2]));
            assert!(close_v(Vec3::from_array(mp[0]), a1, 1e-6));
            let (r0, r1, r2) = (
                Vec3::from_array(mp[0]),
                Vec3::from_array(mp[1]),
                Vec3::from_array(mp[2]),
            );
            assert!(r0.dot(r1).abs() < 1e-6 && (r1.length() - 1.0).abs() < 1e-6);
            assert!(close_v(r0.cross(r1), r2, 1e-6));
            // the matrix of the decoded quaternion is the Gram–Schmidt matrix
            assert!(close_m(&quat_to_matrix(matrix_to_quat(&mp)), &mp, 2e-6));
        }
    }

    #[test]
    fn matrix_to_quat_branches() {
        // half turns exercise the x, y, z candidates; identity the w one
        for (axis, expect) in [
            (Vec3::X, Quat::from_xyzw(1.0, 0.0, 0.0, 0.0)),
            (Vec3::Y, Quat::from_xyzw(0.0, 1.0, 0.0, 0.0)),
            (Vec3::Z, Quat::from_xyzw(0.0, 0.0, 1.0, 0.0)),
        ] {
            let q = matrix_to_quat(&quat_to_matrix(quat_from_axis_angle(axis, PI)));
            assert!(close_q(q, expect, 1e-6), "{q:?}");
        }
        assert_eq!(
            matrix_to_quat(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
            Quat::IDENTITY
        );
        // w >= 0 always
        let q = matrix_to_quat(&quat_to_matrix(Quat::from_xyzw(0.0, 0.0, 0.6, -0.8)));
        assert!(close_q(q, Quat::from_xyzw(0.0, 0.0, -0.6, 0.8), 1e-6) && q.w > 0.0);
    }

    #[test]
    fn euler_round_trips() {
        let mut rng = Lcg(3);
        for order in EulerOrder::ALL {
            assert_eq!(EulerOrder::parse(&order.to_string()), Some(order));
            for _ in 0..200 {
                let q = rng.quat();
                let e = quat_to_euler_f64(q, order, true);
                let q2 = quat_from_euler_f64(e, order, true);
                assert!(close_q(q, q2, 2e-6), "{order} {q:?} {e:?} {q2:?}");
                // middle angle within ±90°
                assert!(e[1].abs() <= 90.0 + 1e-9);
            }
            // gimbal lock and its neighbourhood: middle angle ±(90° − 10^-k °)
            for k in 0..10 {
                for sign in [1.0, -1.0] {
                    let b = sign * (90.0 - 10f64.powi(-k));
                    let a = rng.range(-180.0, 180.0) as f64;
                    let c = rng.range(-180.0, 180.0) as f64;
                    let q = quat_from_euler_f64([a, b, c], order, true);
                    let e = quat_to_euler_f64(q, order, true);
                    let q2 = quat_from_euler_f64(e, order, true);
                    let dq = (q2 - q).length().min((q2 + q).length());
                    assert!(dq < 3e-6, "{order} {a} {b} {c} -> {e:?} {dq}");
                }
            }
        }
        assert_eq!(EulerOrder::parse("zxy"), Some(EulerOrder::ZXY));
        assert_eq!(EulerOrder::parse("ZZY"), None);
        assert_eq!(EulerOrder::parse("ZXYX"), None);
        assert_eq!(EulerOrder::parse("ZX"), None);
    }

    #[test]
    fn quat_between_cases() {
        let mut rng = Lcg(4);
        for _ in 0..300 {
            let (u, v) = (rng.vec3() * 3.0, rng.vec3());
            let q = quat_between(u, v);
            assert!(close_v(quat_apply(q, normalize(u)), normalize(v), 1e-5));
        }
        // antiparallel: half turn about normalize(u × X)
        let q = quat_between(Vec3::Y, -Vec3::Y);
        assert!(
            close_q(q, Quat::from_xyzw(0.0, 0.0, -1.0, 0.0), 1e-7),
            "{q:?}"
        );
        // antiparallel along X: u × X = 0, falls back to u × Y
        let q = quat_between(Vec3::X, -Vec3::X);
        assert!(
            close_q(q, Quat::from_xyzw(0.0, 0.0, 1.0, 0.0), 1e-7),
            "{q:?}"
        );
        assert!(close_v(quat_apply(q, Vec3::X), -Vec3::X, 1e-6));
        // parallel: identity
        assert!(close_q(
            quat_between(Vec3::Z, Vec3::Z * 2.0),
            Quat::IDENTITY,
            1e-7
        ));
        // exactly opposite random vectors, where f32 1 + u·v may round above 1e-7
        for _ in 0..300 {
            let u = rng.vec3();
            let q = quat_between(u, -u);
            assert!(q.w.abs() < 1e-6, "{u:?} {q:?}");
            assert!(close_v(quat_apply(q, normalize(u)), -normalize(u), 1e-5));
            let o = normalize(u.cross(Vec3::X));
            assert!(close_q(q, Quat::from_xyzw(o.x, o.y, o.z, 0.0), 1e-6));
        }
    }

    #[test]
    fn slerp_cases() {
        let a = Quat::IDENTITY;
        let b = yaw_quat(FRAC_PI_2);
        assert!(close_q(
            quat_slerp(a, b, 0.5),
            yaw_quat(FRAC_PI_2 * 0.5),
            1e-6
        ));
        assert!(close_q(quat_slerp(a, b, 0.0), a, 1e-6));
        assert!(close_q(quat_slerp(a, b, 1.0), b, 1e-6));
        // shorter path through −b
        assert!(close_q(
            quat_slerp(a, -b, 0.25),
            yaw_quat(FRAC_PI_2 * 0.25),
            1e-6
        ));
        // nearly equal: linear branch
        let c = yaw_quat(0.01);
        assert!(close_q(quat_slerp(a, c, 0.5), yaw_quat(0.005), 1e-6));
        let mut rng = Lcg(5);
        for _ in 0..200 {
            let (a, b) = (rng.quat(), rng.quat());
            let t = rng.next_f32();
            assert!(close_q(quat_slerp(a, b, t), a.slerp(b, t), 2e-5));
        }
        let mut s = [a, -b, b, -c];
        quat_fix_continuity(&mut s);
        assert!(s.windows(2).all(|w| w[0].dot(w[1]) >= 0.0));
    }

    #[test]
    fn facing_and_canonical() {
        // T-pose facing +Z: left joint at +X
        let l = Vec3::new(0.1, 0.9, 0.0);
        let r = Vec3::new(-0.1, 0.9, 0.0);
        assert!(close_q(facing_yaw(l, r), Quat::IDENTITY, 1e-7));
        // canonical: faces −X, left is +Z
        let cf = CanonicalFrame::from_facing(l, r, Vec3::new(0.0, 0.9, 0.0), 100.0);
        assert!(close_v(
            cf.to_canonical_vec(Vec3::Z),
            -Vec3::X * 100.0,
            1e-4
        ));
        assert!(close_v(cf.to_canonical_vec(Vec3::X), Vec3::Z * 100.0, 1e-4));
        // a character turned +90° (facing +X)
        let q = yaw_quat(FRAC_PI_2);
        let (l2, r2) = (quat_apply(q, l), quat_apply(q, r));
        assert!(close_q(facing_yaw(l2, r2), q, 1e-6));
        assert!(close_v(
            quat_apply(facing_yaw(l2, r2), Vec3::Z),
            Vec3::X,
            1e-6
        ));
        let mut rng = Lcg(6);
        for _ in 0..300 {
            let yaw = yaw_quat(rng.range(-PI, PI));
            let hip = rng.vec3() * 5.0;
            let (l, r) = (
                hip + quat_apply(yaw, l - Vec3::Y * 0.9),
                hip + quat_apply(yaw, r - Vec3::Y * 0.9),
            );
            let f = facing_yaw(l, r);
            assert!(close_q(f, yaw, 1e-5));
            let cf = CanonicalFrame::from_facing(l, r, hip, 100.0);
            // R = yaw(−90°) ⊗ F⁻¹: the character's front goes to −X
            assert!(close_q(
                cf.yaw,
                quat_mul(yaw_quat(-FRAC_PI_2), quat_inv(f)),
                1e-5
            ));
            assert!(close_v(
                cf.to_canonical_vec(quat_apply(f, Vec3::Z)),
                -Vec3::X * 100.0,
                1e-3
            ));
            let c = cf.to_canonical_pos(hip);
            assert!(c.x.abs() < 1e-3 && c.z.abs() < 1e-3 && (c.y - hip.y * 100.0).abs() < 1e-3);
            let x = rng.vec3() * 3.0;
            assert!(close_v(
                cf.from_canonical_pos(cf.to_canonical_pos(x)),
                x,
                2e-6 * 8.0
            ));
            let qq = rng.quat();
            assert!(close_q(
                cf.from_canonical_rot(cf.to_canonical_rot(qq)),
                qq,
                1e-6
            ));
        }
    }
}
