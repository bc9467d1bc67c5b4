#!/usr/bin/env bash
# SPDX-License-Identifier: MIT
# Builds the libFuzzer targets (clang, ASan + UBSan) in ./build-fuzz and runs
# one for a given time on a copy of its committed seed corpus.
#   bash tests/fuzz/run.sh TARGET SECONDS      TARGET: rig_file obj gltf manifest gltf_animation gltf_export
# Findings (crash-*, leak-*, timeout-*) land in build-fuzz/findings/TARGET/;
# each one becomes a regression test in tests/.
set -euo pipefail
cd "$(dirname "$0")/../.."
target=${1:?usage: run.sh rig_file|obj|gltf|manifest|gltf_animation|gltf_export SECONDS}
seconds=${2:-60}
for p in clang libclang-rt-dev libomp-dev; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" ||
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$p" >/dev/null; }
done
# Builds run under a lock shared with other builds on this machine (set
# SKINFFD_BUILD_LOCK to change it); the fuzzing itself does not hold it.
lock=${SKINFFD_BUILD_LOCK:-/tmp/skinffd-build.lock}
jobs=${SKINFFD_BUILD_JOBS:-$(nproc)}
flock "$lock" bash .ci/setup >/dev/null  # the Debian packages the libraries need
CC=clang CXX=clang++ cmake -S . -B build-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSKINFFD_FUZZ=ON \
  -DSKINFFD_BUILD_TESTS=OFF -DSKINFFD_BUILD_BENCH=OFF >/dev/null
flock "$lock" cmake --build build-fuzz -j "$jobs" --target "${target}_fuzz"
work=build-fuzz/corpus/$target findings=build-fuzz/findings/$target
mkdir -p "$work" "$findings"
cp -n tests/fuzz/corpus/"$target"/* "$work"/ 2>/dev/null || true
./build-fuzz/tests/fuzz/"${target}_fuzz" "$work" -max_total_time="$seconds" -max_len=262144 -timeout=10 \
  -rss_limit_mb=2048 -artifact_prefix="$findings/" -print_final_stats=1
