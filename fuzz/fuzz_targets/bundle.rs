#![no_main]
//! See `rsmt_fuzz::bundle`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| rsmt_fuzz::bundle::run(data));
