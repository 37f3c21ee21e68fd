#![no_main]
//! See `rsmt_fuzz::style_clip`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| rsmt_fuzz::style_clip::run(data));
