// SPDX-License-Identifier: MIT
// Whole-file reads and atomic writes (standard library only).
//
// An output is written to a temporary file beside the target, flushed, and
// renamed over it: a failure midway leaves any existing file untouched.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "runtime/status.h"

namespace skinffd::formats {

// Writes `bytes` to `path` via `path.tmp-<random>` (`.skinffd.tmp-<random>`
// beside it when that name would pass 255 bytes) and rename(2).
Status WriteFileAtomically(const std::string& path, std::string_view bytes);

// Reads a regular file (a FIFO or device is refused, never waited on):
// `buffer_for` is told its size and returns where to put it (or an error,
// before anything is read), then at most `max_bytes` of it are read there.
Status ReadFile(const std::string& path, const std::function<Status(uint64_t size, char** buffer)>& buffer_for,
                size_t max_bytes = SIZE_MAX);

// Reads a whole file. Fails with "<path>: cannot open ..." etc.
Status ReadWholeFile(const std::string& path, std::vector<char>* bytes);

}  // namespace skinffd::formats
