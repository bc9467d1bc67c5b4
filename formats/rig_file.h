// SPDX-License-Identifier: MIT
// RigFile: the binary rig file (`.rig`), specified in docs/rig-file.md.
//
// Standard library only: a game links skinffd::runtime + skinffd::rig_file.
// Loading validates everything (header, section table, checksums, counts,
// then runtime::ValidateRig) before the runtime sees the data; after that the
// Rig's arrays point straight into the file's bytes, which are held in a
// 64-byte aligned buffer (no per-element copying).
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "../runtime/rig.h"
#include "../runtime/status.h"

namespace skinffd::formats {

inline constexpr uint16_t kRigFileVersionMajor = 1;
inline constexpr uint16_t kRigFileVersionMinor = 0;
inline constexpr size_t kRigFileAlignment = 64;

// Optional content beside the Rig: joint names (with each joint's index in
// the source glTF skin) and the fitter's report (JSON text).
struct RigFileExtras {
  std::vector<std::string> joint_names;  // empty, or one per joint
  std::vector<uint32_t> skin_indices;    // empty, or one per joint
  std::string report_json;               // empty: no report section
  // The rest mesh's triangles, 3 vertex indices each (empty: a point cloud),
  // so that an exported rig is a mesh without its example set.
  std::vector<uint32_t> triangles;
};

struct RigFileSection {
  std::string tag;  // four characters, e.g. "SKEL"
  bool required = false;
  uint64_t offset = 0;
  uint64_t size = 0;
  bool known = false;  // understood by this reader
};

// The bytes of a rig file. Cost O(file size). Fails only on an invalid rig.
Status SerializeRig(const runtime::Rig& rig, const RigFileExtras& extras, std::string* bytes);

// (WriteRigFile, SerializeRig's bytes written atomically, is the tools':
// formats/atomic_file.h.)

class RigFile {
 public:
  RigFile() = default;
  RigFile(RigFile&&) = default;
  RigFile& operator=(RigFile&&) = default;

  // Reads and validates a rig file. Errors name the path and what is wrong.
  static Status Load(const std::string& path, RigFile* out);
  // Copies `bytes` once into an aligned buffer, then parses it in place.
  static Status LoadFromMemory(std::span<const std::byte> bytes, RigFile* out);
  // No copy: the Rig points into `bytes`, which must be 64-byte aligned and
  // outlive the RigFile.
  static Status ParseInPlace(std::span<const std::byte> bytes, RigFile* out);

  const runtime::Rig& rig() const { return rig_; }
  const RigFileExtras& extras() const { return extras_; }
  const std::vector<RigFileSection>& sections() const { return sections_; }
  uint16_t version_minor() const { return version_minor_; }
  uint64_t file_size() const { return file_size_; }

 private:
  struct AlignedFree {
    void operator()(std::byte* p) const;
  };
  Status Parse(std::span<const std::byte> bytes);

  std::unique_ptr<std::byte[], AlignedFree> storage_;
  runtime::Rig rig_;
  RigFileExtras extras_;
  std::vector<RigFileSection> sections_;
  uint16_t version_minor_ = 0;
  uint64_t file_size_ = 0;
};

}  // namespace skinffd::formats
