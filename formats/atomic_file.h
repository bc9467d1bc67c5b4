// SPDX-License-Identifier: MIT
// Atomic writes, for the tools (POSIX: open O_EXCL, fsync, rename(2)); the
// reads, standard library only, are file_read.h's.
//
// An output is written to a temporary file beside the target, flushed to
// disk, and renamed over it: a failure midway leaves any existing file
// untouched, and a crash after the rename finds the new file whole.
#pragma once

#include <string>
#include <string_view>

#include "formats/rig_file.h"
#include "runtime/status.h"

namespace skinffd::formats {

// Writes `bytes` to `path` via `path.tmp-<random>` (`.skinffd.tmp-<random>`
// beside it when that name would pass 255 bytes) and rename(2).
Status WriteFileAtomically(const std::string& path, std::string_view bytes);

// A rig file: SerializeRig's bytes, written as above. Errors name `path`.
Status WriteRigFile(const std::string& path, const runtime::Rig& rig, const RigFileExtras& extras);

}  // namespace skinffd::formats
