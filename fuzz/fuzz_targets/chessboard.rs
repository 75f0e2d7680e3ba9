//! libFuzzer target `chessboard` (see docs/fuzzing.md and `cps_fuzz::targets::chessboard`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| cps_fuzz::targets::chessboard(data));
