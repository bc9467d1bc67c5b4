#!/usr/bin/env bash
# SPDX-License-Identifier: MIT
# Writes the Cesium Man walk set (see tests/data/sculpt_walk.cpp) into OUT_DIR:
# 16 examples and 8 holdout poses of the file's own walk, sampled by
# `skinffd examples`, then sculpted by skinffd_sculpt_walk.
#
#     cmake --build build --target skinffd skinffd_sculpt_walk
#     tests/data/make_cesium_walk.sh OUT_DIR
#
# Runs from the project root with its build/ (callable from anywhere; OUT_DIR
# is taken relative to the caller's folder), so the manifest's "source" is
# ../shared/data/khronos/cesium_man.gltf as in sculpt_walk.cpp. Deterministic.
set -euo pipefail

if [[ $# -ne 1 ]]; then
  echo "usage: $0 OUT_DIR" >&2
  exit 2
fi
out=$(realpath -m -- "$1")
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
skinffd=./build/fitter/cli/skinffd
sculpt=./build/tests/skinffd_sculpt_walk
for program in "$skinffd" "$sculpt"; do
  if [[ ! -x $program ]]; then
    echo "$0: $program is not built (cmake --build build --target skinffd skinffd_sculpt_walk)" >&2
    exit 1
  fi
done

"$skinffd" examples --from-gltf ../shared/data/khronos/cesium_man.gltf --frames 16 --holdout 8 -o "$out"
"$sculpt" "$out"
