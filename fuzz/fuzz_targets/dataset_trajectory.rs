//! libFuzzer target `dataset_trajectory` (see docs/fuzzing.md and `cps_fuzz::targets::dataset_trajectory`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| cps_fuzz::targets::dataset_trajectory(data));
