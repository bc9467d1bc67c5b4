// SPDX-License-Identifier: MIT
// Hostile and broken inputs (issue 7): every reader, and the `skinffd`
// program over them, answers with a clear error and a non-zero exit, never a
// crash, a hang or an allocation sized from an unchecked count. Also: writes
// that fail or are killed midway leave an existing file untouched, and the
// documented limits are enforced with a clear message.
//
// Regression inputs found by fuzzing live in tests/data/hostile/ (see
// tests/fuzz/README.md); FuzzRegressions reads every one of them.
#include <fcntl.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "formats/atomic_file.h"
#include "formats/file_read.h"
#include "formats/crc32.h"
#include "formats/example_manifest.h"
#include "formats/gltf_animation.h"
#include "formats/example_set_writer.h"
#include "formats/gltf_export.h"
#include "formats/gltf_skin.h"
#include "formats/json_text.h"
#include "formats/obj_mesh.h"
#include "formats/rig_file.h"
#include "fitter/fit_pipeline.h"
#include "runtime/deformer.h"
#include "runtime/rig.h"
#include "test_rigs.h"
#include "test_files.h"

namespace skinffd::formats {
namespace {

using testing::Base64;
using testing::Pack;
using testing::CliRun;
using testing::RunCli;

namespace fs = std::filesystem;
using nlohmann::json;

const std::string kTwistArm = std::string(SKINFFD_SHARED_DATA) + "/twist-arm";
const std::string kHostileData = std::string(SKINFFD_TEST_DATA) + "/hostile";

// ------------------------------------------------------------------ helpers

// The program failed cleanly: exit code 1 (not a signal, not a sanitizer's
// report) and exactly one line, "skinffd: error: ..." naming `file` and
// containing `part`.
void ExpectCliError(const CliRun& run, const std::string& file, const std::string& part) {
  EXPECT_EQ(run.exit_code, 1) << run.output;
  EXPECT_EQ(run.output.rfind("skinffd: error: ", 0), 0u) << run.output;
  ASSERT_FALSE(run.output.empty());
  EXPECT_EQ(run.output.find('\n'), run.output.size() - 1) << "not one line:\n" << run.output;
  EXPECT_NE(run.output.find(file), std::string::npos) << run.output;
  EXPECT_NE(run.output.find(part), std::string::npos) << "expected '" << part << "' in: " << run.output;
}

void ExpectError(const Status& status, std::initializer_list<std::string> parts) {
  ASSERT_FALSE(status.ok()) << "expected an error containing " << *parts.begin();
  for (const std::string& part : parts)
    EXPECT_NE(status.message().find(part), std::string::npos)
        << "expected '" << part << "' in: " << status.message();
}

// A minimal skinned glTF: one triangle, two joints (node 0 "root" > node 1
// "tip"), node 2 holds the mesh and the skin; the scene lists nodes 0 and 2.
// Buffer: positions [0, 36), u8 joints [36, 48), float weights [48, 96), u16
// indices [96, 102).
struct TinyGltf {
  json doc;
  std::string buffer;

  TinyGltf() {
    buffer = Pack<float>({0, 0, 0, 1, 0, 0, 0, 1, 0}) + Pack<uint8_t>({0, 1, 0, 0, 0, 1, 0, 0, 1, 0, 0, 0}) +
             Pack<float>({0.5f, 0.5f, 0, 0, 0.5f, 0.5f, 0, 0, 1, 0, 0, 0}) + Pack<uint16_t>({0, 1, 2, 0});
    doc = {
        {"asset", {{"version", "2.0"}}},
        {"scene", 0},
        {"scenes", {{{"nodes", {0, 2}}}}},
        {"nodes",
         {{{"name", "root"}, {"children", {1}}},
          {{"name", "tip"}, {"translation", {0, 1, 0}}},
          {{"name", "body"}, {"mesh", 0}, {"skin", 0}}}},
        {"skins", {{{"joints", {0, 1}}}}},
        {"meshes",
         {{{"primitives",
            {{{"attributes", {{"POSITION", 0}, {"JOINTS_0", 1}, {"WEIGHTS_0", 2}}}, {"indices", 3}}}}}}},
        {"accessors",
         {{{"bufferView", 0}, {"componentType", 5126}, {"count", 3}, {"type", "VEC3"}},
          {{"bufferView", 1}, {"componentType", 5121}, {"count", 3}, {"type", "VEC4"}},
          {{"bufferView", 2}, {"componentType", 5126}, {"count", 3}, {"type", "VEC4"}},
          {{"bufferView", 3}, {"componentType", 5123}, {"count", 3}, {"type", "SCALAR"}}}},
        {"bufferViews",
         {{{"buffer", 0}, {"byteOffset", 0}, {"byteLength", 36}},
          {{"buffer", 0}, {"byteOffset", 36}, {"byteLength", 12}},
          {{"buffer", 0}, {"byteOffset", 48}, {"byteLength", 48}},
          {{"buffer", 0}, {"byteOffset", 96}, {"byteLength", 6}}}},
    };
  }
  void SetFloat(size_t at, float value) { std::memcpy(&buffer[at], &value, 4); }
  // A new VEC3 float accessor over `values` (its own buffer view); its index.
  int AddVec3(const std::vector<float>& values) {
    const size_t at = buffer.size();
    buffer += std::string(reinterpret_cast<const char*>(values.data()), 4 * values.size());
    doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at}, {"byteLength", 4 * values.size()}});
    doc["accessors"].push_back({{"bufferView", doc["bufferViews"].size() - 1},
                                {"componentType", 5126},
                                {"count", values.size() / 3},
                                {"type", "VEC3"}});
    return int(doc["accessors"].size() - 1);
  }
  // Animation 0: one rotation key (identity at t = 0) on node 1, its input
  // accessor (4) claiming `input_count` keys; accessors 4 and 5 on views 4, 5.
  void AddRotationKey(int64_t input_count) {
    const size_t at = buffer.size();
    buffer += Pack<float>({0.0f}) + Pack<float>({0, 0, 0, 1});
    doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at}, {"byteLength", 4}});
    doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at + 4}, {"byteLength", 16}});
    doc["accessors"].push_back({{"bufferView", 4}, {"componentType", 5126}, {"count", input_count}, {"type", "SCALAR"}});
    doc["accessors"].push_back({{"bufferView", 5}, {"componentType", 5126}, {"count", 1}, {"type", "VEC4"}});
    doc["animations"] = {{{"samplers", {{{"input", 4}, {"output", 5}}}},
                          {"channels", {{{"sampler", 0}, {"target", {{"node", 1}, {"path", "rotation"}}}}}}}};
  }
  std::string Text() const {
    json d = doc;
    d["buffers"] = {{{"byteLength", buffer.size()},
                     {"uri", "data:application/octet-stream;base64," + Base64(buffer)}}};
    return d.dump();
  }
  // The same as a GLB: header, JSON chunk (space-padded), BIN chunk (zero-padded).
  std::string Glb() const {
    json d = doc;
    d["buffers"] = {{{"byteLength", buffer.size()}}};
    std::string text = d.dump(), bin = buffer;
    text.resize((text.size() + 3) / 4 * 4, ' ');
    bin.resize((bin.size() + 3) / 4 * 4, '\0');
    auto u32 = [](uint32_t v) { return std::string(reinterpret_cast<const char*>(&v), 4); };
    return "glTF" + u32(2) + u32(uint32_t(12 + 8 + text.size() + 8 + bin.size())) + u32(uint32_t(text.size())) +
           "JSON" + text + u32(uint32_t(bin.size())) + std::string("BIN\0", 4) + bin;
  }
};

class Hostile : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("skinffd_hostile_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  std::string Write(const std::string& name, const std::string& bytes) const {
    const std::string path = Path(name);
    std::ofstream(path, std::ios::binary) << bytes;
    return path;
  }
  std::string ReadBack(const std::string& path) const {
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  }
  // Every file of `folder` (under the test's folder), by name, with its bytes.
  std::map<std::string, std::string> FolderFiles(const std::string& folder) const {
    std::map<std::string, std::string> files;
    for (const auto& e : fs::directory_iterator(dir_ / folder)) files[e.path().filename().string()] = ReadBack(e.path().string());
    return files;
  }
  // `skinffd examples` of one frame of `gltf` into `out` (under the test's folder).
  Status SampleOneFrame(const std::string& gltf, const std::string& out, bool reference_rest = false) const {
    ExamplesFromGltfOptions options;
    options.gltf_path = Path(gltf);
    options.frames = 1;
    options.out_dir = Path(out);
    options.reference_rest = reference_rest;
    ExamplesFromGltfResult result;
    return WriteExamplesFromGltf(options, &result);
  }
  std::vector<std::string> DirectoryEntries(const std::string& sub = "") const {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir_ / sub)) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
  }

  Status ReadGltf(const TinyGltf& gltf, RestModel* model = nullptr) const {
    RestModel scratch;
    return ReadSkinnedGltf(Write("model.gltf", gltf.Text()), model ? model : &scratch);
  }

  // A manifest over the twist-arm rest model (absolute paths unless a path is given).
  static json Manifest(json examples, const std::string& rest = kTwistArm + "/rest.gltf") {
    return {{"format", "skinffd-examples"}, {"version", 1}, {"rest", rest}, {"examples", std::move(examples)}};
  }
  static json Example(const std::string& name, json pose, const std::string& mesh) {
    return {{"name", name}, {"pose", std::move(pose)}, {"mesh", mesh}};
  }
  static json TwistPose(int degrees) { return {{"forearm", {{"euler", {0, degrees, 0}}}}}; }
  Status ReadManifest(const json& manifest, const std::string& name = "examples.json") const {
    ExampleSet set;
    return ReadExampleSet(Write(name, manifest.dump()), &set);
  }

  fs::path dir_;
};

// --------------------------------------------------------- rig-file patching

std::string SerializeSynthetic(const testing::SyntheticRigOptions& options = {}) {
  const fitter::BakedRig rig = testing::MakeSyntheticBakedRig(options);
  std::string bytes;
  EXPECT_TRUE(SerializeRig(rig.view(), rig.extras, &bytes).ok());
  return bytes;
}

Status LoadRig(const std::string& bytes, RigFile* file = nullptr) {
  RigFile scratch;
  return RigFile::LoadFromMemory(std::as_bytes(std::span<const char>(bytes.data(), bytes.size())),
                                 file ? file : &scratch);
}

// File offset of an array of the (valid) rig `bytes`: parsed in place, the
// Rig's spans point into the buffer, so no knowledge of the layout is needed.
size_t ArrayOffset(const std::string& bytes, const std::function<const void*(const runtime::Rig&)>& pick) {
  auto* aligned = static_cast<std::byte*>(::operator new[](bytes.size(), std::align_val_t(64)));
  std::memcpy(aligned, bytes.data(), bytes.size());
  RigFile file;
  const Status s = RigFile::ParseInPlace(std::span<const std::byte>(aligned, bytes.size()), &file);
  EXPECT_TRUE(s.ok()) << s.message();
  const size_t offset = s.ok() ? size_t(static_cast<const std::byte*>(pick(file.rig())) - aligned) : 0;
  ::operator delete[](aligned, std::align_val_t(64));
  return offset;
}

uint32_t SectionCount(const std::string& bytes) {
  uint32_t count;
  std::memcpy(&count, &bytes[24], 4);
  return count;
}

void FixHeaderChecksums(std::string& bytes) {
  const uint32_t table_crc = Crc32(&bytes[64], 32 * size_t(SectionCount(bytes)));
  std::memcpy(&bytes[28], &table_crc, 4);
  const uint32_t header_crc = Crc32(bytes.data(), 60);
  std::memcpy(&bytes[60], &header_crc, 4);
}

// The section table as written (read directly: the file may already be patched).
std::vector<RigFileSection> RawSections(const std::string& bytes) {
  std::vector<RigFileSection> sections;
  for (size_t i = 0; i < SectionCount(bytes); ++i) {
    RigFileSection s;
    s.tag = bytes.substr(64 + 32 * i, 4);
    std::memcpy(&s.offset, &bytes[64 + 32 * i + 8], 8);
    std::memcpy(&s.size, &bytes[64 + 32 * i + 16], 8);
    sections.push_back(s);
  }
  return sections;
}

// Writes `size` bytes at file offset `at` (inside a section) and fixes every
// checksum, so that the checks behind the checksums are what is tested.
std::string Patch(std::string bytes, size_t at, const void* value, size_t size) {
  const std::vector<RigFileSection> sections = RawSections(bytes);
  for (size_t i = 0; i < sections.size(); ++i) {
    if (at < sections[i].offset || at + size > sections[i].offset + sections[i].size) continue;
    std::memcpy(&bytes[at], value, size);
    const uint32_t crc = Crc32(&bytes[sections[i].offset], sections[i].size);
    std::memcpy(&bytes[64 + 32 * i + 24], &crc, 4);
    FixHeaderChecksums(bytes);
    return bytes;
  }
  ADD_FAILURE() << "offset " << at << " is in no section";
  return bytes;
}

size_t SectionOffset(const std::string& bytes, const std::string& tag, size_t* index = nullptr) {
  const std::vector<RigFileSection> sections = RawSections(bytes);
  for (size_t i = 0; i < sections.size(); ++i)
    if (sections[i].tag == tag) {
      if (index) *index = i;
      return sections[i].offset;
    }
  ADD_FAILURE() << "no section " << tag;
  return 0;
}

// Sets u32 count `k` of the section's count header (docs/rig-file.md).
std::string PatchCount(const std::string& bytes, const std::string& tag, int k, uint32_t value) {
  return Patch(bytes, SectionOffset(bytes, tag) + 4 * size_t(k), &value, 4);
}

template <typename T>
std::string PatchValue(const std::string& bytes, size_t at, T value) {
  return Patch(bytes, at, &value, sizeof value);
}

// --------------------------------------------------------- rig files: CLI

TEST_F(Hostile, TruncatedRigThroughInspectAndEval) {
  const std::string bytes = SerializeSynthetic();
  for (const size_t size : {size_t(0), size_t(10), size_t(64), size_t(200), bytes.size() / 2, bytes.size() - 1}) {
    const std::string rig = Write("truncated_" + std::to_string(size) + ".rig", bytes.substr(0, size));
    ExpectCliError(RunCli("inspect " + rig), rig, size < 64 ? "shorter than the header" : "truncated");
    ExpectCliError(RunCli("eval " + rig + " --examples " + kTwistArm + "/examples.json --out-dir " + Path("out")),
                   rig, size < 64 ? "shorter than the header" : "truncated");
  }
  EXPECT_FALSE(fs::exists(Path("out")));
}

TEST_F(Hostile, BitFlippedRigThroughInspectAndEval) {
  const std::string bytes = SerializeSynthetic();
  for (const size_t at : {size_t(3), size_t(20), size_t(70), bytes.size() / 3, bytes.size() - 70}) {
    std::string bad = bytes;
    bad[at] = char(bad[at] ^ 0x04);
    const std::string rig = Write("flip_" + std::to_string(at) + ".rig", bad);
    const CliRun inspect = RunCli("inspect " + rig);
    ExpectCliError(inspect, rig, at < 8 ? "magic" : "");
    if (at >= 8) {
      EXPECT_NE(inspect.output.find("corrupted"), std::string::npos) << inspect.output;
    }
    ExpectCliError(RunCli("eval " + rig + " --examples " + kTwistArm + "/examples.json --out-dir " + Path("out")),
                   rig, "");
  }
}

// ------------------------------------------- rig files: counts and offsets

TEST_F(Hostile, RigVertexCountTimesInfluencesOverflows32Bits) {
  const std::string bytes = SerializeSynthetic();
  // V * K * 2 bytes = 2^29 * 8 * 2 = 2^33: overflows 32 bits twice over.
  std::string bad = PatchCount(PatchCount(PatchCount(bytes, "GEOM", 0, 1u << 29), "WGHT", 0, 1u << 29), "WGHT", 1, 8);
  ExpectError(LoadRig(bad), {"vertex count is 536870912, limit 67108864"});
  // At the vertex limit, the counts are believed only once the bytes exist.
  bad = PatchCount(PatchCount(bytes, "GEOM", 0, runtime::kMaxVertices), "WGHT", 0, runtime::kMaxVertices);
  ExpectError(LoadRig(bad), {"GEOM section is", "its counts need"});
  ExpectError(LoadRig(PatchCount(bytes, "WGHT", 1, 0xFFFFFFFFu)), {"influences per vertex is 4294967295"});
  ExpectError(LoadRig(PatchCount(bytes, "SKEL", 0, 0xFFFFFFFFu)), {"joint count is 4294967295"});
  ExpectError(LoadRig(PatchCount(bytes, "FFDL", 2, 0xFFFFFFFFu)), {"coefficient count is 4294967295"});
  ExpectError(LoadRig(PatchCount(bytes, "FFDL", 0, 0xFFFFFFFFu)), {"lattice count is 4294967295"});
}

TEST_F(Hostile, RigSectionOffsetPastTheEnd) {
  const std::string bytes = SerializeSynthetic();
  size_t index = 0;
  SectionOffset(bytes, "WGHT", &index);
  for (const uint64_t offset : {uint64_t(bytes.size()) + 64, uint64_t(1) << 62, ~uint64_t(63)}) {
    std::string bad = bytes;
    std::memcpy(&bad[64 + 32 * index + 8], &offset, 8);
    FixHeaderChecksums(bad);
    ExpectError(LoadRig(bad), {"section WGHT lies outside the file"});
  }
  for (const uint64_t size : {uint64_t(bytes.size()), ~uint64_t(0)}) {  // size past the end, and wrapping
    std::string bad = bytes;
    std::memcpy(&bad[64 + 32 * index + 16], &size, 8);
    FixHeaderChecksums(bad);
    ExpectError(LoadRig(bad), {"section WGHT lies outside the file"});
  }
  // A header-only file whose section table would run past its end.
  std::string header = bytes.substr(0, 64);
  const uint64_t file_size = 64;
  std::memcpy(&header[16], &file_size, 8);
  const uint32_t header_crc = Crc32(header.data(), 60);
  std::memcpy(&header[60], &header_crc, 4);
  ExpectError(LoadRig(header), {"section table runs past the end of the file"});
}

TEST_F(Hostile, RigNonFiniteValuesAnywhere) {
  const std::string bytes = SerializeSynthetic();
  const float kBad[] = {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(),
                        -std::numeric_limits<float>::infinity()};
  const size_t positions = ArrayOffset(bytes, [](const runtime::Rig& r) { return r.rest_positions.data() + 7; });
  const size_t normals = ArrayOffset(bytes, [](const runtime::Rig& r) { return r.rest_normals.data() + 4; });
  const size_t coefficients = ArrayOffset(bytes, [](const runtime::Rig& r) { return r.coefficients.data() + 5; });
  const size_t translations =
      ArrayOffset(bytes, [](const runtime::Rig& r) { return r.skeleton.rest_translations.data() + 4; });
  const size_t inverse_bind =
      ArrayOffset(bytes, [](const runtime::Rig& r) { return &r.skeleton.inverse_bind[2].m[1][3]; });
  const size_t frame = ArrayOffset(bytes, [](const runtime::Rig& r) { return &r.lattices[0].frame.m[0][0]; });
  for (const float bad : kBad) {
    ExpectError(LoadRig(PatchValue(bytes, positions, bad)), {"rest geometry holds a NaN or infinite value"});
    ExpectError(LoadRig(PatchValue(bytes, normals, bad)), {"rest geometry holds a NaN or infinite value"});
    ExpectError(LoadRig(PatchValue(bytes, coefficients, bad)), {"FFD coefficients hold a NaN or infinite value"});
    ExpectError(LoadRig(PatchValue(bytes, translations, bad)), {"skeleton holds a NaN or infinite value"});
    ExpectError(LoadRig(PatchValue(bytes, inverse_bind, bad)), {"skeleton holds a NaN or infinite value"});
    ExpectError(LoadRig(PatchValue(bytes, frame, bad)), {"frame holds a NaN or infinite value"});
  }
  // Table keys too.
  testing::SyntheticRigOptions table;
  table.table_keys = {-1.0f, 0.0f, 1.0f};
  const std::string tabled = SerializeSynthetic(table);
  const size_t key = ArrayOffset(tabled, [](const runtime::Rig& r) { return r.driver_keys.data() + 1; });
  ExpectError(LoadRig(PatchValue(tabled, key, kBad[0])), {"table keys hold a NaN or infinite value"});
  // A key no driver reads is a value of the file all the same.
  testing::TestRig spare = testing::MakeSyntheticRig(table);
  spare.driver_keys.push_back(kBad[0]);
  ExpectError(runtime::ValidateRig(spare.view()), {"table keys hold a NaN or infinite value"});
}

// A section holds its arrays and zeros: a non-zero padding byte, or bytes
// after its last array beyond the next multiple of 64, are refused (behind
// valid checksums); a section cut at its last bytes, before the place of an
// empty last array (which the writer keeps, as 1.0 readers require), or
// padded to 64, is accepted.
TEST_F(Hostile, RigSectionsHoldTheirArraysAndZeroPaddingOnly) {
  const std::string bytes = SerializeSynthetic();  // 5 joints: parents take 20 bytes of a 64-byte slot
  RigFile file;
  ASSERT_TRUE(LoadRig(bytes, &file).ok());
  ExpectError(LoadRig(PatchValue(bytes, SectionOffset(bytes, "SKEL") + 64 + 36, uint8_t(0xab))),
              {"SKEL section's padding is not zero"});
  // The file's last section, grown by `extra` bytes of `fill`.
  const std::vector<RigFileSection> sections = RawSections(bytes);
  size_t last = 0;
  for (size_t i = 0; i < sections.size(); ++i)
    if (sections[i].offset > sections[last].offset) last = i;
  auto grown = [&](size_t extra, char fill) {
    // Into the file's own padding after the section, the file grown if need be.
    const size_t end = sections[last].offset + sections[last].size;
    std::string out = bytes;
    if (end + extra > out.size()) out.resize((end + extra + 63) / 64 * 64, '\0');
    std::fill_n(out.begin() + long(end), extra, fill);
    const uint64_t file_size = out.size(), size = sections[last].size + extra;
    std::memcpy(&out[16], &file_size, 8);
    std::memcpy(&out[64 + 32 * last + 16], &size, 8);
    const uint32_t crc = Crc32(&out[sections[last].offset], size);
    std::memcpy(&out[64 + 32 * last + 24], &crc, 4);
    FixHeaderChecksums(out);
    return out;
  };
  const size_t to_64 = (64 - sections[last].size % 64) % 64;
  ASSERT_GT(to_64, 0u) << sections[last].tag << " ends on a multiple of 64: pick a rig whose last array does not";
  EXPECT_TRUE(LoadRig(grown(to_64, '\0'), &file).ok()) << "padded to 64, as the writer before did";
  ExpectError(LoadRig(grown(to_64, 'J')), {sections[last].tag + " section's padding is not zero"});
  ExpectError(LoadRig(grown(to_64 + 64, '\0')), {sections[last].tag + " section is", "bytes after its arrays"});
  // GEOM without normals: the writer gives it the empty normals' place (a
  // multiple of 64); cut to its positions' end it loads the same.
  fitter::BakedRig rig = testing::MakeSyntheticBakedRig({});
  rig.rest_normals.clear();
  std::string plain;
  ASSERT_TRUE(SerializeRig(rig.view(), rig.extras, &plain).ok());
  size_t geom = 0;
  const size_t geom_offset = SectionOffset(plain, "GEOM", &geom);
  uint64_t geom_size = 0;
  std::memcpy(&geom_size, &plain[64 + 32 * geom + 16], 8);
  const uint64_t positions_end = 64 + 12 * uint64_t(rig.vertex_count);
  ASSERT_EQ(geom_size, (positions_end + 63) / 64 * 64) << "the writer pads to the empty normals' place";
  ASSERT_LT(positions_end, geom_size);
  std::string cut = plain;
  std::memcpy(&cut[64 + 32 * geom + 16], &positions_end, 8);
  const uint32_t crc = Crc32(&cut[geom_offset], positions_end);
  std::memcpy(&cut[64 + 32 * geom + 24], &crc, 4);
  FixHeaderChecksums(cut);
  RigFile padded_file, cut_file;
  ASSERT_TRUE(LoadRig(plain, &padded_file).ok());
  const Status cut_status = LoadRig(cut, &cut_file);
  ASSERT_TRUE(cut_status.ok()) << cut_status.message();
  EXPECT_TRUE(cut_file.rig().rest_normals.empty());
  EXPECT_TRUE(std::equal(cut_file.rig().rest_positions.begin(), cut_file.rig().rest_positions.end(),
                         padded_file.rig().rest_positions.begin(), padded_file.rig().rest_positions.end()));
}

TEST_F(Hostile, RigJointIndicesOutOfRange) {
  const std::string bytes = SerializeSynthetic();  // 5 joints
  RigFile file;
  ASSERT_TRUE(LoadRig(bytes, &file).ok());
  const bool u8 = runtime::JointIndexBytes(file.rig().weights) == 1;
  const size_t slot = ArrayOffset(bytes, [u8](const runtime::Rig& r) -> const void* {
    return u8 ? static_cast<const void*>(r.weights.joints8.data() + 9) : r.weights.joints.data() + 9;
  });
  const std::string bad = u8 ? PatchValue<uint8_t>(bytes, slot, 5) : PatchValue<uint16_t>(bytes, slot, 5);
  ExpectError(LoadRig(bad), {"names joint 5, the skeleton has 5"});
  // A parent index out of range, and one pointing at itself (a cycle).
  const size_t parent = ArrayOffset(bytes, [](const runtime::Rig& r) { return r.skeleton.parents.data() + 3; });
  for (const int32_t p : {3, 7, -2, std::numeric_limits<int32_t>::max()})
    ExpectError(LoadRig(PatchValue<int32_t>(bytes, parent, p)), {"joint 3 has parent", "parents first"});
  // A driver naming a joint or lattice that does not exist.
  const size_t driver = ArrayOffset(bytes, [](const runtime::Rig& r) { return r.drivers.data(); });
  ExpectError(LoadRig(PatchValue<uint32_t>(bytes, driver + offsetof(runtime::Driver, joint), 5)),
              {"driver 0 names a joint out of range"});
  ExpectError(LoadRig(PatchValue<uint32_t>(bytes, driver + offsetof(runtime::Driver, lattice), 1)),
              {"driver 0 names a lattice out of range"});
}

TEST_F(Hostile, RigLimitsAreEnforced) {
  const std::string bytes = SerializeSynthetic();
  ExpectError(LoadRig(PatchCount(bytes, "SKEL", 0, runtime::kMaxJoints + 1)), {"joint count is 65536, limit 65535"});
  ExpectError(LoadRig(PatchCount(PatchCount(bytes, "GEOM", 0, runtime::kMaxVertices + 1), "WGHT", 0,
                                 runtime::kMaxVertices + 1)),
              {"vertex count is 67108865, limit 67108864"});
  ExpectError(LoadRig(PatchCount(bytes, "WGHT", 1, runtime::kMaxInfluences + 1)), {"influences per vertex is 9"});
  const size_t lattice = ArrayOffset(bytes, [](const runtime::Rig& r) { return r.lattices.data(); });
  ExpectError(LoadRig(PatchValue<uint32_t>(bytes, lattice + offsetof(runtime::Lattice, divisions) + 4,
                                           runtime::kMaxLatticeDivisions + 1)),
              {"lattice 0 has 17 divisions on an axis, must be 1..16"});
  testing::SyntheticRigOptions table;
  table.table_keys = {-1.0f, 0.0f, 1.0f};
  const std::string tabled = SerializeSynthetic(table);
  const size_t driver = ArrayOffset(tabled, [](const runtime::Rig& r) { return r.drivers.data(); });
  ExpectError(LoadRig(PatchValue<uint32_t>(tabled, driver + offsetof(runtime::Driver, key_count),
                                           runtime::kMaxDriverKeys + 1)),
              {"has 65 table keys, must be 2..64"});
}

TEST_F(Hostile, ZeroByteFileForEveryReader) {
  const std::string empty_rig = Write("empty.rig", "");
  RigFile rig;
  ExpectError(RigFile::Load(empty_rig, &rig), {empty_rig, "shorter than the header"});
  ExpectCliError(RunCli("inspect " + empty_rig), empty_rig, "shorter than the header");

  std::vector<double> positions;
  const std::string empty_obj = Write("empty.obj", "");
  ExpectError(ReadObjPositions(empty_obj, &positions), {empty_obj, "no vertices"});

  RestModel model;
  const std::string empty_gltf = Write("empty.gltf", "");
  ExpectError(ReadSkinnedGltf(empty_gltf, &model), {empty_gltf});
  ExpectError(ReadGltfPositions(empty_gltf, &positions), {empty_gltf});
  const std::string empty_glb = Write("empty.glb", "");
  ExpectError(ReadSkinnedGltf(empty_glb, &model), {empty_glb, "not a GLB file"});

  ExampleSet set;
  const std::string empty_manifest = Write("examples.json", "");
  ExpectError(ReadExampleSet(empty_manifest, &set), {empty_manifest, "invalid JSON"});
  ExpectCliError(RunCli("fit " + empty_manifest + " -o " + Path("x.rig")), empty_manifest, "invalid JSON");
  EXPECT_FALSE(fs::exists(Path("x.rig")));
}

// -------------------------------------------------------------------- glTF

TEST_F(Hostile, GltfTinyModelIsValid) {  // the base of the glTF tests below
  RestModel model;
  const Status s = ReadGltf(TinyGltf(), &model);
  ASSERT_TRUE(s.ok()) << s.message();
  EXPECT_EQ(model.vertex_count(), 3u);
  EXPECT_EQ(model.joint_count(), 2u);
}

// A GLB's header and chunk lengths must fit the file: a BIN chunk cut short
// by up to its 8-byte header had passed tinygltf's check, which then read
// past the end of the file's bytes into the buffer (vertex data from the
// heap, and a heap overflow under AddressSanitizer).
TEST_F(Hostile, GlbChunksMustFitTheFile) {
  const std::string glb = TinyGltf().Glb();
  RestModel model;
  const Status whole = ReadSkinnedGltf(Write("whole.glb", glb), &model);
  ASSERT_TRUE(whole.ok()) << whole.message();
  EXPECT_EQ(model.vertex_count(), 3u);
  auto patch = [](std::string bytes, size_t at, uint32_t value) {
    std::memcpy(&bytes[at], &value, 4);
    return bytes;
  };
  // The BIN chunk's last 4 and 8 bytes cut, the header's total length kept true.
  for (const size_t cut : {4u, 8u}) {
    const std::string shorter = patch(glb.substr(0, glb.size() - cut), 8, uint32_t(glb.size() - cut));
    const std::string path = Write("cut" + std::to_string(cut) + ".glb", shorter);
    ExpectError(ReadSkinnedGltf(path, &model), {path, "GLB chunk 1 says", "bytes after its header"});
  }
  // Bytes after the declared length are a writer's padding: ignored, as tinygltf does.
  const Status padded = ReadSkinnedGltf(Write("padded.glb", glb + std::string(8, '\0')), &model);
  EXPECT_TRUE(padded.ok()) << padded.message();
  const std::string longer = Write("longer.glb", patch(glb, 8, uint32_t(glb.size() + 4)));
  ExpectError(ReadSkinnedGltf(longer, &model), {longer, "the GLB header gives a length of", "the file has"});
  const std::string json_over = Write("json.glb", patch(glb, 12, uint32_t(glb.size())));
  ExpectError(ReadSkinnedGltf(json_over, &model), {json_over, "GLB chunk 0 says"});
  const std::string version = Write("version.glb", patch(glb, 4, 1));
  ExpectError(ReadSkinnedGltf(version, &model), {version, "GLB version 1"});
  const std::string header = Write("header.glb", glb.substr(0, 10));
  ExpectError(ReadSkinnedGltf(header, &model), {header, "GLB header cut short"});
}

// The mesh is read as the file shows it: its default morph weights (the
// node's over the mesh's) applied, for the rest model and an example mesh
// alike. One target moves every vertex by (0, 0, 0.5): weight 0.5 gives z =
// 0.25, the node's weight 1 gives 0.5.
// The animation is sampled onto the skin of the node the rest model was read
// from: here node 2 (skin 0: root, tip) is in no scene and the shown node 3
// uses skin 1, the same joints listed tip first. The channel turns node 1
// ("tip") 90 degrees about z; it had been mapped through skin 0's order,
// onto "root".
TEST_F(Hostile, AnimationUsesTheSkinOfTheNodeRead) {
  TinyGltf gltf;
  gltf.AddRotationKey(1);
  const float quarter[4] = {0, 0, float(std::sqrt(0.5)), float(std::sqrt(0.5))};
  for (int c = 0; c < 4; ++c) gltf.SetFloat(gltf.buffer.size() - 16 + 4 * c, quarter[c]);
  gltf.doc["skins"].push_back({{"joints", {1, 0}}});
  gltf.doc["nodes"].push_back({{"name", "shown"}, {"mesh", 0}, {"skin", 1}});
  gltf.doc["scenes"][0]["nodes"] = {0, 3};
  Write("model.gltf", gltf.Text());
  ASSERT_TRUE(SampleOneFrame("model.gltf", "set").ok());
  ExampleSet set;
  const Status read = ReadExampleSet(Path("set/examples.json"), &set);
  ASSERT_TRUE(read.ok()) << read.message();
  ASSERT_EQ(set.examples.size(), 1u);
  for (uint32_t j = 0; j < set.rest.joint_count(); ++j) {
    const double z = set.examples[0].pose.euler_rad[3 * j + 2];
    if (set.rest.joints[j].name == "tip") EXPECT_NEAR(z, std::acos(-1.0) / 2, 1e-6);
    else EXPECT_NEAR(z, 0, 1e-9) << set.rest.joints[j].name;
  }
}

// The example-set format's own reading of a glTF mesh, POSITION of the first
// primitive, still holds where the rest's reading does not fit: a file with
// no nodes, and one whose node's mesh has a helper primitive beside it
// (more vertices than the rest). A file without scenes shows every node.
TEST_F(Hostile, GltfExampleMeshesKeepTheFormatsFirstPrimitiveReading) {
  TinyGltf gltf;
  json no_nodes = json::parse(gltf.Text());
  no_nodes.erase("nodes");
  no_nodes.erase("skins");
  no_nodes.erase("scenes");
  no_nodes.erase("scene");
  std::vector<double> positions;
  const Status bare = ReadGltfPositions(Write("bare.gltf", no_nodes.dump()), &positions, 3);
  ASSERT_TRUE(bare.ok()) << bare.message();
  EXPECT_EQ(positions, (std::vector<double>{0, 0, 0, 1, 0, 0, 0, 1, 0}));
  TinyGltf helper;
  json extra = helper.doc["meshes"][0]["primitives"][0];
  extra["mode"] = 0;  // points
  helper.doc["meshes"][0]["primitives"].push_back(extra);
  ASSERT_TRUE(ReadGltfPositions(Write("helper.gltf", helper.Text()), &positions, 0).ok());
  EXPECT_EQ(positions.size(), 18u);  // no count asked for: the node's mesh, both primitives
  std::vector<std::string> warnings;
  ASSERT_TRUE(ReadGltfPositions(Write("helper.gltf", helper.Text()), &positions, 3, &warnings).ok());
  EXPECT_EQ(positions, (std::vector<double>{0, 0, 0, 1, 0, 0, 0, 1, 0}));
  const std::string fallback = Path("helper.gltf") +
                               ": node 2's mesh has 6 vertices, not 3; POSITION of mesh 0, primitive 0 (3 vertices) "
                               "is read instead";
  EXPECT_EQ(warnings, std::vector<std::string>{fallback});
  // The fit is told: an example set's mesh warnings reach ExampleSet::warnings.
  ExampleSet set;
  const Status read = ReadExampleSet(
      Write("examples.json", Manifest({Example("a", json::object(), Path("helper.gltf"))}, Write("rest.gltf", TinyGltf().Text())).dump()),
      &set);
  ASSERT_TRUE(read.ok()) << read.message();
  EXPECT_EQ(set.warnings, std::vector<std::string>{fallback});
  TinyGltf unscened;
  unscened.doc.erase("scenes");
  unscened.doc.erase("scene");
  RestModel model;
  ASSERT_TRUE(ReadGltf(unscened, &model).ok());
  EXPECT_TRUE(model.warnings.empty()) << ::testing::PrintToString(model.warnings);
}

TEST_F(Hostile, GltfDefaultMorphWeightsAreApplied) {
  TinyGltf gltf;
  const int delta = gltf.AddVec3({0, 0, 0.5f, 0, 0, 0.5f, 0, 0, 0.5f});
  gltf.doc["meshes"][0]["primitives"][0]["targets"] = {{{"POSITION", delta}}};
  for (const bool node_weight : {false, true}) {
    gltf.doc["meshes"][0]["weights"] = {0.5};
    if (node_weight) gltf.doc["nodes"][2]["weights"] = {1.0};
    const double z = node_weight ? 0.5 : 0.25;
    RestModel model;
    const Status s = ReadGltf(gltf, &model);
    ASSERT_TRUE(s.ok()) << s.message();
    ASSERT_EQ(model.vertex_count(), 3u);
    for (uint32_t v = 0; v < 3; ++v) EXPECT_DOUBLE_EQ(model.positions[3 * v + 2], z) << v;
    EXPECT_EQ(std::count_if(model.warnings.begin(), model.warnings.end(),
                            [](const std::string& w) { return w.find("default morph weights") != std::string::npos; }),
              1);
    std::vector<double> positions;
    std::vector<std::string> warnings;
    ASSERT_TRUE(ReadGltfPositions(Write("example.gltf", gltf.Text()), &positions, 0, &warnings).ok());
    EXPECT_EQ(positions, model.positions);
    EXPECT_EQ(std::count_if(warnings.begin(), warnings.end(),
                            [&](const std::string& w) {
                              return w.starts_with(Path("example.gltf") + ": ") &&
                                     w.find("default morph weights") != std::string::npos;
                            }),
              1)
        << ::testing::PrintToString(warnings);
  }
  gltf.doc["meshes"][0]["weights"] = {0.5, 0.5};
  gltf.doc["nodes"][2].erase("weights");
  ExpectError(ReadGltf(gltf), {"has 1 morph targets for 2 default morph weights"});
}

// Which mesh is read: the skinned node the scene shows, not an earlier one
// no scene shows (said, with every other skinned mesh, in a warning); and an
// example glTF's positions come from the same node, all primitives.
TEST_F(Hostile, GltfMeshIsTheShownSkinnedNodesWithAllPrimitives) {
  TinyGltf gltf;
  const int shifted = gltf.AddVec3({1, 0, 0, 2, 0, 0, 1, 1, 0});  // the triangle moved 1 along x
  json second = gltf.doc["meshes"][0];
  second["primitives"][0]["attributes"]["POSITION"] = shifted;
  second["primitives"].push_back(second["primitives"][0]);  // two primitives: 6 vertices
  gltf.doc["meshes"].push_back(second);
  gltf.doc["nodes"].push_back({{"name", "shown"}, {"mesh", 1}, {"skin", 0}});
  gltf.doc["scenes"][0]["nodes"] = {0, 3};  // node 2 "body" is in no scene
  RestModel model;
  const Status s = ReadGltf(gltf, &model);
  ASSERT_TRUE(s.ok()) << s.message();
  ASSERT_EQ(model.vertex_count(), 6u);
  EXPECT_EQ(model.positions[0], 1.0);
  EXPECT_EQ(model.positions[9], 1.0);  // the second primitive's first vertex
  EXPECT_NE(std::find(model.warnings.begin(), model.warnings.end(),
                      Path("model.gltf") + ": node 2 \"body\" also has a skinned mesh; only node 3 \"shown\" is read"),
            model.warnings.end())
      << ::testing::PrintToString(model.warnings);
  std::vector<double> positions;
  std::vector<std::string> warnings;
  ASSERT_TRUE(ReadGltfPositions(Write("example.gltf", gltf.Text()), &positions, 0, &warnings).ok());
  EXPECT_EQ(positions, model.positions);
  EXPECT_EQ(warnings, std::vector<std::string>{Path("example.gltf") +
                                               ": node 2 \"body\" also has a skinned mesh; only node 3 \"shown\" is read"});
  // No scene shows a skinned node: the first is read, and that is said.
  gltf.doc["scenes"][0]["nodes"] = {0};
  ASSERT_TRUE(ReadGltf(gltf, &model).ok());
  EXPECT_EQ(model.vertex_count(), 3u);
  EXPECT_NE(std::find(model.warnings.begin(), model.warnings.end(),
                      Path("model.gltf") + ": node 2 \"body\" is read, though no scene shows it"),
            model.warnings.end())
      << ::testing::PrintToString(model.warnings);
}

// tinygltf quotes a bad data URI whole (cesium_man's, 338,000 characters, in
// one error line): the payload is cut to its first characters and length.
TEST_F(Hostile, GltfLoaderMessagesDoNotQuoteWholeBuffers) {
  TinyGltf gltf;
  gltf.buffer += std::string(3000, 'x');
  json d = json::parse(gltf.Text());
  d["buffers"][0]["byteLength"] = gltf.buffer.size() + 4;  // says more than the URI holds
  RestModel model;
  const Status s = ReadSkinnedGltf(Write("long.gltf", d.dump()), &model);
  ASSERT_FALSE(s.ok());
  EXPECT_LT(s.message().size(), 400u) << s.message();
  EXPECT_NE(s.message().find("long.gltf: cannot load glTF:"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("... (4" ), std::string::npos) << s.message();  // 4,xxx base64 characters
}

// JOINTS_n and WEIGHTS_n come in pairs: a WEIGHTS_1 without JOINTS_1 had
// been dropped silently (the mesh then skinned by JOINTS_0 alone).
// A zero NORMAL (glTF's are unit vectors) is said, with its count.
TEST_F(Hostile, GltfZeroNormalsAreSaid) {
  TinyGltf gltf;
  const int normals = gltf.AddVec3({0, 0, 1, 0, 0, 0, 0, 0, 1});
  gltf.doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = normals;
  RestModel model;
  ASSERT_TRUE(ReadGltf(gltf, &model).ok());
  EXPECT_EQ(model.warnings, std::vector<std::string>{Path("model.gltf") +
                                                     ": primitive 0: 1 vertices have a zero NORMAL (kept: their "
                                                     "skinned normals are zero)"});
}

TEST_F(Hostile, GltfUnpairedInfluenceSetsAreRefused) {
  for (const char* lone : {"WEIGHTS_1", "JOINTS_1"}) {
    TinyGltf gltf;
    gltf.doc["meshes"][0]["primitives"][0]["attributes"][lone] = std::string(lone) == "WEIGHTS_1" ? 2 : 1;
    ExpectError(ReadGltf(gltf), {"model.gltf", "JOINTS_1 and WEIGHTS_1 must come together"});
  }
}

TEST_F(Hostile, GltfAccessorCountTimesStrideOverflows) {
  TinyGltf gltf;
  // 0x40000001 u32 indices: count * 4 wraps to 4 in 32 bits; never allocated.
  gltf.doc["accessors"][3]["componentType"] = 5125;
  gltf.doc["accessors"][3]["count"] = 0x40000001;
  ExpectError(ReadGltf(gltf), {"accessor 3 (indices)", "1073741825 elements", "exceed the bufferView's 6 bytes"});
  // The same with a stride: count * 252 overflows 32 bits.
  gltf = TinyGltf();
  gltf.doc["bufferViews"][1]["byteStride"] = 252;
  gltf.doc["accessors"][1]["count"] = 0x01040000;
  ExpectError(ReadGltf(gltf), {"accessor 1 (JOINTS)", "exceed"});
  // Counts beyond 32 bits.
  gltf = TinyGltf();
  gltf.doc["accessors"][3]["count"] = uint64_t(1) << 40;
  ExpectError(ReadGltf(gltf), {"accessor 3 (indices)", "exceeds the uint32 range"});
}

TEST_F(Hostile, GltfOffsetsPastTheEnd) {
  TinyGltf gltf;
  gltf.doc["bufferViews"][2]["byteOffset"] = 100;  // 48 bytes from 100: past the 104-byte buffer
  ExpectError(ReadGltf(gltf), {"bufferView 2 (offset 100, length 48) exceeds its buffer of 104 bytes"});
  gltf = TinyGltf();
  gltf.doc["bufferViews"][0]["byteLength"] = uint64_t(1) << 62;
  ExpectError(ReadGltf(gltf), {"bufferView 0", "exceeds its buffer"});
  gltf = TinyGltf();
  gltf.doc["accessors"][0]["byteOffset"] = 36;  // past its 36-byte view
  ExpectError(ReadGltf(gltf), {"accessor 0 (POSITION)", "exceed the bufferView's 36 bytes"});
  gltf = TinyGltf();
  gltf.doc["bufferViews"][0]["buffer"] = 3;
  ExpectError(ReadGltf(gltf), {"refers to missing buffer 3"});
  gltf = TinyGltf();
  gltf.doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 17;
  ExpectError(ReadGltf(gltf), {"accessor 17 (POSITION) does not exist"});
}

TEST_F(Hostile, GltfNonFiniteValues) {
  for (const float bad : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    TinyGltf gltf;
    gltf.SetFloat(4 * 4, bad);  // POSITION of vertex 1, y
    ExpectError(ReadGltf(gltf), {"accessor 0 (POSITION)", "element 1 is not finite"});
    std::vector<double> positions;
    ExpectError(ReadGltfPositions(Write("positions.gltf", gltf.Text()), &positions), {"element 1 is not finite"});
    gltf = TinyGltf();
    gltf.SetFloat(48 + 4, bad);  // a weight
    ExpectError(ReadGltf(gltf), {"accessor 2 (WEIGHTS)", "not finite"});
  }
  {  // finite, but beyond the rig file's 1e8
    TinyGltf huge;
    huge.SetFloat(4 * 4, 2e8f);
    ExpectError(ReadGltf(huge), {"POSITION element 1 has a coordinate of 2e+08", "beyond +-1e8"});
    std::vector<double> positions;
    ExpectError(ReadGltfPositions(Write("huge.gltf", huge.Text()), &positions), {"huge.gltf", "POSITION element 1"});
  }
  // JSON has no NaN; 1e999 would be infinity, which tinygltf's JSON parser
  // refuses ("number overflow"). A NaN or infinite matrix in the buffer:
  TinyGltf gltf;
  gltf.doc["nodes"][0]["matrix"] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  gltf.doc["nodes"][0]["matrix"][12] = 1e308;
  gltf.doc["nodes"][0]["matrix"][13] = 1e308;
  RestModel model;
  Status s = ReadGltf(gltf, &model);
  EXPECT_TRUE(s.ok()) << s.message();  // huge but finite: accepted here (the fitter judges)
  gltf.doc["skins"][0]["inverseBindMatrices"] = 0;  // POSITION as MAT4: refused by type
  ExpectError(ReadGltf(gltf), {"inverseBindMatrices", "expected MAT4"});
  gltf = TinyGltf();
  std::string text = gltf.Text();
  const std::string translation = "\"translation\":[0,1,0]";
  ASSERT_NE(text.find(translation), std::string::npos);
  text.replace(text.find(translation), translation.size(), "\"translation\":[0,1e999,0]");
  ExpectError(ReadSkinnedGltf(Write("inf.gltf", text), &model), {"inf.gltf", "number overflow"});
}

TEST_F(Hostile, GltfJointIndicesOutOfRange) {
  TinyGltf gltf;
  gltf.buffer[36 + 4] = 9;  // vertex 1's first joint: skin joint 9 of 2
  ExpectError(ReadGltf(gltf), {"vertex 1 refers to joint 9 of a skin with 2 joints"});
  gltf = TinyGltf();
  gltf.doc["skins"][0]["joints"] = {0, 99};
  ExpectError(ReadGltf(gltf), {"skin joint 1 refers to missing node 99"});
  gltf = TinyGltf();
  gltf.doc["skins"][0]["joints"] = {0, -5};
  ExpectError(ReadGltf(gltf), {"refers to missing node -5"});
  gltf = TinyGltf();
  gltf.doc["nodes"][0]["children"] = {1, 42};
  ExpectError(ReadGltf(gltf), {"node 0 has missing child 42"});
}

TEST_F(Hostile, GltfCyclicHierarchies) {
  TinyGltf gltf;
  gltf.doc["nodes"][1]["children"] = {0};  // 0 > 1 > 0
  ExpectError(ReadGltf(gltf), {"cycle"});
  gltf = TinyGltf();
  gltf.doc["nodes"][0].erase("children");
  gltf.doc["nodes"][1]["children"] = {1};  // 1 > 1
  ExpectError(ReadGltf(gltf), {"cycle"});
  gltf = TinyGltf();
  gltf.doc["nodes"][2]["children"] = {1};  // two parents
  ExpectError(ReadGltf(gltf), {"node 1 has two parents"});
}

// A skin whose joints have several roots is valid glTF (e.g. a character and
// a prop in one skin): it is accepted, every root joint gets parent -1. A
// joint node that no scene lists is fine too: the skin, not the scene,
// defines the skeleton.
TEST_F(Hostile, GltfDisconnectedHierarchiesAreAccepted) {
  TinyGltf gltf;
  gltf.doc["nodes"][0].erase("children");  // root and tip: two separate roots
  gltf.doc["scenes"][0]["nodes"] = {0, 1, 2};
  RestModel model;
  Status s = ReadGltf(gltf, &model);
  ASSERT_TRUE(s.ok()) << s.message();
  ASSERT_EQ(model.joint_count(), 2u);
  EXPECT_EQ(model.joints[0].parent, -1);
  EXPECT_EQ(model.joints[1].parent, -1);

  gltf = TinyGltf();
  gltf.doc["scenes"][0]["nodes"] = {2};  // the joints are in no scene
  s = ReadGltf(gltf, &model);
  ASSERT_TRUE(s.ok()) << s.message();
  EXPECT_EQ(model.joints[1].parent, 0);
}

TEST_F(Hostile, GltfLimitsAreEnforced) {
  TinyGltf gltf;
  gltf.doc["accessors"][0]["count"] = runtime::kMaxVertices + 1;
  ExpectError(ReadGltf(gltf), {"more than 67108864 vertices (the vertex limit)"});
  std::vector<double> positions;
  ExpectError(ReadGltfPositions(Write("many.gltf", gltf.Text()), &positions),
              {"accessor 0 (POSITION): count 67108865 exceeds the vertex limit (67108864)"});
  // Primitives sharing one accessor: their total is what counts, checked
  // before anything is decoded.
  gltf = TinyGltf();
  gltf.doc["accessors"][0] = {{"componentType", 5126}, {"count", 1 << 20}, {"type", "VEC3"}};  // zeros
  json primitives = json::array();
  for (int p = 0; p < 65; ++p) primitives.push_back({{"attributes", {{"POSITION", 0}}}, {"mode", 0}});
  gltf.doc["meshes"][0]["primitives"] = primitives;
  ExpectError(ReadGltf(gltf), {"the mesh's primitives have more than 67108864 vertices"});
  // An accessor without a bufferView has no bytes behind its count.
  gltf = TinyGltf();
  gltf.doc["accessors"].push_back({{"componentType", 5126}, {"count", (1 << 20) + 1}, {"type", "VEC3"}});
  gltf.doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = 4;
  ExpectError(ReadGltf(gltf), {"accessor 4 (NORMAL): count 1048577 without a bufferView exceeds the limit "
                               "for zero-filled accessors (1048576)"});
  // Joints: the skin lists more than kMaxJoints (checked before the nodes).
  gltf = TinyGltf();
  gltf.doc["skins"][0]["joints"] = std::vector<int>(runtime::kMaxJoints + 1, 0);
  ExpectError(ReadGltf(gltf), {"skin has 65536 joints, more than the limit of 65535"});
  // Influence sets: JOINTS_0..JOINTS_8 (all the same accessor).
  gltf = TinyGltf();
  for (int n = 0; n <= 8; ++n) {
    gltf.doc["meshes"][0]["primitives"][0]["attributes"]["JOINTS_" + std::to_string(n)] = 1;
    gltf.doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_" + std::to_string(n)] = 2;
  }
  ExpectError(ReadGltf(gltf), {"more than 8 JOINTS_n sets"});
}

TEST_F(Hostile, GltfExternalBufferThatIsNotAFile) {
  TinyGltf gltf;
  fs::create_directories(dir_ / "buffer.bin");
  ASSERT_EQ(::mkfifo(Path("fifo.bin").c_str(), 0644), 0);
  for (const char* uri : {"buffer.bin", "fifo.bin", "missing.bin"}) {
    json doc = gltf.doc;
    doc["buffers"] = {{{"byteLength", gltf.buffer.size()}, {"uri", uri}}};
    RestModel model;
    const std::string path = Write("external.gltf", doc.dump());
    ExpectError(ReadSkinnedGltf(path, &model), {path});  // and no hang on the FIFO
  }
}

// --------------------------------------------------------------------- OBJ

TEST_F(Hostile, ObjAbsurdLines) {
  struct Case {
    std::string text, expected;
  };
  const std::string digits(1 << 20, '7');
  const Case cases[] = {
      {"v 1e999 0 0\n", ":1: vertex coordinate is out of range"},
      {"v 0 -1e999 0\n", ":1: vertex coordinate is out of range"},
      {"v 0 0 0\nv nan 0 0\n", ":2: vertex coordinate is not finite"},
      {"v inf 0 0\n", "not finite"},
      {"v -infinity 0 0\n", "not finite"},
      {"v " + digits + " 0 0\n", "out of range"},  // a 1 MB integer
      {"v 1 " + digits + "\n", "out of range"},
      {"v 1 2\n", "expected 3 numbers"},
      {"v 1 2 3x\n", "expected 3 numbers"},
      {std::string("v 1 \0 3\n", 8), "expected 3 numbers"},
      {"v\t\t\t\t\n", "expected 3 numbers"},
      {"f 1 2 3\nvt 0 0\n# v 1 2 3\n", "no vertices"},
      {std::string(1 << 20, '\n'), "no vertices"},
  };
  for (const Case& c : cases) {
    std::vector<double> positions;
    const std::string path = Write("absurd.obj", c.text);
    ExpectError(ReadObjPositions(path, &positions), {path, c.expected});
  }
  // A 1 MB number is still a number; extra numbers on a line are ignored.
  std::vector<double> positions;
  const Status ok = ReadObjPositions(Write("long.obj", "v 0." + digits + " 1 2 3 4 5 6\n"), &positions);
  ASSERT_TRUE(ok.ok()) << ok.message();
  EXPECT_EQ(positions.size(), 3u);
}

TEST_F(Hostile, ObjVertexLimitIsEnforced) {
  std::vector<double> positions;
  ASSERT_TRUE(internal::ParseObjPositions("v 0 0 0\nv 1 0 0\n", "m.obj", 2, &positions).ok());
  ExpectError(internal::ParseObjPositions("v 0 0 0\nv 1 0 0\nv 2 0 0\n", "m.obj", 2, &positions),
              {"m.obj:3: more than 2 vertices (the vertex limit)"});
  // ReadObjPositions applies runtime::kMaxVertices: a file that large (1.6 GB
  // of doubles) is not made here.
}

// ---------------------------------------------------------------- manifests

TEST_F(Hostile, ManifestNonFiniteNumbers) {
  // JSON cannot hold NaN or infinity: the literal NaN is invalid JSON, and
  // nlohmann::json refuses 1e999 (which would overflow to infinity) as a
  // number overflow. Either way the manifest is refused before any check of
  // ours; ReadNumbers' finiteness check is the second line of defence.
  const std::string base = Manifest({Example("a", TwistPose(15), kTwistArm + "/twist_015.obj")}).dump();
  struct Case {
    std::string from, to, expected;
  };
  const std::string euler = "\"euler\":[0,15,0]";
  const Case cases[] = {
      {euler, "\"euler\":[0,1e999,0]", "invalid JSON: [json.exception.out_of_range.406] number overflow parsing '1e999'"},
      {euler, "\"euler\":[-1e999,0,0]", "number overflow parsing '-1e999'"},
      {euler, "\"euler\":[0,NaN,0]", "invalid JSON"},
      {euler, "\"euler\":[0,Infinity,0]", "invalid JSON"},
      {euler, "\"euler\":[0,15,0],\"translation\":[1e999,0,0]", "number overflow"},
      {euler, "\"rotation\":[0,0,1e999,1]", "number overflow"},
      {"\"version\":1", "\"version\":1e999", "number overflow"},
      {euler, "\"euler\":[0,\"15\",0]", "\"euler\" must be an array of 3 finite numbers"},
      {euler, "\"euler\":[0,15]", "\"euler\" must be an array of 3 finite numbers"},
  };
  for (const Case& c : cases) {
    std::string text = base;
    ASSERT_NE(text.find(c.from), std::string::npos) << text;
    text.replace(text.find(c.from), c.from.size(), c.to);
    ExampleSet set;
    const std::string path = Write("examples.json", text);
    ExpectError(ReadExampleSet(path, &set), {path, c.expected});
  }
  // Finite but absurd: the pose would overflow once posed.
  const json absurd = Manifest({Example("a", TwistPose(0), kTwistArm + "/twist_000.obj"),
                                Example("b", {{"forearm", {{"euler", {0, 1e300, 0}}, {"translation", {1e300, 0, 0}}}}},
                                        kTwistArm + "/twist_050.obj")});
  const CliRun run = RunCli("fit " + Write("absurd.json", absurd.dump()) + " -o " + Path("x.rig"));
  // Refused by the reader, naming the file (issue 16: the fitter's error did not).
  ExpectCliError(run, "absurd.json", "example \"b\": joint \"forearm\": \"euler\" angle 1e+300 is beyond +-1e6 degrees");
  EXPECT_FALSE(fs::exists(Path("x.rig")));
  // An OBJ example mesh with a non-finite coordinate, through the program.
  const std::string obj = Write("bad.obj", "v 0 0 0\nv 1e999 0 0\n");
  const std::string manifest = Write("examples.json", Manifest({Example("a", TwistPose(15), obj)}).dump());
  ExpectCliError(RunCli("fit " + manifest + " -o " + Path("x.rig")), obj + ":2", "out of range");
}

TEST_F(Hostile, ManifestExampleMeshWithWrongVertexCount) {
  const std::string obj = Write("three.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n");
  ExpectError(ReadManifest(Manifest({Example("a", TwistPose(0), obj)})),
              {"example \"a\"", obj, "has 3 vertices, the rest mesh has"});
  const std::string manifest = Write("examples.json", Manifest({Example("a", TwistPose(0), obj)}).dump());
  ExpectCliError(RunCli("fit " + manifest + " -o " + Path("x.rig")), obj, "has 3 vertices");
}

TEST_F(Hostile, ManifestUnknownJointNames) {
  const std::string mesh = kTwistArm + "/twist_015.obj";
  ExpectError(ReadManifest(Manifest({Example("a", {{"elbow", {{"euler", {0, 1, 0}}}}}, mesh)})),
              {"example \"a\"", "unknown joint \"elbow\""});
  ExpectError(ReadManifest(Manifest({Example("a", {{"#99", {{"euler", {0, 1, 0}}}}}, mesh)})),
              {"no joint \"#99\": the skin has 3 joints"});
  ExpectError(ReadManifest(Manifest({Example("a", {{"#99999999999999999999", {{"euler", {0, 1, 0}}}}}, mesh)})),
              {"unknown joint"});
  ExpectError(ReadManifest(Manifest({Example("a", {{"", {{"euler", {0, 1, 0}}}}}, mesh)})), {"unknown joint \"\""});
}

TEST_F(Hostile, ManifestEmptyExampleList) {
  ExpectError(ReadManifest(Manifest(json::array())), {"\"examples\" is empty"});
  const std::string manifest = Write("examples.json", Manifest(json::array()).dump());
  ExpectCliError(RunCli("fit " + manifest + " -o " + Path("x.rig")), manifest, "\"examples\" is empty");
}

TEST_F(Hostile, ManifestExampleCountLimit) {
  // 100,001 entries: refused before any entry is read.
  json examples = json::array();
  for (int i = 0; i <= 100000; ++i) examples.push_back(json::object());
  ExpectError(ReadManifest(Manifest(examples)), {"\"examples\" has 100001 entries, more than the limit of 100000"});
  json manifest = Manifest({Example("a", TwistPose(15), kTwistArm + "/twist_015.obj")});
  manifest["holdout"] = examples;
  ExpectError(ReadManifest(manifest), {"\"holdout\" has 100001 entries"});
}

// Every example in one pose: nothing to fit an FFD driver to. The fitter
// refuses it (fit_pipeline) rather than producing garbage.
TEST_F(Hostile, RankDeficientExamplesAllInOnePose) {
  const json manifest = Manifest({Example("a", TwistPose(15), kTwistArm + "/twist_015.obj"),
                                  Example("b", TwistPose(15), kTwistArm + "/twist_050.obj"),
                                  Example("c", TwistPose(15), kTwistArm + "/twist_100.obj")});
  const std::string path = Write("examples.json", manifest.dump());
  const CliRun run = RunCli("fit " + path + " -o " + Path("x.rig"));
  EXPECT_NE(run.exit_code, 0) << run.output;
  EXPECT_NE(run.exit_code, -1) << run.output;
  EXPECT_NE(run.output.find("skinffd: error: "), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("same pose"), std::string::npos) << run.output;
  EXPECT_FALSE(fs::exists(Path("x.rig")));
}

TEST_F(Hostile, ManifestPointingAtItselfOrADirectory) {
  const std::string mesh = kTwistArm + "/twist_015.obj";
  // Itself as a mesh: not a mesh format.
  ExpectError(ReadManifest(Manifest({Example("a", TwistPose(0), Path("examples.json"))})),
              {"unsupported mesh format"});
  // A manifest named .obj naming itself: read as an OBJ without vertices.
  ExpectError(ReadManifest(Manifest({Example("a", TwistPose(0), Path("self.obj"))}), "self.obj"),
              {"self.obj: has no vertices"});
  // A manifest named .gltf as its own rest model, and as its own mesh.
  ExpectError(ReadManifest(Manifest({Example("a", TwistPose(0), mesh)}, "self.gltf"), "self.gltf"),
              {"self.gltf: cannot load glTF"});
  ExpectError(ReadManifest(Manifest({Example("a", TwistPose(0), "self.gltf")}), "self.gltf"),
              {"self.gltf: cannot load glTF"});
  // Directories as meshes and as the rest model; a FIFO (must not hang).
  fs::create_directories(dir_ / "folder.obj");
  ExpectError(ReadManifest(Manifest({Example("a", TwistPose(0), Path("folder.obj"))})), {"folder.obj: is a directory"});
  ExpectError(ReadManifest(Manifest({Example("a", TwistPose(0), "")})), {"unsupported mesh format"});
  ExpectError(ReadManifest(Manifest({Example("a", TwistPose(0), mesh)}, dir_.string())), {"is a directory"});
  ASSERT_EQ(::mkfifo(Path("fifo.obj").c_str(), 0644), 0);
  ExpectError(ReadManifest(Manifest({Example("a", TwistPose(0), Path("fifo.obj"))})),
              {"fifo.obj: is not a regular file"});
  // Through the program: the manifest itself a directory or a FIFO.
  ExpectCliError(RunCli("fit " + Path("fifo.obj") + " -o " + Path("x.rig")), "fifo.obj", "");
  const std::string directory = (dir_ / "folder.obj").string();
  EXPECT_NE(RunCli("fit " + directory + " -o " + Path("x.rig")).exit_code, 0);
}

// ------------------------------------------------------------ atomic writes

// Runs `body` in a child process and returns its exit status (the child
// leaves with _exit, so no test-framework or leak-check teardown runs there).
int InChild(const std::function<int()>& body) {
  const pid_t pid = ::fork();
  if (pid == 0) ::_exit(body());
  int status = 0;
  ::waitpid(pid, &status, 0);
  return status;
}

TEST_F(Hostile, WriteFailingMidwayLeavesTheExistingFile) {
  const std::string path = Path("out.rig");
  const std::string old_contents = "the old file, which must survive";
  ASSERT_TRUE(WriteFileAtomically(path, old_contents).ok());
  testing::SyntheticRigOptions options;
  options.vertices = 20000;
  const fitter::BakedRig big = testing::MakeSyntheticBakedRig(options);
  std::string big_bytes;
  ASSERT_TRUE(SerializeRig(big.view(), big.extras, &big_bytes).ok());
  ASSERT_GT(big_bytes.size(), 100000u);

  // The child may write at most 8 KB per file; SIGXFSZ is ignored so that
  // write(2) fails with EFBIG instead of killing it.
  auto limited = [](const std::function<Status()>& write) {
    return [write] {
      const rlimit limit{8192, 8192};
      if (::setrlimit(RLIMIT_FSIZE, &limit) != 0) return 2;
      ::signal(SIGXFSZ, SIG_IGN);
      const Status s = write();
      if (s.ok()) return 3;
      return s.message().find("write failed") != std::string::npos ? 0 : 4;
    };
  };
  int status = InChild(limited([&] { return WriteFileAtomically(path, std::string(1 << 20, 'x')); }));
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  EXPECT_EQ(ReadBack(path), old_contents);
  EXPECT_EQ(DirectoryEntries(), std::vector<std::string>{"out.rig"});  // no temporary file left

  status = InChild(limited([&] { return WriteRigFile(path, big.view(), big.extras); }));
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  EXPECT_EQ(ReadBack(path), old_contents);
  EXPECT_EQ(DirectoryEntries(), std::vector<std::string>{"out.rig"});

  // Without the limit the same write succeeds and replaces the file.
  ASSERT_TRUE(WriteRigFile(path, big.view(), big.extras).ok());
  EXPECT_EQ(ReadBack(path), big_bytes);
  EXPECT_EQ(DirectoryEntries(), std::vector<std::string>{"out.rig"});
}

// SIGKILL during a large write: the target keeps its old bytes. The killed
// process cannot clean up, so its temporary file (out.rig.tmp-*) may remain:
// that is allowed (the next successful write does not depend on it).
TEST_F(Hostile, WriteKilledMidwayLeavesTheExistingFile) {
  const std::string path = Path("out.rig");
  const std::string old_contents = "old rig bytes";
  ASSERT_TRUE(WriteFileAtomically(path, old_contents).ok());
  const pid_t pid = ::fork();
  if (pid == 0) {
    const std::string big(200u << 20, 'n');  // 200 MB
    ::_exit(WriteFileAtomically(path, big).ok() ? 0 : 1);
  }
  // Kill the child as soon as its temporary file holds some bytes.
  bool killed = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (!killed && std::chrono::steady_clock::now() < deadline) {
    for (const auto& e : fs::directory_iterator(dir_)) {
      std::error_code ec;
      if (e.path().filename().string().rfind("out.rig.tmp-", 0) == 0 && fs::file_size(e.path(), ec) > 0 && !ec) {
        ::kill(pid, SIGKILL);
        killed = true;
        break;
      }
    }
    if (!killed) std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
  if (!killed) ::kill(pid, SIGKILL);
  int status = 0;
  ::waitpid(pid, &status, 0);
  ASSERT_TRUE(killed) << "the temporary file never appeared";
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL)
      << "the child finished its 200 MB write before it could be killed";
  EXPECT_EQ(ReadBack(path), old_contents);
  // Only the target and possibly the killed writer's temporary file.
  for (const std::string& name : DirectoryEntries())
    EXPECT_TRUE(name == "out.rig" || name.rfind("out.rig.tmp-", 0) == 0) << name;
  // A later write succeeds regardless.
  ASSERT_TRUE(WriteFileAtomically(path, "new").ok());
  EXPECT_EQ(ReadBack(path), "new");
}

TEST_F(Hostile, ReadersRefuseNonRegularFiles) {
  std::vector<char> bytes;
  ExpectError(ReadWholeFile(dir_.string(), &bytes), {"is a directory"});
  ASSERT_EQ(::mkfifo(Path("fifo").c_str(), 0644), 0);
  ExpectError(ReadWholeFile(Path("fifo"), &bytes), {"is not a regular file"});
  ExpectError(ReadWholeFile("/dev/zero", &bytes), {"/dev/zero: is not a regular file"});
  RigFile rig;
  ExpectError(RigFile::Load(Path("fifo"), &rig), {"is not a regular file"});
}

// ---------------------------------------------------- fuzzing regressions

// Every input under tests/data/hostile/<target>/ (fuzzer findings and the
// hostile files behind fixed bugs; see tests/fuzz/README.md) is read as its
// fuzz target reads it, without a crash, and refused with an error unless its
// name contains ".accepted".
// ------------------------------------------------- round two (issue 16)

TEST_F(Hostile, JsonDepthIsBoundedBeforeParsing) {
  // The bound itself, against hand-built text: brackets in strings do not count.
  EXPECT_TRUE(CheckJsonDepth(std::string(512, '[') + std::string(512, ']')).ok());
  ExpectError(CheckJsonDepth(std::string(513, '[') + std::string(513, ']')), {"more than 512 deep", "byte 512"});
  EXPECT_TRUE(CheckJsonDepth("{\"a\": \"" + std::string(2000, '[') + "\\\"[\"}").ok());
  // 20,000 arrays deep in a glTF's extras crashed tinygltf (stack overflow),
  // in `examples` and in every command reading a manifest's rest model.
  const std::string deep = std::string(20000, '[') + std::string(20000, ']');
  std::string text = TinyGltf().Text();
  text.insert(1, "\"extras\": " + deep + ",");
  const std::string gltf = Write("deep.gltf", text);
  RestModel model;
  ExpectError(ReadSkinnedGltf(gltf, &model), {"deep.gltf", "more than 512 deep"});
  ExpectCliError(RunCli("examples --from-gltf " + gltf + " --frames 2 -o " + Path("set")), "deep.gltf",
                 "more than 512 deep");
  std::string manifest = Manifest({Example("a", TwistPose(0), kTwistArm + "/twist_000.obj")}).dump();
  manifest.insert(1, "\"extras\": " + deep + ",");
  ExpectError(ReadExampleSet(Write("examples.json", manifest), nullptr), {"examples.json", "more than 512 deep"});
}

TEST_F(Hostile, AnimationAccessorCountIsCheckedBeforeAllocating) {
  // A sampler input claiming 2^31 - 1 keys in a 4-byte view: the reader
  // allocated 16 GB before checking the count against its bytes.
  TinyGltf gltf;
  gltf.AddRotationKey(2147483647);
  const std::string path = Write("animated.gltf", gltf.Text());
  SkinAnimation animation;
  ExpectError(SkinAnimation::Load(path, 0, &animation), {"animated.gltf", "count 2147483647 exceeds the keyframe limit"});
  // Under the limit, the count is checked against the view's 4 bytes before
  // 16 million keys are allocated.
  gltf.doc["accessors"][4]["count"] = 16000000;
  ExpectError(SkinAnimation::Load(Write("animated.gltf", gltf.Text()), 0, &animation),
              {"animated.gltf", "16000000 elements", "exceed the bufferView's 4 bytes"});
  // The same file with a true count loads: the check is the count's, not the layout's.
  gltf.doc["accessors"][4]["count"] = 1;
  EXPECT_TRUE(SkinAnimation::Load(Write("animated.gltf", gltf.Text()), 0, &animation).ok());
}

TEST_F(Hostile, GltfRequiringAnUnreadExtensionIsRefused) {
  TinyGltf gltf;
  gltf.doc["extensionsUsed"] = {"KHR_draco_mesh_compression"};
  gltf.doc["extensionsRequired"] = {"KHR_draco_mesh_compression"};
  ExpectError(ReadGltf(gltf), {"model.gltf", "KHR_draco_mesh_compression", "does not read"});
  // One that only changes materials does not touch the skinning.
  gltf.doc["extensionsUsed"] = {"KHR_materials_unlit"};
  gltf.doc["extensionsRequired"] = {"KHR_materials_unlit"};
  EXPECT_TRUE(ReadGltf(gltf).ok());
}

TEST_F(Hostile, ManifestPoseBoundsAndNamesNameTheFile) {
  const std::string mesh = kTwistArm + "/twist_015.obj";
  ExpectError(ReadManifest(Manifest({Example("a", {{"forearm", {{"euler", {0, 1e300, 0}}}}}, mesh)})),
              {"examples.json", "forearm", "1e+300 is beyond +-1e6 degrees"});
  ExpectError(ReadManifest(Manifest({Example("a", {{"forearm", {{"translation", {1e39, 0, 0}}}}}, mesh)})),
              {"examples.json", "forearm", "1e+39 is beyond +-1e8"});
  EXPECT_TRUE(ReadManifest(Manifest({Example("a", {{"forearm", {{"euler", {0, 9e5, 0}}}}}, mesh)})).ok());
  ExpectError(ReadManifest(Manifest({Example(std::string("a\0b", 3), TwistPose(15), mesh)})),
              {"examples.json", "control character (byte 0)"});
  ExpectError(ReadManifest(Manifest({Example("a\x1b[31m", TwistPose(15), mesh)})), {"control character (byte 27)"});
}

TEST_F(Hostile, ManifestKeyGivenTwice) {
  const std::string mesh = kTwistArm + "/twist_015.obj";
  const std::string rest = kTwistArm + "/rest.gltf";
  // A joint posed twice in one pose, and a second "examples" list.
  const std::string twice =
      R"({"format": "skinffd-examples", "version": 1, "rest": ")" + rest +
      R"(", "examples": [{"name": "a", "mesh": ")" + mesh +
      R"(", "pose": {"forearm": {"euler": [0, 15, 0]}, "forearm": {"euler": [0, 90, 0]}}}]})";
  ExampleSet set;
  ExpectError(ReadExampleSet(Write("twice.json", twice), &set), {"twice.json", "\"forearm\"", "appears twice"});
  const std::string lists = R"({"format": "skinffd-examples", "version": 1, "rest": ")" + rest +
                            R"(", "examples": [{"name": "a", "mesh": ")" + mesh +
                            R"(", "pose": {"forearm": {"euler": [0, 15, 0]}}}], "examples": []})";
  ExpectError(ReadExampleSet(Write("lists.json", lists), &set), {"lists.json", "\"examples\"", "appears twice"});
  // The same key in two different objects is fine.
  const std::string fine = R"({"format": "skinffd-examples", "version": 1, "rest": ")" + rest +
                           R"(", "examples": [{"name": "a", "mesh": ")" + mesh +
                           R"(", "pose": {"forearm": {"euler": [0, 15, 0]}}}, {"name": "b", "mesh": ")" + mesh +
                           R"(", "pose": {"forearm": {"euler": [0, 15, 0]}}}]})";
  EXPECT_TRUE(ReadExampleSet(Write("fine.json", fine), &set).ok());
}

// A copy of the twist-arm set in the test's folder, and a weights-only rig of it.
struct CopiedSet {
  std::string folder, manifest, rig;
};
CopiedSet CopyTwistArm(const fs::path& dir) {
  CopiedSet c{(dir / "set").string(), (dir / "set" / "examples.json").string(), (dir / "arm.rig").string()};
  fs::copy(kTwistArm, c.folder, fs::copy_options::recursive);
  EXPECT_EQ(RunCli("fit " + c.manifest + " -o " + c.rig + " --ffd-solver none").exit_code, 0);
  return c;
}

// Whether `text` is well-formed UTF-8 (no cut or stray continuation bytes).
bool IsUtf8(const std::string& text) {
  for (size_t i = 0; i < text.size();) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    const size_t length = c < 0x80 ? 1 : (c >> 5) == 6 ? 2 : (c >> 4) == 14 ? 3 : (c >> 3) == 30 ? 4 : 0;
    if (length == 0 || i + length > text.size()) return false;
    for (size_t k = 1; k < length; ++k)
      if ((static_cast<unsigned char>(text[i + k]) & 0xC0) != 0x80) return false;
    i += length;
  }
  return true;
}

// Pose names of any length and content reach the HTML report whole: a 450-
// byte name of markup characters once cut its element short (a fixed
// printf buffer), and the rest of the chart was lost. Labels are shortened
// on a character boundary, the full name kept in the tooltip.
TEST_F(Hostile, ReportHtmlKeepsLongAndMarkupNamesWhole) {
  const CopiedSet set = CopyTwistArm(dir_);
  const std::string markup = std::string(300, 'L') + std::string(150, '&') + "<b>\"x\"</b>";
  std::string accented = "a";
  for (int i = 0; i < 60; ++i) accented += "\u00e9";
  {
    std::ifstream in(set.manifest);
    json manifest = json::parse(in);
    manifest["examples"][0]["name"] = markup;
    manifest["examples"][1]["name"] = accented;
    std::ofstream(set.folder + "/named.json") << manifest.dump();
  }
  const std::string html_path = Path("report.html");
  ASSERT_EQ(RunCli("fit " + set.folder + "/named.json -o " + Path("named.rig") + " --ffd-solver none --report-html " +
                   html_path)
                .exit_code,
            0);
  const std::string html = ReadBack(html_path);
  EXPECT_TRUE(IsUtf8(html));
  auto count = [&](const std::string& what) {
    size_t n = 0;
    for (size_t at = html.find(what); at != std::string::npos; at = html.find(what, at + 1)) ++n;
    return n;
  };
  // Every pose has its bar, the last one included, and every element closes.
  EXPECT_EQ(count("fill=\"#3567a8\"><title>"), 5u);
  EXPECT_NE(html.find(">twist_100<"), std::string::npos);
  EXPECT_EQ(count("<title>"), count("</title>"));
  EXPECT_EQ(count("<text"), count("</text>"));
  std::string escaped_markup = std::string(300, 'L');
  for (int i = 0; i < 150; ++i) escaped_markup += "&amp;";
  escaped_markup += "&lt;b&gt;&quot;x&quot;&lt;/b&gt;";
  EXPECT_NE(html.find("<title>" + escaped_markup + "</title>"), std::string::npos);
  EXPECT_NE(html.find("<title>" + accented + "</title>"), std::string::npos);
  EXPECT_NE(html.find(std::string(40, 'L') + "\u2026<"), std::string::npos);
  // 'a' and 19 whole e-acutes fit in 40 bytes: the 20th is not cut in two.
  std::string label = "a";
  for (int i = 0; i < 19; ++i) label += "\u00e9";
  EXPECT_NE(html.find("</title>" + label + "\u2026</text>"), std::string::npos);
  EXPECT_EQ(html.find("<script"), std::string::npos);
}

// --memory-limit bounds building a lattice's problem too, not only its
// normal equations: a 16^3 Bernstein lattice (its support every control
// point of every vertex, about 1 GB on twist-arm) is refused before any of
// it is built, and a search skips the lattices over the limit, saying so.
TEST_F(Hostile, MemoryLimitBoundsBuildingTheLattice) {
  const std::string set = kTwistArm + "/examples.json";
  // Refused once the weights are fitted (their progress comes first).
  const CliRun big = RunCli("fit " + set + " -o " + Path("big.rig") +
                            " --lattice 16x16x16 --lattice-basis bernstein --ffd-model linear --ffd-smoothness 0 "
                            "--refine 0 --memory-limit 16");
  EXPECT_EQ(big.exit_code, 1) << big.output;
  EXPECT_NE(big.output.find("skinffd: error: FFD bernstein lattice 16x16x16: its problem needs up to "),
            std::string::npos)
      << big.output;
  EXPECT_NE(big.output.find("to build, over the memory limit of 16.00 MiB (--memory-limit"), std::string::npos)
      << big.output;
  EXPECT_FALSE(fs::exists(Path("big.rig")));
  const CliRun searched = RunCli("fit " + set + " -o " + Path("small.rig") + " --refine 0 --memory-limit 16");
  ASSERT_EQ(searched.exit_code, 0) << searched.output;
  EXPECT_NE(searched.output.find("to build, over the memory limit of 16.00 MiB"), std::string::npos) << searched.output;
  EXPECT_NE(searched.output.find("memory limit reached"), std::string::npos) << searched.output;
}

TEST_F(Hostile, OutputsNeverReplaceInputs) {
  const CopiedSet set = CopyTwistArm(dir_);
  std::map<std::string, std::string> before;
  for (const auto& e : fs::directory_iterator(set.folder)) before[e.path().string()] = ReadBack(e.path().string());
  const std::string rig_bytes = ReadBack(set.rig);
  // eval into the set's own folder would replace its target meshes.
  ExpectCliError(RunCli("eval " + set.rig + " --examples " + set.manifest + " --out-dir " + set.folder),
                 "twist_000.obj", "is an input");
  // fit over its own manifest, export over its own rig, and through a link.
  ExpectCliError(RunCli("fit " + set.manifest + " -o " + set.manifest + " --ffd-solver none"), "examples.json",
                 "is an input");
  ExpectCliError(RunCli("export " + set.rig + " -o " + set.rig), "arm.rig", "is an input");
  fs::create_symlink(set.rig, dir_ / "link.gltf");
  ExpectCliError(RunCli("export " + set.rig + " -o " + Path("link.gltf")), "link.gltf", "is an input");
  // export --examples over one of the set's meshes, here a glTF (the rest
  // pose's mesh given as the rest file's copy): it had been replaced.
  fs::copy_file(set.folder + "/rest.gltf", set.folder + "/mesh_000.gltf");
  {
    std::ifstream in(set.manifest);
    json manifest = json::parse(in);
    ASSERT_EQ(manifest["examples"][0]["name"], "twist_000");
    manifest["examples"][0]["mesh"] = "mesh_000.gltf";
    std::ofstream(set.folder + "/gltf_mesh.json") << manifest.dump();
  }
  before[set.folder + "/mesh_000.gltf"] = ReadBack(set.folder + "/mesh_000.gltf");
  ExpectCliError(RunCli("export " + set.rig + " -o " + set.folder + "/mesh_000.gltf --examples " + set.folder +
                        "/gltf_mesh.json"),
                 "mesh_000.gltf", "is an input");
  for (const auto& [path, bytes] : before) EXPECT_EQ(ReadBack(path), bytes) << path;
  EXPECT_EQ(ReadBack(set.rig), rig_bytes);
  // A file of another kind is not replaced unless asked.
  const std::string notes = Write("notes.rig", "my notes, not a rig\n");
  ExpectCliError(RunCli("fit " + set.manifest + " -o " + notes + " --ffd-solver none"), "notes.rig",
                 "not a rig file");
  EXPECT_EQ(ReadBack(notes), "my notes, not a rig\n");
  EXPECT_EQ(RunCli("--force fit " + set.manifest + " -o " + notes + " --ffd-solver none").exit_code, 0);
  RigFile replaced;
  EXPECT_TRUE(RigFile::Load(notes, &replaced).ok());
  // Replacing a rig with a rig is what -o is for.
  EXPECT_EQ(RunCli("fit " + set.manifest + " -o " + set.rig + " --ffd-solver none").exit_code, 0);
  // A file is told by its content, not its first byte: a shell script where
  // eval's OBJ goes, an SVG where the HTML report goes, are not replaced;
  // and a refused eval leaves no folder behind.
  fs::create_directories(dir_ / "out");
  const std::string script = Write("out/twist_000.obj", "#!/bin/sh\necho keep me\n");
  ExpectCliError(RunCli("eval " + set.rig + " --examples " + set.manifest + " --out-dir " + Path("out")),
                 "twist_000.obj", "is not an OBJ file");
  EXPECT_EQ(ReadBack(script), "#!/bin/sh\necho keep me\n");
  // A file whose first 4 KiB hold no whole line is no OBJ either.
  fs::remove(script);
  const std::string one_line = Write("out/twist_015.obj", std::string(10000, 'a') + "\n");
  ExpectCliError(RunCli("eval " + set.rig + " --examples " + set.manifest + " --out-dir " + Path("out")),
                 "twist_015.obj", "is not an OBJ file");
  EXPECT_EQ(ReadBack(one_line), std::string(10000, 'a') + "\n");
  fs::remove(one_line);
  Write("out/twist_000.obj", "#!/bin/sh\necho keep me\n");
  EXPECT_EQ(DirectoryEntries("out"), std::vector<std::string>{"twist_000.obj"});
  const std::string svg = Write("chart.html", "<svg xmlns=\"http://www.w3.org/2000/svg\"></svg>\n");
  ExpectCliError(RunCli("fit " + set.manifest + " -o " + Path("new.rig") + " --ffd-solver none --report-html " + svg),
                 "chart.html", "is not an HTML file");
  EXPECT_FALSE(fs::exists(Path("new.rig")));
  {
    std::ifstream in(set.manifest);
    json manifest = json::parse(in);
    manifest["examples"][0]["name"] = "sub/twist";
    std::ofstream(set.folder + "/named.json") << manifest.dump();
  }
  ExpectCliError(RunCli("eval " + set.rig + " --examples " + set.folder + "/named.json --out-dir " + Path("never")),
                 "named.json", "cannot be used as a file name");
  EXPECT_FALSE(fs::exists(Path("never")));
  // An eval output from before is replaced by the next eval.
  ASSERT_EQ(RunCli("eval " + set.rig + " --examples " + set.manifest + " --out-dir " + Path("again")).exit_code, 0);
  EXPECT_EQ(RunCli("eval " + set.rig + " --examples " + set.manifest + " --out-dir " + Path("again")).exit_code, 0);
  // Every output's folder is checked before the fit runs: a report into a
  // folder that does not exist refuses the command, the rig untouched.
  ExpectCliError(RunCli("fit " + set.manifest + " -o " + Path("fresh.rig") + " --ffd-solver none --report " +
                        Path("no/such/folder/report.json")),
                 "report.json", "does not exist");
  EXPECT_FALSE(fs::exists(Path("fresh.rig")));
  // A glTF output must say which glTF it is.
  ExpectCliError(RunCli("export " + set.rig + " -o " + Path("out.txt")), "out.txt", "must end in .gltf");
}

TEST_F(Hostile, SweepOfAHugeAngleIsBounded) {
  const CopiedSet set = CopyTwistArm(dir_);
  const std::string rig = Path("linear.rig");
  ASSERT_EQ(RunCli("fit " + set.manifest + " -o " + rig +
                   " --lattice 1x1x1 --lattice-basis bernstein --ffd-model linear --ffd-smoothness 0 --refine 0")
                .exit_code,
            0);
  // One example at 900,000 degrees (the reader refuses beyond 1e6): the
  // sweep grew a key every 5 degrees to the angle read (1e9 degrees: 1.6 GB).
  std::ifstream in(set.manifest);
  json manifest = json::parse(in);
  manifest["examples"][1]["pose"]["forearm"]["euler"] = {0, 9e5, 0};
  const std::string huge = (fs::path(set.folder) / "huge.json").string();
  std::ofstream(huge) << manifest.dump();
  const std::string out = Path("sweep.glb");
  const CliRun run = RunCli("export " + rig + " -o " + out + " --examples " + huge + " --animation");
  ASSERT_EQ(run.exit_code, 0) << run.output;
  // The mesh and its one morph target are about 120 kB; the sweep over one
  // turn at most 217 keys of 3 joints (a few kB).
  EXPECT_LT(fs::file_size(out), 400u * 1024) << run.output;
  // The exporter bounds a range it is handed, whatever its caller read: a
  // sweep over [-1e7, 1e7] radians is one turn's keys.
  const fitter::BakedRig synthetic = testing::MakeSyntheticBakedRig({});
  GltfExportOptions options;
  options.sweep = true;
  std::string turn, wide;
  options.driver_ranges = {{-3.14159, 3.14159}};
  ASSERT_TRUE(SerializeRigAsGltf(synthetic.view(), options, true, &turn).ok());
  options.driver_ranges = {{-1e7, 1e7}};
  ASSERT_TRUE(SerializeRigAsGltf(synthetic.view(), options, true, &wide).ok());
  EXPECT_LE(wide.size(), turn.size() + 64);
}

TEST_F(Hostile, ArgumentErrorsAreOneLine) {
  const std::string set = kTwistArm + "/examples.json", rig = Path("x.rig");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --lattic 2x2x2"), "--lattic", "did you mean --lattice?");
  ExpectCliError(RunCli("--threads 100000 fit " + set + " -o " + rig), "--threads", "not in range");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --lattice 4294967297x3x1"), "4294967297x3x1",
                 "divisions must be 1..16");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --ffd-ridge nan"), "--ffd-ridge", "not a finite number");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --ffd-smoothness inf"), "--ffd-smoothness", "number >= 0");
  ExpectCliError(RunCli("fit"), "examples", "required");
  // A misspelt command or joint gets the nearest name; a misspelt option
  // before a value no longer reads the value as the manifest.
  ExpectCliError(RunCli("fitt " + set + " -o " + rig), "unknown command 'fitt' (did you mean fit?)",
                 "the commands are fit, eval, inspect, examples, export");
  ExpectCliError(RunCli("--threads 1 zzz"), "unknown command 'zzz'", "the commands are");
  ExpectCliError(RunCli("fit --lattise 2x2x2 " + set + " -o " + rig), "unknown option --lattise for fit",
                 "did you mean --lattice?");
  ExpectCliError(RunCli("--thread 2 fit " + set + " -o " + rig), "unknown option --thread",
                 "did you mean --threads?");
  // What the parser takes stays taken: a value that starts with "--", the
  // program's flags and options before the command, "--x=value".
  const std::string odd = "--skinffd-test-" + std::to_string(::getpid()) + ".json";  // in the working folder
  const CliRun odd_value = RunCli("--force --threads=1 fit " + set + " -o " + rig + " --ffd-solver none --report " + odd);
  EXPECT_EQ(odd_value.exit_code, 0) << odd_value.output;
  EXPECT_TRUE(fs::exists(odd)) << odd_value.output;
  fs::remove(odd);
  fs::remove(rig);
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --driver forarm:y"), "--driver forarm:y",
                 "unknown joint \"forarm\" (did you mean \"forearm\"?)");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --driver spine:y"), "unknown joint \"spine\"",
                 "the rest skeleton has 3 joints");
  EXPECT_FALSE(fs::exists(rig));
  EXPECT_EQ(RunCli("--help").exit_code, 0);
  const CliRun help = RunCli("fit --help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.output.find("--threads N"), std::string::npos) << help.output;
}

// Under an address-space limit (ulimit -v) a default fit that runs out of
// memory ends in the error line and exit code 1, and leaves no rig. Issue 16:
// OpenBLAS's worker retried its buffer allocation forever under 150 MB and
// the exit hung joining it; under 300 MB the supernodal factorisation's BLAS
// call did the same (timeout's exit code 124 here). Under 300 MB the fit now
// fits (simplicial, no BLAS), since the normal equations keep only the data
// term's values on their pattern; a machine with more threads holds more
// folds at once, so there either outcome is clean: the rig written, or the
// error line and no rig. Not under the sanitizers, whose shadow memory needs
// terabytes of address space.
TEST_F(Hostile, FitUnderAnAddressSpaceLimitEndsInTheErrorLine) {
#if defined(__SANITIZE_ADDRESS__)
  GTEST_SKIP() << "AddressSanitizer cannot run under ulimit -v";
#else
  for (const int kib : {150000, 300000}) {
    SCOPED_TRACE(std::to_string(kib) + " KiB");
    const std::string rig = Path("limited.rig");
    const std::string command = "bash -c 'ulimit -v " + std::to_string(kib) + " && exec timeout 120 " +
                                std::string(SKINFFD_CLI) + " fit " + kTwistArm + "/examples.json -o " + rig +
                                "' 2>&1";
    FILE* pipe = popen(command.c_str(), "r");
    ASSERT_NE(pipe, nullptr);
    std::string output;
    char buffer[4096];
    while (size_t n = fread(buffer, 1, sizeof buffer, pipe)) output.append(buffer, n);
    const int status = pclose(pipe);
    ASSERT_TRUE(WIFEXITED(status)) << output;
    if (kib > 150000 && WEXITSTATUS(status) == 0) {
      EXPECT_NE(output.find("wrote " + rig), std::string::npos) << output;
      RigFile file;
      EXPECT_TRUE(RigFile::Load(rig, &file).ok()) << output;
      fs::remove(rig);
      continue;
    }
    EXPECT_EQ(WEXITSTATUS(status), 1) << output;
    const size_t last = output.rfind("skinffd: error: ");
    ASSERT_NE(last, std::string::npos) << output;
    EXPECT_EQ(output.compare(last, 30, "skinffd: error: out of memory "), 0) << output;
    EXPECT_EQ(output.find('\n', last), output.size() - 1) << "the error line is the last: " << output;
    EXPECT_FALSE(fs::exists(rig));
  }
#endif
}

TEST_F(Hostile, RigsThatWouldEvaluateToNaNAreRefused) {
  // Every value finite, but their products are not in float (issue 16:
  // `eval` printed RMSE -nan and exit 0).
  const std::string bytes = SerializeSynthetic();
  const size_t coefficients = ArrayOffset(bytes, [](const runtime::Rig& r) { return r.coefficients.data() + 5; });
  const size_t scales = ArrayOffset(bytes, [](const runtime::Rig& r) { return r.skeleton.rest_scales.data() + 3; });
  const size_t positions = ArrayOffset(bytes, [](const runtime::Rig& r) { return r.rest_positions.data() + 7; });
  ExpectError(LoadRig(PatchValue(bytes, coefficients, 3e38f)), {"FFD coefficients", "beyond 1e8"});
  ExpectError(LoadRig(PatchValue(bytes, scales, 1e30f)), {"skeleton", "beyond 1e8"});
  ExpectError(LoadRig(PatchValue(bytes, scales, 5e4f)), {"rest scale is beyond 1000"});
  ExpectError(LoadRig(PatchValue(bytes, positions, -2e8f)), {"rest geometry", "beyond 1e8"});
  // Within the bounds, each alone, the rig loads and evaluates finite...
  RigFile file;
  ASSERT_TRUE(LoadRig(PatchValue(PatchValue(bytes, coefficients, 9e7f), scales, 900.0f), &file).ok());
  std::unique_ptr<runtime::Deformer> deformer;
  ASSERT_TRUE(runtime::Deformer::Create(file.rig(), &deformer).ok());
  // ...and a chain of three joints each scaled by 999 (999^3 > 1e6) is refused.
  ASSERT_TRUE(LoadRig(bytes, &file).ok());
  const auto parents = file.rig().skeleton.parents;
  size_t grandchild = 0;
  for (size_t j = 0; j < parents.size() && grandchild == 0; ++j)
    if (parents[j] >= 0 && parents[size_t(parents[j])] >= 0) grandchild = j;
  ASSERT_GT(grandchild, 0u) << "the synthetic skeleton has no chain of three joints";
  std::string chained = bytes;
  const size_t scale0 = ArrayOffset(bytes, [](const runtime::Rig& r) { return r.skeleton.rest_scales.data(); });
  for (size_t j : {grandchild, size_t(parents[grandchild]), size_t(parents[size_t(parents[grandchild])])})
    chained = PatchValue(chained, scale0 + 12 * j, 999.0f);
  ExpectError(LoadRig(chained), {"rest scales and parent offsets multiply to beyond 1e6"});
  // So are parent offsets that stretch by 200 each along the same chain
  // (200^3 > 1e6; every entry far below 1e8), while offsets that rotate by
  // 90 degrees, on every joint, stretch nothing.
  const size_t offset0 = ArrayOffset(bytes, [](const runtime::Rig& r) { return &r.skeleton.parent_offsets.data()->m[0][0]; });
  std::string stretched = bytes, rotated = bytes;
  for (size_t j : {grandchild, size_t(parents[grandchild]), size_t(parents[size_t(parents[grandchild])])})
    for (int d = 0; d < 3; ++d) stretched = PatchValue(stretched, offset0 + 48 * j + 4 * (5 * d), 200.0f);
  ExpectError(LoadRig(stretched), {"rest scales and parent offsets multiply to beyond 1e6"});
  for (size_t j = 0; j < parents.size(); ++j) {  // about z: rows (0 -1 0), (1 0 0), (0 0 1)
    rotated = PatchValue(rotated, offset0 + 48 * j + 4 * 0, 0.0f);
    rotated = PatchValue(rotated, offset0 + 48 * j + 4 * 1, -1.0f);
    rotated = PatchValue(rotated, offset0 + 48 * j + 4 * 4, 1.0f);
    rotated = PatchValue(rotated, offset0 + 48 * j + 4 * 5, 0.0f);
  }
  EXPECT_TRUE(LoadRig(rotated, &file).ok());
}

// A newer minor version is read (its additions are ones older readers may
// ignore, docs/rig-file.md); a known section given twice is refused (the
// last table entry retagged as GEOM, every checksum fixed).
TEST_F(Hostile, RigMinorVersionsAreReadAndKnownSectionsAppearOnce) {
  const std::string bytes = SerializeSynthetic();
  std::string minor = bytes;
  const uint16_t one = 1;
  std::memcpy(&minor[10], &one, 2);
  FixHeaderChecksums(minor);
  RigFile file;
  const Status read = LoadRig(minor, &file);
  EXPECT_TRUE(read.ok()) << read.message();
  std::string major = bytes;
  const uint16_t two = 2;
  std::memcpy(&major[8], &two, 2);
  FixHeaderChecksums(major);
  ExpectError(LoadRig(major), {"version 2"});
  std::string twice = bytes;
  const size_t last = SectionCount(twice) - 1;
  ASSERT_NE(twice.substr(64 + 32 * last, 4), "GEOM");
  twice.replace(64 + 32 * last, 4, "GEOM");
  FixHeaderChecksums(twice);
  ExpectError(LoadRig(twice), {"GEOM", "appears twice"});
}

TEST_F(Hostile, RigReservedFieldsAreChecked) {
  const std::string bytes = SerializeSynthetic();
  ASSERT_TRUE(LoadRig(bytes).ok());
  std::string header = bytes;
  header[40] = 1;  // header reserved bytes 32..59
  FixHeaderChecksums(header);
  ExpectError(LoadRig(header), {"header reserved bytes are not zero"});
  std::string flags = bytes;
  flags[64 + 4] |= 2;  // the first section entry's flags: bit 1 is not defined
  FixHeaderChecksums(flags);
  ExpectError(LoadRig(flags), {"unknown flag bits"});
  std::string entry = bytes;
  entry[64 + 28] = 1;  // the first section entry's reserved u32
  FixHeaderChecksums(entry);
  ExpectError(LoadRig(entry), {"non-zero reserved field"});
  for (const char* tag : {"SKEL", "GEOM", "WGHT", "FFDL"})
    ExpectError(LoadRig(PatchCount(bytes, tag, 9, 7)), {std::string("section ") + tag, "reserved word"});
}

TEST_F(Hostile, RigTrianglesAreChecked) {
  fitter::BakedRig rig = testing::MakeSyntheticBakedRig({});  // 500 vertices
  rig.extras.triangles = {0, 1, 2, 2, 1, 499};
  std::string bytes;
  ASSERT_TRUE(SerializeRig(rig.view(), rig.extras, &bytes).ok());
  RigFile file;
  ASSERT_TRUE(LoadRig(bytes, &file).ok());
  EXPECT_EQ(file.extras().triangles, rig.extras.triangles);
  // An index past the last vertex, patched into the file (checksums fixed).
  size_t tris = 0;
  const size_t at = SectionOffset(bytes, "TRIS", &tris) + 64 + 4 * 5;
  ExpectError(LoadRig(PatchValue(bytes, at, uint32_t(500))), {"TRIS section index 500 is not a vertex"});
  // And the writer refuses one.
  rig.extras.triangles = {0, 1, 500};
  ExpectError(SerializeRig(rig.view(), rig.extras, &bytes), {"triangle index 500 is not a vertex"});
  rig.extras.triangles = {0, 1};
  ExpectError(SerializeRig(rig.view(), rig.extras, &bytes), {"not a multiple of 3"});
}

TEST_F(Hostile, RigByteFlippedInsideEverySection) {
  // Each section's own checksum catches a change inside it (the bit-flip
  // test elsewhere flips bytes at fixed offsets, which missed FFDL's).
  const std::string bytes = SerializeSynthetic();
  const std::vector<RigFileSection> sections = RawSections(bytes);
  ASSERT_GE(sections.size(), 5u);
  for (const RigFileSection& section : sections) {
    for (const size_t at : {section.offset, section.offset + section.size / 2, section.offset + section.size - 1}) {
      std::string flipped = bytes;
      flipped[at] ^= 0x10;
      ExpectError(LoadRig(flipped), {"section " + section.tag, "checksum mismatch"});
    }
  }
}

TEST_F(Hostile, ExampleSetIsReplacedWholeOrNotAtAll) {
  ExamplesFromGltfOptions options;
  options.gltf_path = std::string(SKINFFD_SHARED_DATA) + "/khronos/cesium_man.gltf";
  options.frames = 4;
  options.out_dir = Path("set");
  ExamplesFromGltfResult result;
  ASSERT_TRUE(WriteExamplesFromGltf(options, &result).ok());
  auto snapshot = [&] { return FolderFiles("set"); };
  const auto before = snapshot();
  ASSERT_EQ(before.count("example_003.obj"), 1u);
  // A write that fails midway (the file-size limit stops the first mesh):
  // the old set is left exactly as it was, and no staging folder remains.
  options.frames = 3;
  const int status = InChild([&] {
    ::signal(SIGXFSZ, SIG_IGN);
    const rlimit limit{20000, 20000};
    ::setrlimit(RLIMIT_FSIZE, &limit);
    ExamplesFromGltfResult r;
    return WriteExamplesFromGltf(options, &r).ok() ? 0 : 3;
  });
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 3);
  EXPECT_TRUE(snapshot() == before) << "the old set changed";
  EXPECT_EQ(DirectoryEntries(), std::vector<std::string>{"set"});
  // A write that succeeds replaces the set whole: no mesh of the old
  // sampling is left beside the new manifest.
  ASSERT_TRUE(WriteExamplesFromGltf(options, &result).ok());
  const auto after = snapshot();
  EXPECT_EQ(after.count("example_003.obj"), 0u);
  EXPECT_EQ(after.count("example_002.obj"), 1u);
  ExampleSet set;
  ASSERT_TRUE(ReadExampleSet(Path("set/examples.json"), &set).ok());
  EXPECT_EQ(set.examples.size(), 3u);
  // A folder that is not an example set is never replaced.
  fs::create_directories(dir_ / "mine");
  Write("mine/notes.txt", "keep me");
  options.out_dir = Path("mine");
  ExpectError(WriteExamplesFromGltf(options, &result), {"mine", "is not an example set"});
  EXPECT_EQ(ReadBack(Path("mine/notes.txt")), "keep me");
}

TEST_F(Hostile, ExampleSetDoesNotCopyALinkOutOfTheSourceFolder) {
  // A glTF whose buffer is a link, inside its folder, to a file outside it.
  fs::create_directories(dir_ / "src");
  fs::create_directories(dir_ / "secret");
  TinyGltf gltf;
  gltf.AddRotationKey(1);
  Write("secret/data.bin", gltf.buffer);
  fs::create_symlink(dir_ / "secret" / "data.bin", dir_ / "src" / "data.bin");
  json doc = gltf.doc;
  doc["buffers"] = {{{"byteLength", gltf.buffer.size()}, {"uri", "data.bin"}}};
  Write("src/model.gltf", doc.dump());
  // The same file beside its real buffer is copied.
  fs::create_directories(dir_ / "plain");
  Write("plain/data.bin", gltf.buffer);
  Write("plain/model.gltf", doc.dump());
  const Status plain = SampleOneFrame("plain/model.gltf", "plain_set");
  ASSERT_TRUE(plain.ok()) << plain.message();
  EXPECT_TRUE(fs::exists(dir_ / "plain_set" / "data.bin"));
  ExpectError(SampleOneFrame("src/model.gltf", "set"), {"data.bin", "outside its folder"});
  EXPECT_FALSE(fs::exists(dir_ / "set" / "data.bin"));
}

// An example set replaces its folder whole, so it is never written over the
// folder its own source (or a file that source refers to) is in: that
// source would be deleted with the old set. And no command writes over the
// rest file's external buffer, --force or not.
// A resource the source glTF names but that is missing is reported as
// missing, naming the source, also for a source named relative to the
// working folder (it had been called "outside its folder").
TEST_F(Hostile, ExamplesNameAMissingResourceOfARelativeSource) {
  TinyGltf gltf;
  gltf.AddRotationKey(1);
  gltf.doc["images"] = {{{"uri", "missing.png"}}};
  Write("source.gltf", gltf.Text());
  const fs::path before = fs::current_path();
  fs::current_path(dir_);
  ExamplesFromGltfOptions options;
  options.gltf_path = "source.gltf";
  options.frames = 1;
  options.out_dir = "set";
  ExamplesFromGltfResult result;
  const Status s = WriteExamplesFromGltf(options, &result);
  fs::current_path(before);
  ExpectError(s, {"source.gltf: refers to \"missing.png\"", "cannot open"});
  EXPECT_EQ(s.message().find("outside its folder"), std::string::npos) << s.message();
  EXPECT_FALSE(fs::exists(dir_ / "set"));
}

TEST_F(Hostile, OutputsNeverReplaceASourceOrItsBuffers) {
  fs::create_directories(dir_ / "src");
  TinyGltf gltf;
  gltf.AddRotationKey(1);
  json doc = gltf.doc;
  doc["buffers"] = {{{"byteLength", gltf.buffer.size()}, {"uri", "data.bin"}}};
  Write("src/data.bin", gltf.buffer);
  Write("src/model.gltf", doc.dump());
  const Status made = SampleOneFrame("src/model.gltf", "set");
  ASSERT_TRUE(made.ok()) << made.message();
  ASSERT_TRUE(fs::exists(dir_ / "set" / "data.bin"));
  const auto before = FolderFiles("set");
  ExpectCliError(RunCli("--force fit " + Path("set/examples.json") + " -o " + Path("set/data.bin") + " --ffd-solver none"),
                 "data.bin", "is an input");
  EXPECT_TRUE(FolderFiles("set") == before) << "the rest file's buffer changed";
  // The set's own rest file as the source, copied or referred to.
  for (bool reference : {false, true}) {
    ExpectError(SampleOneFrame("set/rest.gltf", "set", reference), {"rest.gltf", "is inside the output folder"});
    EXPECT_TRUE(FolderFiles("set") == before) << "reference_rest " << reference;
  }
  // A source outside whose buffer is inside.
  fs::create_directories(dir_ / "ref");
  doc["buffers"][0]["uri"] = "../set/data.bin";
  Write("ref/model.gltf", doc.dump());
  ExpectError(SampleOneFrame("ref/model.gltf", "set", true), {"data.bin", "is inside the output folder"});
  EXPECT_TRUE(FolderFiles("set") == before);
  // Into another folder, the same source makes a set.
  const Status elsewhere = SampleOneFrame("ref/model.gltf", "elsewhere", true);
  EXPECT_TRUE(elsewhere.ok()) << elsewhere.message();
}

// A repeatable --driver takes one value each time: what follows it is the
// next argument (it had taken the manifest as a second driver).
TEST_F(Hostile, DriverTakesOneValueEachTime) {
  const std::string set = kTwistArm + "/examples.json", rig = Path("x.rig");
  const CliRun run = RunCli("fit --driver forearm:twist-y " + set + " -o " + rig +
                            " --driver forearm:y --ffd-model linear --lattice 1x3x1 --lattice-basis bspline "
                            "--ffd-smoothness 0 --refine 0");
  ASSERT_EQ(run.exit_code, 0) << run.output;
  RigFile file;
  ASSERT_TRUE(RigFile::Load(rig, &file).ok());
  EXPECT_EQ(file.rig().drivers.size(), 2u);
}

// Options that cannot give what they ask for are refused before the fit,
// and no rig is written: a driver given twice (it had been baked twice), an
// empty -o (it failed at the end of the fit), a time limit or search budget
// of 0 or less (no configuration could ever be solved), cross-validation asked for by name
// on 2 examples (it had silently become a fixed configuration), a driver
// whose coordinate never moves (its corrective had nothing to fit).
TEST_F(Hostile, FitRefusesOptionsThatCannotWork) {
  const std::string set = kTwistArm + "/examples.json", rig = Path("x.rig");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --driver forearm:y --driver forearm:y"), "--driver forearm:y",
                 "is given twice");
  ExpectCliError(RunCli("fit " + set + " -o ''"), "-o", "the rig file's name is empty");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --time-limit 0"), "--time-limit", "is not a finite number > 0");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --search-budget 0"), "--search-budget",
                 "is not a finite number > 0");
  const std::string two = Write("two.json", Manifest({Example("a", TwistPose(0), kTwistArm + "/twist_000.obj"),
                                                      Example("b", TwistPose(50), kTwistArm + "/twist_050.obj")})
                                                .dump());
  for (const char* kind : {"leave-one-out", "k-fold"})  // refused before the weights are fitted: one line
    ExpectCliError(RunCli("fit " + two + " -o " + rig + " --validation " + kind), "two.json",
                   std::string("validation by ") + kind + " was asked for, but the set has 2 examples (it needs 3)");
  EXPECT_EQ(RunCli("fit " + two + " -o " + rig + " --validation auto").exit_code, 0);  // auto: a fixed configuration
  fs::remove(rig);
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --driver hand:y"), "examples.json",
                 "driver hand:y does not move across the examples (every example gives it 0 degrees)");
  // Refused before the weights too: a layout the solver cannot fit, and
  // holdout validation of a set without holdout poses.
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --ffd-layout regions --ffd-solver golden"),
                 "--ffd-layout regions", "fits one lattice");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --validation holdout"), "examples.json",
                 "validation by holdout poses was asked for, but the set has none");
  // Values the command line can check are refused as it is read, naming the option.
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --lattice 2x8"), "--lattice", "'2x8' is not 'auto' or of the form LxMxN");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --ffd-axes xzx"), "--ffd-axes", "names axis x twice");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --ffd-smoothness -1"), "--ffd-smoothness", "is not 'auto' or a number");
  ExpectCliError(RunCli("fit " + set + " -o " + rig + " --driver forearm"), "--driver", "'forearm' is not JOINT:COORDINATE");
  EXPECT_FALSE(fs::exists(rig));
}

// What a set gives the fit that it cannot use well is said, by
// ExampleSetWarnings (the fit had run on without a word): a duplicate
// example, one pose with two meshes, a holdout pose that is an example's,
// a rest-pose example whose mesh is not the rest mesh. Twist-arm itself
// gives none.
TEST_F(Hostile, ExampleSetWarningsNameWhatTheFitCannotUse) {
  ExampleSet clean;
  ASSERT_TRUE(ReadExampleSet(kTwistArm + "/examples.json", &clean).ok());
  EXPECT_TRUE(fitter::ExampleSetWarnings(clean).empty()) << ::testing::PrintToString(fitter::ExampleSetWarnings(clean));
  json manifest = Manifest({Example("rest", TwistPose(0), kTwistArm + "/twist_000.obj"),
                            Example("a", TwistPose(50), kTwistArm + "/twist_050.obj"),
                            Example("a_again", TwistPose(50), kTwistArm + "/twist_050.obj"),
                            Example("b", TwistPose(85), kTwistArm + "/twist_085.obj"),
                            Example("b_other", TwistPose(85), kTwistArm + "/twist_100.obj"),
                            Example("wrong_rest", TwistPose(0), kTwistArm + "/twist_050.obj")});
  manifest["holdout"] = {Example("h", TwistPose(50), kTwistArm + "/twist_050.obj")};
  ExampleSet set;
  const Status read = ReadExampleSet(Write("odd.json", manifest.dump()), &set);
  ASSERT_TRUE(read.ok()) << read.message();
  const std::vector<std::string> said = fitter::ExampleSetWarnings(set);
  auto has = [&](const std::string& text) {
    return std::any_of(said.begin(), said.end(), [&](const std::string& w) { return w.find(text) != std::string::npos; });
  };
  EXPECT_TRUE(has("examples \"a\" and \"a_again\" are one pose and one mesh")) << ::testing::PrintToString(said);
  EXPECT_TRUE(has("examples \"b\" and \"b_other\" are one pose with different meshes")) << ::testing::PrintToString(said);
  EXPECT_TRUE(has("holdout pose \"h\" is example \"a\"'s pose")) << ::testing::PrintToString(said);
  EXPECT_TRUE(has("example \"wrong_rest\" is in the rest pose, but its mesh is RMS")) << ::testing::PrintToString(said);
  EXPECT_FALSE(has("example \"rest\" is in the rest pose")) << "twist_000 is the rest mesh";
  // rest and wrong_rest: one pose, two meshes, said once as a pair too.
  EXPECT_TRUE(has("examples \"rest\" and \"wrong_rest\" are one pose with different meshes"));
  EXPECT_EQ(said.size(), 5u) << ::testing::PrintToString(said);
}

// An option given that changes nothing in the fit is said to, with why
// (they had been ignored without a word).
TEST_F(Hostile, FitSaysWhichGivenOptionsHaveNoEffect) {
  const std::string set = kTwistArm + "/examples.json", rig = Path("x.rig");
  const std::string fixed = " --lattice 1x3x1 --ffd-model linear --lattice-basis bernstein --ffd-smoothness 0";
  struct Case {
    std::string options;
    std::vector<std::string> said;
  };
  const Case cases[] = {
      {fixed + " --ffd-solver golden --refine 2",
       {"--ffd-smoothness has no effect: the golden-section search has no smoothness term",
        "--refine has no effect: refinement runs with the exact solver"}},
      {fixed + " --ffd-solver golden --compare --refine 2",
       {"--refine has no effect: refinement runs with the exact solver"}},
      {fixed + " --refine 0 --sweeps 4 --folds 3 --validation interpolated --ffd-key-smoothness 1",
       {"--sweeps has no effect: it counts golden-section sweeps", "--folds has no effect: validation is by interpolated",
        "--fold-targets", "--ffd-key-smoothness has no effect: a linear model has no table keys"}},
      {" --ffd-solver none --lattice 2x2x2", {"--lattice has no effect: no FFD is fitted (--ffd-solver none)"}},
      {fixed + " --refine 0 --ffd-layout one --ffd-support global --ffd-support-weight 0.5",
       {"--ffd-support-weight has no effect: one lattice with --ffd-support global has no regions"}},
      // Not an option without effect, but a golden search whose model and
      // basis were chosen by exact solves: said, naming them.
      {" --lattice 1x1x1 --ffd-solver golden --refine 0",
       {"--ffd-solver golden searches the configuration that exact solves choose for --ffd-model, --lattice-basis "
        "(auto)"}},
  };
  for (const Case& c : cases) {
    const CliRun run = RunCli("--force fit " + set + " -o " + rig + c.options);
    ASSERT_EQ(run.exit_code, 0) << c.options << "\n" << run.output;
    for (const std::string& said : c.said) {
      if (said == "--fold-targets") {  // not given here: not said
        EXPECT_EQ(run.output.find("--fold-targets has no effect"), std::string::npos) << run.output;
        continue;
      }
      EXPECT_NE(run.output.find("warning: " + said), std::string::npos) << said << "\n" << run.output;
    }
  }
  // The same options where they do act: nothing said.
  const CliRun acting = RunCli("--force fit " + set + " -o " + rig +
                               " --lattice 1x3x1 --ffd-model linear --refine 0 --validation k-fold --folds 3"
                               " --ffd-support-weight 0.5");
  ASSERT_EQ(acting.exit_code, 0) << acting.output;
  EXPECT_EQ(acting.output.find("has no effect"), std::string::npos) << acting.output;
}

TEST_F(Hostile, InspectDoesNotSendControlCharactersToTheTerminal) {
  fitter::BakedRig rig = testing::MakeSyntheticBakedRig({});
  // C1 controls too (CSI, U+009B, which some terminals act on, as UTF-8 and
  // as a raw byte), and bytes that are not UTF-8; valid UTF-8 stays.
  rig.extras.joint_names = {"root", "\x1b[2Jclear", "bell\x07", "csi\xc2\x9b" "2J\x9b", "t\xc3\xa9te\xff"};
  std::string bytes;
  ASSERT_TRUE(SerializeRig(rig.view(), rig.extras, &bytes).ok());
  const CliRun run = RunCli("inspect " + Write("names.rig", bytes));
  ASSERT_EQ(run.exit_code, 0) << run.output;
  for (size_t i = 0; i < run.output.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(run.output[i]);
    EXPECT_TRUE(c == '\n' || (c >= 0x20 && c != 0x7f && c != 0x9b && c != 0xff)) << "byte " << int(c);
    if (c == 0xc2 && i + 1 < run.output.size()) {
      EXPECT_GE(static_cast<unsigned char>(run.output[i + 1]), 0xa0);  // no C1 control
    }
  }
  EXPECT_NE(run.output.find("\\x1b[2Jclear"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("bell\\x07"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("csi\\xc2\\x9b2J\\x9b"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("t\xc3\xa9te\\xff"), std::string::npos) << run.output;
}

// inspect says what the file holds: tangents and their bytes, and a
// lattice's edge lengths (its frame's columns) whatever its orientation.
TEST_F(Hostile, InspectReportsTangentsAndRotatedLattices) {
  testing::SyntheticRigOptions options;
  options.tangents = true;
  fitter::BakedRig rig = testing::MakeSyntheticBakedRig(options);
  ASSERT_FALSE(rig.lattices.empty());
  runtime::Affine3f& frame = rig.lattices[0].frame;
  const double edge[3] = {frame.m[0][0], frame.m[1][1], frame.m[2][2]};
  // A quarter turn about z: edge 0 along +y, edge 1 along -x.
  frame.m[1][0] = frame.m[0][0], frame.m[0][0] = 0;
  frame.m[0][1] = -frame.m[1][1], frame.m[1][1] = 0;
  std::string bytes;
  ASSERT_TRUE(SerializeRig(rig.view(), rig.extras, &bytes).ok());
  const CliRun run = RunCli("inspect " + Write("rotated.rig", bytes));
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("tangents: yes"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("per vertex: 40 bytes of geometry"), std::string::npos) << run.output;
  char edges[96];
  std::snprintf(edges, sizeof edges, "edges (%g, %g, %g), rotated", edge[0], edge[1], edge[2]);
  EXPECT_NE(run.output.find(edges), std::string::npos) << edges << " in\n" << run.output;
}

TEST_F(Hostile, InspectRefusesANonRigWithoutReadingIt) {
  // 1 GB of zeros, sparse: the reader refused it only after reading and
  // copying all of it (2.1 GB); now the header decides first.
  const std::string path = Path("big.rig");
  {
    std::ofstream out(path, std::ios::binary);
    out.seekp((std::streamoff(1) << 30) - 1);
    out.put('\0');
  }
  RigFile file;
  ExpectError(RigFile::Load(path, &file), {"big.rig", "not a rig file (wrong magic number)"});
  // A rig whose header says another size is refused on its header too.
  std::string bytes = SerializeSynthetic();
  bytes += std::string(64, '\0');
  ExpectError(RigFile::Load(Write("padded.rig", bytes), &file), {"padded.rig", "truncated or padded"});
}

TEST_F(Hostile, FuzzRegressions) {
  size_t inputs = 0;
  ASSERT_TRUE(fs::is_directory(kHostileData)) << kHostileData << " is committed with the tests";
  for (const auto& target : fs::directory_iterator(kHostileData)) {
    if (!target.is_directory()) continue;
    const std::string name = target.path().filename().string();
    for (const auto& input : fs::directory_iterator(target.path())) {
      ++inputs;
      const std::string path = input.path().string();
      SCOPED_TRACE(path);
      const bool accepted = path.find(".accepted") != std::string::npos;
      Status status;
      if (name == "rig_file") {
        RigFile file;
        status = RigFile::Load(path, &file);
        if (status.ok()) {
          std::unique_ptr<runtime::Deformer> deformer;
          EXPECT_TRUE(runtime::Deformer::Create(file.rig(), &deformer).ok());
        }
      } else if (name == "obj") {
        std::vector<double> positions;
        status = ReadObjPositions(path, &positions);
      } else if (name == "gltf") {
        RestModel model;
        status = ReadSkinnedGltf(path, &model);
        std::vector<double> positions;
        const Status positions_status = ReadGltfPositions(path, &positions);
        if (status.ok()) status = positions_status;
      } else if (name == "manifest") {
        // Read beside the fuzz target's rest model and meshes, as fuzzed.
        for (const char* file : {"rest.gltf", "a.obj", "b.obj"})
          fs::copy_file(fs::path(SKINFFD_TEST_DATA) / "../fuzz/data" / file, dir_ / file,
                        fs::copy_options::overwrite_existing);
        fs::copy_file(input.path(), dir_ / "examples.json", fs::copy_options::overwrite_existing);
        ExampleSet set;
        status = ReadExampleSet(Path("examples.json"), &set);
      } else {
        ADD_FAILURE() << "unknown fuzz target folder " << name;
      }
      EXPECT_EQ(status.ok(), accepted) << status.message();
      if (!status.ok()) {
        EXPECT_FALSE(status.message().empty());
      }
    }
  }
  EXPECT_GT(inputs, 0u);
  std::printf("%zu fuzzing regression inputs\n", inputs);
}

}  // namespace
}  // namespace skinffd::formats
