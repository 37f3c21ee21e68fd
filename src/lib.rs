
pub mod bundle;
pub mod error;
pub mod ffi;
pub mod model;
pub mod nets;
pub mod geometry;
pub mod skeleton;
pub mod convention;
pub mod bvh;
pub mod preview;
pub mod features;
pub mod post;
pub mod style;
pub mod character;
pub mod batch;
