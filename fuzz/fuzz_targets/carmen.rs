//! libFuzzer target `carmen` (see docs/fuzzing.md and `cps_fuzz::targets::carmen`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| cps_fuzz::targets::carmen(data));
