#![no_main]
//! See `rsmt_fuzz::bvh`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| rsmt_fuzz::bvh::run(data));
