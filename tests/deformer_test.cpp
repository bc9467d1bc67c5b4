#include <cmath>
#include <cstdio>
#include <memory>

#include <Eigen/Dense>
#include <gtest/gtest.h>
#include <omp.h>

#include "runtime/deformer.h"
#include "runtime/rig_math.h"
#include "test_rigs.h"

namespace skinffd::runtime {
namespace {

using Mat4 = Eigen::Matrix4d;

Mat4 ToMat4(const Affine3f& a) {
  Mat4 m = Mat4::Identity();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = a.m[r][c];
  return m;
}

double Binomial(uint32_t n, uint32_t k) {
  double r = 1;
  for (uint32_t i = 1; i <= k; ++i) r = r * (n - k + i) / i;
  return r;
}

// Independent double-precision reference of FK + FFD + LBS: elementary
// rotation matrices instead of quaternions for the pose, the closed-form
// Bernstein basis, and a finite-difference deformation gradient for normals.
struct Reference {
  const fitter::BakedRig& rig;

  std::vector<Mat4> SkinMatrices(const std::vector<float>& euler, const std::vector<float>& translations) const {
    const size_t J = rig.parents.size();
    std::vector<Mat4> global(J), skin(J);
    for (size_t j = 0; j < J; ++j) {
      const float* q = &rig.rest_rotations[4 * j];
      const Eigen::Matrix3d rest = Eigen::Quaterniond(q[3], q[0], q[1], q[2]).toRotationMatrix();
      const Eigen::Matrix3d relative = (Eigen::AngleAxisd(euler[3 * j + 2], Eigen::Vector3d::UnitZ()) *
                                        Eigen::AngleAxisd(euler[3 * j + 1], Eigen::Vector3d::UnitY()) *
                                        Eigen::AngleAxisd(euler[3 * j + 0], Eigen::Vector3d::UnitX()))
                                           .toRotationMatrix();
      Mat4 local = Mat4::Identity();
      local.topLeftCorner<3, 3>() =
          rest * relative *
          Eigen::Vector3d(rig.rest_scales[3 * j], rig.rest_scales[3 * j + 1], rig.rest_scales[3 * j + 2]).asDiagonal();
      local.topRightCorner<3, 1>() = Eigen::Vector3d(translations[3 * j], translations[3 * j + 1], translations[3 * j + 2]);
      const Mat4 offset = ToMat4(rig.parent_offsets[j]);
      global[j] = (rig.parents[j] < 0 ? offset : global[rig.parents[j]] * offset) * local;
      skin[j] = global[j] * ToMat4(rig.inverse_bind[j]);
    }
    return skin;
  }

  Eigen::Vector3d Displacement(uint32_t d, const Eigen::Vector3d& p) const {
    const Lattice& lat = rig.lattices[rig.drivers[d].lattice];
    const Eigen::Vector3d stu = ToMat4(lat.frame).inverse().topRows<3>() * p.homogeneous();
    for (int c = 0; c < 3; ++c)
      if (stu[c] < -1e-6 || stu[c] > 1 + 1e-6) return Eigen::Vector3d::Zero();
    const uint32_t l = lat.divisions[0], m = lat.divisions[1], n = lat.divisions[2];
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (uint32_t k = 0; k <= n; ++k)
      for (uint32_t j = 0; j <= m; ++j)
        for (uint32_t i = 0; i <= l; ++i) {
          const double b = Binomial(l, i) * std::pow(stu[0], i) * std::pow(1 - stu[0], l - i) * Binomial(m, j) *
                           std::pow(stu[1], j) * std::pow(1 - stu[1], m - j) * Binomial(n, k) *
                           std::pow(stu[2], k) * std::pow(1 - stu[2], n - k);
          const float* c = &rig.coefficients[rig.drivers[d].coefficient_offset + 3 * (i + (l + 1) * (j + (m + 1) * k))];
          sum += b * Eigen::Vector3d(c[0], c[1], c[2]);
        }
    return sum;
  }

  void Evaluate(const std::vector<float>& euler, const std::vector<float>& translations, std::vector<double>* pos,
                std::vector<double>* nrm) const {
    const std::vector<Mat4> skin = SkinMatrices(euler, translations);
    const uint32_t V = rig.vertex_count, K = rig.influences;
    pos->resize(3 * size_t(V));
    nrm->resize(3 * size_t(V));
    for (uint32_t v = 0; v < V; ++v) {
      const Eigen::Vector3d p(rig.rest_positions[3 * v], rig.rest_positions[3 * v + 1], rig.rest_positions[3 * v + 2]);
      Eigen::Vector3d n(rig.rest_normals[3 * v], rig.rest_normals[3 * v + 1], rig.rest_normals[3 * v + 2]);
      Eigen::Vector3d moved = p;
      for (uint32_t d = 0; d < rig.drivers.size(); ++d) {
        const double angle = euler[3 * rig.drivers[d].joint + rig.drivers[d].axis];
        moved += angle * Displacement(d, p);
        Eigen::Matrix3d grad;
        const double h = 1e-5;
        for (int c = 0; c < 3; ++c) {
          const Eigen::Vector3d e = h * Eigen::Vector3d::Unit(c);
          grad.col(c) = (Displacement(d, p + e) - Displacement(d, p - e)) / (2 * h);
        }
        n -= angle * grad.transpose() * Eigen::Vector3d(rig.rest_normals[3 * v], rig.rest_normals[3 * v + 1],
                                                        rig.rest_normals[3 * v + 2]);
      }
      Mat4 m = Mat4::Zero();
      for (uint32_t k = 0; k < K; ++k) m += (rig.weights[v * K + k] / 65535.0) * skin[rig.joint(v * K + k)];
      const Eigen::Vector3d x = m.topRows<3>() * moved.homogeneous();
      const Eigen::Vector3d y = (m.topLeftCorner<3, 3>() * n).normalized();
      for (int c = 0; c < 3; ++c) {
        (*pos)[3 * v + c] = x[c];
        (*nrm)[3 * v + c] = y[c];
      }
    }
  }
};

void ExpectMatchesReference(const testing::SyntheticRigOptions& options) {
  const fitter::BakedRig rig = testing::MakeSyntheticRig(options);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  // Every kernel level this CPU has.
  for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
    if (!SimdLevelSupported(level)) continue;
    SCOPED_TRACE(SimdLevelName(level));
    EvaluatorOptions evaluator_options;
    evaluator_options.simd_level = level;
    Evaluator evaluator(*deformer, evaluator_options);
    for (uint32_t seed = 1; seed <= 3; ++seed) {
      std::vector<float> euler, translations;
      testing::MakeRandomPose(rig, seed, &euler, &translations);
      std::vector<float> pos(3 * size_t(rig.vertex_count)), nrm(pos.size());
      const EulerPose pose{euler, translations};
      const MeshOutput out{pos, 3, nrm, 3};
      ASSERT_TRUE(evaluator.Validate(pose, out).ok());
      evaluator.Run(pose, out);
      std::vector<double> ref_pos, ref_nrm;
      Reference{rig}.Evaluate(euler, translations, &ref_pos, &ref_nrm);
      for (size_t i = 0; i < pos.size(); ++i) {
        ASSERT_NEAR(pos[i], ref_pos[i], 1e-4 * (1 + std::abs(ref_pos[i]))) << "position " << i;
        ASSERT_NEAR(nrm[i], ref_nrm[i], 2e-3) << "normal " << i;
      }
    }
  }
}

TEST(Deformer, MatchesDoubleReference) { ExpectMatchesReference({}); }

TEST(Deformer, MatchesDoubleReferenceWithNonUniformScaleAndTwoDrivers) {
  testing::SyntheticRigOptions o;
  o.non_uniform_scale = true;
  o.drivers = 2;
  o.joints = 7;
  o.influences = 8;
  o.seed = 9;
  ExpectMatchesReference(o);
}

TEST(Deformer, MatchesDoubleReferenceWithOneInfluence) {
  testing::SyntheticRigOptions o;
  o.influences = 1;
  o.seed = 5;
  ExpectMatchesReference(o);
}

// The blocked layout stores normals as snorm16 (largest component +-32767):
// without drivers the only error left against the double reference is that
// rounding, at most about 2.6e-5 rad of direction, plus float arithmetic.
TEST(Deformer, NormalQuantisationErrorIsBounded) {
  testing::SyntheticRigOptions o;
  o.vertices = 4000;
  o.drivers = 0;
  o.non_uniform_scale = true;
  const fitter::BakedRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 3, &euler, &translations);
  for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
    if (!SimdLevelSupported(level)) continue;
    EvaluatorOptions options;
    options.simd_level = level;
    Evaluator evaluator(*deformer, options);
    std::vector<float> pos(3 * size_t(rig.vertex_count)), nrm(pos.size());
    evaluator.Run(EulerPose{euler, translations}, MeshOutput{pos, 3, nrm, 3});
    std::vector<double> ref_pos, ref_nrm;
    Reference{rig}.Evaluate(euler, translations, &ref_pos, &ref_nrm);
    double worst = 0;
    for (uint32_t v = 0; v < rig.vertex_count; ++v) {
      const Eigen::Vector3d got(nrm[3 * v], nrm[3 * v + 1], nrm[3 * v + 2]);
      const Eigen::Vector3d want(ref_nrm[3 * v], ref_nrm[3 * v + 1], ref_nrm[3 * v + 2]);
      worst = std::max(worst, std::atan2(got.cross(want).norm(), got.dot(want)));
    }
    std::printf("[ measured ] %s: largest normal direction error %.3g rad\n", SimdLevelName(level), worst);
    EXPECT_LT(worst, 4e-5) << SimdLevelName(level);
  }
}

TEST(Deformer, ThreadCountDoesNotChangeResults) {
  testing::SyntheticRigOptions o;
  o.vertices = 20000;
  const fitter::BakedRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 7, &euler, &translations);
  std::vector<std::vector<float>> results;
  for (int threads : {1, 2}) {
    Evaluator evaluator(*deformer, EvaluatorOptions{threads, 0});
    std::vector<float> pos(3 * size_t(rig.vertex_count)), nrm(pos.size());
    evaluator.Run(EulerPose{euler, translations}, MeshOutput{pos, 3, nrm, 3});
    pos.insert(pos.end(), nrm.begin(), nrm.end());
    results.push_back(pos);
  }
  EXPECT_EQ(results[0], results[1]);
}

TEST(Deformer, QuaternionPoseEqualsEulerPose) {
  const fitter::BakedRig rig = testing::MakeSyntheticRig({});
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  Evaluator evaluator(*deformer);
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 3, &euler, &translations);
  std::vector<float> rotations(4 * rig.parents.size());
  for (size_t j = 0; j < rig.parents.size(); ++j) {
    float relative[4];
    rigmath::QuatFromEulerXyz(&euler[3 * j], relative);
    rigmath::QuatMultiply(&rig.rest_rotations[4 * j], relative, &rotations[4 * j]);
  }
  std::vector<float> a(3 * size_t(rig.vertex_count)), b(a.size());
  evaluator.Run(EulerPose{euler, translations}, MeshOutput{a, 3, {}, 3});
  const QuaternionPose qpose{rotations, translations};
  ASSERT_TRUE(evaluator.Validate(qpose, MeshOutput{b, 3, {}, 3}).ok());
  evaluator.Run(qpose, MeshOutput{b, 3, {}, 3});
  for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(a[i], b[i], 1e-5);
}

TEST(Deformer, StridedOutputMatchesPacked) {
  const fitter::BakedRig rig = testing::MakeSyntheticRig({});
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  Evaluator evaluator(*deformer);
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 2, &euler, &translations);
  const size_t V = rig.vertex_count;
  std::vector<float> packed_p(3 * V), packed_n(3 * V), interleaved(8 * V);
  evaluator.Run(EulerPose{euler, {}}, MeshOutput{packed_p, 3, packed_n, 3});
  // position at [8v], normal at [8v + 4]: one interleaved vertex buffer.
  const MeshOutput strided{interleaved, 8, std::span<float>(interleaved).subspan(4), 8};
  ASSERT_TRUE(evaluator.Validate(EulerPose{euler, {}}, strided).ok());
  evaluator.Run(EulerPose{euler, {}}, strided);
  for (size_t v = 0; v < V; ++v)
    for (int c = 0; c < 3; ++c) {
      EXPECT_EQ(interleaved[8 * v + c], packed_p[3 * v + c]);
      EXPECT_EQ(interleaved[8 * v + 4 + c], packed_n[3 * v + c]);
    }
}

TEST(Deformer, ValidateRejectsBadSpans) {
  const fitter::BakedRig rig = testing::MakeSyntheticRig({});
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  Evaluator evaluator(*deformer);
  std::vector<float> euler(3 * rig.parents.size()), pos(3 * size_t(rig.vertex_count));
  std::vector<float> short_angles(2), short_out(10);
  EXPECT_FALSE(evaluator.Validate(EulerPose{short_angles, {}}, MeshOutput{pos, 3, {}, 3}).ok());
  EXPECT_FALSE(evaluator.Validate(EulerPose{euler, short_angles}, MeshOutput{pos, 3, {}, 3}).ok());
  EXPECT_FALSE(evaluator.Validate(EulerPose{euler, {}}, MeshOutput{short_out, 3, {}, 3}).ok());
  EXPECT_FALSE(evaluator.Validate(EulerPose{euler, {}}, MeshOutput{pos, 2, {}, 3}).ok());
  euler[0] = NAN;
  const Status s = evaluator.Validate(EulerPose{euler, {}}, MeshOutput{pos, 3, {}, 3});
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("NaN"), std::string::npos);
}

TEST(Deformer, CreateRejectsInvalidRig) {
  fitter::BakedRig rig = testing::MakeSyntheticRig({});
  rig.parents[1] = 3;  // child before parent
  std::unique_ptr<Deformer> deformer;
  EXPECT_FALSE(Deformer::Create(rig.view(), &deformer).ok());
  rig = testing::MakeSyntheticRig({});
  rig.weights[0] += 1;  // sum no longer 65535
  EXPECT_FALSE(Deformer::Create(rig.view(), &deformer).ok());
  rig = testing::MakeSyntheticRig({});
  ASSERT_FALSE(rig.joints8.empty());  // 5 joints: u8 indices
  rig.joints8[0] = 99;  // joint out of range
  EXPECT_FALSE(Deformer::Create(rig.view(), &deformer).ok());
}

}  // namespace
}  // namespace skinffd::runtime
