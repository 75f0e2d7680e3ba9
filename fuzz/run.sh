#!/usr/bin/env bash
# Bounded fuzz run of every target: fuzz/run.sh [seconds-per-target] [seed]
# Builds the fuzzer (release, debug assertions and overflow checks on) and runs each target
# for the given time (default 60 s); exits 1 if any crash was found (inputs under
# fuzz/artifacts/<target>/). Replay one input: fuzz/target/release/cps-fuzz replay <target> <file>
set -euo pipefail
cd "$(dirname "$0")"
secs="${1:-60}"
seed="${2:-12}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
cargo build --release --offline --quiet
"$CARGO_TARGET_DIR/release/cps-fuzz" all "$secs" "$seed"
