#!/bin/sh
# SPDX-License-Identifier: MIT
# Runs the evaluator benchmark with repetitions, randomly interleaved (so a
# ratio's two rows share the machine's slow and fast moments), and prints a
# table of medians with ratios to the plain scalar reference loop and to the
# ozz-style AoS reference (AosReference), both in the same run. Assumes ./build is configured and built
# (cmake --build build --target skinffd_bench).
#   bench/run_bench.sh [REPETITIONS] [extra benchmark args, e.g. --benchmark_filter=V:100000]
# MIN_TIME (seconds per repetition, default 0.1) trades time for noise; the
# whole matrix takes about 4 minutes at the defaults, 5 at MIN_TIME=0.2 (the
# 12M-vertex fixture alone needs about 1.5 GB of memory).
set -eu
cd "$(dirname "$0")/.."
reps="${1:-5}"
[ $# -gt 0 ] && shift
work="${TMPDIR:-/tmp}/skinffd_bench.$$"
json="$work/bench.json"
mkdir -p "$work"
trap 'rm -rf "$work"' EXIT
# The FittedRig rows time a fitted rig file: the one SKINFFD_BENCH_RIG names,
# or else, when skinffd and skinffd_sculpt_walk are built, Cesium Man's
# sculpted walk (tests/data/make_cesium_walk.sh) fitted with the default
# `skinffd fit`, about 30 s (cmake --build build --target skinffd
# skinffd_sculpt_walk). Without either the rows are left out.
if [ -z "${SKINFFD_BENCH_RIG:-}" ] && [ -x build/fitter/cli/skinffd ] && [ -x build/tests/skinffd_sculpt_walk ]; then
  if ! { bash tests/data/make_cesium_walk.sh "$work/walk" &&
         ./build/fitter/cli/skinffd fit "$work/walk/examples.json" -o "$work/cesium_walk.rig"; } >"$work/fit.log" 2>&1; then
    cat "$work/fit.log" >&2
    echo "$0: fitting the Cesium Man walk for the FittedRig rows failed (log above)" >&2
    exit 1
  fi
  SKINFFD_BENCH_RIG="$work/cesium_walk.rig"
  export SKINFFD_BENCH_RIG
fi
./build/bench/skinffd_bench \
  --benchmark_min_time="${MIN_TIME:-0.1}" --benchmark_repetitions="$reps" \
  --benchmark_enable_random_interleaving=true \
  --benchmark_report_aggregates_only=true \
  --benchmark_out="$json" --benchmark_out_format=json "$@" >/dev/null
python3 bench/bench_table.py "$json"
