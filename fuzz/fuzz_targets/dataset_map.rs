//! libFuzzer target `dataset_map` (see docs/fuzzing.md and `cps_fuzz::targets::dataset_map`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| cps_fuzz::targets::dataset_map(data));
