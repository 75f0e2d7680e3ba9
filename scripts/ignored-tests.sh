#!/usr/bin/env bash
# Runs the ignored tests: the whole-log and whole-study checks of the figures in the docs
# (docs/testing.md). They need the public data beside the repository (../shared/data, or
# the folders named by the environment variables below) and take minutes in release.
#
#   scripts/ignored-tests.sh            # all of them
#   scripts/ignored-tests.sh montecarlo # only tests whose name contains "montecarlo"
set -euo pipefail
cd "$(dirname "$0")/.."
shared="${CPS_SHARED_DATA:-../shared/data}"
export CPS_MIT_CSAIL_DIR="${CPS_MIT_CSAIL_DIR:-$shared/laser/mit-csail}"
export CPS_MRCLAM_DIR="${CPS_MRCLAM_DIR:-$shared/slam/utias-mrclam/MRCLAM_Dataset6}"
for d in "$CPS_MIT_CSAIL_DIR" "$CPS_MRCLAM_DIR"; do
  [ -d "$d" ] || { echo "ignored-tests: data folder $d not found (set CPS_SHARED_DATA)" >&2; exit 2; }
done
export CPS_REALDATA_OUT="${CPS_REALDATA_OUT:-target/realdata}"
filter="${1:-}"
cargo test --release --test integration -- --ignored --test-threads 1 $filter
