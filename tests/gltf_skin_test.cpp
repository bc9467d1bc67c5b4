// SPDX-License-Identifier: MIT
#include "formats/gltf_skin.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "runtime/rig_math.h"
#include "test_files.h"

namespace skinffd::formats {
namespace {

using testing::Base64;
using testing::Pack;

using nlohmann::json;

const std::string kShared = SKINFFD_SHARED_DATA;

// ------------------------------------------------------------------ helpers

// Global rest matrix of every joint times its inverse bind matrix: the matrix
// that maps bind-space positions to the skinned result at rest.
std::vector<Affine3d> RestSkinMatrices(const RestModel& model) {
  std::vector<Affine3d> globals(model.joints.size()), skin(model.joints.size());
  for (size_t j = 0; j < model.joints.size(); ++j) {
    const RestJoint& joint = model.joints[j];
    Affine3d local, offset_local;
    rigmath::AffineFromTrs(joint.translation.data(), joint.rotation.data(), joint.scale.data(),
                           local.data());
    rigmath::AffineMultiply(joint.parent_offset.data(), local.data(), offset_local.data());
    if (joint.parent < 0) {
      globals[j] = offset_local;
    } else {
      rigmath::AffineMultiply(globals[static_cast<size_t>(joint.parent)].data(),
                              offset_local.data(), globals[j].data());
    }
    rigmath::AffineMultiply(globals[j].data(), joint.inverse_bind.data(), skin[j].data());
  }
  return skin;
}

void ExpectAffineNear(const Affine3d& actual, const Affine3d& expected, double tolerance) {
  for (int i = 0; i < 12; ++i) EXPECT_NEAR(actual[i], expected[i], tolerance) << "element " << i;
}

// Total weight of `joint` at vertex `v` over all slots.
double WeightOf(const RestModel& model, size_t v, uint32_t joint) {
  double total = 0;
  for (size_t s = 0; s < model.initial_influences; ++s) {
    const size_t i = v * model.initial_influences + s;
    if (model.initial_joints[i] == joint) total += model.initial_weights[i];
  }
  return total;
}

void ExpectWeightsNormalised(const RestModel& model) {
  ASSERT_GT(model.initial_influences, 0u);
  for (size_t v = 0; v < model.vertex_count(); ++v) {
    double sum = 0;
    for (size_t s = 0; s < model.initial_influences; ++s)
      sum += model.initial_weights[v * model.initial_influences + s];
    ASSERT_NEAR(sum, 1.0, 1e-12) << "vertex " << v;
  }
}

bool AnyWarningContains(const RestModel& model, const std::string& text) {
  for (const std::string& warning : model.warnings)
    if (warning.find(text) != std::string::npos) return true;
  return false;
}

// Builds the binary buffer and its bufferViews of a hand-made glTF.
class BufferBuilder {
 public:
  int AddView(const std::string& data, size_t stride = 0) {
    while (bytes_.size() % 4 != 0) bytes_ += '\0';  // glTF alignment
    json view = {{"buffer", 0}, {"byteOffset", bytes_.size()}, {"byteLength", data.size()}};
    if (stride != 0) view["byteStride"] = stride;
    bytes_ += data;
    views_.push_back(view);
    return static_cast<int>(views_.size()) - 1;
  }
  const std::string& bytes() const { return bytes_; }
  const json& views() const { return views_; }

 private:
  std::string bytes_;
  json views_ = json::array();
};

constexpr int kUByte = 5121, kUShort = 5123, kFloat = 5126;

// A two-primitive skinned glTF exercising what real exporters do less often:
// an interleaved (strided) view, a sparse accessor, a sparse accessor without
// a bufferView, normalized u8 and u16 weights, u8 and u16 joints, node
// matrices (one on a joint), a non-joint node between two joints, and a skin
// listing its joints children first.
//
// Skin joints [node 5 (unnamed), node 3 "knee", node 1 "hip"]; parents first
// they become hip, knee, #0. Nodes: 0 "root" (matrix: +5 z) > 1 "hip" > 2 "mid"
// (not a joint, +1 y) > 3 "knee" (matrix: Rz 90, scale 2, +2 y) > 5; node 4
// holds the mesh.
struct HandMadeGltf {
  json document;
  std::string buffer;

  HandMadeGltf() {
    BufferBuilder b;
    const int interleaved = b.AddView(Pack<float>({0, 0, 0, 0, 0, 1,  //
                                                   1, 0, 0, 0, 0, 1,  //
                                                   0, 1, 0, 0, 0, 1}),
                                      24);
    const int sparse_index = b.AddView(Pack<uint16_t>({1}));
    const int sparse_value = b.AddView(Pack<float>({5, 6, 7}));
    const int joints0 = b.AddView(Pack<uint8_t>({0, 0, 0, 0, 1, 1, 2, 0, 0, 2, 0, 0}));
    const int weights0 = b.AddView(Pack<uint8_t>({255, 0, 0, 0, 128, 127, 0, 0, 100, 100, 0, 0}));
    const int indices0 = b.AddView(Pack<uint8_t>({0, 1, 2}));
    const int positions1 = b.AddView(Pack<float>({2, 0, 0, 3, 0, 0, 4, 0, 0}));
    const int normal_index = b.AddView(Pack<uint8_t>({0, 2}));
    const int normal_value = b.AddView(Pack<float>({0, 1, 0, 1, 0, 0}));
    const int joints1 = b.AddView(Pack<uint16_t>({2, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0}));
    const int weights1 =
        b.AddView(Pack<uint16_t>({65535, 0, 0, 0, 0, 0, 0, 0, 32768, 32767, 0, 0}));
    const int indices1 = b.AddView(Pack<uint16_t>({0, 2, 1}));
    std::vector<float> inverse_binds;
    for (int k = 0; k < 3; ++k) {  // column-major; row 0, column 1 is 0.5
      const std::vector<float> m{1, 0, 0, 0, 0.5, 1, 0, 0, 0, 0, 1, 0, -(k + 1.0f), 10, 20, 1};
      inverse_binds.insert(inverse_binds.end(), m.begin(), m.end());
    }
    const int ibm = b.AddView(std::string(reinterpret_cast<const char*>(inverse_binds.data()),
                                          inverse_binds.size() * sizeof(float)));
    buffer = b.bytes();

    const json accessors = json::array({
        {{"bufferView", interleaved},
         {"componentType", kFloat},
         {"count", 3},
         {"type", "VEC3"},
         {"sparse",
          {{"count", 1},
           {"indices", {{"bufferView", sparse_index}, {"componentType", kUShort}}},
           {"values", {{"bufferView", sparse_value}}}}}},
        {{"bufferView", interleaved},
         {"byteOffset", 12},
         {"componentType", kFloat},
         {"count", 3},
         {"type", "VEC3"}},
        {{"bufferView", joints0}, {"componentType", kUByte}, {"count", 3}, {"type", "VEC4"}},
        {{"bufferView", weights0},
         {"componentType", kUByte},
         {"normalized", true},
         {"count", 3},
         {"type", "VEC4"}},
        {{"bufferView", indices0}, {"componentType", kUByte}, {"count", 3}, {"type", "SCALAR"}},
        {{"bufferView", positions1}, {"componentType", kFloat}, {"count", 3}, {"type", "VEC3"}},
        {{"componentType", kFloat},
         {"count", 3},
         {"type", "VEC3"},  // no bufferView: zeros
         {"sparse",
          {{"count", 2},
           {"indices", {{"bufferView", normal_index}, {"componentType", kUByte}}},
           {"values", {{"bufferView", normal_value}}}}}},
        {{"bufferView", joints1}, {"componentType", kUShort}, {"count", 3}, {"type", "VEC4"}},
        {{"bufferView", weights1},
         {"componentType", kUShort},
         {"normalized", true},
         {"count", 3},
         {"type", "VEC4"}},
        {{"bufferView", indices1}, {"componentType", kUShort}, {"count", 3}, {"type", "SCALAR"}},
        {{"bufferView", ibm}, {"componentType", kFloat}, {"count", 3}, {"type", "MAT4"}},
    });
    document = {
        {"asset", {{"version", "2.0"}}},
        {"scene", 0},
        {"scenes", {{{"nodes", {0, 4}}}}},
        {"nodes",
         {{{"name", "root"},
           {"matrix", {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 5, 1}},
           {"children", {1}}},
          {{"name", "hip"}, {"translation", {1, 0, 0}}, {"children", {2}}},
          {{"name", "mid"}, {"translation", {0, 1, 0}}, {"children", {3}}},
          {{"name", "knee"},
           {"matrix", {0, 2, 0, 0, -2, 0, 0, 0, 0, 0, 2, 0, 0, 2, 0, 1}},
           {"children", {5}}},
          {{"name", "body"}, {"mesh", 0}, {"skin", 0}},
          {{"translation", {0, 0, 1}}}}},
        {"meshes",
         {{{"primitives",
            {{{"attributes", {{"POSITION", 0}, {"NORMAL", 1}, {"JOINTS_0", 2}, {"WEIGHTS_0", 3}}},
              {"indices", 4}},
             {{"attributes", {{"POSITION", 5}, {"NORMAL", 6}, {"JOINTS_0", 7}, {"WEIGHTS_0", 8}}},
              {"indices", 9},
              {"mode", 4}}}}}}},
        {"skins", {{{"joints", {5, 3, 1}}, {"inverseBindMatrices", 10}}}},
        {"accessors", accessors},
        {"bufferViews", b.views()},
        {"buffers",
         {{{"byteLength", buffer.size()},
           {"uri", "data:application/octet-stream;base64," + Base64(buffer)}}}},
    };
  }
};

class GltfSkinTest : public testing::TempDirTest {
 protected:
  std::string WriteGltf(const json& document) { return Write("model.gltf", document.dump()); }

  // Reads `document`, expecting failure with a message naming the file and `text`.
  void ExpectError(const json& document, const std::string& text) {
    const std::string path = WriteGltf(document);
    RestModel model;
    const Status status = ReadSkinnedGltf(path, &model);
    ASSERT_FALSE(status.ok()) << "expected an error containing: " << text;
    EXPECT_NE(status.message().find(path), std::string::npos) << status.message();
    EXPECT_NE(status.message().find(text), std::string::npos) << status.message();
  }

  HandMadeGltf gltf_;
};

// --------------------------------------------------------------- real files

TEST_F(GltfSkinTest, TwistArmRest) {
  RestModel model;
  const Status status = ReadSkinnedGltf(kShared + "/twist-arm/rest.gltf", &model);
  ASSERT_TRUE(status.ok()) << status.message();
  EXPECT_EQ(model.source, kShared + "/twist-arm/rest.gltf");
  EXPECT_EQ(model.vertex_count(), 2440u);
  EXPECT_EQ(model.normals.size(), 3u * 2440);
  EXPECT_EQ(model.triangles.size(), 14400u);
  ASSERT_EQ(model.joint_count(), 3u);
  const char* names[] = {"upperarm", "forearm", "hand"};
  for (uint32_t j = 0; j < 3; ++j) {
    EXPECT_EQ(model.joints[j].name, names[j]);
    EXPECT_EQ(model.joints[j].skin_index, j);
    EXPECT_EQ(model.joints[j].parent, static_cast<int32_t>(j) - 1);
    ExpectAffineNear(model.joints[j].parent_offset, {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}, 0);
  }
  EXPECT_EQ(model.joints[1].translation, (std::array<double, 3>{0, 1, 0}));
  EXPECT_EQ(model.initial_influences, 4u);
  ExpectWeightsNormalised(model);
  EXPECT_TRUE(model.warnings.empty());
  for (const Affine3d& m : RestSkinMatrices(model))
    ExpectAffineNear(m, {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}, 1e-6);
}

TEST_F(GltfSkinTest, CesiumManUnnamedJointsAndWeightRepair) {
  const std::string path = kShared + "/khronos/cesium_man.gltf";
  RestModel model;
  const Status status = ReadSkinnedGltf(path, &model);
  ASSERT_TRUE(status.ok()) << status.message();
  EXPECT_EQ(model.vertex_count(), 3273u);
  ASSERT_EQ(model.joint_count(), 19u);
  for (uint32_t j = 0; j < model.joint_count(); ++j) {
    std::string expected = "#";
    expected += std::to_string(model.joints[j].skin_index);
    EXPECT_EQ(model.joints[j].name, expected);
    EXPECT_LT(model.joints[j].parent, static_cast<int32_t>(j));  // parents first
  }
  EXPECT_EQ(model.joints[0].parent, -1);
  ASSERT_EQ(model.warnings.size(), 1u);
  // 210: counted from the file by GltfImport.CesiumManWeightWarningCountsTheFilesOffSums.
  EXPECT_NE(model.warnings[0].find("cesium_man.gltf: 210 vertices had WEIGHTS_0 not summing to 1"),
            std::string::npos)
      << model.warnings[0];
  ExpectWeightsNormalised(model);
  // The root joint sits under a non-joint node turning Z-up into Y-up.
  const Affine3d z_up_to_y_up{1, 0, 0, 0, 0, 0, 1, 0, 0, -1, 0, 0};
  ExpectAffineNear(model.joints[0].parent_offset, z_up_to_y_up, 1e-12);
  // At rest every joint's G * IBM is that same root transform: the file's
  // rest pose is its bind pose, so reading the hierarchy got every matrix right.
  for (const Affine3d& m : RestSkinMatrices(model)) ExpectAffineNear(m, z_up_to_y_up, 1e-5);
}

TEST_F(GltfSkinTest, RiggedSimpleJointMatrixIsDecomposed) {
  RestModel model;
  const Status status = ReadSkinnedGltf(kShared + "/khronos/rigged_simple.gltf", &model);
  ASSERT_TRUE(status.ok()) << status.message();
  EXPECT_EQ(model.vertex_count(), 160u);
  ASSERT_EQ(model.joint_count(), 2u);
  EXPECT_EQ(model.joints[0].name, "Bone");
  EXPECT_EQ(model.joints[1].name, "Bone.001");
  EXPECT_EQ(model.joints[1].parent, 0);
  // "Bone" has a pure-translation matrix: its elements 12-14 (column-major)
  // are 0, -1.3597e-07, -4.1803297996521 in the file.
  EXPECT_NEAR(model.joints[0].translation[2], -4.1803297996521, 1e-12);
  EXPECT_NEAR(model.joints[0].rotation[3], 1.0, 1e-12);
  EXPECT_NEAR(model.joints[0].scale[0], 1.0, 1e-12);
  ExpectWeightsNormalised(model);
  // Rest pose == bind pose: G * IBM agrees across joints.
  const std::vector<Affine3d> skin = RestSkinMatrices(model);
  ExpectAffineNear(skin[1], skin[0], 1e-5);
}

TEST_F(GltfSkinTest, PositionsOfFirstPrimitive) {
  std::vector<double> positions;
  ASSERT_TRUE(ReadGltfPositions(kShared + "/twist-arm/rest.gltf", &positions).ok());
  EXPECT_EQ(positions.size(), 3u * 2440);
  EXPECT_DOUBLE_EQ(positions[0], 0.25);
}

// ---------------------------------------------------------- hand-made glTF

TEST_F(GltfSkinTest, HandMadeSkeletonOrderAndTransforms) {
  RestModel model;
  const Status status = ReadSkinnedGltf(WriteGltf(gltf_.document), &model);
  ASSERT_TRUE(status.ok()) << status.message();
  ASSERT_EQ(model.joint_count(), 3u);
  EXPECT_EQ(model.joints[0].name, "hip");
  EXPECT_EQ(model.joints[1].name, "knee");
  EXPECT_EQ(model.joints[2].name, "#0");
  EXPECT_EQ(model.joints[0].skin_index, 2u);
  EXPECT_EQ(model.joints[1].skin_index, 1u);
  EXPECT_EQ(model.joints[2].skin_index, 0u);
  EXPECT_EQ(model.joints[0].parent, -1);
  EXPECT_EQ(model.joints[1].parent, 0);
  EXPECT_EQ(model.joints[2].parent, 1);
  // Offsets: the root node's matrix above hip, "mid" between hip and knee.
  ExpectAffineNear(model.joints[0].parent_offset, {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 5}, 0);
  ExpectAffineNear(model.joints[1].parent_offset, {1, 0, 0, 0, 0, 1, 0, 1, 0, 0, 1, 0}, 0);
  ExpectAffineNear(model.joints[2].parent_offset, {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}, 0);
  // knee's matrix decomposed: Rz(90 deg), scale 2, translation (0, 2, 0).
  const RestJoint& knee = model.joints[1];
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(knee.scale[i], 2.0, 1e-12);
  EXPECT_NEAR(knee.translation[1], 2.0, 1e-12);
  EXPECT_NEAR(std::abs(knee.rotation[2]), std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(std::abs(knee.rotation[3]), std::sqrt(0.5), 1e-12);
  // Column-major inverse bind matrices, kept with their joint.
  for (const RestJoint& joint : model.joints) {
    const double k = joint.skin_index;
    ExpectAffineNear(joint.inverse_bind, {1, 0.5, 0, -(k + 1), 0, 1, 0, 10, 0, 0, 1, 20}, 0);
  }
}

TEST_F(GltfSkinTest, HandMadeMeshAccessors) {
  RestModel model;
  ASSERT_TRUE(ReadSkinnedGltf(WriteGltf(gltf_.document), &model).ok());
  // Primitive 0 from a strided view with vertex 1 replaced sparsely;
  // primitive 1 appended after it.
  EXPECT_EQ(model.positions, (std::vector<double>{0, 0, 0, 5, 6, 7, 0, 1, 0,  //
                                                  2, 0, 0, 3, 0, 0, 4, 0, 0}));
  // Primitive 1's normals: an accessor without bufferView, sparse at 0 and 2.
  EXPECT_EQ(model.normals, (std::vector<double>{0, 0, 1, 0, 0, 1, 0, 0, 1,  //
                                                0, 1, 0, 0, 0, 0, 1, 0, 0}));
  EXPECT_EQ(model.triangles, (std::vector<uint32_t>{0, 1, 2, 3, 5, 4}));
}

TEST_F(GltfSkinTest, HandMadeWeightsRemappedMergedNormalised) {
  RestModel model;
  ASSERT_TRUE(ReadSkinnedGltf(WriteGltf(gltf_.document), &model).ok());
  ASSERT_EQ(model.initial_influences, 4u);
  ExpectWeightsNormalised(model);
  // Skin indices 0, 1, 2 are joints 2, 1, 0 parents first.
  EXPECT_DOUBLE_EQ(WeightOf(model, 0, 2), 1.0);
  EXPECT_DOUBLE_EQ(WeightOf(model, 1, 1), 1.0);  // 128 + 127 on the same joint, merged
  EXPECT_DOUBLE_EQ(WeightOf(model, 2, 2), 0.5);  // 100 + 100 of 255, normalised
  EXPECT_DOUBLE_EQ(WeightOf(model, 2, 0), 0.5);
  EXPECT_DOUBLE_EQ(WeightOf(model, 3, 0), 1.0);
  EXPECT_DOUBLE_EQ(WeightOf(model, 4, 1), 1.0);  // all zero: bound to its first joint
  EXPECT_NEAR(WeightOf(model, 5, 2), 32768.0 / 65535, 1e-12);
  EXPECT_NEAR(WeightOf(model, 5, 1), 32767.0 / 65535, 1e-12);
  ASSERT_EQ(model.warnings.size(), 3u);
  EXPECT_TRUE(AnyWarningContains(model, "model.gltf: 1 vertices had WEIGHTS_0 not summing to 1"));
  EXPECT_TRUE(AnyWarningContains(model, "1 vertices had all-zero weights"));
  // Primitive 1's sparse normals leave its vertex 1 (mesh vertex 4) zero.
  EXPECT_TRUE(AnyWarningContains(model, "primitive 1: 1 vertices have a zero NORMAL"));
}

TEST_F(GltfSkinTest, GlbAndExternalBufferGiveTheSameModel) {
  RestModel embedded, glb, external;
  ASSERT_TRUE(ReadSkinnedGltf(WriteGltf(gltf_.document), &embedded).ok());

  json document = gltf_.document;
  document["buffers"][0].erase("uri");
  std::string json_chunk = document.dump();
  while (json_chunk.size() % 4 != 0) json_chunk += ' ';
  std::string bin_chunk = gltf_.buffer;
  while (bin_chunk.size() % 4 != 0) bin_chunk += '\0';
  const auto u32 = [](size_t v) { return Pack<uint32_t>({static_cast<uint32_t>(v)}); };
  const std::string file = "glTF" + u32(2) +
                           u32(12 + 8 + json_chunk.size() + 8 + bin_chunk.size()) +
                           u32(json_chunk.size()) + "JSON" + json_chunk +  //
                           u32(bin_chunk.size()) + std::string("BIN\0", 4) + bin_chunk;
  Status status = ReadSkinnedGltf(Write("model.glb", file), &glb);
  ASSERT_TRUE(status.ok()) << status.message();
  EXPECT_EQ(glb.positions, embedded.positions);
  EXPECT_EQ(glb.initial_weights, embedded.initial_weights);

  document["buffers"][0]["uri"] = "model.bin";
  Write("model.bin", gltf_.buffer);
  status = ReadSkinnedGltf(WriteGltf(document), &external);
  ASSERT_TRUE(status.ok()) << status.message();
  EXPECT_EQ(external.positions, embedded.positions);
  EXPECT_EQ(external.normals, embedded.normals);
}

TEST_F(GltfSkinTest, NonTrianglePrimitiveKeepsVerticesSkipsFaces) {
  json document = gltf_.document;
  document["meshes"][0]["primitives"][1]["mode"] = 1;  // lines
  RestModel model;
  ASSERT_TRUE(ReadSkinnedGltf(WriteGltf(document), &model).ok());
  EXPECT_EQ(model.vertex_count(), 6u);
  EXPECT_EQ(model.triangles, (std::vector<uint32_t>{0, 1, 2}));
  EXPECT_TRUE(AnyWarningContains(model, "primitive 1 has mode 1"));
}

TEST_F(GltfSkinTest, NormalsDroppedWhenSomePrimitiveLacksThem) {
  json document = gltf_.document;
  document["meshes"][0]["primitives"][1]["attributes"].erase("NORMAL");
  RestModel model;
  ASSERT_TRUE(ReadSkinnedGltf(WriteGltf(document), &model).ok());
  EXPECT_TRUE(model.normals.empty());
  EXPECT_TRUE(AnyWarningContains(model, "normals dropped"));
}

// Appends `values` as a buffer of its own (data URI), a view and an
// accessor of `type`; returns the accessor's index.
int AddFloatAccessor(json& document, const std::vector<float>& values, const char* type, size_t count) {
  const std::string bytes(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(float));
  document["buffers"].push_back(
      {{"byteLength", bytes.size()}, {"uri", "data:application/octet-stream;base64," + testing::Base64(bytes)}});
  document["bufferViews"].push_back(
      {{"buffer", document["buffers"].size() - 1}, {"byteOffset", 0}, {"byteLength", bytes.size()}});
  document["accessors"].push_back(
      {{"bufferView", document["bufferViews"].size() - 1}, {"componentType", 5126}, {"count", count}, {"type", type}});
  return int(document["accessors"].size() - 1);
}

// TANGENT: read per primitive in order (xyz and handedness), a writer's float
// noise in w snapped to +-1; a handedness that is neither is an error naming
// the attribute; a primitive without TANGENT drops them with a warning.
TEST_F(GltfSkinTest, TangentsAreReadWithTheirHandedness) {
  json document = gltf_.document;
  const std::vector<float> t0 = {1, 0, 0, 1, 0, 0, 1, -1, 0, 1, 0, 0.9999999f};
  const std::vector<float> t1 = {0, 0, 1, -1, 1, 0, 0, 1, 0, 1, 0, -1.0000001f};
  document["meshes"][0]["primitives"][0]["attributes"]["TANGENT"] = AddFloatAccessor(document, t0, "VEC4", 3);
  document["meshes"][0]["primitives"][1]["attributes"]["TANGENT"] = AddFloatAccessor(document, t1, "VEC4", 3);
  RestModel model;
  const Status s = ReadSkinnedGltf(WriteGltf(document), &model);
  ASSERT_TRUE(s.ok()) << s.message();
  const std::vector<double> want = {1, 0, 0, 1, 0, 0, 1, -1, 0, 1, 0, 1, 0, 0, 1, -1, 1, 0, 0, 1, 0, 1, 0, -1};
  EXPECT_EQ(model.tangents, want);

  json bad = document;
  const std::vector<float> half = {1, 0, 0, 1, 0, 0, 1, 0.5f, 0, 1, 0, 1};
  bad["meshes"][0]["primitives"][0]["attributes"]["TANGENT"] = AddFloatAccessor(bad, half, "VEC4", 3);
  ExpectError(bad, "TANGENT 1 has handedness");

  json partial = document;
  partial["meshes"][0]["primitives"][1]["attributes"].erase("TANGENT");
  ASSERT_TRUE(ReadSkinnedGltf(WriteGltf(partial), &model).ok());
  EXPECT_TRUE(model.tangents.empty());
  EXPECT_TRUE(AnyWarningContains(model, "tangents dropped"));
}

TEST_F(GltfSkinTest, SecondInfluenceSetAddsSlots) {
  json document = gltf_.document;
  document["meshes"][0]["primitives"][0]["attributes"]["JOINTS_1"] = 2;
  document["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_1"] = 3;
  RestModel model;
  ASSERT_TRUE(ReadSkinnedGltf(WriteGltf(document), &model).ok());
  EXPECT_EQ(model.initial_influences, 8u);
  ExpectWeightsNormalised(model);
  EXPECT_DOUBLE_EQ(WeightOf(model, 2, 0), 0.5);  // set 1 repeats set 0: still half and half
  EXPECT_DOUBLE_EQ(WeightOf(model, 3, 0), 1.0);  // primitive 1 has no set 1: padded
}

// ------------------------------------------------------------------ errors

TEST_F(GltfSkinTest, AccessorBeyondItsBufferView) {
  json document = gltf_.document;
  document["accessors"][5]["count"] = 4;
  ExpectError(document, "accessor 5 (POSITION): 4 elements");
  document = gltf_.document;
  document["accessors"][1]["byteOffset"] = 1000;
  ExpectError(document, "accessor 1 (NORMAL)");
}

TEST_F(GltfSkinTest, BufferViewBeyondItsBuffer) {
  json document = gltf_.document;
  document["bufferViews"][0]["byteLength"] = 100000;
  ExpectError(document, "exceeds its buffer");
}

TEST_F(GltfSkinTest, StrideSmallerThanElement) {
  json document = gltf_.document;
  document["bufferViews"][0]["byteStride"] = 8;
  ExpectError(document, "byteStride 8 is smaller than an element");
}

TEST_F(GltfSkinTest, SparseErrors) {
  json document = gltf_.document;
  document["accessors"][0]["sparse"]["count"] = 4;
  ExpectError(document, "sparse count 4");
  document = gltf_.document;
  document["accessors"][0]["sparse"]["values"]["bufferView"] = 99;
  ExpectError(document, "bufferView 99 does not exist");
}

TEST_F(GltfSkinTest, WrongAccessorType) {
  json document = gltf_.document;
  document["accessors"][2]["type"] = "VEC3";
  ExpectError(document, "accessor 2 (JOINTS): is VEC3, expected VEC4");
}

TEST_F(GltfSkinTest, DisallowedComponentTypes) {
  json document = gltf_.document;
  document["accessors"][3].erase("normalized");
  ExpectError(document, "must be normalized");
  document = gltf_.document;
  document["accessors"][0]["componentType"] = kUShort;
  ExpectError(document, "component type 5123 is not allowed");
}

TEST_F(GltfSkinTest, JointIndexOutOfRange) {
  json document = gltf_.document;
  document["skins"][0]["joints"] = {5, 3};
  ExpectError(document, "refers to joint 2 of a skin with 2 joints");
}

// Two non-joint nodes between hip and knee whose transforms do not commute:
// "mid" (+1 y) and below it "turn" (Rz 90 degrees). The knee's parent offset
// is mid * turn, by hand [Rz90 | (0, 1, 0)]; the other order, turn * mid,
// would put the translation at (-1, 0, 0).
TEST_F(GltfSkinTest, NonJointAncestorsComposeInHierarchyOrder) {
  json document = gltf_.document;
  document["nodes"].push_back({{"name", "turn"}, {"rotation", {0, 0, std::sqrt(0.5), std::sqrt(0.5)}}, {"children", {3}}});
  document["nodes"][2]["children"] = {6};
  RestModel model;
  const Status status = ReadSkinnedGltf(WriteGltf(document), &model);
  ASSERT_TRUE(status.ok()) << status.message();
  ASSERT_EQ(model.joints[1].name, "knee");
  ExpectAffineNear(model.joints[1].parent_offset, {0, -1, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0}, 1e-12);
}

TEST_F(GltfSkinTest, NodeWithTwoParents) {
  json document = gltf_.document;
  document["nodes"][5]["children"] = {1};
  ExpectError(document, "node 1 has two parents");
}

TEST_F(GltfSkinTest, NodeCycle) {
  json document = gltf_.document;
  document["nodes"][0].erase("children");
  document["nodes"][5]["children"] = {1};
  ExpectError(document, "cycle");
}

TEST_F(GltfSkinTest, ShearedJointMatrix) {
  json document = gltf_.document;
  document["nodes"][3]["matrix"] = {1, 0, 0, 0, 1, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  ExpectError(document, "shear");
}

TEST_F(GltfSkinTest, NoSkinnedNode) {
  json document = gltf_.document;
  document["nodes"][4].erase("skin");
  ExpectError(document, "no node has both a mesh and a skin");
}

TEST_F(GltfSkinTest, MalformedAndMissingFiles) {
  RestModel model;
  const std::string broken = Write("broken.gltf", "{ not json");
  Status status = ReadSkinnedGltf(broken, &model);
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.message().find(broken), std::string::npos) << status.message();

  const std::string fake_glb = Write("fake.glb", gltf_.document.dump());
  status = ReadSkinnedGltf(fake_glb, &model);
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.message().find("not a GLB"), std::string::npos) << status.message();

  status = ReadSkinnedGltf((dir_ / "absent.gltf").string(), &model);
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.message().find("absent.gltf"), std::string::npos);
}

}  // namespace
}  // namespace skinffd::formats
