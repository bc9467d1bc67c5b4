// SPDX-License-Identifier: MIT
// Deformer and Evaluator: LBS + FFD evaluation of a Rig, in the shape of an
// ozz-animation job.
//
// - Deformer: built once per Rig (O(V * basis functions * a vertex's box of
//   control points), 64 for a B-spline); immutable after, so
//   any number of Evaluators on any threads may share it. It holds what does
//   not depend on the pose: the per-vertex corrective deltas of each driver
//   (see ComputeCorrectiveDeltas), so the FFD costs 3 multiply-adds per
//   output attribute (position, normal, tangent), vertex and active basis
//   function per frame instead of a lattice evaluation; the
//   kernel's copy holds, per block of 16 vertices, only the drivers that
//   move one of them (runtime/kernel.h), so a driver costs nothing where it
//   is zero, and a table driver reads only its two active keys.
// - Evaluator: one per character instance; owns the joint-matrix workspace
//   (allocated at construction, never per frame). Validate() checks the pose
//   and spans; Run() checks them the same way and evaluates, without
//   exceptions or allocation (a refused frame's error message allocates).
//
// Per vertex v, with the activations a_f of the drivers' basis functions
// (runtime/rig.h: the angle itself for a linear driver; at most two hat
// functions of a table driver's keys) read from the pose:
//   p' = p_v + sum_f a_f * delta_p[f][v]             (FFD, bind space)
//   n' = n_v + sum_f a_f * delta_n[f][v]             (first-order FFD normal)
//   t' = t_v + sum_f a_f * delta_t[f][v]             (first-order FFD tangent)
//   M  = sum_k w_vk * Skin[j_vk]                      (blended skin matrix)
//   position = M p',  normal = normalize(linear(M) n'),
//   tangent = (normalize(linear(M) t'), w_v)          (handedness kept)
// Normals use the blended matrix's linear part, exact for rigid and
// uniformly scaled joints (the usual game approximation otherwise).
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "kernel_args.h"
#include "rig.h"
#include "skeleton_pose.h"

namespace skinffd::runtime {

// Instruction-set level of the vertex kernel. kAuto picks the best the CPU
// supports (__builtin_cpu_supports): AVX-512 (F, BW, DQ, VL), else AVX2+FMA,
// else the portable scalar kernel. All levels agree to float tolerance.
enum class SimdLevel : uint32_t { kAuto = 0, kScalar = 1, kAvx2 = 2, kAvx512 = 3 };

// Whether this CPU can run `level` (kAuto and kScalar: always).
bool SimdLevelSupported(SimdLevel level);
// The level kAuto resolves to on this CPU.
SimdLevel BestSimdLevel();
const char* SimdLevelName(SimdLevel level);  // "auto", "scalar", "avx2", "avx512"

// A packed encoding of a unit direction (normal or tangent), as engines'
// GPU vertex formats take them. Components are rounded to nearest.
enum class DirectionEncoding : uint32_t {
  kFloat = 0,    // floats: the MeshOutput's `normals` / `tangents` spans
  kSnorm16 = 1,  // 8 bytes: x, y, z, w as int16, c * 32767 (normals' w = 0; tangents' +-32767)
  kSnorm10 = 2,  // 4 bytes: signed 10:10:10:2, x in bits 0-9, y 10-19, z 20-29 (c * 511), w in 30-31 (0, +-1)
};

// Decoding, as Vulkan, D3D and OpenGL do for snorm: max(q / 32767, -1) or
// max(q / 511, -1); a component is within 0.5 / 32767 (0.5 / 511) of the
// float output, plus float rounding.
struct PackedOutput {
  std::span<std::byte> bytes;  // element v at [stride * v, stride * v + 8 or 4)
  size_t stride = 0;           // bytes, at least the encoding's size
  DirectionEncoding encoding = DirectionEncoding::kFloat;  // kFloat: not used
};

// Output arrays, caller-owned. Element v is written at [stride * v + 0..2],
// stride in floats (3 for packed xyz). Normals are optional (empty span).
// Tangents are optional too (they need normals): x, y, z and the handedness
// w at [stride * v + 0..3], as glTF's TANGENT (stride 4 packed).
struct MeshOutput {
  std::span<float> positions;
  size_t position_stride = 3;
  std::span<float> normals = {};
  size_t normal_stride = 3;
  std::span<float> tangents = {};
  size_t tangent_stride = 4;
  // Normals / tangents packed instead of as floats (leave the float span
  // empty): written by the vertex kernel directly, in the same pass.
  PackedOutput packed_normals = {};
  PackedOutput packed_tangents = {};

  bool wants_normals() const { return !normals.empty() || packed_normals.encoding != DirectionEncoding::kFloat; }
  bool wants_tangents() const { return !tangents.empty() || packed_tangents.encoding != DirectionEncoding::kFloat; }
};

// How the precomputed corrective deltas are stored for the vertex kernel.
enum class DeltaPrecision : uint8_t {
  kFloat,  // the rig's float deltas: the same result as the exporter and the fitter
  // IEEE binary16 with a power-of-two scale per group (positions, normals,
  // tangents): half the bytes, so a frame with many local drivers reads
  // half the memory; each delta within 2^-11 of its float (relative), so a
  // vertex's correction within 2^-11 of the sum of its deltas' magnitudes.
  kHalf,
};

struct DeformerOptions {
  DeltaPrecision deltas = DeltaPrecision::kFloat;
  // Create refuses a rig whose sparse corrective deltas, as kept, would
  // take more (a small file can ask for terabytes: a million vertices under
  // 1,024 table drivers of 64 keys), rather than run out of memory. While
  // it builds them it holds up to about three times that (their floats,
  // staged, beside the copy it keeps).
  size_t max_delta_bytes = kDefaultLoadMemoryBytes;  // 4 GiB, or all a 32-bit address space holds
};

class Deformer {
 public:
  // Validates the rig (ValidateRig) and precomputes the corrective deltas.
  // The rig's arrays must outlive the Deformer.
  static Status Create(const Rig& rig, std::unique_ptr<Deformer>* out, const DeformerOptions& options = {});

  const Rig& rig() const { return rig_; }
  DeltaPrecision delta_precision() const { return delta_precision_; }
  uint32_t vertex_count() const { return rig_.vertex_count; }
  uint32_t joint_count() const { return rig_.skeleton.joint_count; }
  bool has_normals() const { return !rig_.rest_normals.empty(); }
  bool has_tangents() const { return !rig_.rest_tangents.empty(); }

  // Basis functions over all drivers, in driver order (a linear driver has
  // one, a table driver one per key).
  uint32_t basis_count() const { return basis_count_; }
  // Basis function f's corrective deltas (f < basis_count(), over the
  // drivers' basis functions in order) into caller arrays: 3V positions
  // (element 3v + c), and 3V normals and tangents when the rig has them
  // (an empty span skips one). Computed on demand from the lattice
  // (ComputeCorrectiveDeltas), for the exporter and tests: the Deformer
  // keeps only the kernel's sparse blocks. An f out of range or an array of
  // another size is an error. Cost O(V * control points per vertex).
  Status ComputeBasisDeltas(uint32_t f, std::span<float> positions, std::span<float> normals = {},
                            std::span<float> tangents = {}) const;

  // Bytes the Evaluator's kernel reads per vertex per frame, averaged over
  // the vertices: positions, normals, joints, weights, and each block's
  // sparse FFD groups (indices, and the deltas of the entries a frame reads:
  // one of a linear driver, two of a table driver's keys, runtime/kernel.h).
  // Assumes every driver is active, and normals and tangents if the rig has
  // them; the per-frame driver windows (16 bytes per driver, cached) are not
  // counted.
  double kernel_bytes_per_vertex() const;
  // FFD groups of the blocked layout: (block, driver) pairs with a non-zero
  // delta at some vertex of the block; and their entries, one per basis
  // function of the group's driver.
  size_t ffd_group_count() const { return group_driver_.size(); }
  size_t ffd_entry_count() const { return ffd_entry_count_; }

 private:
  friend class Evaluator;
  friend class CrowdEvaluator;
  template <typename T>
  using AlignedVector = std::vector<T, kernel::AlignedAllocator<T>>;

  explicit Deformer(const Rig& rig) : rig_(rig) {}
  // The rig into the kernel's blocked layout (runtime/kernel.h): the
  // vertices, then the FFD deltas, staged per basis function and stored as
  // groups per block. Load time only.
  Status Repack(size_t max_delta_bytes);
  struct StagedDeltas;
  // Positions, snorm16 normals and tangents, joints and weights into their
  // blocks; per vertex, the factor its normal and tangent were scaled by
  // (their deltas get the same).
  void RepackVertices(std::vector<float>* normal_scales, std::vector<float>* tangent_scales);
  // Each basis function's deltas, as stored (directions scaled), in the
  // entries of the blocks it moves; refused past `max_delta_bytes`.
  Status StageDeltas(const std::vector<float>& normal_scales, const std::vector<float>& tangent_scales,
                     size_t max_delta_bytes, StagedDeltas* out) const;
  // The staged entries as the kernel reads them: groups per block, floats or
  // halves (kernel.h).
  Status StoreDeltas(const StagedDeltas& staged, size_t max_delta_bytes);

  Rig rig_;
  uint32_t basis_count_ = 0;
  // The kernel's blocked copy of the rig (see runtime/kernel.h).
  uint32_t block_count_ = 0;
  uint32_t joint_bits_ = 8;
  AlignedVector<float> block_positions_;
  AlignedVector<uint32_t> block_normals_xy_;
  AlignedVector<int16_t> block_normals_z_;
  AlignedVector<uint32_t> block_tangents_xy_;  // as the normals
  AlignedVector<int16_t> block_tangents_z_;
  std::vector<uint16_t> block_tangent_signs_;  // per block: bit i set = lane i's w is -1
  AlignedVector<uint32_t> block_joints_;
  AlignedVector<uint32_t> block_weights_;
  // Sparse FFD deltas (CSR, runtime/kernel.h): block b's groups
  // [block_group_start_[b], block_group_start_[b + 1]), each a driver and its
  // first entry, the entries' deltas in block_deltas_ (or as halves times
  // delta_scales_: positions, normals, tangents).
  std::vector<uint32_t> block_group_start_;
  std::vector<uint32_t> block_table_start_;  // per block: its first table driver's group
  std::vector<uint32_t> table_key_stride_;   // per driver: entries between a table's keys (its block count)
  std::vector<uint32_t> group_driver_;
  std::vector<uint32_t> group_entry_;
  size_t ffd_entry_count_ = 0;
  size_t ffd_read_entry_count_ = 0;  // per frame at most: 1 per linear group, 2 per table group
  DeltaPrecision delta_precision_ = DeltaPrecision::kFloat;
  AlignedVector<float> block_deltas_;           // DeltaPrecision::kFloat
  AlignedVector<uint16_t> block_deltas_half_;   // kHalf: times delta_scales_
  float delta_scales_[3] = {1, 1, 1};
};

// Non-temporal (streaming) stores bypass the cache for outputs that are not
// read back soon; they need a stream that is contiguous (float xyz at stride
// 3, float tangents at 4, packed directions at 8 or 4 bytes) and 64-byte
// aligned, and are used only where the output allows it.
enum class StreamingStores : uint32_t {
  kAuto = 0,    // when the outputs exceed `streaming_threshold_bytes`, where
                // streaming pays on this CPU (StreamingStoresPayOff)
  kAlways = 1,
  kNever = 2,
};

// Whether kAuto streams `output_bytes` of output (at or above the options'
// threshold) written by `threads` threads on this CPU: yes on Intel's (the
// Intel guest: 25-31% faster at 12M vertices); on AMD's below 16 MiB, where
// the outputs and inputs still fit a 32 MiB last-level cache, or with two
// threads or more. Past the cache one thread's streaming stores measured
// slower than cached ones on the AMD EPYC guest, and two threads' faster
// (AVX-512, K = 4, medians, `Stream/` rows and alternated binaries: 12M
// vertices, one thread, 511 against 555 M/s, two threads 1408 against 1228;
// 1M 687 against 706; 2.5M with tangents 484-496 against 508-510), and
// below 16 MiB streaming pays (100k vertices with tangents, 4 MB of output:
// 166-167 us against 175). Cost: one CPUID check, cached.
bool StreamingStoresPayOff(size_t output_bytes, int threads);

struct EvaluatorOptions {
  // OpenMP threads for the vertex loop (0: OpenMP's default). Below
  // `parallel_threshold` vertices the loop runs on the calling thread, where
  // thread start-up would cost more than it saves.
  int max_threads = 0;
  uint32_t parallel_threshold = 16384;
  // Kernel level; a level the CPU lacks falls back to the best one it has.
  SimdLevel simd_level = SimdLevel::kAuto;
  StreamingStores streaming_stores = StreamingStores::kAuto;
  // Outputs larger than the L2 cache are evicted before the caller reads
  // them; streaming them skips the read-for-ownership. Below about an L2's
  // worth the two go either way (runtime/README.md, Streaming stores, has
  // the measurements), so the default is 2 MiB.
  size_t streaming_threshold_bytes = size_t(2) << 20;
};

// A pose as an engine that runs its own forward kinematics hands it in:
// the skin matrices it would upload for GPU skinning, and the drivers' values.
struct SkinnedPose {
  // J entries, joint order of the rig: model-space joint matrix times the
  // joint's inverse bind matrix (Skeleton::inverse_bind), row-major 3x4, no
  // alignment needed (copied into the evaluator's table). The same matrices
  // ComputeSkinMatrices returns.
  std::span<const Affine3f> skin_matrices;
  // One value per driver, in Rig::drivers order: the coordinate the driver
  // reads, in radians (DriverValueFromEuler / DriverValueFromRelativeRotation
  // from the joint's local rotation, or ComputeDriverValues). Finite; an
  // Euler angle or a twist is taken modulo a full turn (WrapDriverValue).
  std::span<const float> driver_values;
};

// The driver values of a pose given as local rotations (QuaternionPose's
// `rotations`, 4J floats): what an engine calls once per frame before
// Run(SkinnedPose). `values` holds rig.drivers.size() floats. Cost O(drivers).
void ComputeDriverValues(const Rig& rig, std::span<const float> local_rotations, std::span<float> values);

// One character instance's per-frame workspace. It refers to its Deformer,
// which must outlive it. Run's vertex loop is an OpenMP region of
// options.max_threads threads above parallel_threshold vertices. 0 means
// OpenMP's default team when called outside any OpenMP region, and the
// calling thread alone inside one (a nested team would be started and joined
// every frame). An engine that calls Run from its own (non-OpenMP) job
// threads, each with its own Evaluator, sets max_threads = 1: libgomp keeps
// a team of every core per calling thread, whose workers spin after each
// region (OMP_WAIT_POLICY=passive stops that). Or it evaluates its instances
// with one CrowdEvaluator.
class Evaluator {
 public:
  explicit Evaluator(const Deformer& deformer, EvaluatorOptions options = {});

  Status Validate(const EulerPose& pose, const MeshOutput& out) const;
  Status Validate(const QuaternionPose& pose, const MeshOutput& out) const;
  Status Validate(const SkinnedPose& pose, const MeshOutput& out) const;

  // Validate(), then evaluate: a pose or output Validate() refuses is
  // returned as its error, and nothing is written (as ozz's jobs do; the
  // check costs O(joints + drivers), about 25 ns on a 3-joint rig).
  Status Run(const EulerPose& pose, const MeshOutput& out);
  Status Run(const QuaternionPose& pose, const MeshOutput& out);
  // The engine's entry: no forward kinematics, the matrices are used as given.
  Status Run(const SkinnedPose& pose, const MeshOutput& out);

  // The skin matrices of the last Run (J entries).
  std::span<const Affine3f> skin_matrices() const { return skin_; }

  // The kernel level Run uses (options.simd_level resolved on this CPU).
  SimdLevel simd_level() const { return level_; }
  // Whether the last Run used streaming stores for positions / normals /
  // tangents (float or packed).
  bool streamed_positions() const { return streamed_positions_; }
  bool streamed_normals() const { return streamed_normals_; }
  bool streamed_tangents() const { return streamed_tangents_; }
  // The threads the last Run's vertex loop ran on.
  int last_run_threads() const { return last_run_threads_; }

 private:
  Status ValidateOutput(const MeshOutput& out) const;
  // The drivers' basis activations from one value per driver.
  void SetActivations(std::span<const float> driver_values);
  void Deform(const MeshOutput& out);
  // Threads Deform runs the vertex loop on (1 below parallel_threshold).
  int DeformThreads() const;
  // Threads a parallel region opened here gets for `max_threads` (0:
  // OpenMP's default): 1 without OpenMP, inside an OpenMP region that cannot
  // nest another, and for 0 inside any OpenMP region. The Evaluator and the
  // crowd both ask it.
  static int RegionThreads(int max_threads);
  // Bytes `out` receives a frame (floats and packed directions), the
  // quantity the streaming decision weighs.
  static size_t OutputBytes(const MeshOutput& out, size_t vertex_count);
  // The per-frame skin table and the kernel's arguments for `out`, and the
  // kernel to run them with over any range of blocks (Deform runs all;
  // CrowdEvaluator splits them among threads).
  // `stream` overrides options.streaming_stores (CrowdEvaluator decides on
  // the whole crowd's outputs).
  void PrepareKernel(const MeshOutput& out, kernel::Args* args, void (**run)(const kernel::Args&, uint32_t, uint32_t),
                     const StreamingStores* stream = nullptr);
  // The pose entries' first half: skin matrices and activations, no vertex.
  void Pose(const EulerPose& pose);
  void Pose(const QuaternionPose& pose);
  void Pose(const SkinnedPose& pose);
  friend class CrowdEvaluator;

  const Deformer& deformer_;
  EvaluatorOptions options_;
  SimdLevel level_;
  bool streamed_positions_ = false;
  bool streamed_normals_ = false;
  bool streamed_tangents_ = false;
  int last_run_threads_ = 1;
  std::vector<Affine3f> globals_;
  std::vector<Affine3f> skin_;
  std::vector<float> driver_values_;  // per driver (the FK entries' workspace)
  std::vector<float> activations_;    // per basis function, drivers in order
  std::vector<kernel::DriverWindow> windows_;  // per driver: its active basis functions
  // Per frame: the pre-scaled skin table the kernel reads (runtime/kernel.h).
  bool per_vertex_kernel_ = false;  // the AVX2 kernel runs (AVX2, or AVX-512 above 64 joints)
  bool column_table_ = false;       // the kernel reads skin_columns_ (else skin_table_)
  Deformer::AlignedVector<float> skin_table_;
  Deformer::AlignedVector<float> skin_columns_;
  uint32_t skin_stride_ = 0;
};

}  // namespace skinffd::runtime
