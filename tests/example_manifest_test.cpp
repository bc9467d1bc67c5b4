// SPDX-License-Identifier: MIT
#include "formats/example_manifest.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>

#include "formats/gltf_skin.h"
#include "formats/obj_mesh.h"
#include "runtime/rig_math.h"
#include "test_files.h"

namespace skinffd::formats {
namespace {

using nlohmann::json;

const std::string kTwistArm = std::string(SKINFFD_SHARED_DATA) + "/twist-arm";
const std::string kCesiumMan = std::string(SKINFFD_SHARED_DATA) + "/khronos/cesium_man.gltf";
constexpr double kDegree = std::numbers::pi / 180;

class ExampleManifestTest : public testing::TempDirTest {
 protected:

  // A manifest over the twist-arm rest model and meshes (absolute paths).
  static json TwistManifest(json examples) {
    return {{"format", "skinffd-examples"},
            {"version", 1},
            {"rest", kTwistArm + "/rest.gltf"},
            {"examples", std::move(examples)}};
  }
  static json ExampleJson(const std::string& name, json pose,
                          const std::string& mesh = "twist_015.obj") {
    return {{"name", name}, {"pose", std::move(pose)}, {"mesh", kTwistArm + "/" + mesh}};
  }

  ExampleSet ReadOk(const json& manifest) {
    ExampleSet set;
    const Status status = ReadExampleSet(Write("examples.json", manifest.dump()), &set);
    EXPECT_TRUE(status.ok()) << status.message();
    return set;
  }

  // Expects reading `text` as a manifest to fail naming the manifest and every one of `parts`.
  void ExpectError(const std::string& text, std::initializer_list<std::string> parts) {
    const std::string path = Write("examples.json", text);
    ExampleSet set;
    const Status status = ReadExampleSet(path, &set);
    ASSERT_FALSE(status.ok());
    EXPECT_NE(status.message().find(path), std::string::npos) << status.message();
    for (const std::string& part : parts)
      EXPECT_NE(status.message().find(part), std::string::npos) << status.message();
  }

};

TEST_F(ExampleManifestTest, ReadsTwistArm) {
  ExampleSet set;
  const Status status = ReadExampleSet(kTwistArm + "/examples.json", &set);
  ASSERT_TRUE(status.ok()) << status.message();
  EXPECT_EQ(set.manifest_path, kTwistArm + "/examples.json");
  EXPECT_EQ(set.rest.joint_count(), 3u);
  ASSERT_EQ(set.examples.size(), 5u);
  EXPECT_TRUE(set.holdout.empty());
  const double twist_degrees[] = {0, 15, 50, 85, 100};
  for (size_t e = 0; e < 5; ++e) {
    const Example& example = set.examples[e];
    EXPECT_EQ(example.mesh_path, kTwistArm + "/" + example.name + ".obj");
    EXPECT_EQ(example.positions.size(), 3u * 2440);
    ASSERT_EQ(example.pose.euler_rad.size(), 9u);
    for (size_t i = 0; i < 9; ++i) {
      const double expected = i == 4 ? twist_degrees[e] * kDegree : 0.0;  // forearm Y
      EXPECT_NEAR(example.pose.euler_rad[i], expected, 1e-15) << example.name << " " << i;
    }
    EXPECT_EQ(example.pose.translations, (std::vector<double>{0, 0, 0, 0, 1, 0, 0, 1, 0}));
  }
  EXPECT_EQ(set.examples[1].name, "twist_015");
}

TEST_F(ExampleManifestTest, RotationFormEqualsEulerForm) {
  // Twist-arm's rest rotations are identity: the absolute rotation is Ry(15).
  const double ry15[4] = {0, std::sin(7.5 * kDegree), 0, std::cos(7.5 * kDegree)};
  const ExampleSet set = ReadOk(
      TwistManifest({ExampleJson("euler", {{"forearm", {{"euler", {0, 15, 0}}}}}),
                     ExampleJson("rotation", {{"forearm",
                                               {{"rotation", {ry15[0], ry15[1], ry15[2], ry15[3]}},
                                                {"translation", {0, 1.25, 0}}}}})}));
  ASSERT_EQ(set.examples.size(), 2u);
  for (int i = 0; i < 9; ++i)
    EXPECT_NEAR(set.examples[1].pose.euler_rad[i], set.examples[0].pose.euler_rad[i], 1e-12) << i;
  EXPECT_DOUBLE_EQ(set.examples[1].pose.translations[4], 1.25);
  EXPECT_DOUBLE_EQ(set.examples[0].pose.translations[4], 1.0);  // rest translation kept
}

// 410 and -310 degrees are 50: each Euler factor is periodic in its own
// angle, and poses are kept in (-180, 180] so that whatever compares or
// averages them sees one pose (by hand: 410 - 360, -310 + 360, 540 - 360,
// -180 -> 180, 179.5 kept).
TEST_F(ExampleManifestTest, EulerAnglesAreReadModulo360) {
  const ExampleSet set = ReadOk(TwistManifest({ExampleJson("a", {{"forearm", {{"euler", {410, -310, 540}}}}}),
                                               ExampleJson("b", {{"forearm", {{"euler", {-180, 179.5, -0.25}}}}})}));
  ASSERT_EQ(set.examples.size(), 2u);
  const double a[3] = {50, 50, 180}, b[3] = {180, 179.5, -0.25};
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(set.examples[0].pose.euler_rad[3 + i], a[i] * kDegree, 1e-12) << i;
    EXPECT_NEAR(set.examples[1].pose.euler_rad[3 + i], b[i] * kDegree, 1e-12) << i;
  }
}

TEST_F(ExampleManifestTest, RotationIsRelativeToANonTrivialRest) {
  // cesium_man's joints are unnamed ("#k") and have non-identity rest rotations.
  RestModel rest;
  ASSERT_TRUE(ReadSkinnedGltf(kCesiumMan, &rest).ok());
  uint32_t joint;
  ASSERT_TRUE(ResolveJointName(rest, "#3", &joint).ok());
  const double euler[3] = {10 * kDegree, -20 * kDegree, 30 * kDegree};
  double relative[4], absolute[4];
  rigmath::QuatFromEulerXyz(euler, relative);
  rigmath::QuatMultiply(rest.joints[joint].rotation.data(), relative, absolute);
  ASSERT_TRUE(WriteObj((dir_ / "rest.obj").string(), rest.positions, {}, "rest").ok());
  const json rotation_pose = {
      {"#3", {{"rotation", {absolute[0], absolute[1], absolute[2], absolute[3]}}}}};
  const json euler_pose = {{"#3", {{"euler", {euler[0], euler[1], euler[2]}}}}};
  const json manifest = {
      {"format", "skinffd-examples"},
      {"version", 1},
      {"rest", kCesiumMan},
      {"angle_unit", "radian"},
      {"examples", {{{"name", "a"}, {"pose", rotation_pose}, {"mesh", "rest.obj"}}}},
      {"holdout", {{{"name", "b"}, {"pose", euler_pose}, {"mesh", "rest.obj"}}}}};
  const ExampleSet set = ReadOk(manifest);
  ASSERT_EQ(set.examples.size(), 1u);
  ASSERT_EQ(set.holdout.size(), 1u);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(set.examples[0].pose.euler_rad[3 * joint + i], euler[i], 1e-9);
    EXPECT_NEAR(set.holdout[0].pose.euler_rad[3 * joint + i], euler[i], 1e-15);
  }
  EXPECT_EQ(set.holdout[0].name, "b");
  EXPECT_EQ(set.holdout[0].mesh_path, (dir_ / "rest.obj").string());
  EXPECT_FALSE(set.rest.warnings.empty());  // the weight repair travels with the set
}

TEST_F(ExampleManifestTest, ResolvesNamesAndSkinIndices) {
  const ExampleSet set = ReadOk(TwistManifest({ExampleJson("e", json::object())}));
  uint32_t joint = 99;
  EXPECT_TRUE(ResolveJointName(set.rest, "forearm", &joint).ok());
  EXPECT_EQ(joint, 1u);
  EXPECT_TRUE(ResolveJointName(set.rest, "#2", &joint).ok());
  EXPECT_EQ(joint, 2u);
  EXPECT_FALSE(ResolveJointName(set.rest, "#3", &joint).ok());
  const Status status = ResolveJointName(set.rest, "elbow", &joint);
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.message().find("\"elbow\""), std::string::npos);
}

TEST_F(ExampleManifestTest, AmbiguousNameNeedsSkinIndex) {
  RestModel model;
  model.joints.resize(2);
  model.joints[0].name = model.joints[1].name = "bone";
  model.joints[1].skin_index = 1;
  uint32_t joint;
  const Status status = ResolveJointName(model, "bone", &joint);
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.message().find("ambiguous"), std::string::npos);
  EXPECT_TRUE(ResolveJointName(model, "#1", &joint).ok());
  EXPECT_EQ(joint, 1u);
}

TEST_F(ExampleManifestTest, RelativePathsAndGltfMeshes) {
  std::filesystem::copy_file(kTwistArm + "/rest.gltf", dir_ / "rest.gltf");
  std::filesystem::copy_file(kTwistArm + "/twist_050.obj", dir_ / "twist_050.obj");
  const json manifest = {
      {"format", "skinffd-examples"},
      {"version", 1},
      {"rest", "rest.gltf"},
      {"examples",
       {{{"name", "obj"}, {"mesh", "twist_050.obj"}}, {{"name", "gltf"}, {"mesh", "rest.gltf"}}}}};
  const ExampleSet set = ReadOk(manifest);
  ASSERT_EQ(set.examples.size(), 2u);
  EXPECT_EQ(set.examples[1].positions, set.rest.positions);
  EXPECT_EQ(set.examples[0].pose.euler_rad, std::vector<double>(9, 0.0));  // no pose: rest
}

// ------------------------------------------------------------------ errors

TEST_F(ExampleManifestTest, UnknownJointNamesManifestExampleAndJoint) {
  ExpectError(TwistManifest({ExampleJson("bent", {{"elbow", {{"euler", {0, 1, 0}}}}})}).dump(),
              {"\"bent\"", "unknown joint \"elbow\""});
}

TEST_F(ExampleManifestTest, WrongVertexCountNamesMeshAndCounts) {
  const std::string mesh = Write("small.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n");
  json manifest = TwistManifest({ExampleJson("e", json::object())});
  manifest["examples"][0]["mesh"] = mesh;
  ExpectError(manifest.dump(), {mesh, "has 3 vertices", "2440"});
}

TEST_F(ExampleManifestTest, HeaderErrors) {
  ExpectError(TwistManifest(json::array()).dump(), {"\"examples\" is empty"});
  json manifest = TwistManifest({ExampleJson("e", json::object())});
  manifest["format"] = "skinffd";
  ExpectError(manifest.dump(), {"\"format\" is \"skinffd\""});
  manifest = TwistManifest({ExampleJson("e", json::object())});
  manifest["version"] = 2;
  ExpectError(manifest.dump(), {"\"version\" must be 1"});
  manifest = TwistManifest({ExampleJson("e", json::object())});
  manifest["rotation_order"] = "ZYX";
  ExpectError(manifest.dump(), {"\"ZYX\" is not supported"});
  manifest = TwistManifest({ExampleJson("e", json::object())});
  manifest["angle_unit"] = "grad";
  ExpectError(manifest.dump(), {"\"angle_unit\""});
  manifest = TwistManifest({ExampleJson("e", json::object())});
  manifest.erase("examples");
  ExpectError(manifest.dump(), {"\"examples\" is missing"});
}

TEST_F(ExampleManifestTest, PoseErrors) {
  ExpectError(TwistManifest({ExampleJson("e", {{"forearm", {{"eular", {0, 1, 0}}}}})}).dump(),
              {"joint \"forearm\"", "unknown key \"eular\""});
  ExpectError(TwistManifest({ExampleJson("e", {{"forearm", {{"rotation", {0, 0, 0, 2}}}}})}).dump(),
              {"not a unit quaternion"});
  ExpectError(TwistManifest({ExampleJson("e", {{"forearm", {{"euler", {0, 1}}}}})}).dump(),
              {"\"euler\" must be an array of 3"});
  ExpectError(
      TwistManifest(
          {ExampleJson("e", {{"forearm", {{"euler", {0, 1, 0}}, {"rotation", {0, 0, 0, 1}}}}})})
          .dump(),
      {"both"});
  ExpectError(
      TwistManifest({ExampleJson("e", {{"forearm", json::object()}, {"#1", json::object()}})})
          .dump(),
      {"posed twice"});
}

TEST_F(ExampleManifestTest, DuplicateExampleNames) {
  json manifest = TwistManifest({ExampleJson("same", json::object())});
  manifest["holdout"] = {ExampleJson("same", json::object())};
  ExpectError(manifest.dump(), {"two examples are named \"same\""});
}

TEST_F(ExampleManifestTest, MissingMeshAndRestFiles) {
  ExpectError(TwistManifest({ExampleJson("e", json::object(), "absent.obj")}).dump(),
              {"absent.obj"});
  json manifest = TwistManifest({ExampleJson("e", json::object())});
  manifest["rest"] = "absent.gltf";
  ExpectError(manifest.dump(), {"absent.gltf"});
}

TEST_F(ExampleManifestTest, MalformedJson) {
  ExpectError("{\"format\": \"skinffd-examples\", ", {"invalid JSON"});
  ExpectError("[1, 2]", {"must be a JSON object"});
}

TEST_F(ExampleManifestTest, MissingManifest) {
  ExampleSet set;
  const Status status = ReadExampleSet((dir_ / "absent.json").string(), &set);
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.message().find("absent.json"), std::string::npos);
}

}  // namespace
}  // namespace skinffd::formats
