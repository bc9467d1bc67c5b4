#!/usr/bin/env bash
# SPDX-License-Identifier: MIT
# The installed package as an engine sees it (ctest: Install.ConsumerProjectsMatchEval).
#   run.sh SOURCE_DIR BUILD_DIR WORK_DIR SHARED_DATA
# 1. `cmake --install BUILD_DIR` into WORK_DIR/prefix; a consumer project
#    (tests/consumer) finds it with find_package(skinffd) and links
#    skinffd::runtime (C++) and skinffd::c (C, compiled as C99); the C program
#    is also built from pkg-config's flags alone.
# 2. The runtime alone (SKINFFD_RUNTIME_ONLY=ON, SKINFFD_OPENMP=OFF) is
#    configured with Eigen, TinyGLTF, nlohmann_json, CLI11, GTest and
#    benchmark made unfindable, built, installed, and consumed the same way.
# 3. With COMPONENTS fitter, a consumer of skinffd::fitter and
#    skinffd::formats measures the rig's RMSE, which must be eval's.
# 4. runtime/README.md's integration example compiles (pkg-config) and runs.
# 5. Every consumer poses a twist-arm rig at each example's angle and must
#    give `skinffd eval`'s mesh, every vertex within 1e-6 of the diagonal.
set -euo pipefail
src=$1 build=$2 work=$3 data=$4
rm -rf "$work" && mkdir -p "$work"
cli="$build/fitter/cli/skinffd"
jobs=${SKINFFD_BUILD_JOBS:-$(nproc)}

cmake --install "$build" --prefix "$work/prefix" >/dev/null
cmake -S "$src/tests/consumer" -B "$work/consumer" -DCMAKE_PREFIX_PATH="$work/prefix" -DCMAKE_BUILD_TYPE=Release \
  -DSKINFFD_CONSUMER_FITTER=ON >/dev/null
cmake --build "$work/consumer" -j "$jobs" >/dev/null
PKG_CONFIG_PATH="$work/prefix/lib/pkgconfig" pkg-config --exists skinffd-c skinffd
cc -std=c99 -Wall -Wextra -Werror -pedantic "$src/tests/consumer/pose_rig.c" -o "$work/pose_rig_pc" \
  $(PKG_CONFIG_PATH="$work/prefix/lib/pkgconfig" pkg-config --cflags --libs skinffd-c) -lm
c++ -std=c++20 -O2 -Wall -Wextra -Werror "$src/tests/consumer/pose_rig.cpp" -o "$work/pose_rig_pc_cxx" \
  $(PKG_CONFIG_PATH="$work/prefix/lib/pkgconfig" pkg-config --cflags --libs skinffd)

# runtime/README.md's integration example, as written there.
sed -n '/<!-- consumer-example begin -->/,/<!-- consumer-example end -->/p' "$src/runtime/README.md" |
  sed '1,2d;$d' | sed '$d' > "$work/readme_example.cpp"
c++ -std=c++20 -O2 -Wall -Wextra -Werror "$work/readme_example.cpp" -o "$work/readme_example" \
  $(PKG_CONFIG_PATH="$work/prefix/lib/pkgconfig" pkg-config --cflags --libs skinffd)

# The runtime alone, without the tools' dependencies.
no_find=()
for p in Eigen3 TinyGLTF nlohmann_json CLI11 GTest benchmark; do no_find+=("-DCMAKE_DISABLE_FIND_PACKAGE_$p=ON"); done
cmake -S "$src" -B "$work/runtime-only" -DCMAKE_BUILD_TYPE=Release -DSKINFFD_RUNTIME_ONLY=ON -DSKINFFD_OPENMP=OFF \
  "${no_find[@]}" >/dev/null
cmake --build "$work/runtime-only" -j "$jobs" >/dev/null
cmake --install "$work/runtime-only" --prefix "$work/prefix-runtime" >/dev/null
if [ -e "$work/prefix-runtime/bin/skinffd" ] || [ -e "$work/prefix-runtime/lib/libskinffd_fitter.a" ]; then
  echo "the runtime-only install holds the tools" >&2
  exit 1
fi
cmake -S "$src/tests/consumer" -B "$work/consumer-runtime" -DCMAKE_PREFIX_PATH="$work/prefix-runtime" \
  -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$work/consumer-runtime" -j "$jobs" >/dev/null

# A table rig (two basis functions active between keys) on the twist-arm.
"$cli" fit "$data/twist-arm/examples.json" -o "$work/arm.rig" --ffd-model table --lattice 1x3x1 \
  --lattice-basis bspline --ffd-smoothness 0 --refine 0 --validation leave-one-out >/dev/null
"$cli" eval "$work/arm.rig" --examples "$data/twist-arm/examples.json" --out-dir "$work/eval" >/dev/null

for angle in 0 15 50 85 100; do
  name=$(printf 'twist_%03d' "$angle")
  for program in consumer/pose_rig consumer/pose_rig_c pose_rig_pc pose_rig_pc_cxx consumer-runtime/pose_rig \
    consumer-runtime/pose_rig_c; do
    out="$work/$(echo "$program" | tr / _)_$name.obj"
    LD_LIBRARY_PATH="$work/prefix/lib" "$work/$program" "$work/arm.rig" forearm 0 "$angle" 0 "$out"
    python3 "$src/tests/consumer/compare_obj.py" "$work/eval/$name.obj" "$out" 1e-6
  done
done
"$work/readme_example" "$work/arm.rig" | grep -q '^vertex 0 at (' ||
  { echo "runtime/README.md's integration example did not run" >&2; exit 1; }

# The fitter component measures the rig's error as `skinffd eval` prints it.
expected=$("$cli" eval "$work/arm.rig" --examples "$data/twist-arm/examples.json" --out-dir "$work/eval2" |
  awk '$1 == "all" && $2 == "example" { print $3 }')
got=$("$work/consumer/measure_rig" "$work/arm.rig" "$data/twist-arm/examples.json" | awk '{ print $3 }')
if [ -z "$expected" ] || [ "$got" != "$expected" ]; then
  echo "measure_rig (installed fitter component) says RMSE '$got', skinffd eval '$expected'" >&2
  exit 1
fi
echo "consumers match skinffd eval at 5 poses, 6 builds; the fitter component's RMSE $got is eval's"
