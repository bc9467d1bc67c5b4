// SPDX-License-Identifier: MIT
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <memory>
#include <random>

#include <Eigen/Dense>
#include <gtest/gtest.h>
#include <omp.h>

#include "runtime/crowd.h"
#include "runtime/deformer.h"
#include "runtime/kernel.h"  // StreamingPaysOn, the rule StreamingStoresPayOff applies
#include "runtime/lattice_ffd.h"
#include "runtime/rig_math.h"
#include "runtime_rigs.h"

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
// Bernstein basis and the Cox-de Boor B-spline, table hat functions by a
// linear scan, and a finite-difference deformation gradient for normals.
struct Reference {
  const testing::TestRig& rig;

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

  // The uniform cubic B-spline N on knots 0, 1, 2, 3, 4 by the Cox-de Boor
  // recursion (not the runtime's closed-form pieces).
  static double UniformCubicBSpline(double x) {
    double n[4];
    for (int i = 0; i < 4; ++i) n[i] = (x >= i && x < i + 1) ? 1.0 : 0.0;
    for (int degree = 1; degree <= 3; ++degree)
      for (int i = 0; i + degree < 4; ++i)
        n[i] = ((x - i) * n[i] + (i + degree + 1 - x) * n[i + 1]) / degree;
    return n[0];
  }

  // Basis function i along one axis of `divisions` at lattice coordinate s.
  static double AxisBasis(LatticeBasis basis, uint32_t divisions, uint32_t i, double s) {
    if (basis == LatticeBasis::kBernstein)
      return Binomial(divisions, i) * std::pow(s, i) * std::pow(1 - s, divisions - i);
    // l spans, l + 3 functions, B_i(s) = N(l s - i + 3); at s = 1 the last
    // span's right end (N is right-open).
    const double x = divisions * std::min(s, 1 - 1e-15) - double(i) + 3;
    return UniformCubicBSpline(x);
  }

  // Basis function f's displacement of driver d at bind-space point p.
  Eigen::Vector3d Displacement(uint32_t d, uint32_t f, const Eigen::Vector3d& p) const {
    const Lattice& lat = rig.lattices[rig.drivers[d].lattice];
    const Eigen::Vector3d stu = ToMat4(lat.frame).inverse().topRows<3>() * p.homogeneous();
    for (int c = 0; c < 3; ++c)
      if (stu[c] < -1e-6 || stu[c] > 1 + 1e-6) return Eigen::Vector3d::Zero();
    const uint32_t extra = lat.basis == LatticeBasis::kCubicBSpline ? 3 : 1;
    const uint32_t n0 = lat.divisions[0] + extra, n1 = lat.divisions[1] + extra, n2 = lat.divisions[2] + extra;
    const size_t per_basis = 3 * size_t(n0) * n1 * n2;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (uint32_t k = 0; k < n2; ++k)
      for (uint32_t j = 0; j < n1; ++j)
        for (uint32_t i = 0; i < n0; ++i) {
          const double b = AxisBasis(lat.basis, lat.divisions[0], i, std::clamp(stu[0], 0.0, 1.0)) *
                           AxisBasis(lat.basis, lat.divisions[1], j, std::clamp(stu[1], 0.0, 1.0)) *
                           AxisBasis(lat.basis, lat.divisions[2], k, std::clamp(stu[2], 0.0, 1.0));
          const float* c = &rig.coefficients[rig.drivers[d].coefficient_offset + f * per_basis +
                                             3 * (i + n0 * (j + n1 * k))];
          sum += b * Eigen::Vector3d(c[0], c[1], c[2]);
        }
    return sum;
  }

  // The activations of driver d's basis functions at `angle`: the angle
  // itself (linear), or a table's hat functions found by a linear scan.
  std::vector<double> Activations(uint32_t d, double angle) const {
    const Driver& drv = rig.drivers[d];
    if (drv.model != DriverModel::kTable) return {angle};
    const float* k = &rig.driver_keys[drv.key_offset];
    const uint32_t n = drv.key_count;
    std::vector<double> a(n, 0.0);
    if (angle <= k[0]) a[0] = 1;
    else if (angle >= k[n - 1]) a[n - 1] = 1;
    else
      for (uint32_t i = 0; i + 1 < n; ++i)
        if (angle >= k[i] && angle < k[i + 1]) {
          a[i] = (k[i + 1] - angle) / (k[i + 1] - k[i]);
          a[i + 1] = (angle - k[i]) / (k[i + 1] - k[i]);
        }
    return a;
  }

  void Evaluate(const std::vector<float>& euler, const std::vector<float>& translations, std::vector<double>* pos,
                std::vector<double>* nrm, std::vector<double>* tan = nullptr) const {
    const std::vector<Mat4> skin = SkinMatrices(euler, translations);
    const uint32_t V = rig.vertex_count, K = rig.influences;
    pos->resize(3 * size_t(V));
    nrm->resize(3 * size_t(V));
    if (tan != nullptr) tan->resize(4 * size_t(V));
    for (uint32_t v = 0; v < V; ++v) {
      const Eigen::Vector3d p(rig.rest_positions[3 * v], rig.rest_positions[3 * v + 1], rig.rest_positions[3 * v + 2]);
      Eigen::Vector3d n(rig.rest_normals[3 * v], rig.rest_normals[3 * v + 1], rig.rest_normals[3 * v + 2]);
      Eigen::Vector3d moved = p;
      Eigen::Vector3d t = Eigen::Vector3d::Zero(), t0 = Eigen::Vector3d::Zero();
      if (tan != nullptr) t0 = t = Eigen::Vector3d(rig.rest_tangents[4 * v], rig.rest_tangents[4 * v + 1],
                                                   rig.rest_tangents[4 * v + 2]);
      for (uint32_t d = 0; d < rig.drivers.size(); ++d) {
        const std::vector<double> a = Activations(d, euler[3 * rig.drivers[d].joint + rig.drivers[d].axis]);
        for (uint32_t f = 0; f < a.size(); ++f) {
          if (a[f] == 0) continue;
          moved += a[f] * Displacement(d, f, p);
          Eigen::Matrix3d grad;
          const double h = 1e-5;
          for (int c = 0; c < 3; ++c) {
            const Eigen::Vector3d e = h * Eigen::Vector3d::Unit(c);
            grad.col(c) = (Displacement(d, f, p + e) - Displacement(d, f, p - e)) / (2 * h);
          }
          n -= a[f] * grad.transpose() *
               Eigen::Vector3d(rig.rest_normals[3 * v], rig.rest_normals[3 * v + 1], rig.rest_normals[3 * v + 2]);
          t += a[f] * grad * t0;  // a surface direction maps by F = I + a G
        }
      }
      Mat4 m = Mat4::Zero();
      for (uint32_t k = 0; k < K; ++k) m += (rig.weights[v * K + k] / 65535.0) * skin[rig.joint(v * K + k)];
      const Eigen::Vector3d x = m.topRows<3>() * moved.homogeneous();
      const Eigen::Vector3d y = (m.topLeftCorner<3, 3>() * n).normalized();
      for (int c = 0; c < 3; ++c) {
        (*pos)[3 * v + c] = x[c];
        (*nrm)[3 * v + c] = y[c];
      }
      if (tan != nullptr) {
        const Eigen::Vector3d u = (m.topLeftCorner<3, 3>() * t).normalized();
        for (int c = 0; c < 3; ++c) (*tan)[4 * v + c] = u[c];
        (*tan)[4 * v + 3] = rig.rest_tangents[4 * v + 3];
      }
    }
  }
};

// Which entry of the Evaluator a reference comparison goes through.
enum class PoseEntry {
  kEuler,  // Run(EulerPose): the runtime's own FK
  // Run(SkinnedPose): skin matrices from the reference's double-precision FK
  // (elementary rotations, not the runtime's quaternions) and driver values
  // read off the Euler angles by hand, as an engine would hand them in.
  kEngine,
};

void ExpectMatchesReference(const testing::SyntheticRigOptions& options, PoseEntry entry = PoseEntry::kEuler) {
  const testing::TestRig rig = testing::MakeSyntheticRig(options);
  const Reference reference{rig};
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
      const MeshOutput out{pos, 3, nrm, 3};
      if (entry == PoseEntry::kEuler) {
        const EulerPose pose{euler, translations};
        ASSERT_TRUE(evaluator.Validate(pose, out).ok());
        ASSERT_TRUE(evaluator.Run(pose, out).ok());
      } else {
        const std::vector<Mat4> skin = reference.SkinMatrices(euler, translations);
        std::vector<Affine3f> matrices(skin.size());
        for (size_t j = 0; j < skin.size(); ++j)
          for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 4; ++c) matrices[j].m[r][c] = float(skin[j](r, c));
        std::vector<float> values;
        for (const Driver& d : rig.drivers) values.push_back(euler[3 * d.joint + d.axis]);
        const SkinnedPose pose{matrices, values};
        ASSERT_TRUE(evaluator.Validate(pose, out).ok());
        ASSERT_TRUE(evaluator.Run(pose, out).ok());
      }
      std::vector<double> ref_pos, ref_nrm;
      reference.Evaluate(euler, translations, &ref_pos, &ref_nrm);
      for (size_t i = 0; i < pos.size(); ++i) {
        ASSERT_NEAR(pos[i], ref_pos[i], 1e-4 * (1 + std::abs(ref_pos[i]))) << "position " << i;
        ASSERT_NEAR(nrm[i], ref_nrm[i], 2e-3) << "normal " << i;
      }
    }
  }
}

TEST(Deformer, MatchesDoubleReference) { ExpectMatchesReference({}); }

// Output normals are unit vectors to float precision at every kernel level:
// |n| within 2e-6 of 1, whatever the pose (by definition; no reference
// needed). A reciprocal square root estimate alone (rsqrt14: 2^-14
// relative, rsqrt: 1.5 * 2^-12) is off by about 1e-4; one Newton step
// brings it to about 1e-7.
// A crowd of instances of two rigs (one with table drivers), chunked finer
// than an instance so chunks of one instance land on different threads:
// every instance matches the double-precision reference, and is bitwise what
// Evaluator::Run gives at the same level, at 1 and 2 threads, in each of
// three frames of different poses (each frame prepares every instance anew).
TEST(Crowd, EveryInstanceMatchesTheReferenceAndTheEvaluator) {
  testing::SyntheticRigOptions with_tables;
  with_tables.vertices = 700;
  with_tables.drivers = 2;
  with_tables.table_keys = {-0.6f, -0.1f, 0.3f, 0.9f};
  testing::SyntheticRigOptions plain;
  plain.vertices = 333;
  plain.joints = 40;
  plain.drivers = 0;
  const testing::TestRig rigs[2] = {testing::MakeSyntheticRig(with_tables), testing::MakeSyntheticRig(plain)};
  std::unique_ptr<Deformer> deformers[2];
  for (int r = 0; r < 2; ++r) ASSERT_TRUE(Deformer::Create(rigs[r].view(), &deformers[r]).ok());
  const int kInstances = 9;
  std::vector<const Deformer*> instances;
  std::vector<int> rig_of;
  for (int i = 0; i < kInstances; ++i) {
    rig_of.push_back(i % 3 == 2 ? 1 : 0);
    instances.push_back(deformers[rig_of.back()].get());
  }
  constexpr int kFrames = 3;
  std::vector<std::vector<float>> euler(kFrames * kInstances), translations(kFrames * kInstances);
  std::vector<std::vector<float>> pos(kInstances), nrm(kInstances);
  std::vector<EulerPose> frame_poses[kFrames];
  std::vector<MeshOutput> outputs;
  for (int i = 0; i < kInstances; ++i) {
    for (int f = 0; f < kFrames; ++f) {
      const int k = f * kInstances + i;
      testing::MakeRandomPose(rigs[rig_of[i]], 10 + k, &euler[k], &translations[k]);
    }
    pos[i].assign(3 * size_t(rigs[rig_of[i]].vertex_count), -1.0f);
    nrm[i].assign(pos[i].size(), -1.0f);
  }
  for (int i = 0; i < kInstances; ++i) {
    for (int f = 0; f < kFrames; ++f)
      frame_poses[f].push_back({euler[f * kInstances + i], translations[f * kInstances + i]});
    outputs.push_back({pos[i], 3, nrm[i], 3});
  }
  const std::vector<EulerPose>& poses = frame_poses[0];
  for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
    if (!SimdLevelSupported(level)) continue;
    for (int threads : {1, 2}) {
      CrowdOptions options;
      options.simd_level = level;
      options.max_threads = threads;
      options.chunk_vertices = 64;
      CrowdEvaluator crowd(instances, options);
      EXPECT_EQ(crowd.vertex_count(), 6u * 700 + 3u * 333);
      for (int frame = 0; frame < kFrames; ++frame) {
        SCOPED_TRACE(std::string(SimdLevelName(level)) + ", threads " + std::to_string(threads) + ", frame " +
                     std::to_string(frame));
        const std::vector<EulerPose>& these = frame_poses[frame];
        ASSERT_TRUE(crowd.Validate(these, outputs).ok());
        ASSERT_TRUE(crowd.Run(these, outputs).ok());
        for (int i = 0; i < kInstances; ++i) {
          const size_t pose = size_t(frame) * kInstances + size_t(i);
          std::vector<double> ref_pos, ref_nrm;
          Reference{rigs[rig_of[i]]}.Evaluate(euler[pose], translations[pose], &ref_pos, &ref_nrm);
          EvaluatorOptions single;
          single.simd_level = level;
          Evaluator evaluator(*instances[i], single);
          std::vector<float> p(pos[i].size()), n(pos[i].size());
          ASSERT_TRUE(evaluator.Run(these[i], MeshOutput{p, 3, n, 3}).ok());
          for (size_t k = 0; k < p.size(); ++k) {
            ASSERT_NEAR(pos[i][k], ref_pos[k], 1e-4 * (1 + std::abs(ref_pos[k])))
                << "instance " << i << " position " << k;
            ASSERT_NEAR(nrm[i][k], ref_nrm[k], 2e-3) << "instance " << i << " normal " << k;
            ASSERT_EQ(pos[i][k], p[k]) << "instance " << i << " position " << k;
            ASSERT_EQ(nrm[i][k], n[k]) << "instance " << i << " normal " << k;
          }
        }
      }
    }
  }
  // Validation names the instance at fault.
  CrowdEvaluator crowd(instances);
  std::vector<MeshOutput> short_outputs = outputs;
  short_outputs[4].positions = short_outputs[4].positions.first(10);
  const Status s = crowd.Validate(poses, short_outputs);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("instance 4"), std::string::npos) << s.message();
  EXPECT_FALSE(crowd.Validate(std::span(poses).first(3), outputs).ok());
  // Run checks as Validate does, and a refused frame writes no instance:
  // instance 0, valid, keeps its sentinel too.
  for (std::vector<float>& p : pos) std::fill(p.begin(), p.end(), -7.0f);
  const Status ran = crowd.Run(poses, short_outputs);
  ASSERT_FALSE(ran.ok());
  EXPECT_NE(ran.message().find("instance 4"), std::string::npos) << ran.message();
  for (int i = 0; i < kInstances; ++i)
    EXPECT_EQ(std::count(pos[i].begin(), pos[i].end(), -7.0f), std::ptrdiff_t(pos[i].size())) << "instance " << i;
}

// The crowd's kAuto stores: a crowd of one shared Deformer streams once its
// outputs reach the threshold, on one thread too and past 16 MiB, where one
// large mesh on an AMD CPU keeps cached stores (so on AMD the previous rule,
// one mesh's, fails this; elsewhere both stream); below the threshold it
// caches; every instance gets the same bits either way.
TEST(Crowd, AutoStreamsASharedRigAboveTheThresholdOnOneThreadPastSixteenMiB) {
  if (!SimdLevelSupported(SimdLevel::kAvx2)) GTEST_SKIP() << "no SIMD level with streaming stores";
  testing::SyntheticRigOptions o;
  o.vertices = 4096;
  o.drivers = 0;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  constexpr int kInstances = 180;  // 180 x 4096 x 24 bytes: 16.9 MiB of positions and normals
  const size_t bytes = size_t(kInstances) * 24 * rig.vertex_count;
  ASSERT_GT(bytes, size_t(16) << 20);
  const std::vector<const Deformer*> instances(kInstances, deformer.get());
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 3, &euler, &translations);
  const std::vector<EulerPose> poses(kInstances, EulerPose{euler, translations});
  using Floats = std::vector<float, kernel::AlignedAllocator<float>>;
  std::vector<Floats> pos(kInstances, Floats(3 * size_t(rig.vertex_count))), nrm = pos;
  std::vector<MeshOutput> outputs;
  for (int i = 0; i < kInstances; ++i) outputs.push_back({pos[i], 3, nrm[i], 3});
  for (SimdLevel level : {SimdLevel::kAvx2, SimdLevel::kAvx512}) {
    if (!SimdLevelSupported(level)) continue;
    SCOPED_TRACE(SimdLevelName(level));
    CrowdOptions options;
    options.simd_level = level;
    options.max_threads = 1;
    CrowdEvaluator streamed(instances, options);
    ASSERT_TRUE(streamed.Run(poses, outputs).ok());
    EXPECT_TRUE(streamed.streamed_positions());
    const std::vector<Floats> streamed_pos = pos, streamed_nrm = nrm;
    for (int i = 0; i < kInstances; ++i) {
      std::fill(pos[i].begin(), pos[i].end(), -7.0f);
      std::fill(nrm[i].begin(), nrm[i].end(), -7.0f);
    }
    options.streaming_threshold_bytes = bytes + 1;
    CrowdEvaluator cached(instances, options);
    ASSERT_TRUE(cached.Run(poses, outputs).ok());
    EXPECT_FALSE(cached.streamed_positions());
    for (int i = 0; i < kInstances; ++i) {
      ASSERT_EQ(pos[i], streamed_pos[i]) << "instance " << i;
      ASSERT_EQ(nrm[i], streamed_nrm[i]) << "instance " << i;
    }
  }
}

// The crowd's two threads meet on every instance: one chunk a block (so an
// instance's chunks are taken by both threads) and many frames, each frame's
// poses new, each instance bitwise what its own Evaluator gives. A thread
// that ran a chunk before its instance was ready for the frame would use the
// previous frame's skin table somewhere among the frames' 2,000 chunks.
TEST(Crowd, EveryFrameIsPreparedBeforeItsChunksRun) {
  if (omp_get_num_procs() < 2) GTEST_SKIP() << "needs two processors";
  testing::SyntheticRigOptions o;
  o.vertices = 16 * 20;  // 20 blocks, 20 chunks an instance
  o.drivers = 2;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  constexpr int kInstances = 5, kFrames = 20;
  const std::vector<const Deformer*> instances(kInstances, deformer.get());
  CrowdOptions options;
  options.max_threads = 2;
  options.chunk_vertices = 16;
  CrowdEvaluator crowd(instances, options);
  std::vector<std::vector<float>> euler(kInstances), translations(kInstances), pos(kInstances), nrm(kInstances);
  std::vector<MeshOutput> outputs;
  for (int i = 0; i < kInstances; ++i) {
    pos[i].assign(3 * size_t(rig.vertex_count), 0.0f);
    nrm[i].assign(pos[i].size(), 0.0f);
    outputs.push_back({pos[i], 3, nrm[i], 3});
  }
  Evaluator single(*deformer);
  std::vector<float> p(pos[0].size()), n(pos[0].size());
  for (int frame = 0; frame < kFrames; ++frame) {
    std::vector<EulerPose> poses;
    for (int i = 0; i < kInstances; ++i) {
      testing::MakeRandomPose(rig, uint32_t(1000 + frame * kInstances + i), &euler[i], &translations[i]);
      poses.push_back({euler[i], translations[i]});
    }
    ASSERT_TRUE(crowd.Run(poses, outputs).ok());
    for (int i = 0; i < kInstances; ++i) {
      ASSERT_TRUE(single.Run(poses[i], MeshOutput{p, 3, n, 3}).ok());
      ASSERT_EQ(pos[i], p) << "frame " << frame << ", instance " << i;
      ASSERT_EQ(nrm[i], n) << "frame " << frame << ", instance " << i;
    }
  }
}

// Evaluator::Run validates before it writes (as ozz's jobs do): a pose or an
// output that Validate refuses is returned as Run's error and nothing is
// written, where an unchecked kernel would read past the pose or write past
// the output. The sentinel after the short output is the out-of-bounds
// write's witness.
TEST(Deformer, RunRefusesWhatValidateRefusesAndWritesNothing) {
  testing::SyntheticRigOptions o;
  o.vertices = 100;
  o.drivers = 1;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 3, &euler, &translations);
  Evaluator evaluator(*deformer);
  const size_t floats = 3 * size_t(rig.vertex_count);
  std::vector<float> buffer(floats + 64, -7.0f);
  auto untouched = [&] { return std::count(buffer.begin(), buffer.end(), -7.0f) == std::ptrdiff_t(buffer.size()); };
  const std::span<float> whole(buffer.data(), floats), short_output(buffer.data(), floats - 3);
  const std::vector<float> few(euler.begin(), euler.end() - 3);
  std::vector<float> nan_pose = euler;
  nan_pose[1] = std::nanf("");
  const std::vector<float> quaternions(4 * rig.parents.size(), 0.5f), not_unit(4 * rig.parents.size(), 0.9f);
  const std::vector<Affine3f> matrices(rig.parents.size() - 1);
  const std::vector<float> values(rig.drivers.size(), 0.0f);
  EXPECT_FALSE(evaluator.Run(EulerPose{euler, translations}, MeshOutput{short_output, 3, {}, 3}).ok());
  EXPECT_TRUE(untouched());
  EXPECT_FALSE(evaluator.Run(EulerPose{few, translations}, MeshOutput{whole, 3, {}, 3}).ok());
  EXPECT_TRUE(untouched());
  EXPECT_FALSE(evaluator.Run(EulerPose{nan_pose, translations}, MeshOutput{whole, 3, {}, 3}).ok());
  EXPECT_TRUE(untouched());
  EXPECT_FALSE(evaluator.Run(QuaternionPose{not_unit, translations}, MeshOutput{whole, 3, {}, 3}).ok());
  EXPECT_TRUE(untouched());
  EXPECT_FALSE(evaluator.Run(SkinnedPose{matrices, values}, MeshOutput{whole, 3, {}, 3}).ok());
  EXPECT_TRUE(untouched());
  // The valid calls write exactly the output.
  ASSERT_TRUE(evaluator.Run(QuaternionPose{quaternions, translations}, MeshOutput{whole, 3, {}, 3}).ok());
  ASSERT_TRUE(evaluator.Run(EulerPose{euler, translations}, MeshOutput{whole, 3, {}, 3}).ok());
  EXPECT_EQ(std::count(buffer.begin(), buffer.begin() + floats, -7.0f), 0);
  EXPECT_EQ(std::count(buffer.begin() + floats, buffer.end(), -7.0f), 64);
}

// Tangents (glTF TANGENT: xyz and handedness w) against the double
// reference at every level: linear and table drivers, Bernstein and B-spline
// lattices, non-uniform scale, packed (stride 4) and interleaved (stride 12,
// after position and normal) outputs, a partial last block. Requesting them
// changes no position or normal bit.
TEST(Deformer, TangentsMatchDoubleReferenceAtEveryLevel) {
  std::vector<testing::SyntheticRigOptions> cases(3);
  cases[0].drivers = 2;
  cases[1].drivers = 2;
  cases[1].table_keys = {-0.5f, 0.0f, 0.4f, 0.9f};
  cases[1].non_uniform_scale = true;
  cases[2].bspline = true;
  cases[2].divisions = {3, 2, 2};
  cases[2].vertices = 333;
  for (size_t n = 0; n < cases.size(); ++n) {
    testing::SyntheticRigOptions& o = cases[n];
    o.tangents = true;
    const testing::TestRig rig = testing::MakeSyntheticRig(o);
    std::unique_ptr<Deformer> deformer;
    ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
    ASSERT_TRUE(deformer->has_tangents());
    const Reference reference{rig};
    const size_t V = rig.vertex_count;
    for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
      if (!SimdLevelSupported(level)) continue;
      SCOPED_TRACE("case " + std::to_string(n) + ", " + SimdLevelName(level));
      EvaluatorOptions options;
      options.simd_level = level;
      Evaluator evaluator(*deformer, options);
      for (uint32_t seed = 1; seed <= 2; ++seed) {
        std::vector<float> euler, translations;
        testing::MakeRandomPose(rig, seed, &euler, &translations);
        std::vector<double> ref_pos, ref_nrm, ref_tan;
        reference.Evaluate(euler, translations, &ref_pos, &ref_nrm, &ref_tan);
        const EulerPose pose{euler, translations};
        // Packed.
        std::vector<float> pos(3 * V), nrm(3 * V), tan(4 * V, 7.0f);
        const MeshOutput packed{pos, 3, nrm, 3, tan, 4};
        ASSERT_TRUE(evaluator.Validate(pose, packed).ok());
        ASSERT_TRUE(evaluator.Run(pose, packed).ok());
        for (size_t v = 0; v < V; ++v) {
          for (int c = 0; c < 3; ++c) ASSERT_NEAR(tan[4 * v + c], ref_tan[4 * v + c], 2e-3) << "tangent " << v;
          ASSERT_EQ(tan[4 * v + 3], float(ref_tan[4 * v + 3])) << "handedness " << v;
        }
        // Without tangents: the same positions and normals, bit for bit.
        std::vector<float> pos2(3 * V), nrm2(3 * V);
        ASSERT_TRUE(evaluator.Run(pose, MeshOutput{pos2, 3, nrm2, 3}).ok());
        ASSERT_EQ(pos, pos2);
        ASSERT_EQ(nrm, nrm2);
        // Streaming stores (64-byte aligned contiguous outputs): the same bits.
        {
          EvaluatorOptions streamed = options;
          streamed.streaming_stores = StreamingStores::kAlways;
          Evaluator streaming(*deformer, streamed);
          std::vector<float, kernel::AlignedAllocator<float>> sp(3 * V), sn(3 * V), st(4 * V);
          ASSERT_TRUE(streaming.Run(pose, MeshOutput{sp, 3, sn, 3, st, 4}).ok());
          ASSERT_EQ(streaming.streamed_positions(), level != SimdLevel::kScalar);  // both SIMD levels stream
          ASSERT_EQ(std::vector<float>(st.begin(), st.end()), tan);
          ASSERT_EQ(std::vector<float>(sn.begin(), sn.end()), nrm);
          ASSERT_EQ(std::vector<float>(sp.begin(), sp.end()), pos);
        }
        // Interleaved: position at 0, normal at 3, tangent at 6..9 of 12.
        std::vector<float> vb(12 * V, 9.0f);
        const MeshOutput interleaved{std::span(vb), 12, std::span(vb).subspan(3), 12, std::span(vb).subspan(6), 12};
        ASSERT_TRUE(evaluator.Validate(pose, interleaved).ok());
        ASSERT_TRUE(evaluator.Run(pose, interleaved).ok());
        for (size_t v = 0; v < V; ++v) {
          for (int c = 0; c < 4; ++c) ASSERT_EQ(vb[12 * v + 6 + c], tan[4 * v + c]) << "interleaved " << v;
          for (int c = 0; c < 3; ++c) ASSERT_EQ(vb[12 * v + c], pos[3 * v + c]);
          for (int c = 10; c < 12; ++c) ASSERT_EQ(vb[12 * v + c], 9.0f) << "wrote past the tangent";
        }
      }
    }
  }
}

// Packed normals and tangents (snorm16 x 4, 10:10:10:2) written by every
// kernel level decode, as a GPU decodes them (max(q / 32767, -1)), to the
// level's own float output within half a quantisation step; the packing is
// checked by hand here (bit fields, w), in streams of their own (the
// kernels' whole-line stores, cached and, 64-byte aligned, streamed) and at
// interleaved strides, which must leave the bytes around each element alone.
TEST(Deformer, PackedDirectionsDecodeToTheFloatOutput) {
  testing::SyntheticRigOptions o;
  o.vertices = 333;
  o.drivers = 2;
  o.tangents = true;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  const size_t V = rig.vertex_count;
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 3, &euler, &translations);
  const EulerPose pose{euler, translations};
  auto sign_extend = [](uint32_t v, int bits) { return int32_t(v << (32 - bits)) >> (32 - bits); };
  for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
    if (!SimdLevelSupported(level)) continue;
    EvaluatorOptions options;
    options.simd_level = level;
    Evaluator evaluator(*deformer, options);
    std::vector<float> pos(3 * V), nrm(3 * V), tan(4 * V);
    ASSERT_TRUE(evaluator.Run(pose, MeshOutput{pos, 3, nrm, 3, tan, 4}).ok());
    EvaluatorOptions streaming_options = options;
    streaming_options.streaming_stores = StreamingStores::kAlways;
    Evaluator streaming(*deformer, streaming_options);
    using enum DirectionEncoding;
    using Bytes = std::vector<std::byte, kernel::AlignedAllocator<std::byte>>;
    using Floats = std::vector<float, kernel::AlignedAllocator<float>>;
    // Normals' and tangents' encodings: the same, each the other's, or one
    // of them floats (contiguous, so streamed with the packed one).
    for (auto [normal_encoding, tangent_encoding] :
         {std::pair{kSnorm16, kSnorm16}, std::pair{kSnorm10, kSnorm10}, std::pair{kSnorm16, kSnorm10},
          std::pair{kSnorm10, kSnorm16}, std::pair{kFloat, kSnorm16}, std::pair{kSnorm10, kFloat}})
    for (size_t guard : {0, 4}) {  // a stream of its own (whole-line stores), or 4 guard bytes after each
    Bytes cached_n, cached_t;  // the cached run's packed bytes, which the streamed run must repeat
    for (bool streamed : {false, true}) {
      if (streamed && guard != 0) continue;  // only a contiguous stream can be streamed
      auto name = [](DirectionEncoding e) { return e == kFloat ? "float" : e == kSnorm16 ? "snorm16" : "10:10:10:2"; };
      SCOPED_TRACE(std::string(SimdLevelName(level)) + " normals " + name(normal_encoding) + ", tangents " +
                   name(tangent_encoding) + ", stride +" + std::to_string(guard) + (streamed ? ", streamed" : ""));
      auto size_of = [](DirectionEncoding e) -> size_t { return e == kFloat ? 0 : e == kSnorm16 ? 8 : 4; };
      const size_t stride_n = size_of(normal_encoding) + guard, stride_t = size_of(tangent_encoding) + guard;
      Bytes packed_n(stride_n * V, std::byte{0xab}), packed_t(stride_t * V, std::byte{0xab});
      Floats pos2(3 * V), nrm2(normal_encoding == kFloat ? 3 * V : 0), tan2(tangent_encoding == kFloat ? 4 * V : 0);
      MeshOutput out{pos2, 3, nrm2, 3, tan2, 4};
      if (normal_encoding != kFloat) out.packed_normals = {packed_n, stride_n, normal_encoding};
      if (tangent_encoding != kFloat) out.packed_tangents = {packed_t, stride_t, tangent_encoding};
      Evaluator& run = streamed ? streaming : evaluator;
      ASSERT_TRUE(run.Validate(pose, out).ok());
      ASSERT_TRUE(run.Run(pose, out).ok());
      // The SIMD levels stream what they are asked to; the scalar one never does.
      ASSERT_EQ(run.streamed_normals(), streamed && level != SimdLevel::kScalar);
      ASSERT_EQ(run.streamed_tangents(), streamed && level != SimdLevel::kScalar);
      ASSERT_EQ(std::vector<float>(pos2.begin(), pos2.end()), pos);
      if (normal_encoding == kFloat) {
        ASSERT_EQ(std::vector<float>(nrm2.begin(), nrm2.end()), nrm);
      }
      if (tangent_encoding == kFloat) {
        ASSERT_EQ(std::vector<float>(tan2.begin(), tan2.end()), tan);
      }
      if (!streamed) {
        cached_n = packed_n, cached_t = packed_t;
      } else {
        ASSERT_TRUE(packed_n == cached_n) << "streamed normals differ from cached ones";
        ASSERT_TRUE(packed_t == cached_t) << "streamed tangents differ from cached ones";
      }
      for (size_t v = 0; v < V; ++v) {
        for (const bool is_tangent : {false, true}) {
          if ((is_tangent ? tangent_encoding : normal_encoding) == kFloat) continue;
          const size_t stride = is_tangent ? stride_t : stride_n;
          const size_t size = size_of(is_tangent ? tangent_encoding : normal_encoding);
          const double scale = size == 8 ? 32767 : 511;
          const std::byte* e = (is_tangent ? packed_t : packed_n).data() + stride * v;
          int32_t q[4];
          if (size == 8) {
            int16_t s16[4];
            std::memcpy(s16, e, 8);
            for (int c = 0; c < 4; ++c) q[c] = s16[c];
          } else {
            uint32_t u;
            std::memcpy(&u, e, 4);
            for (int c = 0; c < 3; ++c) q[c] = sign_extend(u >> (10 * c) & 0x3ffu, 10);
            q[3] = sign_extend(u >> 30, 2);
          }
          const float* want = is_tangent ? &tan[4 * v] : &nrm[3 * v];
          for (int c = 0; c < 3; ++c)
            ASSERT_LE(std::abs(std::max(q[c] / scale, -1.0) - want[c]), 0.5 / scale + 1e-6)
                << (is_tangent ? "tangent " : "normal ") << v << " component " << c;
          const int32_t w = is_tangent ? int32_t(tan[4 * v + 3]) * (size == 8 ? 32767 : 1) : 0;
          ASSERT_EQ(q[3], w) << (is_tangent ? "tangent " : "normal ") << v << " w";
          for (size_t g = size; g < stride; ++g)
            ASSERT_EQ(e[g], std::byte{0xab}) << "wrote past element " << v;
        }
      }
    }
    }
  }
  // Validation: floats and packed at once, a short buffer, a small stride.
  Evaluator evaluator(*deformer);
  std::vector<float> pos(3 * V), nrm(3 * V);
  std::vector<std::byte> bytes(8 * V);
  MeshOutput both{pos, 3, nrm, 3};
  both.packed_normals = {bytes, 8, DirectionEncoding::kSnorm16};
  EXPECT_NE(evaluator.Validate(pose, both).message().find("both"), std::string::npos);
  MeshOutput small{pos, 3};
  small.packed_normals = {std::span(bytes).first(8 * V - 1), 8, DirectionEncoding::kSnorm16};
  EXPECT_NE(evaluator.Validate(pose, small).message().find("needed"), std::string::npos);
  small.packed_normals = {bytes, 6, DirectionEncoding::kSnorm16};
  EXPECT_NE(evaluator.Validate(pose, small).message().find("stride"), std::string::npos);
}

TEST(Deformer, ValidateRejectsBadTangentOutput) {
  testing::SyntheticRigOptions o;
  o.vertices = 40;
  const testing::TestRig plain = testing::MakeSyntheticRig(o);
  o.tangents = true;
  const testing::TestRig with = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> a, b;
  ASSERT_TRUE(Deformer::Create(plain.view(), &a).ok());
  ASSERT_TRUE(Deformer::Create(with.view(), &b).ok());
  std::vector<float> euler, translations;
  testing::MakeRandomPose(plain, 1, &euler, &translations);
  std::vector<float> pos(120), nrm(120), tan(160);
  const EulerPose pose{euler, translations};
  EXPECT_NE(Evaluator(*a).Validate(pose, {pos, 3, nrm, 3, tan, 4}).message().find("rig has none"), std::string::npos);
  EXPECT_NE(Evaluator(*b).Validate(pose, {pos, 3, {}, 3, tan, 4}).message().find("without normals"), std::string::npos);
  EXPECT_NE(Evaluator(*b).Validate(pose, {pos, 3, nrm, 3, tan, 3}).message().find("stride"), std::string::npos);
  EXPECT_NE(Evaluator(*b).Validate(pose, {pos, 3, nrm, 3, std::span(tan).first(159), 4}).message().find("159"),
            std::string::npos);
  // A rig whose handedness is not +-1 is refused.
  testing::TestRig bad = with;
  bad.rest_tangents[4 * 7 + 3] = 0.5f;
  std::unique_ptr<Deformer> c;
  const Status s = Deformer::Create(bad.view(), &c);
  EXPECT_NE(s.message().find("handedness"), std::string::npos) << s.message();
}

TEST(Deformer, NormalsAreUnitAtEveryLevel) {
  testing::SyntheticRigOptions o;
  o.vertices = 1000;
  o.drivers = 2;
  o.non_uniform_scale = true;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
    if (!SimdLevelSupported(level)) continue;
    SCOPED_TRACE(SimdLevelName(level));
    EvaluatorOptions options;
    options.simd_level = level;
    Evaluator evaluator(*deformer, options);
    double worst = 0;
    for (uint32_t seed = 1; seed <= 4; ++seed) {
      std::vector<float> euler, translations;
      testing::MakeRandomPose(rig, seed, &euler, &translations);
      std::vector<float> pos(3 * size_t(rig.vertex_count)), nrm(pos.size());
      ASSERT_TRUE(evaluator.Run(EulerPose{euler, translations}, MeshOutput{pos, 3, nrm, 3}).ok());
      for (uint32_t v = 0; v < rig.vertex_count; ++v) {
        const double x = nrm[3 * v], y = nrm[3 * v + 1], z = nrm[3 * v + 2];
        worst = std::max(worst, std::abs(std::sqrt(x * x + y * y + z * z) - 1));
      }
    }
    EXPECT_LT(worst, 2e-6);
  }
}

TEST(Deformer, MatchesDoubleReferenceWithNonUniformScaleAndTwoDrivers) {
  testing::SyntheticRigOptions o;
  o.non_uniform_scale = true;
  o.drivers = 2;
  o.joints = 7;
  o.influences = 8;
  o.seed = 9;
  ExpectMatchesReference(o);
}

TEST(Deformer, MatchesDoubleReferenceWithTableDrivers) {
  testing::SyntheticRigOptions o;
  o.drivers = 2;
  o.table_keys = {-0.5f, 0.0f, 0.3f, 0.9f};
  o.seed = 4;
  ExpectMatchesReference(o);
}

// 40 table drivers over the whole mesh: 40 groups and 80 entries read per
// block.
TEST(Deformer, MatchesDoubleReferenceWithManyTableDrivers) {
  testing::SyntheticRigOptions o;
  o.vertices = 300;
  o.drivers = 40;
  o.joints = 40;
  o.table_keys = {-0.9f, -0.2f, 0.3f, 0.9f};
  o.seed = 12;
  ExpectMatchesReference(o);
}

TEST(Deformer, MatchesDoubleReferenceWithBSplineLattices) {
  testing::SyntheticRigOptions o;
  o.bspline = true;
  o.drivers = 2;
  o.seed = 6;
  ExpectMatchesReference(o);
  o.table_keys = {-0.7f, -0.1f, 0.0f, 0.6f};
  o.seed = 8;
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
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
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
    ASSERT_TRUE(evaluator.Run(EulerPose{euler, translations}, MeshOutput{pos, 3, nrm, 3}).ok());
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

// Rigs whose drivers each move only part of the mesh, as the sparse blocked
// layout stores them (runtime/kernel.h): every level against a reference
// built from the drivers' own corrective deltas (ComputeCorrectiveDeltas, not
// the Deformer's copies), p' = p + sum_f a_f dp_f, n' = n + sum_f a_f dn_f,
// skinned in double; the vertices no basis function moves must equal, bit
// for bit, the same rig's plain LBS (its drivers removed), including those
// in blocks other vertices of which are moved. Also checks the layout holds
// exactly the (block, driver) pairs with a non-zero delta, each with an
// entry for every basis function of its driver.
void ExpectLocalDriversMatchReference(const testing::TestRig& rig, std::vector<float> euler,
                                      const std::vector<float>& translations) {
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  testing::TestRig lbs_rig = rig;
  lbs_rig.lattices.clear();
  lbs_rig.drivers.clear();
  lbs_rig.driver_keys.clear();
  lbs_rig.coefficients.clear();
  std::unique_ptr<Deformer> lbs;
  ASSERT_TRUE(Deformer::Create(lbs_rig.view(), &lbs).ok());

  const Rig view = rig.view();
  const uint32_t V = rig.vertex_count, K = rig.influences;
  const size_t per_basis = 3 * size_t(V);
  std::vector<std::vector<float>> dp, dn;
  std::vector<double> activation;
  std::vector<uint32_t> driver_of;  // per basis function
  for (uint32_t d = 0; d < rig.drivers.size(); ++d) {
    const Driver& drv = rig.drivers[d];
    std::vector<float> a(DriverBasisCount(drv));
    DriverBasisActivations(drv, rig.driver_keys.data(), euler[3 * drv.joint + drv.axis], a.data());
    for (uint32_t f = 0; f < a.size(); ++f) {
      dp.emplace_back(per_basis);
      dn.emplace_back(per_basis);
      ComputeCorrectiveDeltas(view, d, f, dp.back(), dn.back());
      activation.push_back(a[f]);
      driver_of.push_back(d);
    }
  }
  const size_t F = dp.size();
  ASSERT_EQ(F, deformer->basis_count());
  auto moves = [&](size_t f, uint32_t v) {
    for (int c = 0; c < 3; ++c)
      if (dp[f][3 * v + c] != 0.0f || dn[f][3 * v + c] != 0.0f) return true;
    return false;
  };
  std::vector<bool> moved(V, false);
  size_t groups = 0, entries = 0;
  const uint32_t blocks = (V + kernel::kBlock - 1) / kernel::kBlock;
  for (uint32_t b = 0; b < blocks; ++b)
    for (uint32_t d = 0; d < rig.drivers.size(); ++d) {
      bool any = false;
      for (size_t f = 0; f < F; ++f)
        for (uint32_t v = b * kernel::kBlock; v < std::min(V, (b + 1) * kernel::kBlock); ++v)
          if (driver_of[f] == d && moves(f, v)) any = moved[v] = true;
      groups += any;
      entries += any ? DriverBasisCount(rig.drivers[d]) : 0;
    }
  EXPECT_EQ(deformer->ffd_group_count(), groups);
  EXPECT_EQ(deformer->ffd_entry_count(), entries);
  EXPECT_LT(groups, size_t(blocks) * rig.drivers.size()) << "no block without some driver: the rig is not local";
  // The rig must exercise all three cases: moved vertices, unmoved vertices
  // in blocks with entries, blocks without entries.
  uint32_t moved_count = 0, still_in_moved_block = 0, still_blocks = 0;
  for (uint32_t b = 0; b < blocks; ++b) {
    const uint32_t first = b * kernel::kBlock, last = std::min(V, first + kernel::kBlock);
    const uint32_t in_block = uint32_t(std::count(moved.begin() + first, moved.begin() + last, true));
    moved_count += in_block;
    if (in_block == 0) ++still_blocks;
    else still_in_moved_block += last - first - in_block;
  }
  ASSERT_GT(moved_count, 0u);
  ASSERT_GT(still_in_moved_block, 0u);
  ASSERT_GT(still_blocks, 0u);

  const std::vector<Mat4> skin = Reference{rig}.SkinMatrices(euler, translations);
  std::vector<double> ref_pos(3 * size_t(V)), ref_nrm(3 * size_t(V));
  for (uint32_t v = 0; v < V; ++v) {
    Eigen::Vector3d p, n;
    for (int c = 0; c < 3; ++c) {
      p[c] = rig.rest_positions[3 * v + c];
      n[c] = rig.rest_normals[3 * v + c];
      for (size_t f = 0; f < F; ++f) {
        p[c] += activation[f] * dp[f][3 * v + c];
        n[c] += activation[f] * dn[f][3 * v + c];
      }
    }
    Mat4 m = Mat4::Zero();
    for (uint32_t k = 0; k < K; ++k) m += (rig.weights[v * K + k] / 65535.0) * skin[rig.joint(v * K + k)];
    const Eigen::Vector3d x = m.topRows<3>() * p.homogeneous();
    const Eigen::Vector3d y = (m.topLeftCorner<3, 3>() * n).normalized();
    for (int c = 0; c < 3; ++c) {
      ref_pos[3 * v + c] = x[c];
      ref_nrm[3 * v + c] = y[c];
    }
  }

  for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
    if (!SimdLevelSupported(level)) continue;
    SCOPED_TRACE(SimdLevelName(level));
    EvaluatorOptions options;
    options.simd_level = level;
    Evaluator evaluator(*deformer, options), plain(*lbs, options);
    std::vector<float> pos(3 * size_t(V)), nrm(pos.size()), lbs_pos(pos.size()), lbs_nrm(pos.size());
    const EulerPose pose{euler, translations};
    ASSERT_TRUE(evaluator.Validate(pose, MeshOutput{pos, 3, nrm, 3}).ok());
    // A frame of another pose first (every angle 0.3): nothing of it may
    // leak into the next.
    const std::vector<float> previous(euler.size(), 0.3f);
    ASSERT_TRUE(evaluator.Run(EulerPose{previous, translations}, MeshOutput{pos, 3, nrm, 3}).ok());
    ASSERT_TRUE(evaluator.Run(pose, MeshOutput{pos, 3, nrm, 3}).ok());
    ASSERT_TRUE(plain.Run(pose, MeshOutput{lbs_pos, 3, lbs_nrm, 3}).ok());
    for (uint32_t v = 0; v < V; ++v)
      for (int c = 0; c < 3; ++c) {
        const size_t i = 3 * size_t(v) + c;
        ASSERT_NEAR(pos[i], ref_pos[i], 1e-4 * (1 + std::abs(ref_pos[i]))) << "position " << i;
        ASSERT_NEAR(nrm[i], ref_nrm[i], 2e-4) << "normal " << i;
        if (!moved[v]) {
          ASSERT_EQ(pos[i], lbs_pos[i]) << "unmoved vertex " << v << " position differs from LBS";
          ASSERT_EQ(nrm[i], lbs_nrm[i]) << "unmoved vertex " << v << " normal differs from LBS";
        }
      }
  }
}

TEST(Deformer, LocalLinearDriversMatchReference) {
  testing::RegionRigOptions o;
  o.cells = {3, 2, 2};
  o.cell_vertices = 5;
  o.drivers = 4;
  const testing::TestRig rig = testing::MakeRegionRig(o);
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 3, &euler, &translations);
  euler[3 * rig.drivers[2].joint + rig.drivers[2].axis] = 0.0f;  // an inactive driver
  ExpectLocalDriversMatchReference(rig, euler, translations);
}

TEST(Deformer, LocalTableDriversMatchReference) {
  testing::RegionRigOptions o;
  o.cells = {2, 2, 3};
  o.cell_vertices = 6;
  o.drivers = 5;
  o.influences = 3;
  o.table_keys = {-0.6f, 0.0f, 0.6f};  // two of three keys active per driver
  o.seed = 4;
  const testing::TestRig rig = testing::MakeRegionRig(o);
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 5, &euler, &translations);
  ExpectLocalDriversMatchReference(rig, euler, translations);
}

// Table drivers, with linear ones between them (a block's linear groups
// come first, kernel.h). Keys: 4 with the rest key (0 rad) without a
// corrective, as a fit pins it (its entries are zeros in every group, read
// when the window lands on it); 2 (the window never moves); 17 (as the
// fitter chooses). The tables' values put windows on every case: between a
// zero key and a non-zero one, exactly on a key (one key active), past the
// last key and before the first (one end key), and between two non-zero
// keys; one linear driver is at 0 (its entries skipped), and one table has
// no corrective at all (no group).
TEST(Deformer, LocalTableDriversWindowsMatchReference) {
  std::vector<float> seventeen;
  for (int k = 0; k < 17; ++k) seventeen.push_back(-0.8f + 0.1f * float(k));
  const std::vector<float> key_sets[3] = {{-0.6f, 0.0f, 0.5f, 0.9f}, {-0.5f, 0.5f}, seventeen};
  for (const std::vector<float>& keys : key_sets) {
    SCOPED_TRACE(::testing::Message() << keys.size() << " keys");
    testing::RegionRigOptions o;
    o.cells = {5, 2, 2};
    o.cell_vertices = 5;
    o.drivers = 12;
    o.table_keys = keys;
    o.mixed = true;
    o.seed = 7;
    testing::TestRig rig = testing::MakeRegionRig(o);
    for (const Driver& d : rig.drivers) {
      if (d.model != DriverModel::kTable || keys.size() != 4) continue;
      const size_t per_key = 3 * size_t(ControlPointCount(rig.lattices[d.lattice]));
      std::fill_n(rig.coefficients.begin() + d.coefficient_offset + per_key, per_key, 0.0f);  // key 1
    }
    const Driver& silent = rig.drivers[10];  // a table without corrective
    std::fill_n(rig.coefficients.begin() + silent.coefficient_offset,
                3 * size_t(ControlPointCount(rig.lattices[silent.lattice])) * keys.size(), 0.0f);
    std::vector<float> euler, translations;
    testing::MakeRandomPose(rig, 9, &euler, &translations);
    // Even drivers are tables: between keys, exactly on keys (0.5 is a key
    // of every set, 0 of two), past the last, before the first.
    const float values[12] = {-0.3f, 0.4f, 0.0f, 0.0f, 1.4f, -0.5f, -1.0f, 0.3f, 0.5f, -0.2f, 0.7f, 0.6f};
    for (size_t d = 0; d < rig.drivers.size(); ++d) {
      ASSERT_EQ(rig.drivers[d].model == DriverModel::kTable, d % 2 == 0);
      euler[3 * rig.drivers[d].joint + rig.drivers[d].axis] = values[d];
    }
    ExpectLocalDriversMatchReference(rig, euler, translations);
  }
}

// One B-spline lattice over the whole mesh, drivers' coefficients only on
// the control points of one corner: the deltas vanish outside their support.
// Vertices in random order, so most blocks mix moved and unmoved vertices.
TEST(Deformer, BSplineCornerDriversMatchReference) {
  testing::SyntheticRigOptions o;
  o.vertices = 2000;
  o.joints = 9;
  o.drivers = 3;
  o.bspline = true;
  o.divisions = {4, 4, 4};
  o.seed = 6;
  testing::TestRig rig = testing::MakeSyntheticRig(o);
  const Lattice& lattice = rig.lattices[0];
  const uint32_t nx = ControlPointsAlong(lattice, 0), ny = ControlPointsAlong(lattice, 1);
  const uint32_t P = ControlPointCount(lattice);
  for (size_t f = 0; f < rig.drivers.size(); ++f)
    for (uint32_t p = 0; p < P; ++p) {
      const uint32_t i = p % nx, j = p / nx % ny, k = p / (nx * ny);
      if (i > 1 || j > 1 || k > 1)
        for (int c = 0; c < 3; ++c) rig.coefficients[rig.drivers[f].coefficient_offset + 3 * p + c] = 0.0f;
    }
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 8, &euler, &translations);
  ExpectLocalDriversMatchReference(rig, euler, translations);
}

// A 20,000-vertex synthetic rig (above the parallel threshold) and a pose.
struct PosedRig {
  testing::TestRig rig;
  std::unique_ptr<Deformer> deformer;
  std::vector<float> euler, translations;
  PosedRig() {
    testing::SyntheticRigOptions o;
    o.vertices = 20000;
    rig = testing::MakeSyntheticRig(o);
    if (!Deformer::Create(rig.view(), &deformer).ok()) std::abort();
    testing::MakeRandomPose(rig, 7, &euler, &translations);
  }
};

TEST(Deformer, ThreadCountDoesNotChangeResults) {
  const PosedRig posed;
  const testing::TestRig& rig = posed.rig;
  const Deformer* deformer = posed.deformer.get();
  const std::vector<float>&euler = posed.euler, &translations = posed.translations;
  std::vector<std::vector<float>> results;
  for (int threads : {1, 2}) {
    Evaluator evaluator(*deformer, EvaluatorOptions{threads, 0});
    std::vector<float> pos(3 * size_t(rig.vertex_count)), nrm(pos.size());
    ASSERT_TRUE(evaluator.Run(EulerPose{euler, translations}, MeshOutput{pos, 3, nrm, 3}).ok());
    pos.insert(pos.end(), nrm.begin(), nrm.end());
    results.push_back(pos);
  }
  EXPECT_EQ(results[0], results[1]);
}

#ifdef _OPENMP
// The documented thread rule of Run: max_threads = 0 is OpenMP's default team
// outside any OpenMP region and the calling thread alone inside one, even
// where nesting is allowed (a nested team per call starts and joins OS
// threads every frame); a count nests deliberately where OpenMP allows it.
TEST(Deformer, DefaultThreadsInsideAnOpenMpRegionAreTheCallersAlone) {
  const PosedRig posed;
  const testing::TestRig& rig = posed.rig;
  const Deformer* deformer = posed.deformer.get();
  const std::vector<float>&euler = posed.euler, &translations = posed.translations;
  auto threads_of_run = [&](int max_threads) {
    Evaluator evaluator(*deformer, EvaluatorOptions{max_threads, 0});
    std::vector<float> pos(3 * size_t(rig.vertex_count));
    if (!evaluator.Run(EulerPose{euler, translations}, MeshOutput{pos, 3, {}, 3}).ok()) return -1;
    return evaluator.last_run_threads();
  };
  if (omp_get_thread_limit() < 4 || omp_get_dynamic()) GTEST_SKIP() << "OpenMP may give fewer threads than asked";
  const int saved_levels = omp_get_max_active_levels(), saved_threads = omp_get_max_threads();
  omp_set_num_threads(2);
  EXPECT_EQ(threads_of_run(0), 2);
  omp_set_max_active_levels(2);
  int inside_default = -1, inside_two = -1;
#pragma omp parallel num_threads(2)
  {
#pragma omp single
    {
      inside_default = threads_of_run(0);
      inside_two = threads_of_run(2);
    }
  }
  omp_set_max_active_levels(1);
  int inside_unnestable = -1;
#pragma omp parallel num_threads(2)
  {
#pragma omp single
    inside_unnestable = threads_of_run(2);
  }
  omp_set_max_active_levels(saved_levels);
  omp_set_num_threads(saved_threads);
  EXPECT_EQ(inside_default, 1);
  EXPECT_EQ(inside_two, 2);
  EXPECT_EQ(inside_unnestable, 1);
}
#endif

// Forward kinematics from Euler angles (its own vectorised sin/cos) against
// the double reference's elementary rotations, over angles of every size:
// small, many turns, just inside and beyond the range its argument
// reduction handles (8192 rad), where it falls back to std::sin/std::cos.
TEST(Deformer, ForwardKinematicsMatchesTheReferenceOverWideAngles) {
  testing::SyntheticRigOptions o;
  o.vertices = 20;
  o.joints = 70;  // more than one block of 64 joints
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  const Reference reference{rig};
  std::mt19937 rng(5);
  const float scales[] = {0.01f, 3.0f, 40.0f, 3000.0f, 8191.0f, 8193.0f, 1e5f};
  for (float scale : scales) {
    std::uniform_real_distribution<float> angle(-scale, scale);
    std::vector<float> euler(3 * rig.parents.size()), translations(rig.rest_translations);
    for (float& e : euler) e = angle(rng);
    std::vector<Affine3f> globals(rig.parents.size()), skin(rig.parents.size());
    ComputeSkinMatrices(rig.view().skeleton, EulerPose{euler, translations}, globals, skin);
    const std::vector<Mat4> want = reference.SkinMatrices(euler, translations);
    for (size_t j = 0; j < skin.size(); ++j)
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c)
          ASSERT_NEAR(skin[j].m[r][c], want[j](r, c), 2e-5 * (1 + std::abs(want[j](r, c))))
              << "scale " << scale << ", joint " << j << " (" << r << ", " << c << ")";
  }
}

TEST(Deformer, QuaternionPoseEqualsEulerPose) {
  const testing::TestRig rig = testing::MakeSyntheticRig({});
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
  ASSERT_TRUE(evaluator.Run(EulerPose{euler, translations}, MeshOutput{a, 3, {}, 3}).ok());
  const QuaternionPose qpose{rotations, translations};
  ASSERT_TRUE(evaluator.Validate(qpose, MeshOutput{b, 3, {}, 3}).ok());
  ASSERT_TRUE(evaluator.Run(qpose, MeshOutput{b, 3, {}, 3}).ok());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(a[i], b[i], 1e-5);
  // Quaternions as far off unit length as Validate accepts (|q|^2 = 1 +-
  // 9e-4, an engine's nlerped blend) are the rotations they stand for: the
  // same mesh as the Euler pose, where q itself would scale each limb by
  // up to 9e-4.
  std::vector<float> scaled = rotations, c(a.size());
  for (size_t j = 0; j < rig.parents.size(); ++j)
    for (int k = 0; k < 4; ++k) scaled[4 * j + k] *= std::sqrt(j % 2 ? 1.0009f : 0.9991f);
  ASSERT_TRUE(evaluator.Run(QuaternionPose{scaled, translations}, MeshOutput{c, 3, {}, 3}).ok());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(a[i], c[i], 1e-5 * (1 + std::abs(a[i])));
}

// The engine's entry (SkinnedPose) gives the double reference's mesh, at
// every kernel level, for linear drivers on a Bernstein lattice and table
// drivers on a B-spline one.
TEST(Deformer, EngineSkinMatricesAndDriverValuesMatchDoubleReference) {
  testing::SyntheticRigOptions o;
  o.drivers = 2;
  o.seed = 12;
  ExpectMatchesReference(o, PoseEntry::kEngine);
  o.bspline = true;
  o.table_keys = {-0.6f, 0.0f, 0.2f, 0.8f};
  o.seed = 11;
  ExpectMatchesReference(o, PoseEntry::kEngine);
}

// An engine's driver value past a half turn (an unwrapped animation curve)
// gives the shape of the same angle within (-pi, pi]: it had been used raw,
// 0.13 units off on a twist-arm rig for y + 2 pi.
TEST(Deformer, EngineDriverValuesAreTakenModuloAFullTurn) {
  testing::SyntheticRigOptions o;
  o.drivers = 2;
  o.table_keys = {-0.6f, 0.0f, 0.2f, 0.8f};
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  Evaluator evaluator(*deformer);
  const uint32_t J = deformer->joint_count(), V = deformer->vertex_count();
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 3, &euler, &translations);
  std::vector<Affine3f> globals(J), matrices(J);
  ComputeSkinMatrices(rig.view().skeleton, EulerPose{euler, translations}, globals, matrices);
  std::vector<float> values(rig.drivers.size());
  for (size_t d = 0; d < values.size(); ++d) values[d] = DriverValueFromEuler(rig.drivers[d], &euler[3 * rig.drivers[d].joint]);
  ASSERT_GT(std::abs(values[0]), 0.05f);
  std::vector<float> wanted(3 * size_t(V)), turned(3 * size_t(V));
  const float two_pi = 6.28318530717958647692f;
  ASSERT_TRUE(evaluator.Run(SkinnedPose{matrices, values}, MeshOutput{wanted}).ok());
  for (const float turns : {1.0f, -1.0f, 3.0f}) {
    std::vector<float> shifted = values;
    for (float& v : shifted) v += turns * two_pi;
    ASSERT_TRUE(evaluator.Validate(SkinnedPose{matrices, shifted}, MeshOutput{turned}).ok());
    ASSERT_TRUE(evaluator.Run(SkinnedPose{matrices, shifted}, MeshOutput{turned}).ok());
    double worst = 0;
    for (size_t i = 0; i < wanted.size(); ++i) worst = std::max(worst, double(std::abs(wanted[i] - turned[i])));
    EXPECT_LT(worst, 1e-4) << turns << " turns";
  }
}

// A pose's local rotations R_rest * Rz * Ry * Rx from Eigen's angle-axis
// product (not rigmath), and the relative rotations Rz * Ry * Rx.
void LocalRotationsOfEuler(const testing::TestRig& rig, const std::vector<float>& euler,
                           std::vector<float>* rotations, std::vector<float>* relatives) {
  rotations->resize(4 * rig.parents.size());
  relatives->resize(4 * rig.parents.size());
  for (size_t j = 0; j < rig.parents.size(); ++j) {
    const Eigen::Quaterniond relative = Eigen::AngleAxisd(euler[3 * j + 2], Eigen::Vector3d::UnitZ()) *
                                        Eigen::AngleAxisd(euler[3 * j + 1], Eigen::Vector3d::UnitY()) *
                                        Eigen::AngleAxisd(euler[3 * j + 0], Eigen::Vector3d::UnitX());
    const float* r = &rig.rest_rotations[4 * j];
    const Eigen::Quaterniond q = Eigen::Quaterniond(r[3], r[0], r[1], r[2]) * relative;
    const double qs[4] = {q.x(), q.y(), q.z(), q.w()}, rs[4] = {relative.x(), relative.y(), relative.z(), relative.w()};
    for (int c = 0; c < 4; ++c) (*rotations)[4 * j + c] = float(qs[c]), (*relatives)[4 * j + c] = float(rs[c]);
  }
}

// ComputeDriverValues reads the drivers' Euler coordinates back from local
// quaternions built from known angles (inside (-pi/2, pi/2), where the
// decomposition is unique).
TEST(Deformer, DriverValuesFromLocalRotationsAreTheAngles) {
  testing::SyntheticRigOptions o;
  o.drivers = 3;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::vector<float> euler, translations, rotations, relatives;
  testing::MakeRandomPose(rig, 7, &euler, &translations);
  LocalRotationsOfEuler(rig, euler, &rotations, &relatives);
  std::vector<float> values(rig.drivers.size(), -99.0f);
  ComputeDriverValues(rig.view(), rotations, values);
  for (size_t d = 0; d < rig.drivers.size(); ++d)
    EXPECT_NEAR(values[d], euler[3 * rig.drivers[d].joint + rig.drivers[d].axis], 2e-5) << "driver " << d;
}

// The batch readers stage drivers' atan2s 32 drivers at a time: each driver
// still reads its own coordinate, whatever reads the same joint before it
// (Euler axes, a swing between them, the joint again after another), across
// chunk boundaries (5 x 9 = 45 drivers), from quaternion poses
// (ComputeDriverValues) and from Euler poses (DriverValuesFromEuler, whose
// Euler drivers stage nothing).
TEST(Deformer, DriversSharingAJointEachReadTheirOwnCoordinate) {
  testing::TestRig rig = testing::MakeSyntheticRig({});
  std::vector<float> euler, translations, rotations, relatives;
  testing::MakeRandomPose(rig, 9, &euler, &translations);
  LocalRotationsOfEuler(rig, euler, &rotations, &relatives);
  auto driver = [](uint32_t joint, uint32_t axis, DriverCoordinate coordinate) {
    Driver d;
    d.joint = joint;
    d.axis = axis;
    d.coordinate = coordinate;
    return d;
  };
  const Driver pattern[] = {driver(1, 0, DriverCoordinate::kEuler),  driver(1, 2, DriverCoordinate::kEuler),
                            driver(1, 1, DriverCoordinate::kSwingA), driver(1, 1, DriverCoordinate::kEuler),
                            driver(2, 0, DriverCoordinate::kTwist),  driver(2, 2, DriverCoordinate::kEuler),
                            driver(1, 1, DriverCoordinate::kEuler),  driver(3, 1, DriverCoordinate::kEuler),
                            driver(4, 2, DriverCoordinate::kSwingB)};
  rig.drivers.clear();
  for (int copy = 0; copy < 5; ++copy) rig.drivers.insert(rig.drivers.end(), std::begin(pattern), std::end(pattern));
  std::vector<float> values(rig.drivers.size(), -99.0f), from_euler(rig.drivers.size(), -99.0f);
  ComputeDriverValues(rig.view(), rotations, values);
  DriverValuesFromEuler(rig.drivers, euler, from_euler);
  for (size_t d = 0; d < rig.drivers.size(); ++d) {
    const Driver& dr = rig.drivers[d];
    // An Euler driver reads its angle; a swing-twist one as read on its own
    // (its values: the RuntimeMath and SwingTwist tests).
    const float expect = dr.coordinate == DriverCoordinate::kEuler
                             ? euler[3 * dr.joint + dr.axis]
                             : DriverValueFromRelativeRotation(dr, &relatives[4 * dr.joint]);
    EXPECT_NEAR(values[d], expect, 2e-5) << "driver " << d << ", quaternion pose";
    EXPECT_NEAR(from_euler[d], expect, 2e-5) << "driver " << d << ", Euler pose";
  }
}

TEST(Deformer, ValidateRejectsBadEngineInput) {
  const testing::TestRig rig = testing::MakeSyntheticRig({});
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  Evaluator evaluator(*deformer);
  std::vector<Affine3f> matrices(rig.parents.size(), Affine3f{{{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}}});
  std::vector<float> values(rig.drivers.size(), 0.1f);
  std::vector<float> pos(3 * size_t(rig.vertex_count));
  const MeshOutput out{pos, 3, {}, 3};
  EXPECT_TRUE(evaluator.Validate(SkinnedPose{matrices, values}, out).ok());
  const std::vector<Affine3f> short_matrices(matrices.begin(), matrices.end() - 1);
  EXPECT_EQ(evaluator.Validate(SkinnedPose{short_matrices, values}, out).message(),
            "pose holds " + std::to_string(matrices.size() - 1) + " skin matrices, the rig has " +
                std::to_string(matrices.size()) + " joints");
  matrices[2].m[1][3] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(evaluator.Validate(SkinnedPose{matrices, values}, out).message(),
            "skin matrix of joint 2 is not finite");
  matrices[2].m[1][3] = 0;
  values.push_back(0);
  EXPECT_NE(evaluator.Validate(SkinnedPose{matrices, values}, out).message().find("driver values"),
            std::string::npos);
  values.pop_back();
  values[0] = std::numeric_limits<float>::infinity();
  EXPECT_EQ(evaluator.Validate(SkinnedPose{matrices, values}, out).message(), "value of driver 0 is not finite");
}

// An Euler or quaternion pose holding a NaN or an infinity anywhere (every
// angle, quaternion component and translation in turn, so a vectorised
// check's remainder lanes are covered) is refused; the largest finite
// float, a subnormal and -0 are not.
TEST(Deformer, ValidateRejectsANonFiniteValueAnywhereInAPose) {
  testing::SyntheticRigOptions o;
  o.joints = 7;  // 21 angles and translations, 28 quaternion components: odd remainders
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  const Evaluator evaluator(*deformer);
  std::vector<float> pos(3 * size_t(rig.vertex_count));
  const MeshOutput out{pos, 3};
  std::vector<float> euler(3 * 7, 0.25f), translations(3 * 7, 0.5f), rotations;
  for (int j = 0; j < 7; ++j) rotations.insert(rotations.end(), {0.0f, 0.0f, 0.0f, 1.0f});
  ASSERT_TRUE(evaluator.Validate(EulerPose{euler, translations}, out).ok());
  ASSERT_TRUE(evaluator.Validate(QuaternionPose{rotations, translations}, out).ok());
  const float kNaN = std::numeric_limits<float>::quiet_NaN(), kInf = std::numeric_limits<float>::infinity();
  const std::string refused = "pose holds a NaN or infinite value";
  for (const float bad : {kNaN, -kNaN, kInf, -kInf}) {
    for (float* values : {euler.data(), translations.data()})
      for (size_t i = 0; i < 21; ++i) {
        const float kept = values[i];
        values[i] = bad;
        EXPECT_EQ(evaluator.Validate(EulerPose{euler, translations}, out).message(), refused) << i;
        if (values == translations.data()) {
          EXPECT_EQ(evaluator.Validate(QuaternionPose{rotations, translations}, out).message(), refused) << i;
        }
        values[i] = kept;
      }
    for (size_t i = 0; i < rotations.size(); ++i) {
      const float kept = rotations[i];
      rotations[i] = bad;
      EXPECT_EQ(evaluator.Validate(QuaternionPose{rotations, translations}, out).message(), refused) << i;
      rotations[i] = kept;
    }
  }
  for (const float fine : {std::numeric_limits<float>::max(), -std::numeric_limits<float>::max(),
                           std::numeric_limits<float>::denorm_min(), -0.0f}) {
    for (size_t i = 0; i < 21; ++i) {
      euler[i] = translations[i] = fine;
      EXPECT_TRUE(evaluator.Validate(EulerPose{euler, translations}, out).ok()) << fine << " at " << i;
      euler[i] = 0.25f;
      translations[i] = 0.5f;
    }
  }
}

// StreamingStores::kAuto: the CPU rule by hand (AMD: not past 16 MiB with
// one thread), and the Evaluator applying the threshold: a small rig's
// outputs stream at every SIMD level once the threshold is below them, and
// not while it is above.
TEST(Deformer, AutoStreamingFollowsTheThresholdAndTheCpuRule) {
  const size_t MiB = size_t(1) << 20;
  EXPECT_TRUE(kernel::StreamingPaysOn(true, 4 * MiB, 1));
  EXPECT_FALSE(kernel::StreamingPaysOn(true, 16 * MiB, 1));
  EXPECT_FALSE(kernel::StreamingPaysOn(true, 300 * MiB, 1));
  EXPECT_TRUE(kernel::StreamingPaysOn(true, 300 * MiB, 2));
  EXPECT_TRUE(kernel::StreamingPaysOn(false, 300 * MiB, 1));
  testing::SyntheticRigOptions o;
  o.vertices = 1000;
  o.tangents = true;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 1, &euler, &translations);
  const size_t V = rig.vertex_count;
  std::vector<float, kernel::AlignedAllocator<float>> p(3 * V), n(3 * V), t(4 * V);
  const MeshOutput floats{p, 3, n, 3, t, 4};
  // Packed directions count their own bytes: 12 + 8 + 4 a vertex here.
  std::vector<std::byte, kernel::AlignedAllocator<std::byte>> packed_n(8 * V), packed_t(4 * V);
  MeshOutput packed{p, 3};
  packed.packed_normals = {packed_n, 8, DirectionEncoding::kSnorm16};
  packed.packed_tangents = {packed_t, 4, DirectionEncoding::kSnorm10};
  for (auto [out, bytes] : {std::pair{floats, V * (12 + 12 + 16)}, std::pair{packed, V * (12 + 8 + 4)}}) {
    ASSERT_TRUE(StreamingStoresPayOff(bytes, 1));  // below 16 MiB: on any CPU
    for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
      if (!SimdLevelSupported(level)) continue;
      for (size_t threshold : {bytes, bytes + 1}) {
        SCOPED_TRACE(std::string(SimdLevelName(level)) + (out.normals.empty() ? " packed" : " floats") +
                     ", threshold " + std::to_string(threshold));
        EvaluatorOptions options;
        options.simd_level = level;
        options.max_threads = 1;
        options.streaming_threshold_bytes = threshold;
        Evaluator evaluator(*deformer, options);
        ASSERT_TRUE(evaluator.Run(EulerPose{euler, translations}, out).ok());
        const bool want = threshold <= bytes && level != SimdLevel::kScalar;
        EXPECT_EQ(evaluator.streamed_positions(), want);
        EXPECT_EQ(evaluator.streamed_normals(), want);
        EXPECT_EQ(evaluator.streamed_tangents(), want);
      }
    }
  }
}

// Skin matrices finite but so large that a normal's length overflows (an
// engine's 1e20 scale) give a NaN direction at the SIMD levels: packed, it
// is 0 at every level, as the scalar kernel's zero normal is (AVX2 had
// packed it as +1 in every component).
TEST(Deformer, OverflowingDirectionsPackAsZeroAtEveryLevel) {
  testing::SyntheticRigOptions o;
  o.vertices = 40;
  o.drivers = 0;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  const size_t V = rig.vertex_count, J = deformer->joint_count();
  std::vector<Affine3f> huge(J);
  for (Affine3f& m : huge)
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) m.m[r][c] = r == c ? 1e20f : 0.0f;
  int levels = 0;
  for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
    if (!SimdLevelSupported(level)) continue;
    ++levels;
    EvaluatorOptions options;
    options.simd_level = level;
    Evaluator evaluator(*deformer, options);
    for (DirectionEncoding encoding : {DirectionEncoding::kSnorm16, DirectionEncoding::kSnorm10}) {
      const size_t size = encoding == DirectionEncoding::kSnorm16 ? 8 : 4;
      std::vector<float> pos(3 * V);
      std::vector<std::byte> packed(size * V, std::byte{0xab});
      MeshOutput out{pos, 3};
      out.packed_normals = {packed, size, encoding};
      const SkinnedPose pose{huge, {}};
      ASSERT_TRUE(evaluator.Validate(pose, out).ok());
      ASSERT_TRUE(evaluator.Run(pose, out).ok());
      for (size_t v = 0; v < V; ++v) {
        uint64_t bits = 0;
        std::memcpy(&bits, packed.data() + size * v, size);
        const uint64_t xyz = size == 8 ? (bits & 0xffffffffffffull) : (bits & 0x3fffffffull);
        ASSERT_EQ(xyz, 0u) << SimdLevelName(level) << (size == 8 ? " snorm16" : " 10:10:10:2") << " vertex " << v;
      }
    }
  }
  EXPECT_GE(levels, 1);
}

TEST(Deformer, StridedOutputMatchesPacked) {
  const testing::TestRig rig = testing::MakeSyntheticRig({});
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  Evaluator evaluator(*deformer);
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 2, &euler, &translations);
  const size_t V = rig.vertex_count;
  std::vector<float> packed_p(3 * V), packed_n(3 * V), interleaved(8 * V);
  ASSERT_TRUE(evaluator.Run(EulerPose{euler, {}}, MeshOutput{packed_p, 3, packed_n, 3}).ok());
  // position at [8v], normal at [8v + 4]: one interleaved vertex buffer.
  const MeshOutput strided{interleaved, 8, std::span<float>(interleaved).subspan(4), 8};
  ASSERT_TRUE(evaluator.Validate(EulerPose{euler, {}}, strided).ok());
  ASSERT_TRUE(evaluator.Run(EulerPose{euler, {}}, strided).ok());
  for (size_t v = 0; v < V; ++v)
    for (int c = 0; c < 3; ++c) {
      EXPECT_EQ(interleaved[8 * v + c], packed_p[3 * v + c]);
      EXPECT_EQ(interleaved[8 * v + 4 + c], packed_n[3 * v + c]);
    }
}

// ComputeBasisDeltas checks what it is given: a basis function past the
// last, arrays of another size than 3V (an empty one skips its attribute).
TEST(Deformer, BasisDeltasCheckTheirArguments) {
  const testing::TestRig rig = testing::MakeSyntheticRig({});
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  const size_t per_basis = 3 * size_t(rig.vertex_count);
  std::vector<float> dp(per_basis), dn(per_basis), short_array(per_basis - 1);
  EXPECT_TRUE(deformer->ComputeBasisDeltas(deformer->basis_count() - 1, dp, dn).ok());
  EXPECT_TRUE(deformer->ComputeBasisDeltas(0, dp).ok());
  EXPECT_NE(deformer->ComputeBasisDeltas(deformer->basis_count(), dp).message().find("basis function"),
            std::string::npos);
  EXPECT_NE(deformer->ComputeBasisDeltas(0, short_array).message().find("3V"), std::string::npos);
  EXPECT_NE(deformer->ComputeBasisDeltas(0, dp, short_array).message().find("3V"), std::string::npos);
}

// Create refuses a rig whose sparse deltas would pass DeformerOptions::
// max_delta_bytes, counted as stored (a table group's every key, zero ones
// included), and takes one that fits exactly.
TEST(Deformer, DeltaMemoryLimitIsEnforced) {
  testing::RegionRigOptions o;
  o.cells = {2, 2, 2};
  o.cell_vertices = 4;
  o.drivers = 8;
  o.table_keys = {-0.5f, 0.0f, 0.5f};
  o.mixed = true;  // linear and table drivers
  testing::TestRig rig = testing::MakeRegionRig(o);
  // Each table's key 1 without corrective: stored as zeros, so the stored
  // entries outnumber the non-zero ones.
  for (const Driver& d : rig.drivers) {
    if (d.model != DriverModel::kTable) continue;
    const size_t per_key = 3 * size_t(ControlPointCount(rig.lattices[d.lattice]));
    std::fill_n(rig.coefficients.begin() + d.coefficient_offset + per_key, per_key, 0.0f);
  }
  for (DeltaPrecision precision : {DeltaPrecision::kFloat, DeltaPrecision::kHalf}) {
    std::unique_ptr<Deformer> deformer;
    ASSERT_TRUE(Deformer::Create(rig.view(), &deformer, {precision}).ok());
    const size_t value_bytes = precision == DeltaPrecision::kHalf ? 2 : 4;
    const size_t bytes = deformer->ffd_entry_count() * 6 * kernel::kBlock * value_bytes;  // positions + normals
    ASSERT_GT(bytes, 0u);
    std::unique_ptr<Deformer> exact, over;
    EXPECT_TRUE(Deformer::Create(rig.view(), &exact, {precision, bytes}).ok());
    const Status refused = Deformer::Create(rig.view(), &over, {precision, bytes - 1});
    EXPECT_NE(refused.message().find("beyond the Deformer's limit"), std::string::npos) << refused.message();
    EXPECT_EQ(over, nullptr);
    // Refused while the deltas are computed, not after: at a limit of one
    // entry, the second non-zero entry stops it.
    const Status early = Deformer::Create(rig.view(), &over, {precision, 6 * kernel::kBlock * value_bytes});
    EXPECT_NE(early.message().find("at least 2 entries"), std::string::npos) << early.message();
  }
}

TEST(Deformer, ValidateRejectsBadSpans) {
  const testing::TestRig rig = testing::MakeSyntheticRig({});
  std::unique_ptr<Deformer> deformer;
  ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
  Evaluator evaluator(*deformer);
  std::vector<float> euler(3 * rig.parents.size()), pos(3 * size_t(rig.vertex_count));
  std::vector<float> short_angles(2), short_out(10);
  EXPECT_NE(evaluator.Validate(EulerPose{short_angles, {}}, MeshOutput{pos, 3, {}, 3}).message().find("pose angles: 2 values, expected"), std::string::npos);
  EXPECT_NE(evaluator.Validate(EulerPose{euler, short_angles}, MeshOutput{pos, 3, {}, 3}).message().find("pose translations: 2 values, expected"), std::string::npos);
  EXPECT_NE(evaluator.Validate(EulerPose{euler, {}}, MeshOutput{short_out, 3, {}, 3}).message().find("position output holds 10 floats"), std::string::npos);
  EXPECT_NE(evaluator.Validate(EulerPose{euler, {}}, MeshOutput{pos, 2, {}, 3}).message().find("position stride is below 3 floats"), std::string::npos);
  // A stride whose product with V - 1 wraps around: the wrapped size
  // (below V + 2) fits the spans, and the kernel would write past them.
  const size_t V = rig.vertex_count, wraps = SIZE_MAX / (V - 1) + 1;
  ASSERT_LT(wraps * (V - 1) + 3, pos.size());  // what the unchecked product gives
  std::vector<float> normals(3 * V), tangents(4 * V);
  std::vector<std::byte> packed(8 * V);
  for (const MeshOutput& out :
       {MeshOutput{pos, wraps, {}, 3}, MeshOutput{pos, 3, normals, wraps},
        MeshOutput{pos, 3, {}, 3, {}, 4, {packed, wraps, DirectionEncoding::kSnorm16}}}) {
    const Status wrapped = evaluator.Validate(EulerPose{euler, {}}, out);
    EXPECT_NE(wrapped.message().find("is too large for " + std::to_string(V) + " vertices"), std::string::npos)
        << wrapped.message();
  }
  euler[0] = NAN;
  const Status s = evaluator.Validate(EulerPose{euler, {}}, MeshOutput{pos, 3, {}, 3});
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("NaN"), std::string::npos);
}

TEST(Deformer, CreateRejectsInvalidRig) {
  testing::TestRig rig = testing::MakeSyntheticRig({});
  rig.parents[1] = 3;  // child before parent
  std::unique_ptr<Deformer> deformer;
  EXPECT_NE(Deformer::Create(rig.view(), &deformer).message().find("must be ordered parents first"), std::string::npos);
  rig = testing::MakeSyntheticRig({});
  rig.weights[0] += 1;  // sum no longer 65535
  EXPECT_NE(Deformer::Create(rig.view(), &deformer).message().find("weights sum to 65536/65535"), std::string::npos);
  rig = testing::MakeSyntheticRig({});
  ASSERT_FALSE(rig.joints8.empty());  // 5 joints: u8 indices
  rig.joints8[0] = 99;  // joint out of range
  EXPECT_NE(Deformer::Create(rig.view(), &deformer).message().find("names joint 99, the skeleton has 5"), std::string::npos);
}

}  // namespace
}  // namespace skinffd::runtime

namespace skinffd::runtime {
namespace {

// Driver values are read from the rotation: 50, 410 and -310 degrees are one
// rotation, so every coordinate (Euler, twist, swing) and model (linear,
// table) gives one shape; the Euler and quaternion poses of it agree too.
TEST(Deformer, ARotationPlusFullTurnsGivesTheSameShape) {
  for (bool table : {false, true}) {
    testing::SyntheticRigOptions o;
    o.drivers = 4;
    if (table) o.table_keys = {-1.0f, 0.0f, 0.5f, 1.2f};
    testing::TestRig rig = testing::MakeSyntheticRig(o);
    const DriverCoordinate coordinates[4] = {DriverCoordinate::kEuler, DriverCoordinate::kTwist,
                                             DriverCoordinate::kSwingA, DriverCoordinate::kSwingB};
    for (size_t d = 0; d < rig.drivers.size(); ++d) rig.drivers[d].coordinate = coordinates[d % 4];
    std::unique_ptr<Deformer> deformer;
    ASSERT_TRUE(Deformer::Create(rig.view(), &deformer).ok());
    Evaluator evaluator(*deformer);
    std::vector<float> euler, translations;
    testing::MakeRandomPose(rig, 5, &euler, &translations);
    const float kDegree = 3.14159265f / 180.0f;
    std::vector<std::vector<float>> shapes;
    for (float turns : {0.0f, 1.0f, -1.0f}) {
      std::vector<float> pose = euler;
      for (size_t j = 0; j < rig.parents.size(); ++j) {
        pose[3 * j] = (50.0f + 360.0f * turns) * kDegree;
        pose[3 * j + 2] += 360.0f * turns * kDegree;
      }
      shapes.emplace_back(3 * size_t(rig.vertex_count));
      ASSERT_TRUE(evaluator.Run(EulerPose{pose, translations}, MeshOutput{shapes.back(), 3, {}, 3}).ok());
    }
    double largest_correction = 0;
    for (size_t i = 0; i < shapes[0].size(); ++i) {
      EXPECT_NEAR(shapes[1][i], shapes[0][i], 2e-5) << "table " << table << " at " << i;
      EXPECT_NEAR(shapes[2][i], shapes[0][i], 2e-5) << "table " << table << " at " << i;
    }
    // The drivers are active: the corrections are not zero.
    std::vector<float> dp(3 * size_t(rig.vertex_count));
    for (uint32_t f = 0; f < deformer->basis_count(); ++f) {
      ASSERT_TRUE(deformer->ComputeBasisDeltas(f, dp).ok());
      for (float a : dp) largest_correction = std::max(largest_correction, double(std::abs(a)));
    }
    EXPECT_GT(largest_correction, 1e-3);
  }
}

}  // namespace
}  // namespace skinffd::runtime
