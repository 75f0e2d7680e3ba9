//! libFuzzer target `dataset_records` (see docs/fuzzing.md and `cps_fuzz::targets::dataset_records`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| cps_fuzz::targets::dataset_records(data));
