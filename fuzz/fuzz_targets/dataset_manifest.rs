//! libFuzzer target `dataset_manifest` (see docs/fuzzing.md and `cps_fuzz::targets::dataset_manifest`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| cps_fuzz::targets::dataset_manifest(data));
