#!/usr/bin/env bash
# Bounded coverage-guided fuzz run (cargo-fuzz / libFuzzer) of the CPS readers and the image
# pipeline; see docs/fuzzing.md.
#
#   fuzz/run.sh [--stable] [SECONDS_PER_TARGET] [TARGET...]
#
# SECONDS_PER_TARGET defaults to 60; no TARGET means all of them. For each target the seeds
# built from data/ (plus fuzz/seeds/<target>/ if present) are written into
# fuzz/corpus/<target>/ (git-ignored), the libFuzzer binary runs for the given time, and a
# summary table (executions, libFuzzer's final cov: and ft: coverage figures and corp:
# corpus size, crashes) is printed; logs go to
# fuzz/logs/<target>.log, crash/timeout/OOM inputs to fuzz/artifacts/<target>/. The exit
# status is 1 if any target crashed.
#
# libFuzzer needs -Z flags (sanitizer coverage, ASan); the stable rustc accepts them with
# RUSTC_BOOTSTRAP=1, which this script sets for the cargo-fuzz build only. cargo-fuzz is
# installed under fuzz/target/cargo-fuzz-bin when it is not on PATH.
#
# --stable: no libFuzzer; runs the coverage-blind mutation loop of `cps-fuzz run` instead
# (same target functions, same seeds), for a toolchain where the libFuzzer build fails.
#
# Replay an input on the stable build: fuzz/target/release/cps-fuzz replay <target> <file>
# (or the libFuzzer binary: fuzz/target/x86_64-unknown-linux-gnu/release/<target> <file>).
set -euo pipefail
cd "$(dirname "$0")"
FUZZ_DIR=$PWD

stable=0
if [[ "${1:-}" == "--stable" ]]; then
    stable=1
    shift
fi
secs=60
if [[ "${1:-}" =~ ^[0-9]+$ ]]; then
    secs=$1
    shift
fi

if [[ $stable == 1 ]]; then
    # The stable build of the companion binary (fuzz/target/release, not the caller's
    # CARGO_TARGET_DIR), then its mutation loop per target.
    unset CARGO_TARGET_DIR
    cargo build --release --quiet --bin cps-fuzz
    companion="$FUZZ_DIR/target/release/cps-fuzz"
    [[ $# -gt 0 ]] && targets=("$@") || mapfile -t targets < <("$companion" list)
    status=0
    for t in "${targets[@]}"; do
        "$companion" run "$t" "$secs" || status=1
    done
    exit $status
fi

# cargo-fuzz: on PATH, or the copy under fuzz/target/cargo-fuzz-bin (installed if missing).
if cargo fuzz --version >/dev/null 2>&1; then
    cargo_fuzz=(cargo fuzz)
else
    bin="$FUZZ_DIR/target/cargo-fuzz-bin/bin/cargo-fuzz"
    if [[ ! -x $bin ]]; then
        echo "installing cargo-fuzz into fuzz/target/cargo-fuzz-bin ..." >&2
        cargo install cargo-fuzz --version 0.13.2 --locked --root "$FUZZ_DIR/target/cargo-fuzz-bin"
    fi
    cargo_fuzz=("$bin" fuzz)
fi

# Every binary of the package (the targets and the companion `cps-fuzz`, which writes the
# seeds): release, debug assertions on (cargo-fuzz's default), AddressSanitizer, in
# fuzz/target/<host>/release.
unset CARGO_TARGET_DIR
RUSTC_BOOTSTRAP=1 "${cargo_fuzz[@]}" build
triple=$(rustc -vV | sed -n 's/^host: //p')
bindir="$FUZZ_DIR/target/$triple/release"
companion="$bindir/cps-fuzz"
if [[ $# -gt 0 ]]; then
    targets=("$@")
else
    mapfile -t targets < <("$companion" list)
fi

mkdir -p logs
declare -a rows
status=0
for t in "${targets[@]}"; do
    corpus="corpus/$t"
    artifacts="artifacts/$t"
    mkdir -p "$corpus" "$artifacts"
    "$companion" seeds "$t" "$corpus" >/dev/null
    if [[ -d "seeds/$t" ]]; then
        cp -f "seeds/$t"/* "$corpus"/
    fi
    # Input size limit per target (bytes): a little above the largest seed.
    case $t in
        image_edges | chessboard) dict=dicts/image.dict max_len=131072 ;;
        carmen | dataset_dir) dict=dicts/text.dict max_len=65536 ;;
        mrclam) dict=dicts/text.dict max_len=32768 ;;
        *) dict=dicts/text.dict max_len=16384 ;;
    esac
    before=$(find "$artifacts" -type f | wc -l)
    echo "== $t: ${secs} s ($(find "$corpus" -type f | wc -l) inputs in $corpus)" >&2
    rc=0
    "$bindir/$t" "$corpus" -max_total_time="$secs" -max_len=$max_len -timeout=10 \
        -rss_limit_mb=2048 -dict="$dict" -print_final_stats=1 \
        -artifact_prefix="$artifacts/" >"logs/$t.log" 2>&1 || rc=$?
    after=$(find "$artifacts" -type f | wc -l)
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "logs/$t.log" | tail -1)
    last=$(grep -E '^#[0-9]+' "logs/$t.log" | tail -1 || true)
    cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last")
    ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")
    corp=$(sed -n 's/.* corp: \([0-9]*\)\/.*/\1/p' <<<"$last")
    crashes=$((after - before))
    if [[ $rc != 0 && $crashes == 0 ]]; then
        crashes="rc=$rc"
    fi
    if [[ $rc != 0 ]]; then
        status=1
        grep -m1 -E 'panicked at|ERROR: libFuzzer|ERROR: AddressSanitizer|SUMMARY' "logs/$t.log" >&2 || true
    fi
    rows+=("$(printf '%-20s %12s %7s %7s %8s %8s' "$t" "${execs:-?}" "${cov:-?}" "${ft:-?}" \
        "${corp:-?}" "$crashes")")
done

printf '\n%-20s %12s %7s %7s %8s %8s\n' target executions cov ft corp crashes
for r in "${rows[@]}"; do
    echo "$r"
done
exit $status
