// SPDX-License-Identifier: MIT
#include <array>
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "runtime/lattice_ffd.h"
#include "runtime/rig_math.h"
#include "runtime_rigs.h"

namespace skinffd::runtime {
namespace {

double Binomial(uint32_t n, uint32_t k) {
  double r = 1;
  for (uint32_t i = 1; i <= k; ++i) r = r * (n - k + i) / i;
  return r;
}

TEST(Bernstein, MatchesClosedFormAndDerivative) {
  for (uint32_t n = 0; n <= 6; ++n) {
    for (double s : {0.0, 0.13, 0.5, 0.77, 1.0}) {
      double b[kMaxLatticeDivisions + 1], db[kMaxLatticeDivisions + 1];
      BernsteinBasis(n, s, b, db);
      double sum = 0;
      for (uint32_t i = 0; i <= n; ++i) {
        EXPECT_NEAR(b[i], Binomial(n, i) * std::pow(s, i) * std::pow(1 - s, n - i), 1e-14);
        sum += b[i];
        // Central difference of the closed form.
        const double h = 1e-6;
        auto f = [&](double x) { return Binomial(n, i) * std::pow(x, i) * std::pow(1 - x, n - i); };
        EXPECT_NEAR(db[i], (f(s + h) - f(s - h)) / (2 * h), 1e-6);
      }
      EXPECT_NEAR(sum, 1.0, 1e-14);  // partition of unity
    }
  }
}

// A lattice whose control points all move by one affine map moves every
// point inside by that map (both bases reproduce linear functions).
void ExpectRigidLatticeMovesMeshRigidly(bool bspline) {
  testing::SyntheticRigOptions o;
  o.divisions = {2, 3, 4};
  o.bspline = bspline;
  testing::TestRig rig = testing::MakeSyntheticRig(o);
  const Lattice lattice = rig.lattices[0];
  const double e[3] = {0.4, -0.3, 0.9}, t[3] = {0.2, -0.1, 0.3}, s[3] = {1, 1, 1};
  double q[4], motion[12];
  rigmath::QuatFromEulerXyz(e, q);
  rigmath::AffineFromTrs(t, q, s, motion);
  // Coefficient = displacement per radian; evaluated at 1 radian below.
  const uint32_t nx = ControlPointsAlong(lattice, 0), ny = ControlPointsAlong(lattice, 1),
                 nz = ControlPointsAlong(lattice, 2);
  for (uint32_t k = 0; k < nz; ++k)
    for (uint32_t j = 0; j < ny; ++j)
      for (uint32_t i = 0; i < nx; ++i) {
        const double stu[3] = {ControlPointCoordinate(lattice, 0, i), ControlPointCoordinate(lattice, 1, j),
                               ControlPointCoordinate(lattice, 2, k)};
        double frame[12], p[3], moved[3];
        for (int x = 0; x < 12; ++x) frame[x] = (&lattice.frame.m[0][0])[x];
        rigmath::AffineTransformPoint(frame, stu, p);
        rigmath::AffineTransformPoint(motion, p, moved);
        const size_t index = i + nx * (j + ny * k);
        for (int c = 0; c < 3; ++c) rig.coefficients[3 * index + c] = float(moved[c] - p[c]);
      }
  const Rig view = rig.view();
  std::vector<float> dp(3 * size_t(rig.vertex_count)), dn(3 * size_t(rig.vertex_count));
  ComputeCorrectiveDeltas(view, 0, 0, dp, dn);
  for (uint32_t v = 0; v < rig.vertex_count; ++v) {
    const double p[3] = {rig.rest_positions[3 * v], rig.rest_positions[3 * v + 1], rig.rest_positions[3 * v + 2]};
    double expected[3];
    rigmath::AffineTransformPoint(motion, p, expected);
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(p[c] + dp[3 * v + c], expected[c], 2e-5);
    // The displacement field's gradient is R - I everywhere: the normal
    // correction is -(R - I)^T n.
    const double nrm[3] = {rig.rest_normals[3 * v], rig.rest_normals[3 * v + 1], rig.rest_normals[3 * v + 2]};
    for (int c = 0; c < 3; ++c) {
      double g = 0;
      for (int r = 0; r < 3; ++r) g += (motion[4 * r + c] - (r == c ? 1.0 : 0.0)) * nrm[r];
      EXPECT_NEAR(dn[3 * v + c], -g, 1e-4);
    }
  }
}

TEST(LatticeFfd, RigidlyMovedLatticeMovesMeshRigidly) { ExpectRigidLatticeMovesMeshRigidly(false); }
TEST(LatticeFfd, RigidlyMovedBSplineLatticeMovesMeshRigidly) { ExpectRigidLatticeMovesMeshRigidly(true); }

// The uniform cubic B-spline basis: partition of unity, local support (four
// non-zero), the derivative against central differences.
TEST(CubicBSpline, PartitionOfUnityLocalSupportAndDerivative) {
  for (uint32_t spans : {1u, 2u, 5u}) {
    for (double s : {0.0, 0.07, 0.5, 0.93, 1.0}) {
      double b[kMaxLatticeDivisions + 3], db[kMaxLatticeDivisions + 3], bp[kMaxLatticeDivisions + 3],
          bm[kMaxLatticeDivisions + 3];
      CubicBSplineBasis(spans, s, b, db);
      double sum = 0;
      int nonzero = 0;
      for (uint32_t i = 0; i < spans + 3; ++i) {
        sum += b[i];
        nonzero += b[i] != 0;
      }
      EXPECT_NEAR(sum, 1.0, 1e-14);
      EXPECT_LE(nonzero, 4);
      const double h = 1e-6, lo = std::max(0.0, s - h), hi = std::min(1.0, s + h);
      CubicBSplineBasis<double>(spans, hi, bp, nullptr);
      CubicBSplineBasis<double>(spans, lo, bm, nullptr);
      for (uint32_t i = 0; i < spans + 3; ++i) EXPECT_NEAR(db[i], (bp[i] - bm[i]) / (hi - lo), 1e-4) << spans << " " << s;
    }
  }
}

TEST(LatticeFfd, ZeroCoefficientsAreTheIdentity) {
  testing::SyntheticRigOptions o;
  testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::fill(rig.coefficients.begin(), rig.coefficients.end(), 0.0f);
  std::vector<float> dp(3 * size_t(rig.vertex_count), 1.0f), dn(3 * size_t(rig.vertex_count), 1.0f);
  ComputeCorrectiveDeltas(rig.view(), 0, 0, dp, dn);
  for (float d : dp) EXPECT_EQ(d, 0.0f);
  for (float d : dn) EXPECT_EQ(d, 0.0f);
  // And the undisplaced lattice maps every inside point to itself.
  const Lattice& lattice = rig.lattices[0];
  double frame[12], to_lattice[12];
  for (int x = 0; x < 12; ++x) frame[x] = (&lattice.frame.m[0][0])[x];
  ASSERT_TRUE(rigmath::AffineInverse(frame, to_lattice));
  std::vector<double> w(ControlPointCount(lattice));
  for (uint32_t v = 0; v < rig.vertex_count; ++v) {
    const double p[3] = {rig.rest_positions[3 * v], rig.rest_positions[3 * v + 1], rig.rest_positions[3 * v + 2]};
    ASSERT_TRUE(LatticeBasisWeights<double>(lattice, to_lattice, p, w, {}));
    double sum[3] = {0, 0, 0};
    const uint32_t l = lattice.divisions[0], m = lattice.divisions[1], n = lattice.divisions[2];
    for (uint32_t k = 0; k <= n; ++k)
      for (uint32_t j = 0; j <= m; ++j)
        for (uint32_t i = 0; i <= l; ++i) {
          const double stu[3] = {double(i) / l, double(j) / m, double(k) / n};
          double cp[3];
          rigmath::AffineTransformPoint(frame, stu, cp);
          for (int c = 0; c < 3; ++c) sum[c] += w[i + (l + 1) * (j + (m + 1) * k)] * cp[c];
        }
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(sum[c], p[c], 1e-9);
  }
}

// ComputeCorrectiveDeltas sums over each vertex's box only; the reference
// sums over every control point of the lattice with LatticeBasisWeights
// (weights and gradients of all of them, the definition of the FFD). The
// terms it skips are exact zeros, so the deltas must be the same floats.
void ExpectDeltasMatchTheWholeLatticeSum(bool bspline, std::array<uint32_t, 3> divisions) {
  testing::SyntheticRigOptions o;
  o.vertices = 400;
  o.divisions = divisions;
  o.bspline = bspline;
  o.tangents = true;
  testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> unit(-0.2f, 0.2f);
  for (float& c : rig.coefficients) c = unit(rng);
  for (int c = 0; c < 3; ++c) rig.rest_positions[3 * 5 + c] = 100.0f;  // one vertex outside
  const Rig view = rig.view();
  const size_t V = rig.vertex_count;
  std::vector<float> dp(3 * V), dn(3 * V), dt(3 * V);
  ComputeCorrectiveDeltas(view, 0, 0, dp, dn, dt);

  const Lattice& lattice = rig.lattices[0];
  const uint32_t P = ControlPointCount(lattice);
  double frame[12], to_lattice[12];
  for (int x = 0; x < 12; ++x) frame[x] = (&lattice.frame.m[0][0])[x];
  ASSERT_TRUE(rigmath::AffineInverse(frame, to_lattice));
  std::vector<double> w(P), grad(3 * size_t(P));
  size_t inside = 0;
  for (size_t v = 0; v < V; ++v) {
    const double p[3] = {rig.rest_positions[3 * v], rig.rest_positions[3 * v + 1], rig.rest_positions[3 * v + 2]};
    double d[3] = {0, 0, 0}, g[3][3] = {};
    if (LatticeBasisWeights<double>(lattice, to_lattice, p, w, grad)) {
      ++inside;
      for (uint32_t k = 0; k < P; ++k)
        for (int r = 0; r < 3; ++r) {
          const double c = rig.coefficients[3 * k + r];
          d[r] += w[k] * c;
          for (int col = 0; col < 3; ++col) g[r][col] += c * grad[3 * k + col];
        }
    }
    const float* n = &rig.rest_normals[3 * v];
    const float* t = &rig.rest_tangents[4 * v];
    for (int r = 0; r < 3; ++r) {
      EXPECT_EQ(dp[3 * v + r], float(d[r])) << "vertex " << v;
      EXPECT_EQ(dn[3 * v + r], float(-(g[0][r] * n[0] + g[1][r] * n[1] + g[2][r] * n[2]))) << "vertex " << v;
      EXPECT_EQ(dt[3 * v + r], float(g[r][0] * t[0] + g[r][1] * t[1] + g[r][2] * t[2])) << "vertex " << v;
    }
  }
  EXPECT_GT(inside, V / 2);  // the boxes were exercised, not only the outside branch
  EXPECT_LT(inside, V);
}

TEST(LatticeFfd, BoxDeltasMatchTheWholeLatticeSum) {
  ExpectDeltasMatchTheWholeLatticeSum(true, {5, 7, 4});
  ExpectDeltasMatchTheWholeLatticeSum(true, {1, 1, 1});
  ExpectDeltasMatchTheWholeLatticeSum(false, {2, 3, 4});
}

TEST(LatticeFfd, PointsOutsideTheLatticeDoNotMove) {
  testing::SyntheticRigOptions o;
  testing::TestRig rig = testing::MakeSyntheticRig(o);
  rig.rest_positions[0] = 100.0f;  // far outside
  std::vector<float> dp(3 * size_t(rig.vertex_count)), dn(3 * size_t(rig.vertex_count));
  ComputeCorrectiveDeltas(rig.view(), 0, 0, dp, dn);
  EXPECT_EQ(dp[0], 0.0f);
  EXPECT_EQ(dp[1], 0.0f);
  EXPECT_EQ(dp[2], 0.0f);
}

}  // namespace
}  // namespace skinffd::runtime
