// SPDX-License-Identifier: MIT
#include "crowd.h"

#include <algorithm>
#include <string>

namespace skinffd::runtime {

CrowdEvaluator::CrowdEvaluator(std::span<const Deformer* const> instances, CrowdOptions options)
    : options_(options) {
  EvaluatorOptions evaluator_options;
  evaluator_options.max_threads = 1;  // the crowd's own loops are the parallel ones
  evaluator_options.simd_level = options.simd_level;
  const uint32_t chunk_blocks = std::max<uint32_t>(1, options.chunk_vertices / kernel::kBlock);
  evaluators_.reserve(instances.size());
  for (uint32_t i = 0; i < instances.size(); ++i) {
    evaluators_.push_back(std::make_unique<Evaluator>(*instances[i], evaluator_options));
    const uint32_t blocks = instances[i]->block_count_;
    for (uint32_t b = 0; b < blocks; b += chunk_blocks) chunks_.push_back({i, b, std::min(blocks, b + chunk_blocks)});
    vertex_count_ += instances[i]->vertex_count();
  }
  prepared_.resize(instances.size());
}

SimdLevel CrowdEvaluator::simd_level() const {
  return evaluators_.empty() ? BestSimdLevel() : evaluators_[0]->simd_level();
}

template <typename PoseT>
Status CrowdEvaluator::ValidateAll(std::span<const PoseT> poses, std::span<const MeshOutput> outputs) const {
  if (poses.size() != evaluators_.size() || outputs.size() != evaluators_.size())
    return Status::Error(std::to_string(poses.size()) + " poses and " + std::to_string(outputs.size()) +
                         " outputs for " + std::to_string(evaluators_.size()) + " instances");
  for (size_t i = 0; i < evaluators_.size(); ++i) {
    // The context is built only on failure: Validate runs every frame.
    Status status = evaluators_[i]->Validate(poses[i], outputs[i]);
    if (!status.ok()) return std::move(status).WithContext("instance " + std::to_string(i));
  }
  return Status::Ok();
}

template <typename PoseT>
void CrowdEvaluator::RunAll(std::span<const PoseT> poses, std::span<const MeshOutput> outputs) {
  const int64_t instances = int64_t(evaluators_.size()), chunks = int64_t(chunks_.size());
  // One streaming decision for the frame, on all instances' output bytes.
  StreamingStores stream = options_.streaming_stores;
  const int threads = Evaluator::RegionThreads(options_.max_threads);
  if (stream == StreamingStores::kAuto) {
    size_t bytes = 0;
    for (size_t i = 0; i < outputs.size(); ++i)
      bytes += Evaluator::OutputBytes(outputs[i], evaluators_[i]->deformer_.vertex_count());
    stream = bytes >= options_.streaming_threshold_bytes && StreamingStoresPayOff(bytes, threads) ? StreamingStores::kAlways
                                                                                    : StreamingStores::kNever;
  }
  auto prepare = [&](int64_t i) {
    Evaluator& e = *evaluators_[size_t(i)];
    e.Pose(poses[size_t(i)]);
    e.PrepareKernel(outputs[size_t(i)], &prepared_[size_t(i)].args, &prepared_[size_t(i)].run, &stream);
  };
  auto deform = [&](int64_t c) {
    const Chunk& chunk = chunks_[size_t(c)];
    const Prepared& p = prepared_[chunk.instance];
    p.run(p.args, chunk.block_begin, chunk.block_end);
  };
#ifdef _OPENMP
  if (threads > 1) {
    // One region, two work-shared loops; the implicit barrier between them
    // makes every instance's tables ready before any of its chunks runs.
#pragma omp parallel num_threads(threads)
    {
#pragma omp for schedule(dynamic, 8)
      for (int64_t i = 0; i < instances; ++i) prepare(i);
#pragma omp for schedule(dynamic, 1)
      for (int64_t c = 0; c < chunks; ++c) deform(c);
    }
    return;
  }
#endif
  for (int64_t i = 0; i < instances; ++i) prepare(i);
  for (int64_t c = 0; c < chunks; ++c) deform(c);
}

bool CrowdEvaluator::streamed_positions() const {
  if (prepared_.empty()) return false;
  for (const Prepared& p : prepared_)
    if (!p.args.stream_positions) return false;
  return true;
}

Status CrowdEvaluator::Validate(std::span<const EulerPose> poses, std::span<const MeshOutput> outputs) const {
  return ValidateAll(poses, outputs);
}
Status CrowdEvaluator::Validate(std::span<const QuaternionPose> poses, std::span<const MeshOutput> outputs) const {
  return ValidateAll(poses, outputs);
}
Status CrowdEvaluator::Validate(std::span<const SkinnedPose> poses, std::span<const MeshOutput> outputs) const {
  return ValidateAll(poses, outputs);
}
Status CrowdEvaluator::Run(std::span<const EulerPose> poses, std::span<const MeshOutput> outputs) {
  SKINFFD_RETURN_IF_ERROR(ValidateAll(poses, outputs));
  RunAll(poses, outputs);
  return Status::Ok();
}
Status CrowdEvaluator::Run(std::span<const QuaternionPose> poses, std::span<const MeshOutput> outputs) {
  SKINFFD_RETURN_IF_ERROR(ValidateAll(poses, outputs));
  RunAll(poses, outputs);
  return Status::Ok();
}
Status CrowdEvaluator::Run(std::span<const SkinnedPose> poses, std::span<const MeshOutput> outputs) {
  SKINFFD_RETURN_IF_ERROR(ValidateAll(poses, outputs));
  RunAll(poses, outputs);
  return Status::Ok();
}

}  // namespace skinffd::runtime
