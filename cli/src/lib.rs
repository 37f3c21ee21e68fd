//! The file formats of the `rsmt` command-line tool (src/bin/rsmt/), outside the runtime: an
//! engine links the `rsmt` library alone, and none of this crate's dependencies.
//!
//! - [`bvh`]: motion in and out (BVH reading and writing, runtime poses to BVH).
//! - [`gltf`]: glTF 2.0 in and out (the model's skeleton, a user's skinned character, clips).
//! - [`preview`]: pictures of a baked transition (PNG, animated GIF).
//!
//! Everything here uses the runtime's public API only.
pub mod bvh;
pub mod gltf;
pub mod preview;
