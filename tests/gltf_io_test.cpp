// SPDX-License-Identifier: MIT
// glTF in (animation sampling, example sets from an animated glTF) and glTF
// out (rig export: validator, re-import against the runtime).
#include <gtest/gtest.h>
#include <tiny_gltf.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sys/wait.h>

#include "formats/example_manifest.h"
#include "formats/example_set_writer.h"
#include "formats/gltf_animation.h"
#include "formats/gltf_export.h"
#include "formats/gltf_skin.h"
#include "formats/obj_mesh.h"
#include "formats/rig_file.h"
#include "runtime/deformer.h"
#include "runtime/rig_math.h"
#include "test_rigs.h"

namespace skinffd {
namespace {

namespace fs = std::filesystem;
using formats::Affine3d;
using formats::LocalTrs;
using nlohmann::json;
constexpr double kPi = std::numbers::pi;

const std::string kShared = SKINFFD_SHARED_DATA;
const std::string kCesium = kShared + "/khronos/cesium_man.gltf";
const std::string kRiggedSimple = kShared + "/khronos/rigged_simple.gltf";

class TempDir {
 public:
  TempDir() {
    path_ = fs::temp_directory_path() /
            ("skinffd_gltf_io_" + std::to_string(::getpid()) + "_" + std::to_string(counter_++));
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  std::string operator/(const std::string& name) const { return (path_ / name).string(); }
  const fs::path& path() const { return path_; }

 private:
  static inline int counter_ = 0;
  fs::path path_;
};

struct CommandRun {
  int exit_code;
  std::string output;
};

CommandRun Run(const std::string& command) {
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  std::string output;
  char buffer[4096];
  while (size_t n = fread(buffer, 1, sizeof buffer, pipe)) output.append(buffer, n);
  const int status = pclose(pipe);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, output};
}

CommandRun RunCli(const std::string& args) { return Run(std::string(SKINFFD_CLI) + " " + args); }

// The Khronos glTF-Validator (installed on first use by validate.sh).
CommandRun Validate(const std::string& file) {
  return Run(std::string("SKINFFD_NPM_PREFIX=") + SKINFFD_NPM_PREFIX + " " + SKINFFD_GLTF_VALIDATE + " " + file);
}

double BoundingBoxDiagonal(const std::vector<double>& p) {
  double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (size_t i = 0; i < p.size(); ++i) {
    lo[i % 3] = std::min(lo[i % 3], p[i]);
    hi[i % 3] = std::max(hi[i % 3], p[i]);
  }
  return std::hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
}

double MaxDistance(const std::vector<double>& a, const std::vector<double>& b) {
  double worst = 0;
  for (size_t v = 0; v + 2 < a.size(); v += 3)
    worst = std::max(worst, std::hypot(a[v] - b[v], a[v + 1] - b[v + 1], a[v + 2] - b[v + 2]));
  return worst;
}

// ------------------------------------------------------ a hand-made glTF

// Builds a glTF JSON with one external buffer file.
class GltfBuilder {
 public:
  int Add(const void* data, size_t size, int component_type, const char* type, size_t count,
          bool normalized = false, json min = nullptr, json max = nullptr) {
    while (bin_.size() % 4) bin_.push_back(0);
    const size_t offset = bin_.size();
    bin_.insert(bin_.end(), static_cast<const char*>(data), static_cast<const char*>(data) + size);
    g_["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", offset}, {"byteLength", size}});
    json accessor = {{"bufferView", g_["bufferViews"].size() - 1},
                     {"componentType", component_type},
                     {"type", type},
                     {"count", count}};
    if (normalized) accessor["normalized"] = true;
    if (!min.is_null()) accessor["min"] = min, accessor["max"] = max;
    g_["accessors"].push_back(accessor);
    return static_cast<int>(g_["accessors"].size() - 1);
  }
  int Floats(const std::vector<float>& v, const char* type, size_t width, json min = nullptr,
             json max = nullptr) {
    return Add(v.data(), v.size() * 4, 5126, type, v.size() / width, false, min, max);
  }
  json& gltf() { return g_; }
  void Write(const std::string& gltf_path, const std::string& bin_name) {
    g_["buffers"] = json::array({{{"uri", bin_name}, {"byteLength", bin_.size()}}});
    std::ofstream(fs::path(gltf_path).parent_path() / bin_name, std::ios::binary)
        .write(bin_.data(), static_cast<std::streamsize>(bin_.size()));
    std::ofstream(gltf_path) << g_.dump(1);
  }

 private:
  json g_ = {{"asset", {{"version", "2.0"}}}, {"bufferViews", json::array()}, {"accessors", json::array()}};
  std::vector<char> bin_;
};

struct HandMadeOptions {
  bool animate_scale = false;         // knee scale -> 2
  bool move_root = false;             // animate the non-joint root node away from rest
  bool root_constant = false;         // animate the root node with its rest value
  bool animations = true;
};

// root (non-joint, translation 0 0 5) -> hip (joint) -> knee (joint); a
// 3-vertex triangle. Animation 0 (over [0, 2] s):
//   hip translation STEP keys (0,1,0) (1,1,0) (2,1,0) at 0, 1, 2;
//   hip rotation LINEAR, normalised SHORT keys: identity, 90 deg about x;
//   knee rotation LINEAR float: identity, then -(90 deg about z) (same rotation, other hemisphere);
//   knee translation CUBICSPLINE: x(t) = t^3 - t (Hermite reproduces cubics), y = 1.
void WriteHandMade(const std::string& path, const HandMadeOptions& o = {}) {
  GltfBuilder b;
  json& g = b.gltf();
  g["scene"] = 0;
  g["scenes"] = {{{"nodes", {0}}}};
  g["nodes"] = {{{"name", "root"}, {"translation", {0, 0, 5}}, {"children", {1, 3}}},
                {{"name", "hip"}, {"translation", {0, 1, 0}}, {"children", {2}}},
                {{"name", "knee"}, {"translation", {0, 1, 0}}},
                {{"name", "mesh"}, {"mesh", 0}, {"skin", 0}}};
  const std::vector<float> positions = {0, 1, 0, 0, 2, 0, 1, 2, 0};
  const int pos = b.Floats(positions, "VEC3", 3, {0, 1, 0}, {1, 2, 0});
  const uint8_t joints[] = {0, 0, 0, 0, 0, 1, 0, 0, 1, 0, 0, 0};
  const int jnt = b.Add(joints, sizeof joints, 5121, "VEC4", 3);
  const int wgt = b.Floats({1, 0, 0, 0, 0.5f, 0.5f, 0, 0, 1, 0, 0, 0}, "VEC4", 4);
  const uint16_t indices[] = {0, 1, 2, 0};
  const int idx = b.Add(indices, 6, 5123, "SCALAR", 3);
  json primitive = {{"attributes", {{"POSITION", pos}, {"JOINTS_0", jnt}, {"WEIGHTS_0", wgt}}}, {"indices", idx}};
  g["meshes"] = json::array({json{{"primitives", json::array({primitive})}}});
  // IBM = inverse of the rest globals: T(0,-1,-5), T(0,-2,-5), column-major.
  const std::vector<float> ibm = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, -1, -5, 1,
                                  1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, -2, -5, 1};
  g["skins"] = {{{"joints", {1, 2}}, {"inverseBindMatrices", b.Floats(ibm, "MAT4", 16)}}};
  if (!o.animations) {
    b.Write(path, "hand.bin");
    return;
  }
  json samplers = json::array(), channels = json::array();
  auto channel = [&](int node, const char* path_name, const char* interpolation, int input, int output) {
    samplers.push_back({{"input", input}, {"output", output}, {"interpolation", interpolation}});
    channels.push_back({{"sampler", samplers.size() - 1}, {"target", {{"node", node}, {"path", path_name}}}});
  };
  const int t3 = b.Floats({0, 1, 2}, "SCALAR", 1, {0}, {2});
  const int t2 = b.Floats({0, 2}, "SCALAR", 1, {0}, {2});
  channel(1, "translation", "STEP", t3, b.Floats({0, 1, 0, 1, 1, 0, 2, 1, 0}, "VEC3", 3));
  const int16_t hip_rot[] = {0, 0, 0, 32767, 23170, 0, 0, 23170};
  channel(1, "rotation", "LINEAR", t2, b.Add(hip_rot, sizeof hip_rot, 5122, "VEC4", 2, true));
  const float s = std::sqrt(0.5f);
  channel(2, "rotation", "LINEAR", t2, b.Floats({0, 0, 0, 1, 0, 0, -s, -s}, "VEC4", 4));
  // (in-tangent, value, out-tangent) per key; x' = 3t^2 - 1.
  channel(2, "translation", "CUBICSPLINE", t2,
          b.Floats({0, 0, 0, 0, 1, 0, -1, 0, 0, 11, 0, 0, 6, 1, 0, 0, 0, 0}, "VEC3", 3));
  if (o.animate_scale) channel(2, "scale", "LINEAR", t2, b.Floats({1, 1, 1, 2, 2, 2}, "VEC3", 3));
  if (o.move_root) channel(0, "translation", "LINEAR", t2, b.Floats({0, 0, 5, 0, 3, 5}, "VEC3", 3));
  if (o.root_constant) channel(0, "translation", "LINEAR", t2, b.Floats({0, 0, 5, 0, 0, 5}, "VEC3", 3));
  g["animations"] = {{{"name", "hand"}, {"samplers", samplers}, {"channels", channels}}};
  b.Write(path, "hand.bin");
}

// Rotation angle of unit quaternion q about the unit axis (asserting it is that axis).
double AngleAbout(std::array<double, 4> q, int axis) {
  if (q[3] < 0)
    for (double& c : q) c = -c;  // q and -q are the same rotation
  for (int c = 0; c < 3; ++c)
    if (c != axis) {
      EXPECT_NEAR(q[c], 0, 1e-9);
    }
  return 2 * std::atan2(q[axis], q[3]);
}

TEST(GltfAnimation, SamplesStepLinearAndCubicSplineAsTheSpecSays) {
  TempDir dir;
  const std::string path = dir / "hand.gltf";
  WriteHandMade(path);
  formats::SkinAnimation anim;
  ASSERT_TRUE(formats::SkinAnimation::Load(path, 0, &anim).ok());
  EXPECT_EQ(anim.name(), "hand");
  EXPECT_EQ(anim.start_time(), 0);
  EXPECT_EQ(anim.end_time(), 2);
  ASSERT_EQ(anim.rest().joint_count(), 2u);
  ASSERT_EQ(anim.external_uris(), std::vector<std::string>{"hand.bin"});

  std::vector<LocalTrs> l;
  struct Expect {
    double t, hip_x;
  };
  for (const Expect e : {Expect{-1, 0}, Expect{0, 0}, Expect{0.5, 0}, Expect{0.999, 0}, Expect{1, 1},
                         Expect{1.5, 1}, Expect{2, 2}, Expect{3, 2}}) {
    anim.Sample(e.t, &l);
    const double t = std::clamp(e.t, 0.0, 2.0);
    EXPECT_NEAR(l[0].translation[0], e.hip_x, 1e-12) << "STEP at t=" << e.t;
    EXPECT_NEAR(l[0].translation[1], 1, 1e-12);
    // Slerp: the angle grows linearly, also from quantised SHORT keys.
    EXPECT_NEAR(AngleAbout(l[0].rotation, 0), kPi / 2 * t / 2, 1e-9) << "slerp at t=" << e.t;
    // Shorter arc although the last key is in the other hemisphere.
    EXPECT_NEAR(AngleAbout(l[1].rotation, 2), kPi / 2 * t / 2, 1e-6) << "slerp at t=" << e.t;
    EXPECT_NEAR(l[1].translation[0], t * t * t - t, 1e-6) << "CUBICSPLINE at t=" << e.t;
    EXPECT_NEAR(l[1].translation[1], 1, 1e-6);
    EXPECT_EQ(l[1].scale, (std::array<double, 3>{1, 1, 1}));
    EXPECT_TRUE(anim.CheckManifestCompatible(e.t, l).ok());
  }
}

TEST(GltfAnimation, RefusesWhatAManifestCannotExpressNamingTheFile) {
  TempDir dir;
  const std::string path = dir / "hand.gltf";
  formats::SkinAnimation anim;
  std::vector<LocalTrs> l;

  WriteHandMade(path, {.animate_scale = true});
  ASSERT_TRUE(formats::SkinAnimation::Load(path, 0, &anim).ok());
  anim.Sample(0, &l);
  EXPECT_TRUE(anim.CheckManifestCompatible(0, l).ok());  // scale 1 at t = 0
  anim.Sample(1, &l);
  Status s = anim.CheckManifestCompatible(1, l);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find(path), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("scale"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("knee"), std::string::npos) << s.message();
  formats::ExamplesFromGltfResult result;
  s = formats::WriteExamplesFromGltf({.gltf_path = path, .frames = 3, .out_dir = dir / "out"}, &result);
  EXPECT_FALSE(s.ok());
  EXPECT_FALSE(fs::exists(dir / "out/examples.json"));

  WriteHandMade(path, {.move_root = true});
  ASSERT_TRUE(formats::SkinAnimation::Load(path, 0, &anim).ok());
  anim.Sample(1, &l);
  s = anim.CheckManifestCompatible(1, l);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find(path), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("ancestor"), std::string::npos) << s.message();

  WriteHandMade(path, {.root_constant = true});  // animated, but never leaves its rest
  ASSERT_TRUE(formats::SkinAnimation::Load(path, 0, &anim).ok());
  anim.Sample(1, &l);
  EXPECT_TRUE(anim.CheckManifestCompatible(1, l).ok());

  s = formats::SkinAnimation::Load(path, 3, &anim);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find(path), std::string::npos);
  EXPECT_NE(s.message().find("no animation 3"), std::string::npos) << s.message();
  WriteHandMade(path, {.animations = false});
  s = formats::SkinAnimation::Load(path, 0, &anim);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("has no animations"), std::string::npos) << s.message();
}

TEST(ExampleSetWriter, PlansExamplesEvenlyAndHoldoutsBetween) {
  std::vector<double> ex, ho;
  ASSERT_TRUE(formats::PlanFrameTimes(0, 2, false, 5, 2, &ex, &ho).ok());
  EXPECT_EQ(ex, (std::vector<double>{0, 0.5, 1, 1.5, 2}));
  EXPECT_EQ(ho, (std::vector<double>{0.75, 1.75}));  // midpoints of gaps 1 and 3 of 4
  ASSERT_TRUE(formats::PlanFrameTimes(0, 2, true, 4, 4, &ex, &ho).ok());
  EXPECT_EQ(ex, (std::vector<double>{0, 0.5, 1, 1.5}));  // a loop: 2 s is 0 s again
  EXPECT_EQ(ho, (std::vector<double>{0.25, 0.75, 1.25, 1.75}));
  ASSERT_TRUE(formats::PlanFrameTimes(1, 2, false, 2, 3, &ex, &ho).ok());
  EXPECT_EQ(ex, (std::vector<double>{1, 2}));
  EXPECT_EQ(ho, (std::vector<double>{1.25, 1.5, 1.75}));  // 3 in one gap split it evenly
  ASSERT_TRUE(formats::PlanFrameTimes(0, 2, false, 1, 0, &ex, &ho).ok());
  EXPECT_EQ(ex, (std::vector<double>{0}));
  EXPECT_NE(formats::PlanFrameTimes(0, 2, false, 1, 1, &ex, &ho).message().find("--holdout needs at least 2 frames"), std::string::npos);
  EXPECT_NE(formats::PlanFrameTimes(1, 1, false, 2, 0, &ex, &ho).message().find("single instant (1 s)"), std::string::npos);
  EXPECT_NE(formats::PlanFrameTimes(0, 2, false, 0, 0, &ex, &ho).message().find("--frames must be at least 1"), std::string::npos);
}

// ------------------------------------- the file's own skinning, independently

// Evaluates the glTF's own skinning by walking its node tree (tinygltf), with
// the skin's joints posed as a read-back manifest pose says: local rotation
// R_rest * Rz Ry Rx, the pose's translation, the node's scale.
class GltfNodeSkinning {
 public:
  explicit GltfNodeSkinning(const std::string& path) {
    tinygltf::TinyGLTF loader;
    std::string err, warn;
    const bool ok = path.ends_with(".glb") ? loader.LoadBinaryFromFile(&m_, &err, &warn, path)
                                           : loader.LoadASCIIFromFile(&m_, &err, &warn, path);
    EXPECT_TRUE(ok) << err;
    parent_.assign(m_.nodes.size(), -1);
    for (size_t n = 0; n < m_.nodes.size(); ++n)
      for (int c : m_.nodes[n].children) parent_[static_cast<size_t>(c)] = static_cast<int>(n);
    for (const auto& node : m_.nodes)
      if (node.mesh >= 0 && node.skin >= 0) {
        skin_ = &m_.skins[static_cast<size_t>(node.skin)];
        break;
      }
  }

  std::vector<double> Evaluate(const formats::RestModel& rest, const formats::Pose& pose) const {
    std::vector<Affine3d> local(m_.nodes.size());
    for (size_t n = 0; n < m_.nodes.size(); ++n) local[n] = NodeMatrix(m_.nodes[n]);
    for (size_t j = 0; j < rest.joints.size(); ++j) {
      const formats::RestJoint& joint = rest.joints[j];
      const tinygltf::Node& node = m_.nodes[static_cast<size_t>(skin_->joints[joint.skin_index])];
      double relative[4], q[4], rest_q[4] = {0, 0, 0, 1}, s[3] = {1, 1, 1};
      if (node.rotation.size() == 4) std::copy_n(node.rotation.begin(), 4, rest_q);
      if (node.scale.size() == 3) std::copy_n(node.scale.begin(), 3, s);
      rigmath::QuatFromEulerXyz(&pose.euler_rad[3 * j], relative);
      rigmath::QuatMultiply(rest_q, relative, q);
      rigmath::AffineFromTrs(&pose.translations[3 * j], q, s,
                             local[static_cast<size_t>(skin_->joints[joint.skin_index])].data());
    }
    std::vector<double> out(rest.positions.size());
    std::vector<Affine3d> skin(rest.joints.size());
    for (size_t j = 0; j < rest.joints.size(); ++j) {
      Affine3d g = local[static_cast<size_t>(skin_->joints[rest.joints[j].skin_index])], above;
      for (int n = parent_[static_cast<size_t>(skin_->joints[rest.joints[j].skin_index])]; n != -1;
           n = parent_[static_cast<size_t>(n)]) {
        rigmath::AffineMultiply(local[static_cast<size_t>(n)].data(), g.data(), above.data());
        g = above;
      }
      rigmath::AffineMultiply(g.data(), rest.joints[j].inverse_bind.data(), skin[j].data());
    }
    const size_t K = rest.initial_influences;
    for (size_t v = 0; v < rest.vertex_count(); ++v) {
      for (size_t k = 0; k < K; ++k) {
        double p[3];
        rigmath::AffineTransformPoint(skin[rest.initial_joints[v * K + k]].data(), &rest.positions[3 * v], p);
        for (int c = 0; c < 3; ++c) out[3 * v + c] += rest.initial_weights[v * K + k] * p[c];
      }
    }
    return out;
  }

 private:
  static Affine3d NodeMatrix(const tinygltf::Node& node) {
    Affine3d m;
    if (node.matrix.size() == 16) {
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) m[4 * r + c] = node.matrix[static_cast<size_t>(4 * c + r)];
      return m;
    }
    double t[3] = {0, 0, 0}, q[4] = {0, 0, 0, 1}, s[3] = {1, 1, 1};
    if (node.translation.size() == 3) std::copy_n(node.translation.begin(), 3, t);
    if (node.rotation.size() == 4) std::copy_n(node.rotation.begin(), 4, q);
    if (node.scale.size() == 3) std::copy_n(node.scale.begin(), 3, s);
    rigmath::AffineFromTrs(t, q, s, m.data());
    return m;
  }
  tinygltf::Model m_;
  std::vector<int> parent_;
  const tinygltf::Skin* skin_ = nullptr;
};

// Writes a set from `gltf`, reads it back and checks every mesh against the
// file's own skinning at the read-back pose (through rotation -> Euler).
void CheckExampleSetRoundTrip(const std::string& gltf, uint32_t frames, uint32_t holdout,
                              formats::ExamplesFromGltfResult* result, formats::ExampleSet* set) {
  TempDir dir;
  const Status written =
      formats::WriteExamplesFromGltf({.gltf_path = gltf, .frames = frames, .holdout = holdout, .out_dir = dir / "set"},
                                     result);
  ASSERT_TRUE(written.ok()) << written.message();
  EXPECT_EQ(result->example_times.size(), frames);
  EXPECT_EQ(result->holdout_times.size(), holdout);
  const Status read = formats::ReadExampleSet(dir / "set/examples.json", set);
  ASSERT_TRUE(read.ok()) << read.message();
  ASSERT_EQ(set->examples.size(), frames);
  ASSERT_EQ(set->holdout.size(), holdout);
  const GltfNodeSkinning skinning(dir / ("set/" + result->rest));
  const double diagonal = BoundingBoxDiagonal(set->rest.positions);
  for (const auto* list : {&set->examples, &set->holdout}) {
    for (const formats::Example& ex : *list) {
      const std::vector<double> expected = skinning.Evaluate(set->rest, ex.pose);
      EXPECT_LE(MaxDistance(expected, ex.positions), 1e-5 * diagonal) << gltf << " " << ex.name;
    }
  }
  // The target is not the rest pose (else the check says little).
  EXPECT_GT(MaxDistance(set->examples[1].positions, set->rest.positions), 1e-3 * diagonal);
}

TEST(ExampleSetWriter, CesiumManRoundTripsThroughTheManifest) {
  formats::ExamplesFromGltfResult result;
  formats::ExampleSet set;
  CheckExampleSetRoundTrip(kCesium, 8, 3, &result, &set);
  EXPECT_TRUE(result.looping);
  EXPECT_EQ(result.example_times, (std::vector<double>{0, 0.25, 0.5, 0.75, 1, 1.25, 1.5, 1.75}));
  EXPECT_EQ(result.holdout_times, (std::vector<double>{0.375, 1.125, 1.625}));
  EXPECT_EQ(set.rest.joint_count(), 19u);
  bool normalised = false;
  for (const std::string& w : result.warnings)
    normalised |= w.find(kCesium) != std::string::npos && w.find("210 vertices") != std::string::npos;
  EXPECT_TRUE(normalised);
}

TEST(ExampleSetWriter, RiggedSimpleRoundTripsThroughTheManifest) {
  formats::ExamplesFromGltfResult result;
  formats::ExampleSet set;
  CheckExampleSetRoundTrip(kRiggedSimple, 5, 4, &result, &set);
  EXPECT_EQ(set.rest.joints[1].name, "Bone.001");
}

TEST(ExampleSetWriter, HandMadeCopiesItsExternalBufferAndRoundTrips) {
  TempDir src;
  WriteHandMade(src / "hand.gltf");
  formats::ExamplesFromGltfResult result;
  formats::ExampleSet set;
  CheckExampleSetRoundTrip(src / "hand.gltf", 3, 2, &result, &set);
  EXPECT_FALSE(result.looping);
  EXPECT_EQ(result.example_times, (std::vector<double>{0, 1, 2}));
  EXPECT_EQ(result.holdout_times, (std::vector<double>{0.5, 1.5}));
  EXPECT_EQ(set.examples[0].name, "example_000");
  EXPECT_EQ(set.holdout[1].name, "holdout_001");
}

TEST(ExampleSetWriter, CliWritesASetAndFailsClearly) {
  TempDir dir;
  CommandRun ok = RunCli("examples --from-gltf " + kRiggedSimple + " --frames 4 --holdout 2 -o " + (dir / "set"));
  ASSERT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_TRUE(fs::exists(dir / "set/examples.json"));
  EXPECT_TRUE(fs::exists(dir / "set/rest.gltf"));
  EXPECT_TRUE(fs::exists(dir / "set/holdout_001.obj"));
  EXPECT_EQ(ok.output.find("replaced the example set"), std::string::npos) << ok.output;
  // Written again over it: said (rigs fitted from the old set no longer match).
  CommandRun again = RunCli("examples --from-gltf " + kRiggedSimple + " --frames 3 -o " + (dir / "set"));
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_NE(again.output.find("; it replaced the example set that was there"), std::string::npos) << again.output;

  WriteHandMade(dir / "still.gltf", {.animations = false});
  CommandRun bad = RunCli("examples --from-gltf " + (dir / "still.gltf") + " --frames 4 -o " + (dir / "x"));
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find(dir / "still.gltf"), std::string::npos) << bad.output;
  EXPECT_FALSE(fs::exists(dir / "x/examples.json"));
  WriteHandMade(dir / "hand.gltf");  // not a loop: one example leaves no gap for a holdout
  CommandRun one = RunCli("examples --from-gltf " + (dir / "hand.gltf") + " --frames 1 --holdout 1 -o " + (dir / "y"));
  EXPECT_NE(one.exit_code, 0);
  EXPECT_NE(one.output.find("--holdout"), std::string::npos) << one.output;
}

// ---------------------------------------------------------------- export

// Decodes a (packed or strided) float / unsigned byte / unsigned short accessor.
std::vector<double> Decode(const tinygltf::Model& m, int index) {
  const tinygltf::Accessor& a = m.accessors[static_cast<size_t>(index)];
  if (a.sparse.isSparse) {  // zeros (this test's exports have no base view), then the listed elements
    EXPECT_EQ(a.bufferView, -1);
    EXPECT_EQ(a.componentType, TINYGLTF_COMPONENT_TYPE_FLOAT);
    const size_t n = size_t(tinygltf::GetNumComponentsInType(static_cast<uint32_t>(a.type)));
    std::vector<double> out(a.count * n, 0.0);
    const auto& iv = m.bufferViews[static_cast<size_t>(a.sparse.indices.bufferView)];
    const auto& vv = m.bufferViews[static_cast<size_t>(a.sparse.values.bufferView)];
    const unsigned char* indices = m.buffers[size_t(iv.buffer)].data.data() + iv.byteOffset + a.sparse.indices.byteOffset;
    const unsigned char* values = m.buffers[size_t(vv.buffer)].data.data() + vv.byteOffset + a.sparse.values.byteOffset;
    for (int i = 0; i < a.sparse.count; ++i) {
      uint32_t at = 0;
      if (a.sparse.indices.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT) {
        uint16_t u;
        std::memcpy(&u, indices + 2 * i, 2);
        at = u;
      } else {
        std::memcpy(&at, indices + 4 * i, 4);
      }
      for (size_t c = 0; c < n; ++c) {
        float f;
        std::memcpy(&f, values + 4 * (size_t(i) * n + c), 4);
        out[at * n + c] = f;
      }
    }
    return out;
  }
  const tinygltf::BufferView& view = m.bufferViews[static_cast<size_t>(a.bufferView)];
  const unsigned char* base = m.buffers[static_cast<size_t>(view.buffer)].data.data() + view.byteOffset + a.byteOffset;
  const int n = tinygltf::GetNumComponentsInType(static_cast<uint32_t>(a.type));
  const int size = tinygltf::GetComponentSizeInBytes(static_cast<uint32_t>(a.componentType));
  const size_t stride = view.byteStride ? view.byteStride : static_cast<size_t>(n * size);
  std::vector<double> out;
  for (size_t i = 0; i < a.count; ++i) {
    for (int c = 0; c < n; ++c) {
      const unsigned char* p = base + i * stride + static_cast<size_t>(c * size);
      if (a.componentType == TINYGLTF_COMPONENT_TYPE_FLOAT) {
        float f;
        std::memcpy(&f, p, 4);
        out.push_back(f);
      } else if (a.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE) {
        out.push_back(a.normalized ? *p / 255.0 : *p);
      } else {
        uint16_t u;
        std::memcpy(&u, p, 2);
        out.push_back(a.normalized ? u / 65535.0 : u);
      }
    }
  }
  return out;
}

// A glTF engine in miniature: node TRS from animation `anim` at key `key`,
// node hierarchy, morph targets (weights from the animation), then skinning.
struct Reimported {
  std::vector<double> positions, normals, tangents, morph_weights;  // tangents: xyzw
};

Reimported EvaluateGltf(const tinygltf::Model& m, int anim, size_t key) {
  std::vector<std::array<double, 3>> t(m.nodes.size(), {0, 0, 0}), s(m.nodes.size(), {1, 1, 1});
  std::vector<std::array<double, 4>> r(m.nodes.size(), {0, 0, 0, 1});
  std::vector<bool> has_matrix(m.nodes.size());
  for (size_t n = 0; n < m.nodes.size(); ++n) {
    const auto& node = m.nodes[n];
    has_matrix[n] = node.matrix.size() == 16;
    if (node.translation.size() == 3) std::copy_n(node.translation.begin(), 3, t[n].begin());
    if (node.rotation.size() == 4) std::copy_n(node.rotation.begin(), 4, r[n].begin());
    if (node.scale.size() == 3) std::copy_n(node.scale.begin(), 3, s[n].begin());
  }
  int mesh_node = -1;
  for (size_t n = 0; n < m.nodes.size(); ++n)
    if (m.nodes[n].mesh >= 0) mesh_node = static_cast<int>(n);
  const tinygltf::Mesh& mesh = m.meshes[static_cast<size_t>(m.nodes[static_cast<size_t>(mesh_node)].mesh)];
  Reimported out;
  out.morph_weights = mesh.weights;
  for (const auto& channel : m.animations[static_cast<size_t>(anim)].channels) {
    const auto& sampler = m.animations[static_cast<size_t>(anim)].samplers[static_cast<size_t>(channel.sampler)];
    const std::vector<double> v = Decode(m, sampler.output);
    const auto n = static_cast<size_t>(channel.target_node);
    if (channel.target_path == "translation") std::copy_n(&v[3 * key], 3, t[n].begin());
    if (channel.target_path == "rotation") std::copy_n(&v[4 * key], 4, r[n].begin());
    if (channel.target_path == "weights") {
      const size_t D = mesh.weights.size();
      out.morph_weights.assign(&v[D * key], &v[D * key] + D);
    }
  }
  std::vector<int> parent(m.nodes.size(), -1);
  for (size_t n = 0; n < m.nodes.size(); ++n)
    for (int c : m.nodes[n].children) parent[static_cast<size_t>(c)] = static_cast<int>(n);
  std::function<Affine3d(int)> global = [&](int n) {
    Affine3d local, g;
    const auto u = static_cast<size_t>(n);
    if (has_matrix[u]) {
      for (int row = 0; row < 3; ++row)
        for (int c = 0; c < 4; ++c) local[4 * row + c] = m.nodes[u].matrix[static_cast<size_t>(4 * c + row)];
    } else {
      rigmath::AffineFromTrs(t[u].data(), r[u].data(), s[u].data(), local.data());
    }
    if (parent[u] < 0) return local;
    rigmath::AffineMultiply(global(parent[u]).data(), local.data(), g.data());
    return g;
  };
  const tinygltf::Skin& skin = m.skins[0];
  const std::vector<double> ibm = Decode(m, skin.inverseBindMatrices);
  std::vector<Affine3d> skin_m(skin.joints.size());
  for (size_t j = 0; j < skin.joints.size(); ++j) {
    Affine3d inv;
    for (int row = 0; row < 3; ++row)
      for (int c = 0; c < 4; ++c) inv[4 * row + c] = ibm[16 * j + 4 * c + row];
    rigmath::AffineMultiply(global(skin.joints[j]).data(), inv.data(), skin_m[j].data());
  }
  const tinygltf::Primitive& prim = mesh.primitives[0];
  std::vector<double> p = Decode(m, prim.attributes.at("POSITION"));
  std::vector<double> nrm, tan;
  if (prim.attributes.count("NORMAL")) nrm = Decode(m, prim.attributes.at("NORMAL"));
  if (prim.attributes.count("TANGENT")) tan = Decode(m, prim.attributes.at("TANGENT"));
  for (size_t k = 0; k < prim.targets.size(); ++k) {
    const std::vector<double> dp = Decode(m, prim.targets[k].at("POSITION"));
    for (size_t i = 0; i < p.size(); ++i) p[i] += out.morph_weights[k] * dp[i];
    if (!nrm.empty()) {
      const std::vector<double> dn = Decode(m, prim.targets[k].at("NORMAL"));
      for (size_t i = 0; i < nrm.size(); ++i) nrm[i] += out.morph_weights[k] * dn[i];
    }
    if (!tan.empty()) {  // a target's TANGENT is xyz deltas; w stays
      const std::vector<double> dt = Decode(m, prim.targets[k].at("TANGENT"));
      for (size_t v = 0; v < tan.size() / 4; ++v)
        for (int c = 0; c < 3; ++c) tan[4 * v + c] += out.morph_weights[k] * dt[3 * v + c];
    }
  }
  const size_t V = p.size() / 3;
  std::vector<double> joints, weights;
  size_t K = 0;
  for (int set = 0; prim.attributes.count("JOINTS_" + std::to_string(set)); ++set) K += 4;
  joints.resize(V * K);
  weights.resize(V * K);
  for (size_t set = 0; 4 * set < K; ++set) {
    const std::vector<double> js = Decode(m, prim.attributes.at("JOINTS_" + std::to_string(set)));
    const std::vector<double> ws = Decode(m, prim.attributes.at("WEIGHTS_" + std::to_string(set)));
    for (size_t v = 0; v < V; ++v)
      for (size_t c = 0; c < 4; ++c) {
        joints[v * K + 4 * set + c] = js[4 * v + c];
        weights[v * K + 4 * set + c] = ws[4 * v + c];
      }
  }
  out.positions.assign(3 * V, 0.0);
  if (!nrm.empty()) out.normals.assign(3 * V, 0.0);
  if (!tan.empty()) out.tangents.assign(4 * V, 0.0);
  for (size_t v = 0; v < V; ++v) {
    double blend[12] = {};
    for (size_t k = 0; k < K; ++k)
      for (int i = 0; i < 12; ++i) blend[i] += weights[v * K + k] * skin_m[static_cast<size_t>(joints[v * K + k])][i];
    rigmath::AffineTransformPoint(blend, &p[3 * v], &out.positions[3 * v]);
    if (!nrm.empty()) {
      double n[3];
      rigmath::AffineTransformVector(blend, &nrm[3 * v], n);
      const double len = std::hypot(n[0], n[1], n[2]);
      for (int c = 0; c < 3; ++c) out.normals[3 * v + c] = n[c] / len;
    }
    if (!tan.empty()) {
      double t[3];
      rigmath::AffineTransformVector(blend, &tan[4 * v], t);
      const double len = std::hypot(t[0], t[1], t[2]);
      for (int c = 0; c < 3; ++c) out.tangents[4 * v + c] = t[c] / len;
      out.tangents[4 * v + 3] = tan[4 * v + 3];
    }
  }
  return out;
}

struct RuntimeResult {
  std::vector<double> positions, normals, tangents;
};

RuntimeResult EvaluateRuntime(const runtime::Deformer& deformer, const std::vector<double>& euler,
                              const std::vector<double>& translations) {
  const std::vector<float> e(euler.begin(), euler.end()), tr(translations.begin(), translations.end());
  std::vector<float> p(3 * size_t(deformer.vertex_count())), n(deformer.has_normals() ? p.size() : 0),
      t(deformer.has_tangents() ? 4 * size_t(deformer.vertex_count()) : 0);
  runtime::Evaluator evaluator(deformer);
  const runtime::EulerPose pose{e, tr};
  const runtime::MeshOutput out{.positions = p, .normals = n, .tangents = t};
  EXPECT_TRUE(evaluator.Run(pose, out).ok());
  return {std::vector<double>(p.begin(), p.end()), std::vector<double>(n.begin(), n.end()),
          std::vector<double>(t.begin(), t.end())};
}

// The count in cesium_man's weight warning, counted here from the file's
// WEIGHTS_0 (float VEC4, tinygltf, Decode above): vertices whose four weights
// sum more than 1e-3 away from 1, the reader's tolerance for float weights.
TEST(GltfImport, CesiumManWeightWarningCountsTheFilesOffSums) {
  tinygltf::Model m;
  tinygltf::TinyGLTF loader;
  std::string err, warn;
  ASSERT_TRUE(loader.LoadASCIIFromFile(&m, &err, &warn, kCesium)) << err;
  ASSERT_EQ(m.meshes.size(), 1u);
  ASSERT_EQ(m.meshes[0].primitives.size(), 1u);
  const int accessor = m.meshes[0].primitives[0].attributes.at("WEIGHTS_0");
  ASSERT_EQ(m.accessors[size_t(accessor)].componentType, TINYGLTF_COMPONENT_TYPE_FLOAT);
  const std::vector<double> w = Decode(m, accessor);
  size_t off = 0;
  for (size_t v = 0; v < w.size() / 4; ++v) off += std::abs(w[4 * v] + w[4 * v + 1] + w[4 * v + 2] + w[4 * v + 3] - 1) > 1e-3;
  EXPECT_GT(off, 0u);
  formats::RestModel model;
  ASSERT_TRUE(formats::ReadSkinnedGltf(kCesium, &model).ok());
  ASSERT_EQ(model.warnings.size(), 1u);
  EXPECT_NE(model.warnings[0].find(": " + std::to_string(off) + " vertices had WEIGHTS_0 not summing to 1"),
            std::string::npos)
      << off << " vs " << model.warnings[0];
}

tinygltf::Model LoadExported(const std::string& bytes, bool binary) {
  tinygltf::Model m;
  tinygltf::TinyGLTF loader;
  std::string err, warn;
  const bool ok = binary ? loader.LoadBinaryFromMemory(&m, &err, &warn,
                                                       reinterpret_cast<const unsigned char*>(bytes.data()),
                                                       static_cast<unsigned>(bytes.size()))
                         : loader.LoadASCIIFromString(&m, &err, &warn, bytes.data(),
                                                      static_cast<unsigned>(bytes.size()), "");
  EXPECT_TRUE(ok) << err;
  return m;
}

void ExpectMatchesRuntime(const Reimported& got, const RuntimeResult& want, const std::string& what) {
  const double diagonal = BoundingBoxDiagonal(want.positions);
  EXPECT_LE(MaxDistance(got.positions, want.positions), 1e-5 * diagonal) << what;
  ASSERT_EQ(got.normals.size(), want.normals.size()) << what;
  if (!want.normals.empty()) {
    EXPECT_LE(MaxDistance(got.normals, want.normals), 1e-4) << what;
  }
  ASSERT_EQ(got.tangents.size(), want.tangents.size()) << what;
  for (size_t v = 0; v < want.tangents.size() / 4; ++v) {
    for (int c = 0; c < 3; ++c) ASSERT_NEAR(got.tangents[4 * v + c], want.tangents[4 * v + c], 2e-4) << what << " tangent " << v;
    ASSERT_EQ(got.tangents[4 * v + 3], want.tangents[4 * v + 3]) << what << " handedness " << v;
  }
}

struct ExportCase {
  uint32_t joints, influences, drivers;
  bool triangles;
  bool swing_twist = false;  // drivers read twist, swing A, swing B in turn (else Euler angles)
  bool local = false;        // B-spline lattice, coefficients on a corner only: sparse morph targets
  bool tangents = false;     // the rig has tangents: TANGENT and its morph deltas
  bool two_roots = false;    // joint 3 a second root (with a parent offset): one skeleton root node above both
  bool sheared = false;      // joint 2's parent offset S(1, 2, 1) * Rz(45 deg): two node matrices, each TRS
};

// The Euler angle a driver's coordinate moves with alone (a twist's own
// axis, a swing component's axis).
size_t SweepSlot(const runtime::Driver& d) {
  const uint32_t offset = d.coordinate == runtime::DriverCoordinate::kSwingA   ? 1
                          : d.coordinate == runtime::DriverCoordinate::kSwingB ? 2
                                                                               : 0;
  return 3 * size_t(d.joint) + (d.axis + offset) % 3;
}

void CheckExport(const ExportCase& c) {
  testing::SyntheticRigOptions o;
  o.vertices = 240;
  o.joints = c.joints;
  o.influences = c.influences;
  o.drivers = c.drivers;
  o.tangents = c.tangents;
  if (c.local) {
    o.bspline = true;
    o.divisions = {4, 6, 4};
  }
  fitter::BakedRig baked = testing::MakeSyntheticBakedRig(o);
  if (c.local) {  // only control points i, j, k < 3 move: the vertices near one corner
    const uint32_t nx = runtime::ControlPointsAlong(baked.lattices[0], 0), ny = runtime::ControlPointsAlong(baked.lattices[0], 1);
    for (size_t i = 0; i < baked.coefficients.size(); ++i) {
      const uint32_t k = uint32_t(i / 3 % runtime::ControlPointCount(baked.lattices[0]));
      if (k % nx >= 3 || k / nx % ny >= 3 || k / (nx * ny) >= 3) baked.coefficients[i] = 0;
    }
  }
  // Non-joint nodes above a root and between two joints.
  const double offset_euler[3] = {0.3, -0.2, 0.5}, t[3] = {0.1, 0.2, -0.3}, one[3] = {1, 1, 1};
  double q[4], m[12];
  rigmath::QuatFromEulerXyz(offset_euler, q);
  rigmath::AffineFromTrs(t, q, one, m);
  for (uint32_t j : {0u, std::min(2u, c.joints - 1)})
    for (int i = 0; i < 12; ++i) baked.parent_offsets[j].m[i / 4][i % 4] = float(m[i]);
  if (c.sheared) {  // non-joint nodes: a scale (1, 2, 1) above a 45-degree turn about z (columns not orthogonal)
    ASSERT_GT(c.joints, 2u);
    const float h = float(std::sqrt(0.5));
    const float sheared[3][4] = {{h, -h, 0, 0.1f}, {2 * h, 2 * h, 0, 0.3f}, {0, 0, 1, -0.2f}};
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 4; ++k) baked.parent_offsets[2].m[r][k] = sheared[r][k];
  }
  if (c.two_roots) {
    ASSERT_GT(c.joints, 3u);
    baked.parents[3] = -1;
    baked.parent_offsets[3] = baked.parent_offsets[0];
  }
  if (c.swing_twist) {
    const runtime::DriverCoordinate coordinates[3] = {runtime::DriverCoordinate::kTwist,
                                                      runtime::DriverCoordinate::kSwingA,
                                                      runtime::DriverCoordinate::kSwingB};
    for (size_t d = 0; d < baked.drivers.size(); ++d) baked.drivers[d].coordinate = coordinates[d % 3];
  }
  const runtime::Rig rig = baked.view();
  std::unique_ptr<runtime::Deformer> deformer;
  ASSERT_TRUE(runtime::Deformer::Create(rig, &deformer).ok());

  formats::GltfExportOptions options;
  for (uint32_t j = 0; j < c.joints; ++j) options.joint_names.push_back("joint" + std::to_string(j));
  if (c.triangles)
    for (uint32_t v = 0; v + 2 < o.vertices; v += 3) options.triangles.insert(options.triangles.end(), {v, v + 1, v + 2});
  for (uint32_t i = 0; i < 4; ++i) {
    std::vector<float> e, tr;
    testing::MakeRandomPose(baked, 100 + i, &e, &tr);
    options.poses.push_back({"pose" + std::to_string(i), {e.begin(), e.end()}, {tr.begin(), tr.end()}});
  }
  options.sweep = true;
  TempDir dir;
  for (const bool binary : {false, true}) {
    const std::string what = "J=" + std::to_string(c.joints) + " K=" + std::to_string(c.influences) +
                             (binary ? " glb" : " gltf");
    const std::string path = dir / (binary ? "rig.glb" : "rig.gltf");
    const Status s = formats::WriteRigAsGltf(path, rig, options);
    ASSERT_TRUE(s.ok()) << s.message();
    const CommandRun validation = Validate(path);
    EXPECT_EQ(validation.exit_code, 0) << validation.output;
    EXPECT_NE(validation.output.find(": 0 errors"), std::string::npos) << validation.output;

    std::ifstream in(path, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const tinygltf::Model model = LoadExported(bytes, binary);
    ASSERT_EQ(model.animations.size(), c.drivers > 0 ? 2u : 1u);
    ASSERT_EQ(model.skins.size(), 1u);
    if (c.two_roots) {  // the validator's SKIN_NO_COMMON_ROOT, checked here too: one root above every joint
      ASSERT_GE(model.skins[0].skeleton, 0);
      std::vector<int> parent(model.nodes.size(), -1);
      for (size_t n = 0; n < model.nodes.size(); ++n)
        for (int child : model.nodes[n].children) parent[size_t(child)] = int(n);
      for (int joint : model.skins[0].joints) {
        int n = joint;
        while (n >= 0 && n != model.skins[0].skeleton) n = parent[size_t(n)];
        EXPECT_EQ(n, model.skins[0].skeleton) << "joint node " << joint;
      }
    }
    EXPECT_EQ(model.meshes[0].primitives[0].mode, c.triangles ? TINYGLTF_MODE_TRIANGLES : TINYGLTF_MODE_POINTS);
    // Two targets per linear driver, weight 1 at +-pi (no driver_ranges).
    EXPECT_EQ(model.meshes[0].primitives[0].targets.size(), 2 * c.drivers);
    auto driver_value = [](const Reimported& got, size_t d) {
      EXPECT_GE(got.morph_weights[2 * d], 0.0);
      EXPECT_LE(got.morph_weights[2 * d], 1.0);
      EXPECT_GE(got.morph_weights[2 * d + 1], 0.0);
      EXPECT_LE(got.morph_weights[2 * d + 1], 1.0);
      EXPECT_EQ(got.morph_weights[2 * d] * got.morph_weights[2 * d + 1], 0.0);
      return (got.morph_weights[2 * d] - got.morph_weights[2 * d + 1]) * std::numbers::pi;
    };
    size_t sparse = 0;
    for (const auto& a : model.accessors) sparse += a.sparse.isSparse;
    EXPECT_EQ(sparse > 0, c.local) << "sparse accessors: " << sparse;
    for (size_t i = 0; i < options.poses.size(); ++i) {
      const Reimported got = EvaluateGltf(model, 0, i);
      for (size_t d = 0; d < rig.drivers.size() && !c.swing_twist; ++d)
        EXPECT_NEAR(driver_value(got, d), options.poses[i].euler_rad[3 * rig.drivers[d].joint + rig.drivers[d].axis],
                    1e-6);
      ExpectMatchesRuntime(got, EvaluateRuntime(*deformer, options.poses[i].euler_rad, options.poses[i].translations),
                           what + " " + options.poses[i].name);
    }
    if (c.drivers > 0) {  // the sweep: every key is a pose with one driver angle set
      const std::vector<double> times = Decode(model, model.animations[1].samplers[0].input);
      EXPECT_GT(times.size(), 20u);
      std::vector<double> rest_t(rig.skeleton.rest_translations.begin(), rig.skeleton.rest_translations.end());
      for (size_t key = 0; key < times.size(); key += 7) {
        const Reimported got = EvaluateGltf(model, 1, key);
        std::vector<double> euler(3 * size_t(c.joints), 0.0);
        for (size_t d = 0; d < rig.drivers.size(); ++d)
          if (const double v = driver_value(got, d); v != 0) euler[SweepSlot(rig.drivers[d])] = v;
        ExpectMatchesRuntime(got, EvaluateRuntime(*deformer, euler, rest_t), what + " sweep key " + std::to_string(key));
      }
    }
  }
}

TEST(GltfExport, FourInfluencesValidatesAndReimportsAsTheRuntime) { CheckExport({5, 4, 3, true}); }
TEST(GltfExport, EightInfluencesUseTwoSets) { CheckExport({6, 7, 2, true}); }
TEST(GltfExport, ManyJointsAndNoTrianglesGivePoints) { CheckExport({300, 3, 1, false}); }
TEST(GltfExport, WeightsOnly) { CheckExport({3, 2, 0, true}); }
// A parent offset with shear (a non-joint node scaled unevenly above a
// rotated one) cannot be one node matrix, which must decompose into TRS: two
// nodes whose product is it; the validator's NODE_MATRIX_NON_TRS, and the
// skinning re-evaluated from the file, check both.
TEST(GltfExport, ShearedParentOffsetsBecomeTwoTrsNodes) {
  ExportCase c{5, 4, 2, true};
  c.sheared = true;
  CheckExport(c);
}
// Two root joints (root bones side by side under an armature node): one
// skeleton root node above both, as a skin needs (glTF 2.0, skins).
TEST(GltfExport, TwoRootJointsShareOneSkeletonRoot) {
  ExportCase c{5, 4, 2, true};
  c.two_roots = true;
  CheckExport(c);
}
// Tangents: TANGENT (unit xyz, w = +-1) and each target's TANGENT deltas,
// played by the independent evaluator as the runtime's tangents.
TEST(GltfExport, TangentsPlayAsTheRuntime) { CheckExport({5, 4, 3, true, false, false, true}); }
// Swing-twist drivers: the morph weights are the coordinates the runtime
// reads, so the imported mesh is the runtime's in every pose.
TEST(GltfExport, SwingTwistDriversPlayAsTheRuntime) { CheckExport({5, 4, 3, true, true}); }
// Local correctives: morph targets as sparse accessors over the vertices they move.
TEST(GltfExport, LocalCorrectivesAreSparseMorphTargets) { CheckExport({5, 4, 2, true, false, true}); }

TEST(GltfExport, RefusesMismatchedOptions) {
  testing::SyntheticRigOptions o;
  o.vertices = 30;
  const fitter::BakedRig baked = testing::MakeSyntheticBakedRig(o);
  std::string bytes;
  formats::GltfExportOptions options;
  options.triangles = {0, 1, 30};
  Status s = formats::SerializeRigAsGltf(baked.view(), options, false, &bytes);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("out of range"), std::string::npos) << s.message();
  options.triangles.clear();
  options.poses.push_back({"short", {0, 0, 0}, {}});
  EXPECT_FALSE(formats::SerializeRigAsGltf(baked.view(), options, false, &bytes).ok());
  TempDir dir;
  s = formats::WriteRigAsGltf(dir / "x.glb", baked.view(), options);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find(dir / "x.glb"), std::string::npos) << s.message();
  EXPECT_FALSE(fs::exists(dir / "x.glb"));
}

// The whole user story on a real file: examples from rigged_simple's
// animation, fit, export with --examples --animation, validate, re-import.
TEST(GltfExport, CliExamplesFitExportReimport) {
  TempDir dir;
  CommandRun r = RunCli("examples --from-gltf " + kRiggedSimple + " --frames 6 --holdout 2 -o " + (dir / "set"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = RunCli("--threads 1 fit " + (dir / "set/examples.json") + " -o " + (dir / "rig.rig"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* out : {"out.glb", "out.gltf"}) {
    r = RunCli("export " + (dir / "rig.rig") + " -o " + (dir / out) + " --examples " + (dir / "set/examples.json") +
               " --animation");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const CommandRun validation = Validate(dir / out);
    EXPECT_EQ(validation.exit_code, 0) << validation.output;
  }
  formats::RigFile file;
  ASSERT_TRUE(formats::RigFile::Load(dir / "rig.rig", &file).ok());
  std::unique_ptr<runtime::Deformer> deformer;
  ASSERT_TRUE(runtime::Deformer::Create(file.rig(), &deformer).ok());
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(dir / "set/examples.json", &set).ok());
  std::ifstream in(dir / "out.glb", std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const tinygltf::Model model = LoadExported(bytes, true);
  EXPECT_EQ(model.meshes[0].primitives[0].mode, TINYGLTF_MODE_TRIANGLES);
  EXPECT_EQ(Decode(model, model.meshes[0].primitives[0].indices).size(), set.rest.triangles.size());
  size_t key = 0;
  for (const auto* list : {&set.examples, &set.holdout})
    for (const formats::Example& ex : *list)
      ExpectMatchesRuntime(EvaluateGltf(model, 0, key++), EvaluateRuntime(*deformer, ex.pose.euler_rad, ex.pose.translations),
                           ex.name);

  // Errors: one line naming the file, non-zero exit, nothing written.
  r = RunCli("export " + (dir / "rig.rig") + " -o " + (dir / "bad.glb") + " --examples " + (dir / "nope.json"));
  EXPECT_NE(r.exit_code, 0);
  formats::ExamplesFromGltfResult other;
  ASSERT_TRUE(formats::WriteExamplesFromGltf({.gltf_path = kCesium, .frames = 2, .out_dir = dir / "cesium"}, &other).ok());
  r = RunCli("export " + (dir / "rig.rig") + " -o " + (dir / "bad.glb") + " --examples " + (dir / "cesium/examples.json"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("vertices"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir / "bad.glb"));
}

// `export --error-map` and `eval --error-map` on a coarse twist-arm fit,
// against an error computed here from `eval`'s OBJs and the set's meshes:
// _ERROR is each vertex's RMS distance over the poses, COLOR_0 is the
// viridis colour of it, linearised (the endpoints' values computed by hand
// from #440154 and #fde725), and the eval OBJs' colours put the largest
// distance at the top of the scale in sRGB.
TEST(GltfExport, ErrorMapIsTheFitsPerVertexError) {
  TempDir dir;
  const std::string examples = kShared + "/twist-arm/examples.json";
  CommandRun r = RunCli("--threads 1 fit " + examples + " -o " + (dir / "arm.rig") +
                        " --ffd-model linear --lattice 1x3x1 --refine 0");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = RunCli("export " + (dir / "arm.rig") + " -o " + (dir / "map.glb") + " --examples " + examples + " --error-map");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const CommandRun validation = Validate(dir / "map.glb");
  EXPECT_NE(validation.output.find(": 0 errors"), std::string::npos) << validation.output;
  r = RunCli("eval " + (dir / "arm.rig") + " --examples " + examples + " --out-dir " + (dir / "plain"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = RunCli("eval " + (dir / "arm.rig") + " --examples " + examples + " --out-dir " + (dir / "map") + " --error-map");
  ASSERT_EQ(r.exit_code, 0) << r.output;

  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(examples, &set).ok());
  const size_t V = set.rest.vertex_count();
  std::vector<double> sum(V, 0.0);
  double largest = 0;
  size_t largest_vertex = 0;
  for (const formats::Example& ex : set.examples) {
    std::vector<double> got;
    ASSERT_TRUE(formats::ReadObjPositions(dir / ("plain/" + ex.name + ".obj"), &got).ok());
    for (size_t v = 0; v < V; ++v) {
      double d2 = 0;
      for (int c = 0; c < 3; ++c) d2 += std::pow(got[3 * v + c] - ex.positions[3 * v + c], 2);
      sum[v] += d2;
      if (std::sqrt(d2) > largest) largest = std::sqrt(d2), largest_vertex = v;
    }
  }
  std::ifstream in(dir / "map.glb", std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const tinygltf::Model model = LoadExported(bytes, true);
  const tinygltf::Primitive& prim = model.meshes[0].primitives[0];
  ASSERT_TRUE(prim.attributes.count("COLOR_0") && prim.attributes.count("_ERROR"));
  const std::vector<double> error = Decode(model, prim.attributes.at("_ERROR"));
  const std::vector<double> color = Decode(model, prim.attributes.at("COLOR_0"));
  ASSERT_EQ(error.size(), V);
  ASSERT_EQ(color.size(), 3 * V);
  const double diagonal = BoundingBoxDiagonal(set.rest.positions);
  size_t top = 0, bottom = 0;
  for (size_t v = 0; v < V; ++v) {
    EXPECT_NEAR(error[v], std::sqrt(sum[v] / double(set.examples.size())), 1e-6 * diagonal) << "vertex " << v;
    if (error[v] > error[top]) top = v;
    if (error[v] < error[bottom]) bottom = v;
  }
  const tinygltf::Value& info = model.asset.extras.Get("skinffdErrorMap");
  ASSERT_TRUE(info.IsObject());
  EXPECT_FLOAT_EQ(float(info.Get("high").GetNumberAsDouble()), float(error[top]));
  EXPECT_EQ(info.Get("scale").Get<std::string>(), "viridis");
  const double top_linear[3] = {0.982251, 0.799103, 0.0185};
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(color[3 * top + c], top_linear[c], 1e-5);
  // The bottom vertex is near, not at, zero error: its colour lies between
  // the scale's first two samples, dark and blue-violet.
  const double t = error[bottom] / error[top];
  EXPECT_LT(t, 0.1);
  EXPECT_GT(color[3 * bottom + 2], color[3 * bottom + 0]);
  EXPECT_LT(color[3 * bottom + 1], 0.05);

  // eval's colours: sRGB, one range over all poses, #fde725 at the largest distance.
  int largest_seen = 0;
  for (const formats::Example& ex : set.examples) {
    std::ifstream obj(dir / ("map/" + ex.name + ".obj"));
    std::string line;
    size_t v = 0;
    while (std::getline(obj, line)) {
      if (line.rfind("v ", 0) != 0) continue;
      double x, y, z, rgb[3];
      ASSERT_EQ(std::sscanf(line.c_str(), "v %lf %lf %lf %lf %lf %lf", &x, &y, &z, &rgb[0], &rgb[1], &rgb[2]), 6) << line;
      for (double c : rgb) EXPECT_TRUE(c >= 0 && c <= 1) << line;
      if (v == largest_vertex) {
        double d2 = 0;
        const double p[3] = {x, y, z};
        for (int c = 0; c < 3; ++c) d2 += std::pow(p[c] - ex.positions[3 * v + c], 2);
        if (std::abs(std::sqrt(d2) - largest) < 1e-9 * diagonal) {
          EXPECT_NEAR(rgb[0], 0xfd / 255.0, 1e-4);
          EXPECT_NEAR(rgb[1], 0xe7 / 255.0, 1e-4);
          EXPECT_NEAR(rgb[2], 0x25 / 255.0, 1e-4);
          ++largest_seen;
        }
      }
      ++v;
    }
    EXPECT_EQ(v, V) << ex.name;
  }
  EXPECT_EQ(largest_seen, 1);  // the largest distance is one pose's, and its colour was checked
  r = RunCli("export " + (dir / "arm.rig") + " -o " + (dir / "nomap.glb") + " --error-map");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("--examples"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace skinffd
