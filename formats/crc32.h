// SPDX-License-Identifier: MIT
// CRC-32 (IEEE 802.3, the zlib/PNG polynomial), standard library only, so the
// rig-file reader needs no zlib.
#pragma once

#include <cstddef>
#include <cstdint>

namespace skinffd::formats {

// CRC of `size` bytes, continuing from `crc` (0 to start). Slicing-by-8,
// about 1-2 GB/s.
uint32_t Crc32(const void* data, size_t size, uint32_t crc = 0);

}  // namespace skinffd::formats
