// SPDX-License-Identifier: MIT
// skinffd_sculpt_walk (tests/data/sculpt_walk.cpp) on a small Cesium Man set
// with two hand-made poses added: the rest pose, and one knee flexed with
// every other joint at rest. Checked against the file's own skinning (by
// formats::SkinRestModel, which the sculpt also calls: this test checks what
// the sculpt adds to it; SkinRestModel itself is checked against tinygltf's
// node tree, evaluated independently, by gltf_io_test's ExampleSetWriter
// round trips): what a joint at rest, a flexed joint and flesh far from it
// give, and that the output is deterministic.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <sys/wait.h>

#include "formats/example_manifest.h"
#include "formats/example_set_writer.h"
#include "formats/obj_mesh.h"
#include "formats/rig_file.h"
#include "runtime/deformer.h"
#include "runtime/rig_math.h"

namespace skinffd {
namespace {

namespace fs = std::filesystem;
using nlohmann::ordered_json;

const std::string kCesium = std::string(SKINFFD_SHARED_DATA) + "/khronos/cesium_man.gltf";
constexpr double kFlexDegrees = 60;

std::string ReadText(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

int RunSculpt(const fs::path& dir, std::string* output) {
  FILE* pipe = popen((std::string(SKINFFD_SCULPT_WALK) + " " + dir.string() + " 2>&1").c_str(), "r");
  char buffer[4096];
  while (size_t n = fread(buffer, 1, sizeof buffer, pipe)) output->append(buffer, n);
  const int status = pclose(pipe);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// The file's own skinning at a manifest pose, as OBJ text stores it (the
// sculpt writes 9 significant digits; equal doubles print equally).
std::vector<double> OwnSkinning(const formats::RestModel& rest, const formats::Pose& pose) {
  std::vector<formats::LocalTrs> locals(rest.joint_count());
  for (size_t j = 0; j < locals.size(); ++j) {
    double relative[4];
    rigmath::QuatFromEulerXyz(&pose.euler_rad[3 * j], relative);
    rigmath::QuatMultiply(rest.joints[j].rotation.data(), relative, locals[j].rotation.data());
    std::copy_n(&pose.translations[3 * j], 3, locals[j].translation.begin());
    locals[j].scale = rest.joints[j].scale;
  }
  std::vector<double> skinned, printed;
  EXPECT_TRUE(formats::SkinRestModel(rest, locals, &skinned).ok());
  EXPECT_TRUE(formats::internal::ParseObjPositions(formats::FormatObj(skinned, {}, ""), "own", 1u << 24, &printed)
                  .ok());
  return printed;
}

double Distance(const std::vector<double>& a, const std::vector<double>& b, size_t v) {
  return std::hypot(a[3 * v] - b[3 * v], a[3 * v + 1] - b[3 * v + 1], a[3 * v + 2] - b[3 * v + 2]);
}

class SculptWalk : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("skinffd_sculpt_walk_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    formats::ExamplesFromGltfResult result;
    const Status written =
        formats::WriteExamplesFromGltf({.gltf_path = kCesium, .frames = 4, .holdout = 2, .out_dir = dir_ / "set"},
                                       &result);
    ASSERT_TRUE(written.ok()) << written.message();

    // The knee: the middle joint (a parent and one child) with the longest
    // bone to its child, found from the bind matrices.
    formats::ExampleSet set;
    ASSERT_TRUE(formats::ReadExampleSet((dir_ / "set/examples.json").string(), &set).ok());
    const formats::RestModel& rest = set.rest;
    for (uint32_t j = 0; j < rest.joint_count(); ++j) {
      int children = 0;
      uint32_t child = 0;
      for (uint32_t c = 0; c < rest.joint_count(); ++c) {
        if (rest.joints[c].parent != static_cast<int32_t>(j)) continue;
        ++children;
        child = c;
      }
      if (rest.joints[j].parent < 0 || children != 1) continue;
      const double bone = std::sqrt(DistanceSquared(BindPosition(rest, j), BindPosition(rest, child)));
      if (bone > bone_) {
        knee_ = j;
        bone_ = bone;
      }
    }
    ASSERT_GT(bone_, 0);
    parent_bone_ =
        std::sqrt(DistanceSquared(BindPosition(rest, knee_), BindPosition(rest, uint32_t(rest.joints[knee_].parent))));

    // Two more examples, the poses given as Euler angles; their meshes are
    // placeholders the sculpt overwrites.
    ordered_json manifest = ordered_json::parse(ReadText(dir_ / "set/examples.json"));
    std::string knee_name = "#";  // appended, not "#" + ...: GCC 12 warns falsely (-Wrestrict)
    knee_name += std::to_string(rest.joints[knee_].skin_index);
    manifest["examples"].push_back({{"name", "rest"}, {"pose", ordered_json::object()}, {"mesh", "rest.obj"}});
    manifest["examples"].push_back(
        {{"name", "flex"}, {"pose", {{knee_name, {{"euler", {0, 0, kFlexDegrees}}}}}}, {"mesh", "flex.obj"}});
    std::ofstream(dir_ / "set/examples.json") << manifest.dump(2) << "\n";
    fs::copy_file(dir_ / "set/example_000.obj", dir_ / "set/rest.obj");
    fs::copy_file(dir_ / "set/example_000.obj", dir_ / "set/flex.obj");
    manifest_bytes_ = ReadText(dir_ / "set/examples.json");
  }
  void TearDown() override { fs::remove_all(dir_); }

  static std::array<double, 3> BindPosition(const formats::RestModel& rest, uint32_t j) {
    formats::Affine3d bind;
    EXPECT_TRUE(rigmath::AffineInverse(rest.joints[j].inverse_bind.data(), bind.data()));
    return {bind[3], bind[7], bind[11]};
  }
  static double DistanceSquared(const std::array<double, 3>& a, const std::array<double, 3>& b) {
    return (a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]);
  }

  fs::path dir_;
  uint32_t knee_ = 0;
  double bone_ = 0, parent_bone_ = 0;
  std::string manifest_bytes_;
};

TEST_F(SculptWalk, RestIsUntouchedAFlexedKneeBulgesLocallyAndTheWalkChanges) {
  std::string output;
  ASSERT_EQ(RunSculpt(dir_ / "set", &output), 0) << output;
  EXPECT_NE(output.find("rewrote 8 OBJ files"), std::string::npos) << output;
  EXPECT_EQ(ReadText(dir_ / "set/examples.json"), manifest_bytes_);  // the manifest is left as is

  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet((dir_ / "set/examples.json").string(), &set).ok());
  const formats::RestModel& rest = set.rest;
  const size_t V = rest.vertex_count();
  ASSERT_EQ(set.examples.size(), 6u);

  // (a) The rest pose: every joint at rest, no offset, the file's own skinning.
  const formats::Example& at_rest = set.examples[4];
  ASSERT_EQ(at_rest.name, "rest");
  const std::vector<double> own_rest = OwnSkinning(rest, at_rest.pose);
  double worst = 0;
  for (size_t v = 0; v < V; ++v) worst = std::max(worst, Distance(at_rest.positions, own_rest, v));
  EXPECT_LE(worst, 1e-9);

  // (b) The knee flexed by 60 degrees: its bulge alone is at least
  // 0.16 L (1 - cos 60)/2 = 0.04 L at the knee (L its bone to the ankle),
  // times the falloff within 0.2 L of it ((1 - (0.2/0.6)^2)^3 = 0.70); after
  // skinning at least half of that (blending the thigh's and the shin's
  // rotations, 60 degrees apart, shortens an offset by at most cos 30).
  // Flesh further than 2 x the longer of the knee's two bones from the knee
  // is outside both terms' support (the muscle's reaches 0.5 + 0.6 parent
  // bones), and so is flesh with no weight on the hip, the knee or the ankle
  // (the other leg, 0.14 away); every other joint is at rest. Both keep the
  // file's own skinning exactly.
  const formats::Example& flex = set.examples[5];
  ASSERT_EQ(flex.name, "flex");
  const std::vector<double> own_flex = OwnSkinning(rest, flex.pose);
  const std::array<double, 3> knee = BindPosition(rest, knee_);
  const double far = 2 * std::max(bone_, parent_bone_);
  const uint32_t K = rest.initial_influences;
  double near_change = 0, far_change = 0, off_limb_change = 0;
  size_t near_count = 0, far_count = 0, off_limb_near_count = 0;
  for (size_t v = 0; v < V; ++v) {
    const double d =
        std::sqrt(DistanceSquared({rest.positions[3 * v], rest.positions[3 * v + 1], rest.positions[3 * v + 2]}, knee));
    const double change = Distance(flex.positions, own_flex, v);
    if (d < 0.2 * bone_) {
      near_change = std::max(near_change, change);
      ++near_count;
    }
    if (d > far) {
      far_change = std::max(far_change, change);
      ++far_count;
    }
    double limb = 0;
    for (uint32_t k = 0; k < K; ++k) {
      const uint32_t j = rest.initial_joints[v * K + k];
      if (j == knee_ || j == uint32_t(rest.joints[knee_].parent) || rest.joints[j].parent == int32_t(knee_))
        limb += rest.initial_weights[v * K + k];
    }
    if (limb == 0) {
      off_limb_change = std::max(off_limb_change, change);
      if (d < bone_) ++off_limb_near_count;
    }
  }
  EXPECT_GT(near_count, 10u);
  EXPECT_GT(far_count, V / 2);  // most of the body
  EXPECT_GT(off_limb_near_count, 50u);  // the other knee is within the falloff
  EXPECT_GE(near_change, 0.5 * 0.04 * 0.70 * bone_);
  EXPECT_LE(near_change, 0.3 * bone_);  // plausible: a bulge, not a spike
  EXPECT_LE(far_change, 1e-9);
  EXPECT_LE(off_limb_change, 1e-9);

  // The walk's own poses change (the sculpt is there), by less than 5% of the
  // rest bounding box anywhere.
  double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (size_t i = 0; i < rest.positions.size(); ++i) {
    lo[i % 3] = std::min(lo[i % 3], rest.positions[i]);
    hi[i % 3] = std::max(hi[i % 3], rest.positions[i]);
  }
  const double diagonal = std::hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
  for (const formats::Example& ex : set.examples) {
    if (ex.name == "rest" || ex.name == "flex") continue;
    const std::vector<double> own = OwnSkinning(rest, ex.pose);
    double change = 0;
    for (size_t v = 0; v < V; ++v) change = std::max(change, Distance(ex.positions, own, v));
    EXPECT_GT(change, 1e-3 * diagonal) << ex.name;
    EXPECT_LT(change, 5e-2 * diagonal) << ex.name;
  }
}

TEST_F(SculptWalk, RunsAreByteIdenticalWhereverTheSetIs) {
  fs::copy(dir_ / "set", dir_ / "copy", fs::copy_options::recursive);
  std::string output;
  ASSERT_EQ(RunSculpt(dir_ / "set", &output), 0) << output;
  ASSERT_EQ(RunSculpt(dir_ / "copy", &output), 0) << output;
  std::vector<std::string> first;
  for (const char* name : {"example_000.obj", "example_003.obj", "holdout_001.obj", "flex.obj"})
    first.push_back(ReadText(dir_ / "set" / name));
  // Again on the sculpted set: the targets come from the rest mesh and the
  // poses, not from the meshes already there.
  ASSERT_EQ(RunSculpt(dir_ / "set", &output), 0) << output;
  size_t i = 0;
  for (const char* name : {"example_000.obj", "example_003.obj", "holdout_001.obj", "flex.obj"}) {
    EXPECT_EQ(ReadText(dir_ / "set" / name), first[i]) << name;
    EXPECT_EQ(ReadText(dir_ / "copy" / name), first[i]) << name;
    ++i;
  }
}

TEST_F(SculptWalk, RefusesAFolderWithoutASet) {
  std::string output;
  EXPECT_EQ(RunSculpt(dir_ / "nothing", &output), 1);
  EXPECT_NE(output.find("examples.json"), std::string::npos) << output;
}

// The whole-character target, as a user runs it: on the sculpted walk (16
// examples, 8 holdout frames), `skinffd fit` with no options lays the
// correctives out per joint region, and its holdout error is at most half
// that of the weights alone (K = 4). Under the sanitizers (several times
// slower) the search gets a smaller budget and refinement fewer rounds:
// there the fit need only beat the weights.
TEST(CesiumWalk, DefaultFitHalvesTheWeightsOnlyHoldoutError) {
  const fs::path dir = fs::temp_directory_path() / ("skinffd_cesium_walk_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  formats::ExamplesFromGltfResult written;
  ASSERT_TRUE(
      formats::WriteExamplesFromGltf({.gltf_path = kCesium, .frames = 16, .holdout = 8, .out_dir = dir.string()},
                                     &written)
          .ok());
  std::string output;
  ASSERT_EQ(RunSculpt(dir, &output), 0) << output;
  const std::string command = std::string(SKINFFD_CLI) + " fit " + (dir / "examples.json").string() + " -o " +
                              (dir / "walk.rig").string() + " --report " + (dir / "report.json").string() +
#if defined(__SANITIZE_ADDRESS__)
                              " --search-budget 4 --refine 2" +
#endif
                              " > /dev/null 2>&1";
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  const nlohmann::json report = nlohmann::json::parse(ReadText(dir / "report.json"));
  // `skinffd inspect` says what the runtime reads of the correctives, as
  // given and with the vertices ordered by driver set: the groups a block
  // the Deformer builds, and on a whole character the order's saving
  // (6.38 -> 3.31 on the default fit).
  {
    const std::string rig = (dir / "walk.rig").string(), text = (dir / "inspect.txt").string();
    ASSERT_EQ(std::system((std::string(SKINFFD_CLI) + " inspect " + rig + " > " + text).c_str()), 0);
    const std::string printed = ReadText(text);
    double given = NAN, ordered = NAN;
    const size_t at = printed.find("runtime: ");
    ASSERT_NE(at, std::string::npos) << printed;
    ASSERT_EQ(std::sscanf(printed.c_str() + at,
                          "runtime: %lf corrective groups a 16-vertex block, %*f bytes read a vertex a frame (float "
                          "deltas); ordered by driver set (OrderVerticesByDrivers) %lf",
                          &given, &ordered),
              2)
        << printed.substr(at, 200);
    formats::RigFile file;
    ASSERT_TRUE(formats::RigFile::Load(rig, &file).ok());
    std::unique_ptr<runtime::Deformer> deformer;
    ASSERT_TRUE(runtime::Deformer::Create(file.rig(), &deformer).ok());
    const double blocks = double((file.rig().vertex_count + 15) / 16);
    EXPECT_NEAR(given, double(deformer->ffd_group_count()) / blocks, 0.005);
    EXPECT_LT(ordered, 0.7 * given);
  }
  fs::remove_all(dir);
  ASSERT_TRUE(report.contains("regions"));
  EXPECT_GE(report["regions"]["regions"].size(), 10u);
  // The choices are per region: the report gives no one configuration.
  EXPECT_EQ(report["ffd"]["layout"], "regions");
  EXPECT_TRUE(report["ffd"]["chosen"].is_null()) << report["ffd"]["chosen"].dump();
  for (const auto& region : report["regions"]["regions"]) EXPECT_GT(region["chosen"]["coefficients"], 0) << region.dump();
  double weights = NAN, chosen = NAN;
  for (const auto& stage : report["stages"]) {
    if (stage["name"] == "weights only") weights = stage["holdout_rmse"];
    if (stage["name"] == report["chosen_stage"]) chosen = stage["holdout_rmse"];
  }
#if defined(__SANITIZE_ADDRESS__)
  EXPECT_LT(chosen, weights) << report["chosen_stage"];
#else
  EXPECT_LE(chosen, 0.5 * weights) << report["chosen_stage"] << " " << chosen << " vs weights only " << weights;
#endif
}

}  // namespace
}  // namespace skinffd
