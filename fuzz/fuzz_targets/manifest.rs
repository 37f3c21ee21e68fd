#![no_main]
//! See `rsmt_fuzz::manifest`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| rsmt_fuzz::manifest::run(data));
