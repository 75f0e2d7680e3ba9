//! libFuzzer target `mrclam` (see docs/fuzzing.md and `cps_fuzz::targets::mrclam`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| cps_fuzz::targets::mrclam(data));
