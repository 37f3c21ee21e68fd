//! rsmt for Godot 4 (4.3 and later): a GDExtension built with godot-rust (the `godot` crate,
//! API level 4.3), linking the rsmt runtime as a Rust library.
//!
//! Classes (see samples/godot/README.md for a scene that uses them):
//! - `RsmtModel` (Resource): a `.rsmt` bundle, loaded once and shared by every character.
//! - `RsmtCharacter` (SkeletonModifier3D): drives its `Skeleton3D` through the core's retarget
//!   map (bone names, rest poses and size of the user's rig), with root motion into the bones
//!   or onto a node.
//! - `RsmtWorld` (engine singleton): owns the characters and steps them all in one batch per
//!   frame.
//! - `RsmtBundleLoader` (ResourceFormatLoader): `.rsmt` files load as `RsmtModel` resources and
//!   are exported with the game.
//!
//! The logic that needs no engine is in [`world`] (batched advance by engine time) and [`rig`]
//! (bone poses, target placement), unit-tested with `cargo test -p rsmt-godot`; [`classes`]
//! is the thin Godot layer over them.

use godot::prelude::*;

pub mod classes;
pub mod rig;
pub mod world;

#[cfg(test)]
mod sample_files;

/// What the unit tests share: the test bundle and Skeleton3D's forward kinematics.
#[cfg(test)]
mod test_support {
    use std::path::PathBuf;
    use std::sync::Arc;

    use glam::{Quat, Vec3};
    use rsmt::model::Model;

    use crate::rig::{BonePose, SkeletonDesc};

    /// A path in the repository.
    pub fn repo(path: &str) -> PathBuf {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).join(path)
    }

    /// The tiny random test bundle (tests/fixtures/tiny.rsmt).
    pub fn tiny() -> Arc<Model> {
        Arc::new(Model::from_file(repo("tests/fixtures/tiny.rsmt")).expect("the test bundle loads"))
    }

    /// Global bone positions (skeleton space) as Skeleton3D computes them from local poses;
    /// bones without a position keep their rest one.
    pub fn godot_fk(skel: &SkeletonDesc, poses: &[BonePose]) -> Vec<Vec3> {
        godot_fk_frames(skel, poses).0
    }

    /// [`godot_fk`]'s global positions and rotations.
    pub fn godot_fk_frames(skel: &SkeletonDesc, poses: &[BonePose]) -> (Vec<Vec3>, Vec<Quat>) {
        let (mut gp, mut gq): (Vec<Vec3>, Vec<Quat>) = (Vec::new(), Vec::new());
        for (k, bp) in poses.iter().enumerate() {
            let pos = bp.position.unwrap_or(skel.rest_positions[k]);
            if skel.parents[k] < 0 {
                gp.push(pos);
                gq.push(bp.rotation);
            } else {
                let p = skel.parents[k] as usize;
                gp.push(gp[p] + gq[p] * pos);
                gq.push(gq[p] * bp.rotation);
            }
        }
        (gp, gq)
    }
}

struct RsmtExtension;

/// Entry symbol `gdext_rust_init` (the .gdextension file names it).
#[gdextension]
unsafe impl ExtensionLibrary for RsmtExtension {
    fn on_stage_init(stage: InitStage) {
        if stage == InitStage::Scene {
            classes::loader::register();
        }
    }

    fn on_stage_deinit(stage: InitStage) {
        if stage == InitStage::Scene {
            classes::loader::unregister();
        }
    }
}
