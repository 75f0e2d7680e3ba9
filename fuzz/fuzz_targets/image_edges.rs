//! libFuzzer target `image_edges` (see docs/fuzzing.md and `cps_fuzz::targets::image_edges`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| cps_fuzz::targets::image_edges(data));
