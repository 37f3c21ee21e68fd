//! The file formats of the `rsmt` command-line tool (src/bin/rsmt/), outside the runtime: an
//! engine links the `rsmt` library alone, and none of this crate's dependencies.
//!
//! - [`bvh`]: motion in and out (BVH reading and writing, runtime poses to BVH).
//! - [`preview`]: pictures of a baked transition (PNG, animated GIF).
//!
//! A further motion format (glTF, say) is a module beside [`bvh`], its parser a dependency of
//! this crate. Everything here uses the runtime's public API only.
pub mod bvh;
pub mod preview;
