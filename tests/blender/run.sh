#!/usr/bin/env bash
# SPDX-License-Identifier: MIT
# Blender plays skinffd's glTF export as skinffd evaluates it. For three rigs
# (a linear-model twist-arm, whose twist reaches 100 degrees, i.e. past one
# radian; the default table-model twist-arm; a many-driver twist-bend-arm) it
# fits, exports with --examples, evaluates with `skinffd eval`, and has
# Blender 3.4's own importer (Debian's `blender`, headless) load the export
# and compare its deformed mesh at every example and holdout key with the
# eval OBJs: every vertex within 1e-5 of the bounding-box diagonal, and every
# morph weight inside its shape key's slider range. Last, it renders the
# table rig's error map (export --error-map) with Blender.
#
#   run.sh SKINFFD SHARED_DATA TESTS_DATA WORK_DIR
set -euo pipefail
skinffd=$1 shared=$2 tests_data=$3 work=$4
here=$(cd "$(dirname "$0")" && pwd)
if ! command -v blender >/dev/null 2>&1; then
  echo "blender_import: blender is not installed (bash .ci/setup --tests installs it)" >&2
  exit 1
fi
rm -rf "$work" && mkdir -p "$work"

check() {  # NAME EXAMPLES FIT_OPTIONS...
  local name=$1 examples=$2
  shift 2
  "$skinffd" --threads 2 fit "$examples" -o "$work/$name.rig" "$@" >"$work/$name.fit.log" 2>&1 ||
    { cat "$work/$name.fit.log" >&2; exit 1; }
  "$skinffd" export "$work/$name.rig" -o "$work/$name.glb" --examples "$examples"
  "$skinffd" eval "$work/$name.rig" --examples "$examples" --out-dir "$work/$name.eval" >/dev/null
  mapfile -t poses < <(python3 -c 'import json, sys
m = json.load(open(sys.argv[1]))
for e in m["examples"] + m.get("holdout", []): print(e["name"])' "$examples")
  blender -b --factory-startup --python-exit-code 1 --python "$here/compare_import.py" -- \
    "$work/$name.glb" "$work/$name.eval" "${poses[@]}" >"$work/$name.blender.log" 2>&1 ||
    { cat "$work/$name.blender.log" >&2; echo "blender_import: $name failed" >&2; exit 1; }
  grep "pose\|shape key" "$work/$name.blender.log"
}

check linear "$shared/twist-arm/examples.json" --ffd-model linear
check table "$shared/twist-arm/examples.json"
check many-driver "$tests_data/twist-bend-arm/examples.json" --ffd-model linear \
  --driver forearm:y --driver forearm:z --driver forearm:twist-y --driver forearm:swing-y.z --lattice 4x4x4 --refine 1

# The error map: the table rig's export with --error-map, rendered by
# Blender (Cycles on the CPU, unlit) at the twist_100 key; the picture must
# show both ends of the scale (viridis #440154 and #fde725).
"$skinffd" export "$work/table.rig" -o "$work/error-map.glb" --examples "$shared/twist-arm/examples.json" --error-map
blender -b --factory-startup --python-exit-code 1 --python "$here/render_error_map.py" -- \
  "$work/error-map.glb" "$work/error-map.png" 4 >"$work/render.log" 2>&1 || { cat "$work/render.log" >&2; exit 1; }
python3 "$here/../report/check_png.py" "$work/error-map.png" 0.2 440154=500 fde725=50
echo "blender_import: all three rigs play in Blender as skinffd eval gives them; error map rendered ($work/error-map.png)"
