// SPDX-License-Identifier: MIT
#include "crowd.h"

#include <algorithm>
#include <string>
#include <thread>
#if defined(__x86_64__) || defined(_M_X64) || defined(__i386__) || defined(_M_IX86)
#include <immintrin.h>
#endif

namespace skinffd::runtime {
namespace {

// A spin-wait's pause: lets the core's other work (or its SMT sibling) run
// and leaves the spin without a memory-order mis-speculation.
inline void CpuRelax() {
#if defined(__x86_64__) || defined(_M_X64) || defined(__i386__) || defined(_M_IX86)
  _mm_pause();
#elif defined(__aarch64__) && (defined(__GNUC__) || defined(__clang__))
  asm volatile("yield");
#endif
}

}  // namespace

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
    for (uint32_t b = 0, k = 0; b < blocks; b += chunk_blocks, ++k)
      chunks_.push_back({i, b, std::min(blocks, b + chunk_blocks), i + uint64_t(kPrepareLag) * k});
    vertex_count_ += instances[i]->vertex_count();
  }
  std::vector<const Deformer*> sorted(instances.begin(), instances.end());
  std::sort(sorted.begin(), sorted.end());
  shares_deformers_ = std::adjacent_find(sorted.begin(), sorted.end()) != sorted.end();
  // An instance's later chunks are handed out a few chunks after its first,
  // so the thread that takes one rarely finds the instance still being
  // prepared (RunAll).
  std::stable_sort(chunks_.begin(), chunks_.end(), [](const Chunk& a, const Chunk& b) { return a.order < b.order; });
  prepared_ = std::make_unique<Prepared[]>(instances.size());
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
  // One streaming decision for the frame, on all instances' output bytes:
  // from the threshold on, where streaming pays for one mesh of that size
  // (StreamingStoresPayOff) or the instances share a Deformer, whose rest
  // data cached stores would push out of the cache (CrowdOptions).
  StreamingStores stream = options_.streaming_stores;
  const int threads = Evaluator::RegionThreads(options_.max_threads);
  if (stream == StreamingStores::kAuto) {
    size_t bytes = 0;
    for (size_t i = 0; i < outputs.size(); ++i)
      bytes += Evaluator::OutputBytes(outputs[i], evaluators_[i]->deformer_.vertex_count());
    stream = bytes >= options_.streaming_threshold_bytes && (shares_deformers_ || StreamingStoresPayOff(bytes, threads))
                 ? StreamingStores::kAlways
                 : StreamingStores::kNever;
  }
  // An instance is prepared (forward kinematics, driver activations, skin
  // table) by the first thread to reach one of its chunks; a thread that
  // reaches another while it is being prepared waits for it (about 1 us).
  // Nothing waits on a thread that is not preparing, so no order of the
  // chunks can deadlock. With no barrier between the two kinds of work, one
  // thread's forward kinematics (arithmetic) runs beside another's vertex
  // kernel (memory): at 2 threads the separate phases left 400 us of a
  // 3.1 ms frame to a prepare loop that scaled 1.3x (runtime/README.md).
  const uint64_t preparing = 2 * ++frame_, ready = preparing + 1;
  auto deform = [&](int64_t c) {
    const Chunk& chunk = chunks_[size_t(c)];
    Prepared& p = prepared_[chunk.instance];
    uint64_t state = p.state.load(std::memory_order_acquire);
    if (state != ready) {
      if (state < preparing && p.state.compare_exchange_strong(state, preparing, std::memory_order_acquire)) {
        Evaluator& e = *evaluators_[chunk.instance];
        e.Pose(poses[chunk.instance]);
        e.PrepareKernel(outputs[chunk.instance], &p.args, &p.run, &stream);
        p.state.store(ready, std::memory_order_release);
      } else {
        // A bounded spin, then yields: if the preparing thread was
        // descheduled (more threads than free cores), the waiter gives its
        // core back instead of spinning out its time slice.
        for (uint32_t spins = 0; p.state.load(std::memory_order_acquire) != ready; ++spins) {
          if (spins < 4096) CpuRelax();
          else std::this_thread::yield();
        }
      }
    }
    p.run(p.args, chunk.block_begin, chunk.block_end);
  };
  const int64_t chunks = int64_t(chunks_.size());
#ifdef _OPENMP
  if (threads > 1) {
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1)
    for (int64_t c = 0; c < chunks; ++c) deform(c);
    return;
  }
#endif
  for (int64_t c = 0; c < chunks; ++c) deform(c);
}

bool CrowdEvaluator::streamed_positions() const {
  if (evaluators_.empty()) return false;
  for (size_t i = 0; i < evaluators_.size(); ++i)
    if (!prepared_[i].args.stream_positions) return false;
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
