//! glTF 2.0 in and out for the CLI: a bake written on the model's own skeleton, a user's
//! character (a skinned `.glb` or `.gltf`) read as a retarget rig and written back with one new
//! animation, and a file's animation read as a clip (start, target, style).
//!
//! - [`asset`]: the file in memory (`gltf` reads and validates it, `gltf-json` is the document
//!   written back), its buffers loaded and packed again into one binary.
//! - [`skin`]: a skin as a [`rsmt::retarget::Rig`], and poses between the rig and its joint
//!   nodes.
//! - [`anim`]: joint tracks written as a linear animation (seconds; one key per frame), and a
//!   file's animation sampled back into model poses.
//! - [`native`]: the model's skeleton as nodes, a skin and an optional generated body.
//!
//! glTF's axes are the runtime's native ones (right-handed, +Y up, +Z front) and its unit the
//! metre, so native poses go in and out without a change of basis.

pub mod anim;
pub mod asset;
pub mod native;
pub mod skin;

use std::path::Path;
use std::sync::Arc;

use rsmt::model::Model;
use rsmt::retarget::RetargetMap;

pub use anim::{Clip, Tracks};
pub use asset::{Asset, is_glb, is_gltf};
pub use skin::{Sim, SkinRig};

/// What went wrong with a glTF file, as one sentence naming the part of the file at fault.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GltfError(pub String);

impl std::fmt::Display for GltfError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for GltfError {}

/// The name of the animation a bake adds.
pub const ANIMATION_NAME: &str = "rsmt";

/// The `generator` of the files this crate writes.
pub fn generator() -> String {
    format!("rsmt {}", env!("CARGO_PKG_VERSION"))
}

/// Model poses (`10 + 4·J` floats each, native metres) at `fps` as a glTF asset on the
/// model's own skeleton ([`native`]), with a generated body when `mesh`.
pub fn native_bake(model: &Model, poses: &[f32], fps: f32, mesh: bool) -> Asset {
    let skel = model.skeleton();
    let mut asset = native::skeleton_asset(skel, mesh, &generator());
    let tracks = native::model_tracks(skel, poses);
    anim::add_animation(&mut asset, ANIMATION_NAME, fps, &tracks);
    asset
}

/// A user's character: the file and one of its skins as a rig, matched to a model.
#[derive(Clone, Debug)]
pub struct Character {
    pub asset: Asset,
    pub rig: SkinRig,
    pub map: Arc<RetargetMap>,
}

impl Character {
    /// Reads `path` and matches its skin `skin` (or its only one) to `model`'s skeleton.
    pub fn read(path: &Path, skin: Option<&str>, model: &Model) -> Result<Character, GltfError> {
        let asset = Asset::read(path)?;
        Character::new(asset, skin, model)
    }

    pub fn new(asset: Asset, skin: Option<&str>, model: &Model) -> Result<Character, GltfError> {
        let rig = SkinRig::new(&asset.document()?, skin)?;
        let map = Arc::new(rig.map(model)?);
        Ok(Character { asset, rig, map })
    }

    /// The character's file with one new animation: model poses at `fps` retargeted onto the
    /// skin's joint nodes. Nothing else in the file changes.
    pub fn bake(&self, poses: &[f32], fps: f32) -> Result<Asset, GltfError> {
        let n = self.map.model_pose_floats();
        let tracks = anim::rig_tracks(&self.rig, &self.map, poses, n)?;
        let mut asset = self.asset.clone();
        anim::add_animation(&mut asset, ANIMATION_NAME, fps, &tracks);
        Ok(asset)
    }

    /// The file's animation on this skin as model poses ([`Clip::read`]).
    pub fn clip(&self, model: &Model) -> Result<Clip, GltfError> {
        Clip::read(&self.asset, &self.rig, &self.map, model)
    }
}
