#!/bin/sh
# SPDX-License-Identifier: MIT
# Runs the Khronos glTF-Validator on the given files; installs the npm package
# `gltf-validator` under $SKINFFD_NPM_PREFIX (default: <repo>/build/npm) first
# if it is missing. Exit status: 0 no errors, 1 errors, 2 usage/install failure.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
prefix=${SKINFFD_NPM_PREFIX:-$here/../../build/npm}
if [ ! -f "$prefix/node_modules/gltf-validator/package.json" ]; then
  mkdir -p "$prefix"
  npm install --prefix "$prefix" --no-audit --no-fund --silent gltf-validator@2.0.0-dev.3.10 >&2 ||
    { echo "validate.sh: cannot install gltf-validator into $prefix" >&2; exit 2; }
fi
exec node "$here/validate.mjs" "$prefix" "$@"
