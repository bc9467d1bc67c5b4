// SPDX-License-Identifier: MIT
#include "runtime/deformer.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "runtime/kernel.h"
#include "runtime/lattice_ffd.h"
#include "runtime/rig_math.h"

#if SKINFFD_X86_KERNELS
#include <cpuid.h>
#endif

namespace skinffd::runtime {

#if SKINFFD_X86_KERNELS
namespace {
// F16C (the AVX2 kernel's half-to-float convert of the FFD deltas), from
// CPUID: Clang's __builtin_cpu_supports does not know the name. Every CPU
// with AVX2 shipped so far has it.
bool HasF16c() {
  unsigned eax = 0, ebx = 0, ecx = 0, edx = 0;
  return __get_cpuid(1, &eax, &ebx, &ecx, &edx) != 0 && (ecx & bit_F16C) != 0;
}
}  // namespace
#endif

bool SimdLevelSupported(SimdLevel level) {
  switch (level) {
    case SimdLevel::kAuto:
    case SimdLevel::kScalar:
      return true;
#if SKINFFD_X86_KERNELS
    case SimdLevel::kAvx2:
      return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && HasF16c();
    case SimdLevel::kAvx512:
      return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
             __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl");
#else
    // Not built for x86-64: only the portable kernel exists.
    case SimdLevel::kAvx2:
    case SimdLevel::kAvx512:
      return false;
#endif
  }
  return false;
}

bool StreamingStoresPayOff(size_t output_bytes, int threads) {
#if SKINFFD_X86_KERNELS
  static const bool amd = __builtin_cpu_is("amd");
  return kernel::StreamingPaysOn(amd, output_bytes, threads);
#else
  (void)output_bytes, (void)threads;
  return true;  // no streaming stores are used off x86-64 (the x86 SIMD kernels only)
#endif
}

SimdLevel BestSimdLevel() {
  static const SimdLevel best = SimdLevelSupported(SimdLevel::kAvx512) ? SimdLevel::kAvx512
                                : SimdLevelSupported(SimdLevel::kAvx2) ? SimdLevel::kAvx2
                                                                       : SimdLevel::kScalar;
  return best;
}

const char* SimdLevelName(SimdLevel level) {
  switch (level) {
    case SimdLevel::kAuto: return "auto";
    case SimdLevel::kScalar: return "scalar";
    case SimdLevel::kAvx2: return "avx2";
    case SimdLevel::kAvx512: return "avx512";
  }
  return "?";
}

namespace {

SimdLevel ResolveLevel(SimdLevel requested) {
  if (requested == SimdLevel::kAuto) return BestSimdLevel();
  // Fall back to the best supported level at or below the requested one.
  for (uint32_t l = uint32_t(requested); l > uint32_t(SimdLevel::kScalar); --l)
    if (SimdLevelSupported(SimdLevel(l))) return SimdLevel(l);
  return SimdLevel::kScalar;
}

}  // namespace

Status Deformer::Create(const Rig& rig, std::unique_ptr<Deformer>* out, const DeformerOptions& options) {
  SKINFFD_RETURN_IF_ERROR(ValidateRig(rig));
  std::unique_ptr<Deformer> deformer(new Deformer(rig));
  deformer->delta_precision_ = options.deltas;
  uint32_t basis_count = 0;
  for (const Driver& d : rig.drivers) basis_count += DriverBasisCount(d);
  deformer->basis_count_ = basis_count;
  SKINFFD_RETURN_IF_ERROR(deformer->Repack(options.max_delta_bytes));
  *out = std::move(deformer);
  return Status::Ok();
}

Status Deformer::ComputeBasisDeltas(uint32_t f, std::span<float> positions, std::span<float> normals,
                                    std::span<float> tangents) const {
  const size_t per_basis = 3 * size_t(vertex_count());
  if (f >= basis_count_)
    return Status::Error("basis function " + std::to_string(f) + " of " + std::to_string(basis_count_));
  if (positions.size() != per_basis || (!normals.empty() && normals.size() != per_basis) ||
      (!tangents.empty() && tangents.size() != per_basis))
    return Status::Error("basis deltas need arrays of 3V = " + std::to_string(per_basis) + " floats (or empty)");
  uint32_t driver = 0;
  while (f >= DriverBasisCount(rig_.drivers[driver])) f -= DriverBasisCount(rig_.drivers[driver++]);
  ComputeCorrectiveDeltas(rig_, driver, f, positions, has_normals() ? normals : std::span<float>(),
                          has_tangents() ? tangents : std::span<float>());
  return Status::Ok();
}

namespace {

// snorm16, scaled so the largest component is +-32767; returns the scale,
// which the direction's FFD deltas get too, so the direction of
// x + sum a_d dx_d is kept.
float QuantiseDirection(const float* x, uint32_t* xy, int16_t* z) {
  const float largest = std::max({std::abs(x[0]), std::abs(x[1]), std::abs(x[2])});
  const float scale = largest > 0.0f ? 32767.0f / largest : 32767.0f;
  int16_t q[3];
  for (int c = 0; c < 3; ++c) q[c] = int16_t(std::clamp(std::lround(x[c] * scale), -32767L, 32767L));
  *xy = uint32_t(uint16_t(q[0])) | uint32_t(uint16_t(q[1])) << 16;
  *z = q[2];
  return scale;
}

}  // namespace

// Every basis function's deltas cut into the entries of the blocks it moves
// (StageDeltas): what StoreDeltas stores follows from these.
struct Deformer::StagedDeltas {
  size_t entry_values = 0;  // rows (positions, normals, tangents x 3) x kBlock
  std::vector<float> values;  // entry_values per staged entry
  std::vector<std::vector<std::pair<uint32_t, size_t>>> moved;  // per basis: (block, staged entry), blocks ascending
  float largest[3] = {0, 0, 0};  // magnitude, as stored: positions, normals, tangents
};

Status Deformer::Repack(size_t max_delta_bytes) {
  std::vector<float> normal_scales, tangent_scales;
  RepackVertices(&normal_scales, &tangent_scales);
  StagedDeltas staged;
  SKINFFD_RETURN_IF_ERROR(StageDeltas(normal_scales, tangent_scales, max_delta_bytes, &staged));
  return StoreDeltas(staged, max_delta_bytes);
}

void Deformer::RepackVertices(std::vector<float>* normal_scales, std::vector<float>* tangent_scales) {
  using kernel::kBlock;
  const uint32_t V = rig_.vertex_count, K = rig_.weights.influences;
  const bool normals = has_normals(), tangents = has_tangents();
  block_count_ = (V + kBlock - 1) / kBlock;
  joint_bits_ = joint_count() <= 256 ? 8 : 16;
  const uint32_t per_row = 32 / joint_bits_;
  const uint32_t joint_rows = (K + per_row - 1) / per_row, weight_rows = (K + 1) / 2;
  const size_t padded = size_t(block_count_) * kBlock;
  block_positions_.assign(3 * padded, 0.0f);
  if (normals) {
    block_normals_xy_.assign(padded, 0u);
    block_normals_z_.assign(padded, 0);
  }
  if (tangents) {
    block_tangents_xy_.assign(padded, 0u);
    block_tangents_z_.assign(padded, 0);
    block_tangent_signs_.assign(block_count_, 0);
  }
  block_joints_.assign(joint_rows * padded, 0u);
  block_weights_.assign(weight_rows * padded, 0u);
  normal_scales->assign(normals ? V : 0, 0.0f);
  tangent_scales->assign(tangents ? V : 0, 0.0f);
  for (uint32_t v = 0; v < V; ++v) {
    const size_t b = v / kBlock, i = v % kBlock;
    // -0.0 stored as +0.0: a lane's result then does not depend on which
    // other lanes' groups its block holds (-0 + a * 0 would be +0), so a
    // vertex order (vertex_order.h) changes no vertex's bits.
    for (int c = 0; c < 3; ++c)
      block_positions_[(3 * b + c) * kBlock + i] = rig_.rest_positions[3 * size_t(v) + c] + 0.0f;
    if (normals)
      (*normal_scales)[v] = QuantiseDirection(&rig_.rest_normals[3 * size_t(v)], &block_normals_xy_[b * kBlock + i],
                                              &block_normals_z_[b * kBlock + i]);
    if (tangents) {
      (*tangent_scales)[v] = QuantiseDirection(&rig_.rest_tangents[4 * size_t(v)],
                                               &block_tangents_xy_[b * kBlock + i], &block_tangents_z_[b * kBlock + i]);
      if (rig_.rest_tangents[4 * size_t(v) + 3] < 0) block_tangent_signs_[b] |= uint16_t(1u << i);
    }
    for (uint32_t k = 0; k < K; ++k) {
      const size_t joint_slot = (b * joint_rows + k / per_row) * kBlock + i;
      block_joints_[joint_slot] |= JointIndex(rig_.weights, size_t(v) * K + k) << (joint_bits_ * (k % per_row));
      const size_t weight_slot = (b * weight_rows + k / 2) * kBlock + i;
      block_weights_[weight_slot] |= uint32_t(rig_.weights.weights[size_t(v) * K + k]) << (16 * (k % 2));
    }
  }
}

namespace {

Status DeltasTooLarge(size_t entries, size_t entry_values, size_t max_delta_bytes) {
  return Status::Error("the rig's corrective deltas need at least " + std::to_string(entries) + " entries of " +
                       std::to_string(entry_values) + " floats, beyond the Deformer's limit of " +
                       (max_delta_bytes >= (size_t(1) << 20) ? std::to_string(max_delta_bytes >> 20) + " MiB"
                                                             : std::to_string(max_delta_bytes) + " bytes") +
                       " (DeformerOptions::max_delta_bytes)");
}

}  // namespace

Status Deformer::StageDeltas(const std::vector<float>& normal_scales, const std::vector<float>& tangent_scales,
                             size_t max_delta_bytes, StagedDeltas* out) const {
  using kernel::kBlock;
  const uint32_t V = rig_.vertex_count;
  const bool normals = has_normals(), tangents = has_tangents();
  const size_t rows = 3 + (normals ? 3 : 0) + (tangents ? 3 : 0), entry_values = rows * kBlock;
  const size_t value_bytes = delta_precision_ == DeltaPrecision::kHalf ? sizeof(uint16_t) : sizeof(float);
  out->entry_values = entry_values;
  out->moved.assign(basis_count_, {});
  std::vector<float>& staged = out->values;
  float* largest = out->largest;
  // Each basis function's deltas, one at a time (3V floats, not kept), cut
  // into the entries of the blocks it moves: memory O(non-zero entries).
  std::vector<float> dp(3 * size_t(V)), dn(normals ? 3 * size_t(V) : 0), dt(tangents ? 3 * size_t(V) : 0);
  for (size_t f = 0; f < basis_count_; ++f) {
    SKINFFD_RETURN_IF_ERROR(ComputeBasisDeltas(uint32_t(f), dp, dn, dt));
    // The bounds ValidateRig enforces keep these finite; a rig that still
    // overflows is refused here rather than evaluated to NaN every frame.
    for (const std::vector<float>* deltas : {&dp, &dn, &dt})
      for (float x : *deltas)
        if (!std::isfinite(x)) return Status::Error("rig's corrections are not finite in float arithmetic");
    for (uint32_t b = 0; b < block_count_; ++b) {
      const uint32_t first = b * kBlock, count = std::min(kBlock, V - first);
      const size_t at = staged.size();
      staged.resize(at + entry_values, 0.0f);
      float* entry = staged.data() + at;
      bool nonzero = false;
      for (uint32_t i = 0; i < count; ++i) {
        const size_t v = first + i;
        for (int c = 0; c < 3; ++c) {
          const float values[3] = {dp[3 * v + c], normals ? normal_scales[v] * dn[3 * v + c] : 0.0f,
                                   tangents ? tangent_scales[v] * dt[3 * v + c] : 0.0f};
          for (int g = 0; g < 3; ++g) {
            if (g * 3 + 3 > int(rows)) break;
            entry[(3 * g + c) * kBlock + i] = values[g];
            nonzero |= values[g] != 0.0f;
            largest[g] = std::max(largest[g], std::fabs(values[g]));
          }
        }
      }
      if (nonzero) out->moved[f].push_back({b, at / entry_values});
      else staged.resize(at);
      // (as stored: floats or halves; staged entries are a subset of those stored)
      if (staged.size() * value_bytes > max_delta_bytes)
        return DeltasTooLarge(staged.size() / entry_values, entry_values, max_delta_bytes);
    }
  }
  return Status::Ok();
}

Status Deformer::StoreDeltas(const StagedDeltas& staged, size_t max_delta_bytes) {
  // FFD deltas, sparse: per block a group for each driver with a non-zero
  // (as stored: normal deltas scaled) delta at one of its vertices, so a
  // driver costs nothing per frame in the blocks it does not move. A table
  // group has an entry for every key, zero ones included, so the frame's
  // window indexes it (kernel.h). Groups are appended block by block, the
  // linear drivers' first, then the tables', drivers ascending in each.
  // As halves (kernel.h), each group's largest magnitude, as stored, sets
  // its power-of-two scale.
  using kernel::kBlock;
  const bool half = delta_precision_ == DeltaPrecision::kHalf;
  const size_t entry_values = staged.entry_values, D = basis_count_;
  const size_t value_bytes = half ? sizeof(uint16_t) : sizeof(float);
  for (int g = 0; g < 3; ++g) {
    int e = 0;
    if (staged.largest[g] > 0) std::frexp(staged.largest[g], &e);  // largest in [2^(e-1), 2^e)
    delta_scales_[g] = std::ldexp(1.0f, e - 15);                     // largest / scale in [2^14, 2^15)
  }
  block_group_start_.assign(size_t(block_count_) + 1, 0u);
  block_table_start_.assign(block_count_, 0u);
  group_driver_.clear();
  group_entry_.clear();
  block_deltas_.clear();
  block_deltas_half_.clear();
  ffd_entry_count_ = ffd_read_entry_count_ = 0;
  std::vector<size_t> first_basis(rig_.drivers.size(), 0);
  for (size_t d = 1; d < rig_.drivers.size(); ++d)
    first_basis[d] = first_basis[d - 1] + DriverBasisCount(rig_.drivers[d - 1]);
  // Basis f's staged entry at block b, or null (zero there). Each basis is
  // asked with b ascending within a pass; `next` starts each pass at 0.
  std::vector<size_t> next(D, 0);
  auto staged_at = [&](size_t f, uint32_t b) -> const float* {
    const auto& list = staged.moved[f];
    size_t& i = next[f];
    while (i < list.size() && list[i].first < b) ++i;
    return i < list.size() && list[i].first == b ? staged.values.data() + list[i].second * entry_values : nullptr;
  };
  const std::vector<float> zeros(entry_values, 0.0f);
  auto append_entry = [&](const float* entry) {
    if (entry == nullptr) entry = zeros.data();
    if (half) {
      for (size_t x = 0; x < entry_values; ++x)
        block_deltas_half_.push_back(kernel::HalfFromDouble(double(entry[x]) / delta_scales_[x / (3 * kBlock)]));
    } else {
      block_deltas_.insert(block_deltas_.end(), entry, entry + entry_values);
    }
    ++ffd_entry_count_;
  };
  // The stored entries (a table group's every key, zero ones included)
  // within the limit too, before any is stored.
  {
    size_t entries = 0;
    for (uint32_t driver = 0; driver < rig_.drivers.size(); ++driver) {
      const Driver& drv = rig_.drivers[driver];
      if (drv.model != DriverModel::kTable) {
        entries += staged.moved[first_basis[driver]].size();
        continue;
      }
      std::vector<uint8_t> touched(block_count_, 0);
      size_t blocks = 0;
      for (uint32_t k = 0; k < DriverBasisCount(drv); ++k)
        for (const auto& [b, _] : staged.moved[first_basis[driver] + k]) blocks += touched[b] == 0, touched[b] = 1;
      entries += blocks * DriverBasisCount(drv);
    }
    if (entries > max_delta_bytes / (entry_values * value_bytes))
      return DeltasTooLarge(entries, entry_values, max_delta_bytes);
    if (half) block_deltas_half_.reserve(entries * entry_values);
    else block_deltas_.reserve(entries * entry_values);
  }
  // Linear drivers' entries block by block, inline; a table driver's
  // groups hold for now their rank among the driver's blocks.
  table_key_stride_.assign(rig_.drivers.size(), 0u);
  std::vector<std::vector<uint32_t>> table_blocks(rig_.drivers.size());
  for (uint32_t b = 0; b < block_count_; ++b) {
    block_group_start_[b] = uint32_t(group_driver_.size());
    for (uint32_t driver = 0; driver < rig_.drivers.size(); ++driver) {
      if (rig_.drivers[driver].model == DriverModel::kTable) continue;
      const float* entry = staged_at(first_basis[driver], b);
      if (entry == nullptr) continue;
      group_driver_.push_back(driver);
      group_entry_.push_back(uint32_t(ffd_entry_count_));
      append_entry(entry);
      ++ffd_read_entry_count_;
    }
    block_table_start_[b] = uint32_t(group_driver_.size());
    for (uint32_t driver = 0; driver < rig_.drivers.size(); ++driver) {
      if (rig_.drivers[driver].model != DriverModel::kTable) continue;
      bool moves = false;  // some key non-zero in the block (every key asked, for the cursors)
      for (uint32_t k = 0; k < DriverBasisCount(rig_.drivers[driver]); ++k)
        moves |= staged_at(first_basis[driver] + k, b) != nullptr;
      if (!moves) continue;
      group_driver_.push_back(driver);
      group_entry_.push_back(uint32_t(table_blocks[driver].size()));
      table_blocks[driver].push_back(b);
      ffd_read_entry_count_ += 2;
    }
  }
  // Then each table driver's entries key by key (all its blocks' entries of
  // key 0, then of key 1, ...), so the two keys a frame reads lie in two
  // contiguous runs, whatever the key count: entry = the driver's base +
  // key * its block count (table_key_stride_) + the block's rank.
  next.assign(D, 0);
  std::vector<uint32_t> table_base(rig_.drivers.size(), 0u);
  for (uint32_t driver = 0; driver < rig_.drivers.size(); ++driver) {
    if (rig_.drivers[driver].model != DriverModel::kTable) continue;
    table_base[driver] = uint32_t(ffd_entry_count_);
    table_key_stride_[driver] = uint32_t(table_blocks[driver].size());
    for (uint32_t k = 0; k < DriverBasisCount(rig_.drivers[driver]); ++k)
      for (uint32_t b : table_blocks[driver]) append_entry(staged_at(first_basis[driver] + k, b));
  }
  block_group_start_[block_count_] = uint32_t(group_driver_.size());
  for (uint32_t b = 0; b < block_count_; ++b)
    for (uint32_t g = block_table_start_[b]; g < block_group_start_[b + 1]; ++g)
      group_entry_[g] += table_base[group_driver_[g]];
  block_deltas_.shrink_to_fit();
  block_deltas_half_.shrink_to_fit();
  return Status::Ok();
}

double Deformer::kernel_bytes_per_vertex() const {
  const size_t K = rig_.weights.influences;
  const size_t per_row = 32 / joint_bits_;
  const size_t joints = (K + per_row - 1) / per_row * 4, weights = (K + 1) / 2 * 4;
  // Per block: the whole padded block of each attribute is read.
  const double padded = double(block_count_) * kernel::kBlock / double(vertex_count());
  const double blocked = padded * double(12 + (has_normals() ? 6 : 0) + joints + weights) +
                         (has_tangents() ? padded * 6.0 + 2.0 * block_count_ / double(vertex_count()) : 0.0);
  // The deltas of the entries a frame reads, each group's driver and first
  // entry, and each block's two starts (its groups, its first table group).
  const size_t starts = basis_count_ > 0 ? block_count_ : 0;  // not read without drivers
  const size_t entry_values = (3 + (has_normals() ? 3 : 0) + (has_tangents() ? 3 : 0)) * size_t(kernel::kBlock);
  const size_t value_bytes = delta_precision_ == DeltaPrecision::kHalf ? sizeof(uint16_t) : sizeof(float);
  const double ffd = double(ffd_read_entry_count_ * entry_values * value_bytes +
                            group_driver_.size() * 2 * sizeof(uint32_t) + starts * 2 * sizeof(uint32_t)) /
                     double(vertex_count());
  return blocked + ffd;
}

Evaluator::Evaluator(const Deformer& deformer, EvaluatorOptions options)
    : deformer_(deformer),
      options_(options),
      globals_(deformer.joint_count()),
      skin_(deformer.joint_count()),
      driver_values_(deformer.rig().drivers.size()),
      activations_(deformer.basis_count()),
      windows_(deformer.rig().drivers.size()) {
  level_ = ResolveLevel(options.simd_level);
  const uint32_t J = deformer.joint_count();
  // The per-vertex (AVX2) kernel needs no permute or gather, so it also
  // serves the AVX-512 level above 64 joints, where the SoA kernel would
  // gather (at J = 128 it ran 203 M/s against the gathers' 122:
  // runtime/README.md). It and the scalar kernel read the per-joint column
  // table.
  per_vertex_kernel_ = level_ == SimdLevel::kAvx2 || (level_ == SimdLevel::kAvx512 && J > 64);
  column_table_ = per_vertex_kernel_ || level_ == SimdLevel::kScalar;
  // Zeroed once: the per-frame fill writes 12 (AVX2) or 12 of 16 (scalar)
  // entries a joint, and the AVX2 kernel loads entries 12..15 too.
  if (column_table_) skin_columns_.assign(16 * size_t(J), 0.0f);
  // The AVX-512 kernel's transposed table: rows of 16, 32 or 64 floats, as
  // many as its register permutes take.
  skin_stride_ = J <= 16 ? 16 : J <= 32 ? 32 : 64;
  if (!column_table_) skin_table_.assign(12 * size_t(skin_stride_), 0.0f);
}

Status Evaluator::ValidateOutput(const MeshOutput& out) const {
  const size_t V = deformer_.vertex_count();
  // A strided output of V items of `item` elements, `stride` apart, holds
  // stride * (V - 1) + item; a stride so large that this overflows is
  // refused (wrapped, the product would pass the size check).
  auto fits = [V](const char* what, size_t size, size_t stride, size_t item, const char* unit) -> Status {
    if (V > 1 && stride > (SIZE_MAX - item) / (V - 1))
      return Status::Error(std::string(what) + " stride " + std::to_string(stride) + " is too large for " +
                           std::to_string(V) + " vertices");
    const size_t needed = V == 0 ? 0 : stride * (V - 1) + item;
    if (size < needed)
      return Status::Error(std::string(what) + " output holds " + std::to_string(size) + " " + unit + ", " +
                           std::to_string(needed) + " needed");
    return Status::Ok();
  };
  auto check = [&](const char* what, std::span<float> s, size_t stride) -> Status {
    if (stride < 3) return Status::Error(std::string(what) + " stride is below 3 floats");
    return fits(what, s.size(), stride, 3, "floats");
  };
  auto check_packed = [&](const char* what, const std::span<float>& floats, const PackedOutput& p) -> Status {
    if (p.encoding == DirectionEncoding::kFloat) return Status::Ok();
    if (uint32_t(p.encoding) > uint32_t(DirectionEncoding::kSnorm10))
      return Status::Error(std::string(what) + " encoding " + std::to_string(uint32_t(p.encoding)) + " is unknown");
    if (!floats.empty()) return Status::Error(std::string(what) + "s requested both as floats and packed");
    const size_t size = kernel::PackedDirectionBytes(uint32_t(p.encoding));
    if (p.stride < size)
      return Status::Error(std::string(what) + " packed stride " + std::to_string(p.stride) + " is below " +
                           std::to_string(size) + " bytes");
    return fits((std::string(what) + " packed").c_str(), p.bytes.size(), p.stride, size, "bytes");
  };
  SKINFFD_RETURN_IF_ERROR(check("position", out.positions, out.position_stride));
  if (out.wants_normals()) {
    if (!deformer_.has_normals()) return Status::Error("normals requested but the rig has none");
    if (!out.normals.empty()) SKINFFD_RETURN_IF_ERROR(check("normal", out.normals, out.normal_stride));
    SKINFFD_RETURN_IF_ERROR(check_packed("normal", out.normals, out.packed_normals));
  }
  if (out.wants_tangents()) {
    if (!deformer_.has_tangents()) return Status::Error("tangents requested but the rig has none");
    if (!out.wants_normals()) return Status::Error("tangents are requested without normals");
    SKINFFD_RETURN_IF_ERROR(check_packed("tangent", out.tangents, out.packed_tangents));
    if (!out.tangents.empty()) {
      if (out.tangent_stride < 4) return Status::Error("tangent stride is below 4 floats");
      SKINFFD_RETURN_IF_ERROR(fits("tangent", out.tangents.size(), out.tangent_stride, 4, "floats"));
    }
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

void Evaluator::SetActivations(std::span<const float> driver_values) {
  const Rig& rig = deformer_.rig();
  const bool half = deformer_.delta_precision_ == DeltaPrecision::kHalf;
  float* activation = activations_.data();
  for (size_t d = 0; d < rig.drivers.size(); ++d) {
    const uint32_t n = DriverBasisCount(rig.drivers[d]);
    DriverBasisActivations(rig.drivers[d], rig.driver_keys.data(), driver_values[d], activation);
    // The window (kernel.h): a table's two keys around the value (at most
    // two adjacent activations are non-zero, DriverBasisActivations), moved
    // one key down when only the last key is active, so both entries are
    // the driver's, as entry offsets (keys are block-count entries apart);
    // a linear driver's value.
    kernel::DriverWindow& w = windows_[d];
    w = kernel::DriverWindow{};
    if (rig.drivers[d].model == DriverModel::kTable) {
      uint32_t f = 0;
      while (f + 2 < n && activation[f] == 0.0f) ++f;
      w.step = deformer_.table_key_stride_[d];
      w.offset = f * w.step;
      w.basis[0].activation = activation[f];
      w.basis[1].activation = activation[f + 1];
    } else {
      w.basis[0].activation = activation[0];
    }
    for (kernel::ActiveBasis& basis : w.basis)
      for (int g = 0; g < 3; ++g) basis.weight[g] = half ? basis.activation * deformer_.delta_scales_[g] : basis.activation;
    activation += n;
  }
}

void Evaluator::Pose(const EulerPose& pose) {
  const Rig& rig = deformer_.rig();
  ComputeSkinMatrices(rig.skeleton, pose, globals_, skin_);
  DriverValuesFromEuler(rig.drivers, pose.euler_rad, driver_values_);
  SetActivations(driver_values_);
}

void Evaluator::Pose(const QuaternionPose& pose) {
  const Rig& rig = deformer_.rig();
  ComputeSkinMatrices(rig.skeleton, pose, globals_, skin_);
  ComputeDriverValues(rig, pose.rotations, driver_values_);
  SetActivations(driver_values_);
}

void Evaluator::Pose(const SkinnedPose& pose) {
  std::copy(pose.skin_matrices.begin(), pose.skin_matrices.end(), skin_.begin());
  // An engine's own angle may be unwrapped (an animation curve past 180
  // degrees): taken modulo a full turn, as a pose's, so it gives one shape.
  const Rig& rig = deformer_.rig();
  for (size_t d = 0; d < rig.drivers.size(); ++d)
    driver_values_[d] = WrapDriverValue(rig.drivers[d], pose.driver_values[d]);
  SetActivations(driver_values_);
}

Status Evaluator::Run(const EulerPose& pose, const MeshOutput& out) {
  SKINFFD_RETURN_IF_ERROR(Validate(pose, out));
  Pose(pose);
  Deform(out);
  return Status::Ok();
}

Status Evaluator::Run(const QuaternionPose& pose, const MeshOutput& out) {
  SKINFFD_RETURN_IF_ERROR(Validate(pose, out));
  Pose(pose);
  Deform(out);
  return Status::Ok();
}

Status Evaluator::Validate(const SkinnedPose& pose, const MeshOutput& out) const {
  const Rig& rig = deformer_.rig();
  if (pose.skin_matrices.size() != rig.skeleton.joint_count)
    return Status::Error("pose holds " + std::to_string(pose.skin_matrices.size()) + " skin matrices, the rig has " +
                         std::to_string(rig.skeleton.joint_count) + " joints");
  // Every entry tested, then the joint looked for only if one is not finite
  // (NotFinite: the loop vectorises).
  auto matrix_not_finite = [](const Affine3f& m) {
    uint32_t not_finite = 0;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) not_finite |= NotFinite(m.m[r][c]);
    return not_finite;
  };
  uint32_t not_finite = 0;
  for (const Affine3f& m : pose.skin_matrices) not_finite |= matrix_not_finite(m);
  if (not_finite != 0)
    for (size_t j = 0; j < pose.skin_matrices.size(); ++j)
      if (matrix_not_finite(pose.skin_matrices[j]) != 0)
        return Status::Error("skin matrix of joint " + std::to_string(j) + " is not finite");
  if (pose.driver_values.size() != rig.drivers.size())
    return Status::Error("pose holds " + std::to_string(pose.driver_values.size()) + " driver values, the rig has " +
                         std::to_string(rig.drivers.size()) + " drivers");
  for (size_t d = 0; d < pose.driver_values.size(); ++d)
    if (!std::isfinite(pose.driver_values[d]))
      return Status::Error("value of driver " + std::to_string(d) + " is not finite");
  return ValidateOutput(out);
}

Status Evaluator::Run(const SkinnedPose& pose, const MeshOutput& out) {
  SKINFFD_RETURN_IF_ERROR(Validate(pose, out));
  Pose(pose);
  Deform(out);
  return Status::Ok();
}

void ComputeDriverValues(const Rig& rig, std::span<const float> local_rotations, std::span<float> values) {
  DriverValuesFromLocalRotations(rig.skeleton, rig.drivers, local_rotations, values);
}

void Evaluator::PrepareKernel(const MeshOutput& out, kernel::Args* args,
                              void (**run)(const kernel::Args&, uint32_t, uint32_t), const StreamingStores* stream) {
  const Deformer& df = deformer_;
  const Rig& rig = df.rig();
  const uint32_t J = df.joint_count();

  // Skin table, per joint (column by column: packed for the AVX2 kernel,
  // a padded column each for the scalar one; kernel.h) or transposed
  // (entry-major), pre-scaled by 1/65535 so the kernels use the unorm16
  // weights as integers.
  constexpr float kUnorm = 1.0f / 65535.0f;
  for (uint32_t j = 0; j < J; ++j) {
    const float* m = &skin_[j].m[0][0];
    if (per_vertex_kernel_) {
      float* entries = &skin_columns_[16 * size_t(j)];
      for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 3; ++r) entries[3 * c + r] = m[4 * r + c] * kUnorm;
    } else if (column_table_) {
      float* columns = &skin_columns_[16 * size_t(j)];
      for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 3; ++r) columns[4 * c + r] = m[4 * r + c] * kUnorm;
    } else {
      for (int e = 0; e < 12; ++e) skin_table_[size_t(e) * skin_stride_ + j] = m[e] * kUnorm;
    }
  }
  // The kernels read, of each block's group, the entries of its driver's
  // window (kernel.h). With no window open, no group is visited at all.
  const bool ffd_active = std::any_of(windows_.begin(), windows_.end(), [](const kernel::DriverWindow& w) {
    return w.basis[0].activation != 0.0f || w.basis[1].activation != 0.0f;
  });

  kernel::Args& a = *args;
  a = kernel::Args{};
  a.vertex_count = df.vertex_count();
  a.influences = rig.weights.influences;
  a.positions = df.block_positions_.data();
  if (out.wants_normals()) {
    a.normals_xy = df.block_normals_xy_.data();
    a.normals_z = df.block_normals_z_.data();
  }
  a.joints = df.block_joints_.data();
  a.joint_bits = df.joint_bits_;
  a.weights = df.block_weights_.data();
  a.half_deltas = df.delta_precision_ == DeltaPrecision::kHalf;
  if (a.half_deltas)
    a.deltas_half = df.block_deltas_half_.data();
  else
    a.deltas = df.block_deltas_.data();
  a.group_start = df.block_group_start_.data();
  a.table_start = df.block_table_start_.data();
  a.group_driver = df.group_driver_.data();
  a.group_entry = df.group_entry_.data();
  a.delta_normals = df.has_normals();
  a.delta_tangents = df.has_tangents();
  if (out.wants_tangents()) {
    a.tangents_xy = df.block_tangents_xy_.data();
    a.tangents_z = df.block_tangents_z_.data();
    a.tangent_signs = df.block_tangent_signs_.data();
    a.out_tangents = out.tangents.data();
    a.tangent_stride = out.tangent_stride;
  }
  a.windows = windows_.data();
  a.ffd_active = ffd_active;
  a.skin = skin_table_.data();
  a.skin_columns = skin_columns_.data();
  a.joint_count = J;
  a.out_positions = out.positions.data();
  a.position_stride = out.position_stride;
  a.out_normals = out.normals.empty() ? nullptr : out.normals.data();
  a.normal_stride = out.normal_stride;
  a.normal_encoding = uint32_t(out.packed_normals.encoding);
  a.out_normals_packed = reinterpret_cast<uint8_t*>(out.packed_normals.bytes.data());
  a.normal_packed_stride = out.packed_normals.stride;
  a.tangent_encoding = uint32_t(out.packed_tangents.encoding);
  a.out_tangents_packed = reinterpret_cast<uint8_t*>(out.packed_tangents.bytes.data());
  a.tangent_packed_stride = out.packed_tangents.stride;

  const size_t V = df.vertex_count();
  const size_t out_bytes = OutputBytes(out, V);
  const StreamingStores mode = stream != nullptr ? *stream : options_.streaming_stores;
  const bool want_stream = mode == StreamingStores::kAlways ||
                           (mode == StreamingStores::kAuto && out_bytes >= options_.streaming_threshold_bytes &&
                            StreamingStoresPayOff(out_bytes, DeformThreads()));
  // A stream is streamed when it is contiguous and 64-byte aligned, so a
  // block's elements fill whole lines: float xyz (stride 3), float xyzw
  // tangents (stride 4), packed directions in a stream of their own (8
  // bytes a vertex for snorm16 x 4, 4 for 10:10:10:2).
  auto aligned = [](const void* p) { return p != nullptr && reinterpret_cast<uintptr_t>(p) % 64 == 0; };
  auto packed_contiguous = [](uint32_t encoding, size_t stride) {
    return stride == kernel::PackedDirectionBytes(encoding);
  };
  // The SIMD kernels have streaming stores (they write whole lines); the
  // scalar one has none.
  const bool can_stream = want_stream && (level_ == SimdLevel::kAvx512 || per_vertex_kernel_);
  a.stream_positions = can_stream && aligned(a.out_positions) && a.position_stride == 3;
  a.stream_normals = can_stream && (a.normal_encoding != 0
                                        ? aligned(a.out_normals_packed) &&
                                              packed_contiguous(a.normal_encoding, a.normal_packed_stride)
                                        : aligned(a.out_normals) && a.normal_stride == 3);
  a.stream_tangents = can_stream && (a.tangent_encoding != 0
                                         ? aligned(a.out_tangents_packed) &&
                                               packed_contiguous(a.tangent_encoding, a.tangent_packed_stride)
                                         : aligned(a.out_tangents) && a.tangent_stride == 4);
  streamed_positions_ = a.stream_positions;
  streamed_normals_ = a.stream_normals;
  streamed_tangents_ = a.stream_tangents;

  *run = kernel::RunScalar;
#if SKINFFD_X86_KERNELS
  if (per_vertex_kernel_) *run = kernel::RunAvx2;
  else if (level_ == SimdLevel::kAvx512) *run = kernel::RunAvx512;
#endif
}

size_t Evaluator::OutputBytes(const MeshOutput& out, size_t vertex_count) {
  auto packed = [](const PackedOutput& p) -> size_t {
    return p.encoding == DirectionEncoding::kFloat ? 0 : kernel::PackedDirectionBytes(uint32_t(p.encoding));
  };
  const size_t normals = out.normals.empty() ? packed(out.packed_normals) : 12;
  const size_t tangents = out.tangents.empty() ? packed(out.packed_tangents) : 16;
  return vertex_count * (12 + normals + tangents);
}

int Evaluator::RegionThreads(int max_threads) {
#ifdef _OPENMP
  // Called from inside a parallel region (an engine's own OpenMP jobs), the
  // default asks for no team: a nested team is started and joined by
  // libgomp on every call, which on a 2.4k-vertex rig made a frame 119 us
  // instead of 3.5. A count asks for nesting deliberately, where OpenMP
  // allows it.
  if (omp_get_level() > 0 && max_threads == 0) return 1;
  if (omp_get_active_level() >= omp_get_max_active_levels()) return 1;
  return max_threads > 0 ? max_threads : omp_get_max_threads();
#else
  (void)max_threads;
  return 1;
#endif
}

int Evaluator::DeformThreads() const {
  if (deformer_.vertex_count() < options_.parallel_threshold || deformer_.block_count_ <= 1) return 1;
  return RegionThreads(options_.max_threads);
}

void Evaluator::Deform(const MeshOutput& out) {
  kernel::Args a;
  void (*run)(const kernel::Args&, uint32_t, uint32_t) = nullptr;
  PrepareKernel(out, &a, &run);
  const uint32_t blocks = deformer_.block_count_;
#ifdef _OPENMP
  const int threads = DeformThreads();
  last_run_threads_ = threads;
  if (threads <= 1) {
    run(a, 0, blocks);
    return;
  }
  // One contiguous range of blocks per thread: each vertex is computed by the
  // same instructions whichever thread runs it, so results are bitwise
  // independent of the thread count.
#pragma omp parallel num_threads(threads)
  {
    const uint32_t t = uint32_t(omp_get_thread_num()), n = uint32_t(omp_get_num_threads());
    if (t == 0) last_run_threads_ = int(n);  // what OpenMP gave, which may be fewer
    const uint32_t begin = uint32_t(uint64_t(blocks) * t / n), end = uint32_t(uint64_t(blocks) * (t + 1) / n);
    if (begin < end) run(a, begin, end);
  }
#else
  // Built without OpenMP (SKINFFD_OPENMP=OFF): the caller's thread runs all.
  run(a, 0, blocks);
#endif
}

}  // namespace skinffd::runtime
