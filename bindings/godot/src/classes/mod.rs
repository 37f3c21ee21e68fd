//! The Godot classes: thin wrappers over [`crate::world`] and [`crate::rig`].

mod character;
pub mod loader;
mod model;
mod world;

pub use character::RsmtCharacter;
pub use loader::RsmtBundleLoader;
pub use model::RsmtModel;
pub use world::RsmtWorld;

use glam::{Affine3A, Mat3A, Quat, Vec3, Vec3A};
use godot::builtin::{Basis, Quaternion, Transform3D, Vector3};

pub(crate) fn vec_in(v: Vector3) -> Vec3 {
    Vec3::new(v.x, v.y, v.z)
}
pub(crate) fn vec_out(v: Vec3) -> Vector3 {
    Vector3::new(v.x, v.y, v.z)
}
pub(crate) fn quat_out(q: Quat) -> Quaternion {
    Quaternion::new(q.x, q.y, q.z, q.w)
}
pub(crate) fn affine_in(t: Transform3D) -> Affine3A {
    let c = |v: Vector3| Vec3A::new(v.x, v.y, v.z);
    Affine3A {
        matrix3: Mat3A::from_cols(c(t.basis.col_a()), c(t.basis.col_b()), c(t.basis.col_c())),
        translation: c(t.origin),
    }
}
pub(crate) fn affine_out(a: Affine3A) -> Transform3D {
    let c = |v: Vec3A| Vector3::new(v.x, v.y, v.z);
    Transform3D::new(
        Basis::from_cols(
            c(a.matrix3.x_axis),
            c(a.matrix3.y_axis),
            c(a.matrix3.z_axis),
        ),
        c(a.translation),
    )
}
/// The rotation of a basis that may carry scale (columns normalised first).
pub(crate) fn rotation_in(b: Basis) -> Quat {
    let n = |v: Vector3| vec_in(v).normalize_or_zero();
    Quat::from_mat3(&glam::Mat3::from_cols(
        n(b.col_a()),
        n(b.col_b()),
        n(b.col_c()),
    ))
    .normalize()
}
