// Deformer and Evaluator: LBS + FFD evaluation of a Rig, in the shape of an
// ozz-animation job.
//
// - Deformer: built once per Rig (O(V * control points)); immutable after, so
//   any number of Evaluators on any threads may share it. It holds what does
//   not depend on the pose: the per-vertex corrective deltas of each driver
//   (see ComputeCorrectiveDeltas), so the FFD costs 3 multiply-adds per vertex
//   and driver per frame instead of a lattice evaluation.
// - Evaluator: one per character instance; owns the joint-matrix workspace
//   (allocated at construction, never per frame). Validate() checks the spans,
//   Run() evaluates without checks, exceptions or allocation.
//
// Per vertex v, with driver angles a_d read from the pose:
//   p' = p_v + sum_d a_d * delta_p[d][v]             (FFD, bind space)
//   n' = n_v + sum_d a_d * delta_n[d][v]             (first-order FFD normal)
//   M  = sum_k w_vk * Skin[j_vk]                      (blended skin matrix)
//   position = M p',  normal = normalize(linear(M) n')
// Normals use the blended matrix's linear part, exact for rigid and
// uniformly scaled joints (the usual game approximation otherwise).
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "runtime/rig.h"
#include "runtime/skeleton_pose.h"

namespace skinffd::runtime {

// Output arrays, caller-owned. Element v is written at [stride * v + 0..2],
// stride in floats (3 for packed xyz). Normals are optional (empty span).
struct MeshOutput {
  std::span<float> positions;
  size_t position_stride = 3;
  std::span<float> normals;
  size_t normal_stride = 3;
};

class Deformer {
 public:
  // Validates the rig (ValidateRig) and precomputes the corrective deltas.
  // The rig's arrays must outlive the Deformer.
  static Status Create(const Rig& rig, std::unique_ptr<Deformer>* out);

  const Rig& rig() const { return rig_; }
  uint32_t vertex_count() const { return rig_.vertex_count; }
  uint32_t joint_count() const { return rig_.skeleton.joint_count; }
  bool has_normals() const { return !rig_.rest_normals.empty(); }

  // Per driver d: delta_positions()[d * 3V + 3v + c]; likewise normals.
  std::span<const float> delta_positions() const { return delta_positions_; }
  std::span<const float> delta_normals() const { return delta_normals_; }

 private:
  explicit Deformer(const Rig& rig) : rig_(rig) {}
  Rig rig_;
  std::vector<float> delta_positions_;
  std::vector<float> delta_normals_;
};

struct EvaluatorOptions {
  // OpenMP threads for the vertex loop (0: OpenMP's default). Below
  // `parallel_threshold` vertices the loop runs on the calling thread, where
  // thread start-up would cost more than it saves.
  int max_threads = 0;
  uint32_t parallel_threshold = 16384;
};

class Evaluator {
 public:
  explicit Evaluator(const Deformer& deformer, EvaluatorOptions options = {});

  Status Validate(const EulerPose& pose, const MeshOutput& out) const;
  Status Validate(const QuaternionPose& pose, const MeshOutput& out) const;

  // Evaluate; the pose and output must have passed Validate().
  void Run(const EulerPose& pose, const MeshOutput& out);
  void Run(const QuaternionPose& pose, const MeshOutput& out);

  // The skin matrices of the last Run (J entries).
  std::span<const Affine3f> skin_matrices() const { return skin_; }

 private:
  Status ValidateOutput(const MeshOutput& out) const;
  void Deform(const MeshOutput& out);

  const Deformer& deformer_;
  EvaluatorOptions options_;
  std::vector<Affine3f> globals_;
  std::vector<Affine3f> skin_;
  std::vector<float> driver_angles_;
};

}  // namespace skinffd::runtime
