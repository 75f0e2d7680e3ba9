//! libFuzzer target `willson` (see docs/fuzzing.md and `cps_fuzz::targets::willson`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| cps_fuzz::targets::willson(data));
