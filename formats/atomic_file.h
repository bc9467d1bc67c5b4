// Whole-file reads and atomic writes (standard library only).
//
// An output is written to a temporary file beside the target, flushed, and
// renamed over it: a failure midway leaves any existing file untouched.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "runtime/status.h"

namespace skinffd::formats {

// Writes `bytes` to `path` via `path.tmp-<random>` and rename(2).
Status WriteFileAtomically(const std::string& path, std::string_view bytes);

// Reads a whole file. Fails with "<path>: cannot open ..." etc.
Status ReadWholeFile(const std::string& path, std::vector<char>* bytes);

}  // namespace skinffd::formats
