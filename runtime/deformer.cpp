#include "runtime/deformer.h"

#include <cmath>
#include <string>

#include <omp.h>

#include "runtime/lattice_ffd.h"
#include "runtime/rig_math.h"

namespace skinffd::runtime {

Status Deformer::Create(const Rig& rig, std::unique_ptr<Deformer>* out) {
  SKINFFD_RETURN_IF_ERROR(ValidateRig(rig));
  std::unique_ptr<Deformer> deformer(new Deformer(rig));
  const size_t per_driver = 3 * size_t(rig.vertex_count);
  deformer->delta_positions_.resize(per_driver * rig.drivers.size());
  if (!rig.rest_normals.empty()) deformer->delta_normals_.resize(per_driver * rig.drivers.size());
  for (uint32_t d = 0; d < rig.drivers.size(); ++d) {
    std::span<float> normals;
    if (!deformer->delta_normals_.empty())
      normals = std::span<float>(deformer->delta_normals_).subspan(d * per_driver, per_driver);
    ComputeCorrectiveDeltas(rig, d, std::span<float>(deformer->delta_positions_).subspan(d * per_driver, per_driver),
                            normals);
  }
  *out = std::move(deformer);
  return Status::Ok();
}

Evaluator::Evaluator(const Deformer& deformer, EvaluatorOptions options)
    : deformer_(deformer),
      options_(options),
      globals_(deformer.joint_count()),
      skin_(deformer.joint_count()),
      driver_angles_(deformer.rig().drivers.size()) {}

Status Evaluator::ValidateOutput(const MeshOutput& out) const {
  const size_t V = deformer_.vertex_count();
  auto check = [V](const char* what, std::span<float> s, size_t stride) -> Status {
    if (stride < 3) return Status::Error(std::string(what) + " stride is below 3 floats");
    const size_t needed = stride * (V - 1) + 3;
    if (s.size() < needed)
      return Status::Error(std::string(what) + " output holds " + std::to_string(s.size()) + " floats, " +
                           std::to_string(needed) + " needed");
    return Status::Ok();
  };
  SKINFFD_RETURN_IF_ERROR(check("position", out.positions, out.position_stride));
  if (!out.normals.empty()) {
    if (!deformer_.has_normals()) return Status::Error("normals requested but the rig has none");
    SKINFFD_RETURN_IF_ERROR(check("normal", out.normals, out.normal_stride));
  }
  return Status::Ok();
}

Status Evaluator::Validate(const EulerPose& pose, const MeshOutput& out) const {
  SKINFFD_RETURN_IF_ERROR(ValidatePose(deformer_.rig().skeleton, pose));
  return ValidateOutput(out);
}

Status Evaluator::Validate(const QuaternionPose& pose, const MeshOutput& out) const {
  SKINFFD_RETURN_IF_ERROR(ValidatePose(deformer_.rig().skeleton, pose));
  return ValidateOutput(out);
}

void Evaluator::Run(const EulerPose& pose, const MeshOutput& out) {
  const Rig& rig = deformer_.rig();
  ComputeSkinMatrices(rig.skeleton, pose, globals_, skin_);
  for (size_t d = 0; d < rig.drivers.size(); ++d)
    driver_angles_[d] = pose.euler_rad[3 * rig.drivers[d].joint + rig.drivers[d].axis];
  Deform(out);
}

void Evaluator::Run(const QuaternionPose& pose, const MeshOutput& out) {
  const Rig& rig = deformer_.rig();
  ComputeSkinMatrices(rig.skeleton, pose, globals_, skin_);
  for (size_t d = 0; d < rig.drivers.size(); ++d) {
    float euler[3];
    EulerRelativeToRest(rig.skeleton, rig.drivers[d].joint, &pose.rotations[4 * rig.drivers[d].joint], euler);
    driver_angles_[d] = euler[rig.drivers[d].axis];
  }
  Deform(out);
}

void Evaluator::Deform(const MeshOutput& out) {
  const Rig& rig = deformer_.rig();
  const int64_t V = rig.vertex_count;
  const uint32_t K = rig.weights.influences;
  const size_t D = rig.drivers.size();
  const float* rest_p = rig.rest_positions.data();
  const float* rest_n = rig.rest_normals.data();
  const uint16_t* joints = rig.weights.joints.data();
  const uint16_t* weights = rig.weights.weights.data();
  const float* delta_p = deformer_.delta_positions().data();
  const float* delta_n = deformer_.delta_normals().data();
  const float* angles = driver_angles_.data();
  const Affine3f* skin = skin_.data();
  float* out_p = out.positions.data();
  float* out_n = out.normals.empty() ? nullptr : out.normals.data();
  const size_t ps = out.position_stride, ns = out.normal_stride;
  const size_t driver_stride = 3 * size_t(V);
  const bool parallel = V >= int64_t(options_.parallel_threshold);
  const int threads = options_.max_threads > 0 ? options_.max_threads : omp_get_max_threads();

#pragma omp parallel for schedule(static) if (parallel) num_threads(threads)
  for (int64_t v = 0; v < V; ++v) {
    float p[3] = {rest_p[3 * v], rest_p[3 * v + 1], rest_p[3 * v + 2]};
    for (size_t d = 0; d < D; ++d)
      for (int c = 0; c < 3; ++c) p[c] += angles[d] * delta_p[d * driver_stride + 3 * v + c];

    float m[12] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
    for (uint32_t k = 0; k < K; ++k) {
      const float w = float(weights[v * K + k]) * (1.0f / 65535.0f);
      const float* s = &skin[joints[v * K + k]].m[0][0];
      for (int i = 0; i < 12; ++i) m[i] += w * s[i];
    }
    rigmath::AffineTransformPoint(m, p, &out_p[ps * v]);

    if (out_n != nullptr) {
      float n[3] = {rest_n[3 * v], rest_n[3 * v + 1], rest_n[3 * v + 2]};
      for (size_t d = 0; d < D; ++d)
        for (int c = 0; c < 3; ++c) n[c] += angles[d] * delta_n[d * driver_stride + 3 * v + c];
      float r[3];
      rigmath::AffineTransformVector(m, n, r);
      const float len2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
      const float inv = len2 > 0 ? 1.0f / std::sqrt(len2) : 0.0f;
      for (int c = 0; c < 3; ++c) out_n[ns * v + c] = r[c] * inv;
    }
  }
}

}  // namespace skinffd::runtime
