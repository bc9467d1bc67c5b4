// SPDX-License-Identifier: MIT
// OrderVerticesByDrivers / ReorderVertices: a reordered rig gives every
// vertex the bits it had, and its blocks read about the delta entries their
// vertices need.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <numeric>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "runtime/deformer.h"
#include "runtime/vertex_order.h"
#include "runtime_rigs.h"

namespace skinffd::runtime {
namespace {

// Vertex v's drivers, found by brute force: driver d moves v when one of its
// basis functions' position or normal deltas at v is non-zero (for rigs
// without tangents).
std::vector<std::vector<uint32_t>> DriversOfEachVertex(const Deformer& deformer) {
  const Rig& rig = deformer.rig();
  const size_t V = rig.vertex_count;
  std::vector<std::vector<uint32_t>> sets(V);
  std::vector<float> dp(3 * V), dn(deformer.has_normals() ? 3 * V : 0);
  uint32_t f = 0;
  for (uint32_t d = 0; d < rig.drivers.size(); ++d)
    for (uint32_t k = 0; k < DriverBasisCount(rig.drivers[d]); ++k, ++f) {
      EXPECT_TRUE(deformer.ComputeBasisDeltas(f, dp, dn).ok());
      for (size_t v = 0; v < V; ++v) {
        bool moved = false;
        for (int c = 0; c < 3; ++c) moved |= dp[3 * v + c] != 0.0f || (!dn.empty() && dn[3 * v + c] != 0.0f);
        if (moved && (sets[v].empty() || sets[v].back() != d)) sets[v].push_back(d);
      }
    }
  return sets;
}

// 4 cells of 4^3 vertices, a linear driver on each.
testing::TestRig SmallRegionRig() {
  testing::RegionRigOptions grid;
  grid.cells = {2, 2, 1};
  grid.cell_vertices = 4;
  grid.drivers = 4;
  return testing::MakeRegionRig(grid);
}

std::vector<uint32_t> Order(const Rig& rig) {
  std::vector<uint32_t> order(rig.vertex_count);
  EXPECT_TRUE(OrderVerticesByDrivers(rig, order).ok());
  return order;
}

// Evaluated in the order given and in `order`, each vertex's position,
// normal and tangent are the same floats: its data moved with it, and the
// groups its new block adds for other vertices add exact zeros.
void ExpectSameBitsPerVertex(const testing::TestRig& rig, const std::vector<uint32_t>& order) {
  RigArrays reordered;
  ASSERT_TRUE(ReorderVertices(rig.view(), order, &reordered).ok());
  const size_t V = rig.vertex_count;
  const bool tangents = !rig.rest_tangents.empty();
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 7, &euler, &translations);
  const EulerPose pose{euler, translations};
  for (DeltaPrecision precision : {DeltaPrecision::kFloat, DeltaPrecision::kHalf}) {
    std::unique_ptr<Deformer> source, sorted;
    ASSERT_TRUE(Deformer::Create(rig.view(), &source, {precision}).ok());
    ASSERT_TRUE(Deformer::Create(reordered.view(), &sorted, {precision}).ok());
    for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
      if (!SimdLevelSupported(level)) continue;
      SCOPED_TRACE(std::string(SimdLevelName(level)) + (precision == DeltaPrecision::kHalf ? ", half" : ", float"));
      EvaluatorOptions options;
      options.simd_level = level;
      std::vector<float> p0(3 * V), n0(3 * V), t0(tangents ? 4 * V : 0), p1(p0), n1(n0), t1(t0);
      ASSERT_TRUE(Evaluator(*source, options).Run(pose, MeshOutput{p0, 3, n0, 3, t0, 4}).ok());
      ASSERT_TRUE(Evaluator(*sorted, options).Run(pose, MeshOutput{p1, 3, n1, 3, t1, 4}).ok());
      // Bit for bit (memcmp: -0.0 and +0.0 differ).
      size_t differing = 0;
      for (size_t i = 0; i < V; ++i) {
        const size_t v = order[i];
        differing += std::memcmp(&p1[3 * i], &p0[3 * v], 3 * sizeof(float)) != 0 ||
                     std::memcmp(&n1[3 * i], &n0[3 * v], 3 * sizeof(float)) != 0 ||
                     (tangents && std::memcmp(&t1[4 * i], &t0[4 * v], 4 * sizeof(float)) != 0);
      }
      EXPECT_EQ(differing, 0u);
    }
  }
}

// The drivers' order, and any other: a random shuffle.
void ExpectSameBitsPerVertex(const testing::TestRig& rig) {
  {
    SCOPED_TRACE("by drivers");
    ExpectSameBitsPerVertex(rig, Order(rig.view()));
  }
  SCOPED_TRACE("shuffled");
  std::vector<uint32_t> order(rig.vertex_count);
  std::iota(order.begin(), order.end(), 0u);
  std::mt19937 rng(3);
  std::shuffle(order.begin(), order.end(), rng);
  ExpectSameBitsPerVertex(rig, order);
}

TEST(VertexOrder, ReorderedRigGivesEveryVertexTheSameBits) {
  // Linear and table drivers on local lattices, with tangents, and some rest
  // coordinates -0.0 (as mirrored meshes have; the Deformer stores them as
  // +0.0, so the zeros a vertex's new block adds cannot flip a sign).
  testing::RegionRigOptions grid;
  grid.cells = {2, 3, 2};
  grid.cell_vertices = 5;
  grid.drivers = 12;
  grid.table_keys = {-0.6f, -0.1f, 0.3f, 0.8f};
  grid.mixed = true;
  testing::TestRig local = testing::MakeRegionRig(grid);
  testing::AddRandomTangents(3, &local);
  for (size_t x = 0; x < local.rest_positions.size(); x += 7) local.rest_positions[x] = -0.0f;
  {
    SCOPED_TRACE("local drivers");
    ExpectSameBitsPerVertex(local);
  }
  // B-spline lattices, u16 joint indices (300 joints).
  testing::SyntheticRigOptions wide;
  wide.vertices = 300;
  wide.joints = 300;
  wide.drivers = 3;
  wide.bspline = true;
  wide.divisions = {3, 2, 2};
  const testing::TestRig u16 = testing::MakeSyntheticRig(wide);
  ASSERT_FALSE(u16.joints.empty());
  SCOPED_TRACE("u16 joints");
  ExpectSameBitsPerVertex(u16);
}

// ReorderVerticesByDrivers is the two steps; RemapIndices renames a
// triangle list's indices so each triangle keeps its vertices.
TEST(VertexOrder, TrianglesKeepTheirVertices) {
  const testing::TestRig rig = SmallRegionRig();
  std::vector<uint32_t> order;
  RigArrays reordered;
  ASSERT_TRUE(ReorderVerticesByDrivers(rig.view(), &order, &reordered).ok());
  EXPECT_EQ(order, Order(rig.view()));
  std::vector<uint32_t> triangles;
  std::mt19937 rng(2);
  for (int t = 0; t < 300; ++t) triangles.push_back(uint32_t(rng() % rig.vertex_count));
  std::vector<uint32_t> renamed = triangles;
  ASSERT_TRUE(RemapIndices(order, renamed).ok());
  for (size_t k = 0; k < triangles.size(); ++k) {
    ASSERT_EQ(order[renamed[k]], triangles[k]) << k;
    for (int c = 0; c < 3; ++c)  // the same vertex: its position moved with it
      EXPECT_EQ(reordered.rest_positions[3 * renamed[k] + c], rig.rest_positions[3 * triangles[k] + c]);
  }
  renamed.push_back(rig.vertex_count);
  const std::vector<uint32_t> before = renamed;
  const Status bad = RemapIndices(order, renamed);
  EXPECT_NE(bad.message().find("index " + std::to_string(rig.vertex_count) + " is not a vertex"), std::string::npos)
      << bad.message();
  EXPECT_EQ(renamed, before);  // unchanged on error
}

// The (vertex, driver) pairs are refused past the memory limit, as the
// Deformer's deltas are.
TEST(VertexOrder, RefusesPairsPastTheMemoryLimit) {
  const testing::TestRig rig = SmallRegionRig();
  std::vector<uint32_t> order(rig.vertex_count);
  const Status refused = OrderVerticesByDrivers(rig.view(), order, 64);
  EXPECT_NE(refused.message().find("exceed the memory limit of 64 bytes"), std::string::npos) << refused.message();
  EXPECT_TRUE(OrderVerticesByDrivers(rig.view(), order, 1 << 20).ok());
}

// A block's groups are the union of its vertices' driver sets: at least its
// largest set, so at least the mean set size a block on average. The region grid, cell
// by cell in Morton order, reads 2.3x that bound; ordered by driver set
// (1.11x measured: a run of one set rarely fills whole blocks), the blocks
// must come within 1.15x of it.
TEST(VertexOrder, BlocksReadAboutTheEntriesTheirVerticesNeed) {
  testing::RegionRigOptions o;
  o.cell_vertices = 5;  // 7,500 vertices, 60 linear drivers
  const testing::TestRig rig = testing::MakeRegionRig(o);
  std::unique_ptr<Deformer> source, sorted;
  ASSERT_TRUE(Deformer::Create(rig.view(), &source).ok());
  RigArrays reordered;
  const std::vector<uint32_t> order = Order(rig.view());
  ASSERT_TRUE(ReorderVertices(rig.view(), order, &reordered).ok());
  ASSERT_TRUE(Deformer::Create(reordered.view(), &sorted).ok());
  const std::vector<std::vector<uint32_t>> sets = DriversOfEachVertex(*source);
  // The order as documented: each set's vertices in one run, runs by
  // ascending driver list, the given order within a run.
  for (size_t i = 1; i < order.size(); ++i) {
    const auto &a = sets[order[i - 1]], &b = sets[order[i]];
    ASSERT_TRUE(a < b || (a == b && order[i - 1] < order[i])) << "at " << i;
  }
  double bound = 0;
  for (const auto& s : sets) bound += double(s.size());
  bound /= kernel::kBlock;  // groups of all blocks, were each block's sets equal
  const double as_given = double(source->ffd_group_count()) / bound;
  const double ordered = double(sorted->ffd_group_count()) / bound;
  EXPECT_GT(as_given, 1.5) << as_given;  // the case the order is for
  EXPECT_LE(ordered, 1.15);
  EXPECT_GE(ordered, 1.0);
}

TEST(VertexOrder, RigWithoutDriversKeepsItsOrder) {
  testing::SyntheticRigOptions o;
  o.drivers = 0;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::vector<uint32_t> identity(rig.vertex_count);
  std::iota(identity.begin(), identity.end(), 0u);
  EXPECT_EQ(Order(rig.view()), identity);
}

TEST(VertexOrder, RefusesAnOrderThatIsNotAPermutation) {
  testing::SyntheticRigOptions o;
  o.vertices = 20;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::vector<uint32_t> order(19);
  Status status = OrderVerticesByDrivers(rig.view(), order);
  EXPECT_NE(status.message().find("19 entries for 20 vertices"), std::string::npos) << status.message();
  RigArrays out;
  out.vertex_count = 99;  // left as it was on error
  EXPECT_FALSE(ReorderVertices(rig.view(), order, &out).ok());
  order.resize(20);
  std::iota(order.begin(), order.end(), 0u);
  order[5] = 20;
  status = ReorderVertices(rig.view(), order, &out);
  EXPECT_NE(status.message().find("vertex 20 out of range"), std::string::npos) << status.message();
  order[5] = 4;
  status = ReorderVertices(rig.view(), order, &out);
  EXPECT_NE(status.message().find("vertex 4 twice"), std::string::npos) << status.message();
  EXPECT_EQ(out.vertex_count, 99u);
  testing::TestRig invalid = rig;
  invalid.weights.pop_back();
  order.resize(20);
  EXPECT_FALSE(OrderVerticesByDrivers(invalid.view(), order).ok());
}

}  // namespace
}  // namespace skinffd::runtime
