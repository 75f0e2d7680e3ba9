//! libFuzzer target `dataset_dir` (see docs/fuzzing.md and `cps_fuzz::targets::dataset_dir`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| cps_fuzz::targets::dataset_dir(data));
