//! The CLI crate's integration tests, one test binary: the `rsmt` binary end to end (`cli`),
//! `rsmt bench`'s JSON (`bench`), the fuzz targets' bodies over their committed seeds
//! (`fuzz_seeds`, with the ignored mutation run) and glTF out and in (`gltf`). The tests run on
//! parallel threads; each writes its own folder under CARGO_TARGET_TMPDIR.

mod bench;
mod cli;
mod fuzz_seeds;
mod gltf;
