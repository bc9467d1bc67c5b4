#!/bin/sh
# SPDX-License-Identifier: MIT
# Runs the evaluator benchmark with repetitions and prints a table of medians
# with ratios to the plain scalar reference loop and to the ozz-style AoS
# reference (AosReference), both in the same run. Assumes ./build is configured and built
# (cmake --build build --target skinffd_bench).
#   bench/run_bench.sh [REPETITIONS] [extra benchmark args, e.g. --benchmark_filter=V:100000]
# MIN_TIME (seconds per repetition, default 0.1) trades time for noise; the
# whole matrix takes about 4 minutes at the defaults, 5 at MIN_TIME=0.2 (the
# 12M-vertex fixture alone needs about 1.5 GB of memory).
set -eu
cd "$(dirname "$0")/.."
reps="${1:-5}"
[ $# -gt 0 ] && shift
json="${TMPDIR:-/tmp}/skinffd_bench.$$.json"
trap 'rm -f "$json"' EXIT
./build/bench/skinffd_bench \
  --benchmark_min_time="${MIN_TIME:-0.1}" --benchmark_repetitions="$reps" \
  --benchmark_report_aggregates_only=true \
  --benchmark_out="$json" --benchmark_out_format=json "$@" >/dev/null
python3 bench/bench_table.py "$json"
