//! rsmt: real-time stylized motion transitions (RSMT, Tang et al. 2023) for game characters.
//!
//! The data path, in the order a frame flows through it:
//! - [`bundle`]: a `.rsmt` file (docs/bundle.md) parsed and validated; [`model`] builds its
//!   [`nets`] (tract graphs, optimised once, shared) and dry-runs them.
//! - [`style`]: a style clip encoded once by the `style` graph into immutable caches.
//! - [`character`]: one character (`set_target` plans, `step` steps) over its state (history,
//!   transition, noise); [`batch`] runs the networks on the states of one or many characters
//!   and calls back into the state to post-process; [`clock`] turns engine time into model
//!   steps and interpolated poses, for one character or many.
//! - The math they share: [`geometry`] (quaternions, 6D, canonical frame), [`skeleton`] (FK),
//!   [`features`] (network inputs), [`post`] (output post-processing), [`convention`]
//!   (engine axes and units), [`retarget`] (model joints to a user rig and back), [`pose_io`]
//!   (a caller's poses in and out through both).
//! - Around it: [`ffi`] (the C API, the only unsafe layer), [`error`]. The command-line tool
//!   and its file formats (BVH, preview pictures) are the `rsmt-cli` crate (cli/), outside
//!   this library.
//!
//! Units: poses in and out are metres in the native convention (right-handed, +Y up, +Z the
//! character's front); inside, the networks work in centimetres in each transition's canonical frame.
pub mod batch;
pub mod bundle;
pub mod character;
pub mod clock;
pub mod convention;
pub mod error;
pub mod features;
pub mod ffi;
pub mod geometry;
pub mod job;
pub mod model;
pub mod nets;
pub mod parts;
pub mod pose_io;
pub mod pose_range;
pub mod post;
pub mod retarget;
pub mod skeleton;
pub mod style;
