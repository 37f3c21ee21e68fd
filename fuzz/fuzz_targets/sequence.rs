#![no_main]
//! See `rsmt_fuzz::sequence`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| rsmt_fuzz::sequence::run(data));
