// SPDX-License-Identifier: MIT
// Whole-file reads, C++ standard library only (the rig-file reader's, so an
// engine builds it on any platform; writes are in atomic_file.h, the tools').
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "../runtime/status.h"  // relative: the installed headers keep this layout

namespace skinffd::formats {

// Reads a regular file (a directory, FIFO or device is refused before it is
// opened, so never waited on): `buffer_for` is told its size and returns
// where to put it (or an error, before anything is read), then at most
// `max_bytes` of it are read there. Errors are prefixed by `path`.
Status ReadFile(const std::string& path, const std::function<Status(uint64_t size, char** buffer)>& buffer_for,
                size_t max_bytes = SIZE_MAX);

// Reads a whole file. Fails with "<path>: cannot open ..." etc.
Status ReadWholeFile(const std::string& path, std::vector<char>* bytes);

}  // namespace skinffd::formats
