// SPDX-License-Identifier: MIT
// The SIMD kernels against the scalar kernel: every level this CPU has, on
// random rigs (K = 1..8, K below the slot count, zero weights, non-uniform
// scale, joint counts on every fetch path, vertex counts around the block
// size), with and without FFD and normals, packed and strided, cached and
// streaming stores; and thread-count independence, bitwise.
#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "runtime/deformer.h"
#include "runtime/kernel.h"
#include "runtime/skeleton_pose.h"
#include "runtime_rigs.h"

namespace skinffd::runtime {
namespace {

struct Case {
  uint32_t vertices, joints, influences, drivers;
  bool non_uniform_scale, sparse;
};

std::vector<SimdLevel> SupportedLevels() {
  std::vector<SimdLevel> levels;
  for (SimdLevel l : {SimdLevel::kAvx2, SimdLevel::kAvx512})
    if (SimdLevelSupported(l)) levels.push_back(l);
  return levels;
}

// 64-byte aligned output (so streaming stores are really exercised).
struct AlignedFloats {
  explicit AlignedFloats(size_t n) : data(n, 0.0f) {}
  std::vector<float, kernel::AlignedAllocator<float>> data;
  std::span<float> span() { return data; }
};

void Evaluate(const Deformer& deformer, EvaluatorOptions options, const EulerPose& pose, bool normals,
              size_t stride, std::vector<float>* pos, std::vector<float>* nrm, SimdLevel* used = nullptr) {
  Evaluator evaluator(deformer, options);
  if (used != nullptr) *used = evaluator.simd_level();
  const size_t V = deformer.vertex_count();
  AlignedFloats p(stride * V), n(stride * V);
  MeshOutput out{p.span(), stride, normals ? n.span() : std::span<float>(), stride};
  ASSERT_TRUE(evaluator.Validate(pose, out).ok());
  ASSERT_TRUE(evaluator.Run(pose, out).ok());
  pos->assign(p.data.begin(), p.data.end());
  nrm->assign(n.data.begin(), n.data.end());
}

void ExpectClose(const std::vector<float>& got, const std::vector<float>& want, const char* what,
                 SimdLevel level) {
  ASSERT_EQ(got.size(), want.size());
  for (size_t i = 0; i < got.size(); ++i)
    ASSERT_NEAR(got[i], want[i], 1e-5 * std::max(1.0f, std::abs(want[i])))
        << what << " " << i << " at " << SimdLevelName(level);
}

TEST(KernelLevels, ReportsLevels) {
  EXPECT_TRUE(SimdLevelSupported(SimdLevel::kScalar));
  EXPECT_TRUE(SimdLevelSupported(BestSimdLevel()));
  const testing::TestRig rig = testing::MakeSyntheticRig({});
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  EXPECT_EQ(Evaluator(*deformer).simd_level(), BestSimdLevel());
  EXPECT_EQ(Evaluator(*deformer, EvaluatorOptions{.simd_level = SimdLevel::kScalar}).simd_level(),
            SimdLevel::kScalar);
  for (SimdLevel l : SupportedLevels())
    EXPECT_EQ(Evaluator(*deformer, EvaluatorOptions{.simd_level = l}).simd_level(), l);
}

// Every supported SIMD level against the scalar kernel on `deformer` at
// `pose`: with and without normals, contiguous (stride 3) and strided, cached
// and streaming stores.
void ExpectLevelsMatchScalar(const std::unique_ptr<Deformer>& deformer, const EulerPose& pose) {
  for (bool normals : {true, false}) {
    for (size_t stride : {size_t(3), size_t(4)}) {
      std::vector<float> ref_p, ref_n;
      EvaluatorOptions scalar;
      scalar.simd_level = SimdLevel::kScalar;
      Evaluate(*deformer, scalar, pose, normals, stride, &ref_p, &ref_n);
      for (SimdLevel level : SupportedLevels()) {
        for (StreamingStores stream : {StreamingStores::kNever, StreamingStores::kAlways}) {
          SCOPED_TRACE(::testing::Message() << "normals=" << normals << " stride=" << stride
                                            << " stream=" << int(stream));
          EvaluatorOptions options;
          options.simd_level = level;
          options.streaming_stores = stream;
          std::vector<float> p, n;
          SimdLevel used;
          Evaluate(*deformer, options, pose, normals, stride, &p, &n, &used);
          ASSERT_EQ(used, level);
          ExpectClose(p, ref_p, "position", level);
          ExpectClose(n, ref_n, "normal", level);
        }
      }
    }
  }
}

// The same with the deltas stored as floats and as halves.
void ExpectLevelsMatchScalar(const testing::TestRig& rig, const EulerPose& pose) {
  for (DeltaPrecision precision : {DeltaPrecision::kFloat, DeltaPrecision::kHalf}) {
    SCOPED_TRACE(precision == DeltaPrecision::kHalf ? "half deltas" : "float deltas");
    std::unique_ptr<Deformer> deformer;
    ASSERT_TRUE(Deformer::Create(rig.view(), &deformer, {precision}).ok());
    ExpectLevelsMatchScalar(deformer, pose);
  }
}

TEST(KernelLevels, SimdMatchesScalarOnRandomRigs) {
  const std::vector<Case> cases = {
      {1, 3, 1, 0, false, false},     {15, 5, 2, 1, true, true},     {17, 12, 3, 2, false, true},
      {1001, 20, 4, 1, true, true},   {1001, 32, 4, 0, false, false}, {33, 40, 5, 3, true, true},
      {100, 64, 6, 1, false, true},   {257, 70, 7, 2, true, true},    {1001, 150, 8, 1, true, true},
      {31, 9, 8, 0, false, true},     {16, 16, 4, 1, true, false},    {48, 8, 1, 2, false, true},
      // Above 256 joints the indices are u16 (the per-vertex kernel reads them wide).
      {100, 300, 4, 1, false, true},  {40, 600, 3, 0, true, true},
  };
  uint32_t seed = 11;
  for (const Case& c : cases) {
    testing::SyntheticRigOptions o;
    o.vertices = c.vertices;
    o.joints = c.joints;
    o.influences = c.influences;
    o.drivers = c.drivers;
    o.non_uniform_scale = c.non_uniform_scale;
    o.sparse_weights = c.sparse;
    o.seed = seed++;
    const testing::TestRig rig = testing::MakeSyntheticRig(o);
    std::vector<float> euler, translations;
    testing::MakeRandomPose(rig, seed, &euler, &translations);
    if (c.drivers > 1) euler[3 * rig.drivers[1].joint + rig.drivers[1].axis] = 0.0f;  // an inactive driver
    SCOPED_TRACE(::testing::Message() << "V=" << c.vertices << " J=" << c.joints << " K=" << c.influences
                                      << " D=" << c.drivers);
    ExpectLevelsMatchScalar(rig, EulerPose{euler, translations});
  }
}

// Drivers that each move a local part of the mesh: blocks with several
// entries, with none, and entries of inactive basis functions (an angle at
// 0; table drivers' inactive keys), above and below 64 joints (the AVX-512
// level's SoA and per-vertex kernels).
TEST(KernelLevels, SimdMatchesScalarWithLocalDrivers) {
  struct LocalCase {
    std::array<uint32_t, 3> cells;
    uint32_t cell_vertices, influences, drivers;
    std::vector<float> table_keys;
    bool mixed = false;
  };
  const std::vector<LocalCase> cases = {
      {{3, 2, 2}, 5, 4, 6, {}},
      {{2, 3, 2}, 4, 2, 12, {-0.5f, 0.1f, 0.7f}},
      {{5, 4, 4}, 3, 8, 40, {}},  // 80 joints
      // Tables and linear drivers alternating, windows at the ends, on keys
      // and between them (the values set below).
      {{4, 2, 2}, 4, 4, 12, {-0.6f, 0.0f, 0.5f, 0.9f}, true},
  };
  uint32_t seed = 21;
  for (const LocalCase& c : cases) {
    testing::RegionRigOptions o;
    o.cells = c.cells;
    o.cell_vertices = c.cell_vertices;
    o.influences = c.influences;
    o.drivers = c.drivers;
    o.table_keys = c.table_keys;
    o.mixed = c.mixed;
    o.seed = seed++;
    const testing::TestRig rig = testing::MakeRegionRig(o);
    std::vector<float> euler, translations;
    testing::MakeRandomPose(rig, seed, &euler, &translations);
    euler[3 * rig.drivers[1].joint + rig.drivers[1].axis] = 0.0f;  // a zero angle (inactive if linear)
    if (c.mixed) {
      const float values[12] = {-0.3f, 0.4f, 0.0f, 0.0f, 1.4f, -0.5f, -1.0f, 0.3f, 0.5f, -0.2f, 0.7f, 0.6f};
      for (size_t d = 0; d < rig.drivers.size(); ++d) euler[3 * rig.drivers[d].joint + rig.drivers[d].axis] = values[d];
    }
    SCOPED_TRACE(::testing::Message() << "cells=" << c.cells[0] << "x" << c.cells[1] << "x" << c.cells[2]
                                      << " K=" << c.influences << " D=" << c.drivers
                                      << " keys=" << c.table_keys.size());
    ExpectLevelsMatchScalar(rig, EulerPose{euler, translations});
  }
}

// Half-precision deltas against float ones, at every level, on a rig of
// local drivers: each stored delta is within 2^-11 of its float (relative),
// so a vertex's correction moves by at most 2^-11 sum_f |a_f| |delta_f| per
// component in bind space, and by at most sqrt(3) times that once skinned
// (the blended matrix is a convex combination of rotations: no scale in
// this rig). Plus float rounding.
TEST(KernelLevels, HalfDeltasStayWithinTheirBound) {
  // Linear drivers, and tables of 4 keys (the random pose's windows).
  for (bool table : {false, true}) {
    SCOPED_TRACE(table ? "table drivers" : "linear drivers");
    testing::RegionRigOptions o;
    o.cells = {3, 3, 2};
    o.cell_vertices = 5;
    o.drivers = 12;
    o.seed = 5;
    if (table) o.table_keys = {-0.8f, -0.3f, 0.2f, 0.8f};
    const testing::TestRig rig = testing::MakeRegionRig(o);
    std::vector<float> euler, translations;
    testing::MakeRandomPose(rig, 9, &euler, &translations);
    std::unique_ptr<Deformer> exact, half;
    ASSERT_TRUE(Deformer::Create(rig.view(), &exact).ok());
    ASSERT_TRUE(Deformer::Create(rig.view(), &half, {DeltaPrecision::kHalf}).ok());
    const uint32_t V = exact->vertex_count();
    // sum_f |a_f| max_c |delta_f(v, c)| per vertex, from the float deltas.
    std::vector<double> spread(V, 0.0);
    uint32_t f = 0;
    for (const Driver& d : rig.drivers) {
      std::vector<float> a(DriverBasisCount(d));
      DriverBasisActivations<float>(d, rig.view().driver_keys.data(), DriverValueFromEuler(d, &euler[3 * d.joint]),
                                    a.data());
      for (float activation : a) {
        std::vector<float> dp(3 * size_t(V));
        ASSERT_TRUE(exact->ComputeBasisDeltas(f, dp).ok());
        for (uint32_t v = 0; v < V; ++v) {
          double largest = 0;
          for (int c = 0; c < 3; ++c) largest = std::max(largest, double(std::abs(dp[3 * v + c])));
          spread[v] += std::abs(activation) * largest;
        }
        ++f;
      }
    }
    bool moved = false;
    std::vector<SimdLevel> levels = SupportedLevels();
    levels.push_back(SimdLevel::kScalar);  // the only level on ARM64
    for (SimdLevel level : levels) {
      EvaluatorOptions options;
      options.simd_level = level;
      std::vector<float> p_exact, n_exact, p_half, n_half;
      Evaluate(*exact, options, EulerPose{euler, translations}, true, 3, &p_exact, &n_exact);
      Evaluate(*half, options, EulerPose{euler, translations}, true, 3, &p_half, &n_half);
      for (uint32_t v = 0; v < V; ++v)
        for (int c = 0; c < 3; ++c) {
          const double got = std::abs(double(p_half[3 * v + c]) - p_exact[3 * v + c]);
          const double bound = std::sqrt(3.0) * std::ldexp(spread[v], -11) + 1e-6 * (1 + std::abs(p_exact[3 * v + c]));
          ASSERT_LE(got, bound) << "vertex " << v << " at " << SimdLevelName(level);
          moved = moved || got > 0;
        }
    }
    EXPECT_TRUE(moved) << "half and float deltas gave the same bits: the test compared nothing";
  }
}

TEST(KernelLevels, ThreadCountDoesNotChangeResultsAtAnyLevel) {
  testing::SyntheticRigOptions o;
  o.vertices = 20001;
  o.joints = 24;
  o.drivers = 2;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 4, &euler, &translations);
  std::vector<SimdLevel> levels = SupportedLevels();
  levels.push_back(SimdLevel::kScalar);
  for (SimdLevel level : levels) {
    std::vector<float> first_p, first_n;
    for (int threads : {1, 2, 3}) {
      EvaluatorOptions options;
      options.max_threads = threads;
      options.parallel_threshold = 0;
      options.simd_level = level;
      std::vector<float> p, n;
      Evaluate(*deformer, options, EulerPose{euler, translations}, true, 3, &p, &n);
      if (threads == 1) {
        first_p = p;
        first_n = n;
      } else {
        EXPECT_EQ(p, first_p) << SimdLevelName(level) << " threads " << threads;
        EXPECT_EQ(n, first_n) << SimdLevelName(level) << " threads " << threads;
      }
    }
  }
}

}  // namespace
}  // namespace skinffd::runtime

namespace skinffd::runtime {
// The FFD deltas are stored as binary16 (kernel.h). The conversions against
// the definition: every finite half decodes to its value (sign, exponent,
// mantissa read off the bits by hand) and encodes back to itself; and a
// double encodes to the nearest half, ties to the even mantissa, found by
// searching the ordered positive halves (brute force).
namespace {
double HalfValue(uint16_t h) {  // by the definition of binary16
  const int exponent = (h >> 10) & 0x1f, mantissa = h & 0x3ff;
  const double magnitude = exponent == 0 ? std::ldexp(mantissa, -24) : std::ldexp(1024 + mantissa, exponent - 25);
  return (h & 0x8000) ? -magnitude : magnitude;
}
}  // namespace

TEST(KernelLevels, HalfConversionsMatchTheDefinition) {
  for (uint32_t h = 0; h < 0x10000; ++h) {
    if (((h >> 10) & 0x1f) == 0x1f) continue;  // inf and NaN are never stored
    const float f = kernel::FloatFromHalf(uint16_t(h));
    ASSERT_EQ(double(f), HalfValue(uint16_t(h))) << "half " << h;
    ASSERT_EQ(kernel::HalfFromDouble(double(f)), uint16_t(h)) << "half " << h;
  }
  std::vector<double> positive;  // values of halves 0 .. 0x7bff, ascending
  for (uint16_t h = 0; h <= 0x7bff; ++h) positive.push_back(HalfValue(h));
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> exponent(-26.0, 16.0);
  for (int i = 0; i < 200000; ++i) {
    double x = std::exp2(exponent(rng));
    if (x >= 65504.0) continue;
    if (i % 4 == 0) {  // exactly between two halves: ties
      const size_t k = size_t(std::upper_bound(positive.begin(), positive.end(), x) - positive.begin());
      if (k >= positive.size()) continue;
      x = 0.5 * (positive[k - 1] + positive[k]);
    }
    const size_t above = size_t(std::lower_bound(positive.begin(), positive.end(), x) - positive.begin());
    size_t nearest = above;
    if (above > 0) {
      const double below_gap = x - positive[above - 1], above_gap = positive[above] - x;
      if (below_gap < above_gap || (below_gap == above_gap && (above - 1) % 2 == 0)) nearest = above - 1;
    }
    const double sign = i % 2 ? -1.0 : 1.0;
    ASSERT_EQ(kernel::HalfFromDouble(sign * x), uint16_t(nearest | (sign < 0 ? 0x8000u : 0u))) << "x = " << x;
  }
}

}  // namespace skinffd::runtime
