// SPDX-License-Identifier: MIT
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "formats/atomic_file.h"
#include "formats/file_read.h"
#include "formats/crc32.h"
#include "formats/example_manifest.h"
#include "formats/rig_file.h"
#include "fitter/fit_pipeline.h"
#include "fitter/rig_error.h"
#include "runtime/skeleton_pose.h"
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
  if (!a.empty()) {  // empty spans may hold null pointers, which memcmp must not get
    EXPECT_EQ(std::memcmp(a.data(), b.data(), a.size_bytes()), 0);
  }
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
  o.tangents = true;
  fitter::BakedRig rig = testing::MakeSyntheticBakedRig(o);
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
  ASSERT_EQ(b.rest_tangents.size(), 4u * a.vertex_count);
  ExpectSpansEqual(a.rest_tangents, b.rest_tangents);
  ExpectSpansEqual(a.weights.joints, b.weights.joints);
  ExpectSpansEqual(a.weights.joints8, b.weights.joints8);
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

// TANG is optional: a rig without tangents has no such section; one whose
// vertex count differs from GEOM's, or whose handedness is not +-1, is
// refused with the section named.
TEST(RigFile, TangentsSectionIsOptionalAndChecked) {
  testing::SyntheticRigOptions o;
  o.vertices = 50;
  fitter::BakedRig plain = testing::MakeSyntheticBakedRig(o);
  RigFile file;
  ASSERT_TRUE(Load(Serialize(plain), &file).ok());
  EXPECT_TRUE(file.rig().rest_tangents.empty());
  for (const auto& section : file.sections()) EXPECT_NE(section.tag, "TANG");
  o.tangents = true;
  fitter::BakedRig with = testing::MakeSyntheticBakedRig(o);
  std::string bytes = Serialize(with);
  ASSERT_TRUE(Load(bytes, &file).ok());
  bool found = false;
  for (const auto& section : file.sections()) found |= section.tag == "TANG" && !section.required;
  EXPECT_TRUE(found);
  with.rest_tangents[4 * 3 + 3] = 0.0f;  // handedness 0: ValidateRig refuses it before writing
  std::string refused;
  const Status s = SerializeRig(with.view(), with.extras, &refused);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("handedness"), std::string::npos) << s.message();
}

TEST(RigFile, WriteAndLoadFromPath) {
  const fitter::BakedRig rig = testing::MakeSyntheticBakedRig({});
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
  const std::string bytes = Serialize(testing::MakeSyntheticBakedRig({}));
  for (size_t size = 0; size < bytes.size(); size += 1 + size / 7) {
    RigFile file;
    EXPECT_FALSE(Load(bytes.substr(0, size), &file).ok()) << "size " << size;
  }
}

TEST(RigFile, RejectsBitFlipsAnywhere) {
  const std::string bytes = Serialize(testing::MakeSyntheticBakedRig({}));
  for (size_t at = 0; at < bytes.size(); at += 1 + at / 13) {
    std::string bad = bytes;
    bad[at] = char(bad[at] ^ 0x10);
    RigFile file;
    EXPECT_FALSE(Load(bad, &file).ok()) << "flip at " << at;
  }
}

TEST(RigFile, RejectsWrongMagicAndVersion) {
  const std::string bytes = Serialize(testing::MakeSyntheticBakedRig({}));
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
  const fitter::BakedRig rig = testing::MakeSyntheticBakedRig({});
  const std::string bytes = Serialize(rig);
  RigFile file;
  const float nan = NAN;
  Status s = Load(PatchSection(bytes, "GEOM", 64, &nan, 4), &file);  // first position
  EXPECT_NE(s.message().find("NaN"), std::string::npos) << s.message();
  const uint8_t joint = 200;  // 5 joints: u8 indices
  s = Load(PatchSection(bytes, "WGHT", 64, &joint, 1), &file);  // first joint index
  EXPECT_NE(s.message().find("names joint 200"), std::string::npos) << s.message();
  const int32_t parent = 4;  // joint 2's parent after it: a cycle or disorder
  s = Load(PatchSection(bytes, "SKEL", 64 + 8, &parent, 4), &file);
  EXPECT_NE(s.message().find("parents first"), std::string::npos) << s.message();
  const uint32_t huge = 0xFFFFFFFFu;  // vertex count that overflows when multiplied
  s = Load(PatchSection(bytes, "GEOM", 0, &huge, 4), &file);
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("vertex count"), std::string::npos) << s.message();
}

// WGHT count 3: the joint index encoding (1 = u8, 2 = u16).
uint32_t IndexEncoding(const std::string& bytes) {
  RigFile file;
  EXPECT_TRUE(Load(bytes, &file).ok());
  for (const RigFileSection& s : file.sections())
    if (s.tag == "WGHT") {
      uint32_t v;
      std::memcpy(&v, &bytes[s.offset + 12], 4);
      return v;
    }
  return 0;
}

uint64_t SectionSize(const RigFile& file, const std::string& tag) {
  for (const RigFileSection& s : file.sections())
    if (s.tag == tag) return s.size;
  return 0;
}

TEST(RigFile, EightBitJointIndicesUpTo256Joints) {
  for (uint32_t J : {1u, 5u, 256u}) {
    testing::SyntheticRigOptions o;
    o.joints = J;
    o.vertices = 300;
    const fitter::BakedRig rig = testing::MakeSyntheticBakedRig(o);
    // The bake chooses u8 too.
    EXPECT_TRUE(rig.joints.empty()) << J;
    ASSERT_EQ(rig.joints8.size(), size_t(o.vertices) * o.influences) << J;
    const std::string bytes = Serialize(rig);
    EXPECT_EQ(IndexEncoding(bytes), 1u) << J;
    RigFile file;
    ASSERT_TRUE(Load(bytes, &file).ok()) << J;
    const runtime::SkinWeights& w = file.rig().weights;
    EXPECT_TRUE(w.joints.empty());
    EXPECT_EQ(runtime::JointIndexBytes(w), 1u);
    ExpectSpansEqual(std::span<const uint8_t>(rig.joints8), w.joints8);
    ExpectSpansEqual(std::span<const uint16_t>(rig.weights), w.weights);
    // In place: the indices point into the loaded buffer, 64-byte aligned.
    EXPECT_EQ(reinterpret_cast<uintptr_t>(w.joints8.data()) % 64, 0u);
    // WGHT: header, V*K bytes of indices padded to 64, V*K u16 weights.
    const size_t VK = size_t(o.vertices) * o.influences;
    EXPECT_EQ(SectionSize(file, "WGHT"), 64 + (VK + 63) / 64 * 64 + 2 * VK);
    std::string again;
    ASSERT_TRUE(SerializeRig(file.rig(), file.extras(), &again).ok());
    EXPECT_EQ(again, bytes);
  }
}

TEST(RigFile, SixteenBitJointIndicesAbove256Joints) {
  for (uint32_t J : {257u, 300u}) {
    testing::SyntheticRigOptions o;
    o.joints = J;
    o.vertices = 400;
    const fitter::BakedRig rig = testing::MakeSyntheticBakedRig(o);
    EXPECT_TRUE(rig.joints8.empty()) << J;
    ASSERT_EQ(rig.joints.size(), size_t(o.vertices) * o.influences) << J;
    uint32_t largest = 0;
    for (uint16_t j : rig.joints) largest = std::max<uint32_t>(largest, j);
    EXPECT_GE(largest, 256u) << "the test should need 16 bits";
    const std::string bytes = Serialize(rig);
    EXPECT_EQ(IndexEncoding(bytes), 2u) << J;
    RigFile file;
    ASSERT_TRUE(Load(bytes, &file).ok()) << J;
    const runtime::SkinWeights& w = file.rig().weights;
    EXPECT_TRUE(w.joints8.empty());
    EXPECT_EQ(runtime::JointIndexBytes(w), 2u);
    ExpectSpansEqual(std::span<const uint16_t>(rig.joints), w.joints);
    ExpectSpansEqual(std::span<const uint16_t>(rig.weights), w.weights);
    for (size_t i = 0; i < rig.joints.size(); ++i) ASSERT_EQ(runtime::JointIndex(w, i), rig.joint(i));
    std::string again;
    ASSERT_TRUE(SerializeRig(file.rig(), file.extras(), &again).ok());
    EXPECT_EQ(again, bytes);
  }
}

TEST(RigFile, WriterNarrowsOrWidensIndicesToTheJointCount) {
  // A Rig holding u16 indices for 5 joints is written with u8 ones, and one
  // holding u8 indices for 300 joints with u16 ones: same bytes as the bake's.
  const fitter::BakedRig small = testing::MakeSyntheticBakedRig({});
  fitter::BakedRig wide = small;
  wide.joints.assign(small.joints8.begin(), small.joints8.end());
  wide.joints8.clear();
  ASSERT_TRUE(runtime::ValidateRig(wide.view()).ok());
  EXPECT_EQ(Serialize(wide), Serialize(small));

  testing::SyntheticRigOptions o;
  o.joints = 300;
  o.vertices = 200;
  fitter::BakedRig big = testing::MakeSyntheticBakedRig(o);
  for (uint16_t& j : big.joints) j = uint16_t(j % 256);  // representable in u8
  fitter::BakedRig narrow = big;
  narrow.joints8.assign(big.joints.begin(), big.joints.end());
  narrow.joints.clear();
  ASSERT_TRUE(runtime::ValidateRig(narrow.view()).ok());
  EXPECT_EQ(Serialize(narrow), Serialize(big));
  EXPECT_EQ(IndexEncoding(Serialize(narrow)), 2u);
}

TEST(RigFile, RejectsOutOfRangeJointIndicesInBothEncodings) {
  RigFile file;
  {  // u8: 5 joints, index 5 (the first out of range) and 255
    const std::string bytes = Serialize(testing::MakeSyntheticBakedRig({}));
    ASSERT_EQ(IndexEncoding(bytes), 1u);
    for (uint8_t joint : {uint8_t(5), uint8_t(255)}) {
      const size_t slot = 7;
      const Status s = Load(PatchSection(bytes, "WGHT", 64 + slot, &joint, 1), &file);
      EXPECT_FALSE(s.ok());
      EXPECT_NE(s.message().find("names joint " + std::to_string(joint) + ", the skeleton has 5"), std::string::npos)
          << s.message();
    }
  }
  {  // u16: 300 joints, index 300 and 65535
    testing::SyntheticRigOptions o;
    o.joints = 300;
    o.vertices = 100;
    const std::string bytes = Serialize(testing::MakeSyntheticBakedRig(o));
    ASSERT_EQ(IndexEncoding(bytes), 2u);
    for (uint16_t joint : {uint16_t(300), uint16_t(65535)}) {
      const size_t slot = 9;
      const Status s = Load(PatchSection(bytes, "WGHT", 64 + 2 * slot, &joint, 2), &file);
      EXPECT_FALSE(s.ok());
      EXPECT_NE(s.message().find("names joint " + std::to_string(joint) + ", the skeleton has 300"),
                std::string::npos)
          << s.message();
    }
  }
}

TEST(RigFile, RejectsUnknownWeightAndIndexEncodings) {
  const std::string bytes = Serialize(testing::MakeSyntheticBakedRig({}));
  RigFile file;
  for (uint32_t encoding : {0u, 3u}) {
    Status s = Load(PatchSection(bytes, "WGHT", 12, &encoding, 4), &file);
    EXPECT_NE(s.message().find("unknown joint index encoding " + std::to_string(encoding)), std::string::npos)
        << s.message();
    s = Load(PatchSection(bytes, "WGHT", 8, &encoding, 4), &file);
    EXPECT_NE(s.message().find("unknown weight encoding"), std::string::npos) << s.message();
  }
  // u16 declared over u8 data: the section is too short for its counts.
  const uint32_t u16 = 2;
  const Status s = Load(PatchSection(bytes, "WGHT", 12, &u16, 4), &file);
  EXPECT_FALSE(s.ok());
}

TEST(ValidateRig, NeedsExactlyOneJointIndexArray) {
  fitter::BakedRig rig = testing::MakeSyntheticBakedRig({});
  runtime::Rig view = rig.view();
  ASSERT_TRUE(runtime::ValidateRig(view).ok());
  std::vector<uint16_t> wide(rig.joints8.begin(), rig.joints8.end());
  view.weights.joints = wide;
  Status s = runtime::ValidateRig(view);
  EXPECT_NE(s.message().find("both as u8 and as u16"), std::string::npos) << s.message();
  view.weights.joints8 = {};
  EXPECT_TRUE(runtime::ValidateRig(view).ok());
  view.weights.joints = {};
  s = runtime::ValidateRig(view);
  EXPECT_NE(s.message().find("missing"), std::string::npos) << s.message();
  view.weights.joints8 = std::span<const uint8_t>(rig.joints8).first(10);
  s = runtime::ValidateRig(view);
  EXPECT_NE(s.message().find("skin joint indices"), std::string::npos) << s.message();
}

// The reader's limits on lattices and drivers are ValidateRig's too, so the
// writer refuses what the reader would (a fitted rig of 1,025 drivers had
// been written, then refused on load).
TEST(ValidateRig, HoldsTheReadersLatticeAndDriverLimits) {
  fitter::BakedRig rig = testing::MakeSyntheticBakedRig({});
  runtime::Rig view = rig.view();
  ASSERT_FALSE(view.drivers.empty());
  ASSERT_FALSE(view.lattices.empty());
  const std::vector<runtime::Driver> drivers(runtime::kMaxDrivers + 1, view.drivers[0]);
  const std::vector<runtime::Lattice> lattices(runtime::kMaxLattices + 1, view.lattices[0]);
  runtime::Rig many = view;
  many.drivers = drivers;
  Status s = runtime::ValidateRig(many);
  EXPECT_NE(s.message().find("rig has 1025 drivers, limit 1024"), std::string::npos) << s.message();
  std::string bytes;
  EXPECT_FALSE(SerializeRig(many, rig.extras, &bytes).ok());
  many = view;
  many.lattices = lattices;
  s = runtime::ValidateRig(many);
  EXPECT_NE(s.message().find("rig has 257 lattices, limit 256"), std::string::npos) << s.message();
  EXPECT_FALSE(SerializeRig(many, rig.extras, &bytes).ok());
}

TEST(RigFile, SkipsUnknownOptionalSectionAndRejectsUnknownRequired) {
  const std::string bytes = Serialize(testing::MakeSyntheticBakedRig({}));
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
  const std::string bytes = Serialize(testing::MakeSyntheticBakedRig({}));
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

// The RMSE change unorm16 quantisation causes, on twist-arm's fitted weights
// (weights only, so both evaluations are plain LBS in double from the rest
// positions): below 1e-5 of the bounding-box diagonal, and every vertex's
// displacement within the bound docs/rig-file.md derives,
// |dx| <= floor(K/2)/65535 * max_{k,l} |M_k p - M_l p|.
TEST(Quantisation, TwistArmWeightsRmseChangeIsWithinTheStatedBound) {
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(std::string(SKINFFD_SHARED_DATA) + "/twist-arm/examples.json", &set).ok());
  fitter::FitOptions options;
  options.ffd.solver = fitter::FfdSolverKind::kNone;
  fitter::FitResult result;
  ASSERT_TRUE(fitter::FitExampleSet(set, options, &result).ok());
  const fitter::BakedRig& rig = result.rig;
  const fitter::WeightSolution& ws = result.weight_solution;
  ASSERT_TRUE(rig.drivers.empty());
  fitter::BakedRig again = rig;
  fitter::BakeWeights(ws.influences, ws.joints, ws.weights, &again);
  ASSERT_EQ(again.weights, rig.weights) << "the rig's weights are the quantised solution";
  ASSERT_EQ(again.joints8, rig.joints8);
  ASSERT_FALSE(rig.joints8.empty());
  const runtime::Rig view = rig.view();
  const uint32_t V = rig.vertex_count, K = rig.influences, J = view.skeleton.joint_count;
  std::vector<runtime::Affine3f> globals(J), skin(J);
  std::vector<float> euler, translations;
  double se_q = 0, se_d = 0, largest_dx = 0;
  size_t n = 0;
  for (const formats::Example& ex : set.examples) {
    fitter::ToRuntimePose(ex.pose, &euler, &translations);
    runtime::ComputeSkinMatrices(view.skeleton, runtime::EulerPose{euler, translations}, globals, skin);
    for (uint32_t v = 0; v < V; ++v) {
      const double p[3] = {rig.rest_positions[3 * v], rig.rest_positions[3 * v + 1], rig.rest_positions[3 * v + 2]};
      auto image = [&](uint32_t j, int r) {
        const float* m = skin[j].m[r];
        return m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + m[3];
      };
      double xq[3] = {}, xd[3] = {}, spread = 0;
      for (uint32_t k = 0; k < K; ++k) {
        const size_t i = size_t(v) * K + k;
        for (int r = 0; r < 3; ++r) {
          xq[r] += rig.weights[i] / 65535.0 * image(rig.joint(i), r);
          xd[r] += ws.weights[i] * image(ws.joints[i], r);
        }
        for (uint32_t l = 0; l < K; ++l) {
          const size_t o = size_t(v) * K + l;
          if (ws.weights[i] == 0 || ws.weights[o] == 0) continue;
          double d2 = 0;
          for (int r = 0; r < 3; ++r) d2 += std::pow(image(ws.joints[i], r) - image(ws.joints[o], r), 2);
          spread = std::max(spread, std::sqrt(d2));
        }
      }
      double dx2 = 0;
      for (int r = 0; r < 3; ++r) {
        se_q += std::pow(xq[r] - ex.positions[3 * v + r], 2);
        se_d += std::pow(xd[r] - ex.positions[3 * v + r], 2);
        dx2 += std::pow(xq[r] - xd[r], 2);
      }
      ASSERT_LE(std::sqrt(dx2), (K / 2) / 65535.0 * spread + 1e-12) << "vertex " << v << " of " << ex.name;
      largest_dx = std::max(largest_dx, std::sqrt(dx2));
      ++n;
    }
  }
  const double rmse_q = std::sqrt(se_q / n), rmse_d = std::sqrt(se_d / n);
  EXPECT_LE(std::abs(rmse_q - rmse_d), 1e-5 * result.bbox_diagonal) << rmse_q << " vs " << rmse_d;
  EXPECT_LE(largest_dx, 1e-5 * result.bbox_diagonal);
  EXPECT_GT(largest_dx, 0.0) << "the poses should move some vertex's joints apart";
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

// A legal name of up to 255 bytes is written: its temporary name, the name
// and a suffix of about 20 bytes, would pass the limit, so it gets a short
// one beside it (this had failed with "File name too long"); none is left.
TEST(AtomicFile, LongestFileNamesAreWritten) {
  const auto dir = std::filesystem::temp_directory_path() / "skinffd_atomic_long";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  for (const size_t length : {size_t(230), size_t(255)}) {
    const std::string path = (dir / std::string(length, 'a')).string();
    for (const char* bytes : {"first", "second"}) {  // a new file, then one replaced
      const Status s = WriteFileAtomically(path, bytes);
      ASSERT_TRUE(s.ok()) << length << ": " << s.message();
      std::vector<char> back;
      ASSERT_TRUE(ReadWholeFile(path, &back).ok());
      EXPECT_EQ(std::string(back.begin(), back.end()), bytes);
    }
  }
  size_t entries = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) entries += e.is_regular_file();
  EXPECT_EQ(entries, 2u);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace skinffd::formats
