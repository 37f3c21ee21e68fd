#![no_main]
//! See `rsmt_fuzz::gltf`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| rsmt_fuzz::gltf::run(data));
