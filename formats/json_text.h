// SPDX-License-Identifier: MIT
// Checks on JSON text before a parser builds a tree from it. Internal to
// formats/ (the manifest and the glTF readers).
#pragma once

#include <cstdint>
#include <string_view>

#include "runtime/status.h"

namespace skinffd::formats {

// The deepest nesting of arrays and objects any reader accepts. A manifest
// is 5 deep and a glTF's structure 6; only `extras` go deeper. The parsers
// (tinygltf's conversion of `extras` in particular) recurse once per level,
// so an unbounded depth is a stack overflow: 20,000 levels crashed them.
inline constexpr uint32_t kMaxJsonDepth = 512;

// Fails when `text` nests arrays and objects deeper than `max_depth`
// (brackets inside strings do not count). O(bytes), no allocation.
Status CheckJsonDepth(std::string_view text, uint32_t max_depth = kMaxJsonDepth);

}  // namespace skinffd::formats
