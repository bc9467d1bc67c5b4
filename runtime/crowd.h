// SPDX-License-Identifier: MIT
// CrowdEvaluator: many character instances per frame (a crowd: hundreds of
// instances of a few rigs), evaluated as one job.
//
// Built once for a fixed list of instances, each naming the Deformer of its
// rig (shared, immutable: a rig's data is held once however many instances
// use it). Each instance gets its own Evaluator workspace at construction;
// Run() allocates nothing. One Run evaluates every instance's pose into its
// own output, in one OpenMP loop over chunks of at most `chunk_vertices`
// vertices of any instance, dynamically scheduled, so small and large
// instances spread evenly over the threads. A chunk runs the vertex kernel
// (cost O(vertices in the chunk)); the first chunk of an instance to run
// prepares it first: forward kinematics (or the engine's skin matrices),
// the driver activations, the per-frame skin table (cost O(J + drivers)).
// Each vertex is computed by the same kernel instructions as
// Evaluator::Run at the same SIMD level, so the results are the same bits,
// whatever the thread count or chunking.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "deformer.h"

namespace skinffd::runtime {

struct CrowdOptions {
  // OpenMP threads for the whole job (0: OpenMP's default; the calling
  // thread alone when called inside an OpenMP region, see Evaluator).
  int max_threads = 0;
  // The kernel level every instance uses (see EvaluatorOptions).
  SimdLevel simd_level = SimdLevel::kAuto;
  // Largest unit of vertex work handed to a thread: small enough that 2
  // threads balance over a few large instances, large enough that the
  // per-chunk overhead (one kernel call, about 0.1 us) stays under 1%.
  uint32_t chunk_vertices = 4096;
  // Streaming stores (see EvaluatorOptions), decided once per frame: kAuto
  // streams when the whole crowd's outputs reach
  // `streaming_threshold_bytes` and streaming pays for one mesh of that
  // size on this CPU at the crowd's thread count (StreamingStoresPayOff),
  // or the instances share a Deformer. One large mesh on AMD's cores with
  // one thread writes faster with cached stores past 16 MiB; a crowd of
  // shared rigs does not: cached stores push the shared rest data out of
  // the cache. On
  // the AMD EPYC guest of the README's figures, 500 instances of 5,000
  // vertices, one thread, alternated, three rounds, medians of 3: AVX-512
  // with tangents 4.96-5.10 ms a frame streamed against 5.19-5.20 cached,
  // without 3.76-3.78 against 3.90-3.93; AVX2 with tangents 9.12-9.32
  // against 9.62-10.05, without 7.55-8.00 against 7.76-7.91 (the
  // `Crowd/.../stream` and `/cached` rows). Two threads streamed already.
  StreamingStores streaming_stores = StreamingStores::kAuto;
  size_t streaming_threshold_bytes = size_t(2) << 20;
};

class CrowdEvaluator {
 public:
  // One instance per entry; a Deformer may appear any number of times and
  // must outlive the CrowdEvaluator. Cost: one Evaluator per instance
  // (O(J + basis functions) floats each).
  explicit CrowdEvaluator(std::span<const Deformer* const> instances, CrowdOptions options = {});

  uint32_t instance_count() const { return uint32_t(evaluators_.size()); }
  SimdLevel simd_level() const;
  // Vertices over all instances.
  uint64_t vertex_count() const { return vertex_count_; }
  // Whether the last Run streamed every instance's positions (one decision
  // per frame, for all instances; normals and tangents, float or packed,
  // follow it where their own buffers are contiguous and 64-byte aligned).
  bool streamed_positions() const;

  // One pose and one output per instance, in instance order; each checked as
  // Evaluator::Validate checks it. Errors name the instance.
  Status Validate(std::span<const EulerPose> poses, std::span<const MeshOutput> outputs) const;
  Status Validate(std::span<const QuaternionPose> poses, std::span<const MeshOutput> outputs) const;
  Status Validate(std::span<const SkinnedPose> poses, std::span<const MeshOutput> outputs) const;

  // Validate(), then evaluate every instance; if any instance is refused,
  // its error is returned and no instance is evaluated.
  Status Run(std::span<const EulerPose> poses, std::span<const MeshOutput> outputs);
  Status Run(std::span<const QuaternionPose> poses, std::span<const MeshOutput> outputs);
  Status Run(std::span<const SkinnedPose> poses, std::span<const MeshOutput> outputs);

 private:
  struct Chunk {
    uint32_t instance, block_begin, block_end;
    uint64_t order;  // instance + kPrepareLag * (its chunk index): the run order
  };
  // Sorted by `order`, an instance's k-th chunk runs at least kPrepareLag * k
  // chunks after its first (more when instances have several chunks), so
  // with 2 threads a thread almost never finds the instance still being
  // prepared.
  static constexpr uint32_t kPrepareLag = 2;
  // Per instance, written by the thread that prepares it in a frame, read by
  // every thread that runs one of its chunks. `state` is 2 * frame while
  // it is being prepared, 2 * frame + 1 once ready (below: an earlier
  // frame's); a cache line each, as threads prepare neighbours at once.
  struct alignas(64) Prepared {
    kernel::Args args;
    void (*run)(const kernel::Args&, uint32_t, uint32_t) = nullptr;
    std::atomic<uint64_t> state{0};
  };
  template <typename PoseT>
  Status ValidateAll(std::span<const PoseT> poses, std::span<const MeshOutput> outputs) const;
  template <typename PoseT>
  void RunAll(std::span<const PoseT> poses, std::span<const MeshOutput> outputs);

  CrowdOptions options_;
  std::vector<std::unique_ptr<Evaluator>> evaluators_;
  bool shares_deformers_ = false;  // two instances or more of one Deformer
  std::unique_ptr<Prepared[]> prepared_;
  std::vector<Chunk> chunks_;
  uint64_t vertex_count_ = 0;
  uint64_t frame_ = 0;  // Runs so far
};

}  // namespace skinffd::runtime
