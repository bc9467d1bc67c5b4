#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "formats/atomic_file.h"
#include "formats/crc32.h"
#include "formats/rig_file.h"
#include "test_rigs.h"

namespace skinffd::formats {
namespace {

std::string Serialize(const fitter::BakedRig& rig) {
  std::string bytes;
  EXPECT_TRUE(SerializeRig(rig.view(), rig.extras, &bytes).ok());
  return bytes;
}

Status Load(const std::string& bytes, RigFile* file) {
  return RigFile::LoadFromMemory(std::as_bytes(std::span<const char>(bytes.data(), bytes.size())), file);
}

template <typename T>
void ExpectSpansEqual(std::span<const T> a, std::span<const T> b) {
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(std::memcmp(a.data(), b.data(), a.size_bytes()), 0);
}

TEST(Crc32, KnownVector) {
  EXPECT_EQ(Crc32("123456789", 9), 0xCBF43926u);
  EXPECT_EQ(Crc32("", 0), 0u);
  // Continuation equals one pass.
  EXPECT_EQ(Crc32("56789", 5, Crc32("1234", 4)), 0xCBF43926u);
}

TEST(RigFile, RoundTripIsBitExact) {
  testing::SyntheticRigOptions o;
  o.drivers = 2;
  fitter::BakedRig rig = testing::MakeSyntheticRig(o);
  rig.extras.report_json = "{\"note\": \"test\"}";
  const std::string bytes = Serialize(rig);
  EXPECT_EQ(bytes.size() % kRigFileAlignment, 0u);
  RigFile file;
  ASSERT_TRUE(Load(bytes, &file).ok());
  const runtime::Rig a = rig.view(), &b = file.rig();
  EXPECT_EQ(a.vertex_count, b.vertex_count);
  EXPECT_EQ(a.skeleton.joint_count, b.skeleton.joint_count);
  ExpectSpansEqual(a.skeleton.parents, b.skeleton.parents);
  ExpectSpansEqual(a.skeleton.rest_translations, b.skeleton.rest_translations);
  ExpectSpansEqual(a.skeleton.rest_rotations, b.skeleton.rest_rotations);
  ExpectSpansEqual(a.skeleton.rest_scales, b.skeleton.rest_scales);
  ExpectSpansEqual(a.skeleton.parent_offsets, b.skeleton.parent_offsets);
  ExpectSpansEqual(a.skeleton.inverse_bind, b.skeleton.inverse_bind);
  ExpectSpansEqual(a.rest_positions, b.rest_positions);
  ExpectSpansEqual(a.rest_normals, b.rest_normals);
  ExpectSpansEqual(a.weights.joints, b.weights.joints);
  ExpectSpansEqual(a.weights.weights, b.weights.weights);
  ExpectSpansEqual(a.lattices, b.lattices);
  ExpectSpansEqual(a.drivers, b.drivers);
  ExpectSpansEqual(a.coefficients, b.coefficients);
  EXPECT_EQ(file.extras().joint_names, rig.extras.joint_names);
  EXPECT_EQ(file.extras().skin_indices, rig.extras.skin_indices);
  EXPECT_EQ(file.extras().report_json, rig.extras.report_json);
  // Arrays are used in place: 64-byte aligned, inside the loaded buffer.
  EXPECT_EQ(reinterpret_cast<uintptr_t>(b.rest_positions.data()) % 64, 0u);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(b.weights.weights.data()) % 64, 0u);
  // Re-serialising the loaded rig gives the same bytes.
  std::string again;
  ASSERT_TRUE(SerializeRig(file.rig(), file.extras(), &again).ok());
  EXPECT_EQ(again, bytes);
}

TEST(RigFile, WriteAndLoadFromPath) {
  const fitter::BakedRig rig = testing::MakeSyntheticRig({});
  const std::string path = (std::filesystem::temp_directory_path() / "skinffd_rig_file_test.rig").string();
  ASSERT_TRUE(WriteRigFile(path, rig.view(), rig.extras).ok());
  RigFile file;
  ASSERT_TRUE(RigFile::Load(path, &file).ok());
  EXPECT_EQ(file.rig().vertex_count, rig.vertex_count);
  std::filesystem::remove(path);
  const Status missing = RigFile::Load(path, &file);
  EXPECT_FALSE(missing.ok());
  EXPECT_NE(missing.message().find(path), std::string::npos);
}

TEST(RigFile, RejectsEveryTruncation) {
  const std::string bytes = Serialize(testing::MakeSyntheticRig({}));
  for (size_t size = 0; size < bytes.size(); size += 1 + size / 7) {
    RigFile file;
    EXPECT_FALSE(Load(bytes.substr(0, size), &file).ok()) << "size " << size;
  }
}

TEST(RigFile, RejectsBitFlipsAnywhere) {
  const std::string bytes = Serialize(testing::MakeSyntheticRig({}));
  for (size_t at = 0; at < bytes.size(); at += 1 + at / 13) {
    std::string bad = bytes;
    bad[at] = char(bad[at] ^ 0x10);
    RigFile file;
    EXPECT_FALSE(Load(bad, &file).ok()) << "flip at " << at;
  }
}

TEST(RigFile, RejectsWrongMagicAndVersion) {
  const std::string bytes = Serialize(testing::MakeSyntheticRig({}));
  std::string bad = bytes;
  bad[0] = 'X';
  RigFile file;
  Status s = Load(bad, &file);
  EXPECT_NE(s.message().find("magic"), std::string::npos) << s.message();
  bad = bytes;
  bad[8] = 2;  // major version 2
  const uint32_t crc = Crc32(bad.data(), 60);
  std::memcpy(&bad[60], &crc, 4);
  s = Load(bad, &file);
  EXPECT_NE(s.message().find("version 2.0 is not supported"), std::string::npos) << s.message();
}

// The table checksum lives in the header, which has its own checksum.
void FixTableChecksum(std::string& bytes, size_t section_count) {
  const uint32_t table_crc = Crc32(&bytes[64], 32 * section_count);
  std::memcpy(&bytes[28], &table_crc, 4);
  const uint32_t header_crc = Crc32(bytes.data(), 60);
  std::memcpy(&bytes[60], &header_crc, 4);
}

// Patches a section's payload and fixes its checksum, to test the checks
// behind the checksums.
std::string PatchSection(std::string bytes, const std::string& tag, size_t at, const void* value, size_t size) {
  RigFile file;
  EXPECT_TRUE(Load(bytes, &file).ok());
  const auto& sections = file.sections();
  for (size_t i = 0; i < sections.size(); ++i) {
    if (sections[i].tag != tag) continue;
    std::memcpy(&bytes[sections[i].offset + at], value, size);
    const uint32_t crc = Crc32(&bytes[sections[i].offset], sections[i].size);
    std::memcpy(&bytes[64 + 32 * i + 24], &crc, 4);
    FixTableChecksum(bytes, sections.size());
  }
  return bytes;
}

TEST(RigFile, RejectsContentErrorsBehindValidChecksums) {
  const fitter::BakedRig rig = testing::MakeSyntheticRig({});
  const std::string bytes = Serialize(rig);
  RigFile file;
  const float nan = NAN;
  Status s = Load(PatchSection(bytes, "GEOM", 64, &nan, 4), &file);  // first position
  EXPECT_NE(s.message().find("NaN"), std::string::npos) << s.message();
  const uint16_t joint = 999;
  s = Load(PatchSection(bytes, "WGHT", 64, &joint, 2), &file);  // first joint index
  EXPECT_NE(s.message().find("names joint 999"), std::string::npos) << s.message();
  const int32_t parent = 4;  // joint 2's parent after it: a cycle or disorder
  s = Load(PatchSection(bytes, "SKEL", 64 + 8, &parent, 4), &file);
  EXPECT_NE(s.message().find("parents first"), std::string::npos) << s.message();
  const uint32_t huge = 0xFFFFFFFFu;  // vertex count that overflows when multiplied
  s = Load(PatchSection(bytes, "GEOM", 0, &huge, 4), &file);
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("vertex count"), std::string::npos) << s.message();
}

TEST(RigFile, SkipsUnknownOptionalSectionAndRejectsUnknownRequired) {
  const std::string bytes = Serialize(testing::MakeSyntheticRig({}));
  RigFile file;
  ASSERT_TRUE(Load(bytes, &file).ok());
  // Rename the NAME section (optional) to an unknown tag: still loads.
  size_t names_index = 0;
  for (size_t i = 0; i < file.sections().size(); ++i)
    if (file.sections()[i].tag == "NAME") names_index = i;
  auto retag = [&](bool required) {
    std::string bad = bytes;
    std::memcpy(&bad[64 + 32 * names_index], "ZZZZ", 4);
    const uint32_t flags = required ? 1 : 0;
    std::memcpy(&bad[64 + 32 * names_index + 4], &flags, 4);
    FixTableChecksum(bad, file.sections().size());
    return bad;
  };
  RigFile skipped;
  ASSERT_TRUE(Load(retag(false), &skipped).ok());
  EXPECT_TRUE(skipped.extras().joint_names.empty());
  EXPECT_FALSE(skipped.sections()[names_index].known);
  const Status s = Load(retag(true), &skipped);
  EXPECT_NE(s.message().find("required but unknown"), std::string::npos) << s.message();
}

TEST(RigFile, ParseInPlaceNeedsAlignment) {
  const std::string bytes = Serialize(testing::MakeSyntheticRig({}));
  auto* aligned = static_cast<std::byte*>(::operator new[](bytes.size() + 64, std::align_val_t(64)));
  std::memcpy(aligned, bytes.data(), bytes.size());
  RigFile file;
  EXPECT_TRUE(RigFile::ParseInPlace(std::span<const std::byte>(aligned, bytes.size()), &file).ok());
  EXPECT_EQ(static_cast<const void*>(file.rig().rest_positions.data()),
            static_cast<const void*>(aligned + file.sections()[1].offset + 64));
  std::memmove(aligned + 4, aligned, bytes.size());
  EXPECT_FALSE(RigFile::ParseInPlace(std::span<const std::byte>(aligned + 4, bytes.size()), &file).ok());
  ::operator delete[](aligned, std::align_val_t(64));
}

TEST(AtomicFile, FailedWriteLeavesExistingFileUntouched) {
  const auto dir = std::filesystem::temp_directory_path() / "skinffd_atomic_test";
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "out.rig").string();
  ASSERT_TRUE(WriteFileAtomically(path, "old contents").ok());
  // A target that cannot be replaced (a directory of that name inside a
  // read-only place is hard to set up as root; a path under a file is not).
  const Status s = WriteFileAtomically(path + "/child", "new");
  EXPECT_FALSE(s.ok());
  std::vector<char> back;
  ASSERT_TRUE(ReadWholeFile(path, &back).ok());
  EXPECT_EQ(std::string(back.begin(), back.end()), "old contents");
  // No temporary file is left behind.
  size_t entries = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) entries += e.is_regular_file();
  EXPECT_EQ(entries, 1u);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace skinffd::formats
