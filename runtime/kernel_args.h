// SPDX-License-Identifier: MIT
// The data the Deformer and Evaluator hand the vertex kernels: the blocked
// layout's arrays (Args; the layout itself is described in kernel.h, which
// holds the kernels and is internal) and a driver's window this frame. Held
// by value in the public classes, so installed with them; no macros, no code.
#pragma once

#include <cstddef>
#include <cstdint>
#include <new>

namespace skinffd::runtime::kernel {

inline constexpr uint32_t kBlock = 16;

// Minimal 64-byte aligned allocator, so blocks and skin rows start on cache
// lines (aligned loads, streaming stores, no split lines).
template <typename T>
struct AlignedAllocator {
  using value_type = T;
  AlignedAllocator() = default;
  template <typename U>
  AlignedAllocator(const AlignedAllocator<U>&) {}
  T* allocate(size_t n) { return static_cast<T*>(::operator new(n * sizeof(T), std::align_val_t{64})); }
  void deallocate(T* p, size_t) { ::operator delete(p, std::align_val_t{64}); }
  template <typename U>
  bool operator==(const AlignedAllocator<U>&) const { return true; }
};

// Bytes per vertex of a packed direction: DirectionEncoding (deformer.h) 1,
// snorm16 x 4, is 8; 2, 10:10:10:2, is 4.
inline constexpr size_t PackedDirectionBytes(uint32_t encoding) { return encoding == 1 ? 8 : 4; }

// One basis function of a driver's window this frame: its activation, and
// that times each group's delta scale (positions, normals, tangents; 1 with
// float deltas), which every kernel multiplies halves by. The products are
// made once a frame here, not per entry of every block (in the SIMD kernels
// a multiply and a broadcast from a register each, where they now broadcast
// from memory): the same float products, so the same bits as before. The
// scale is a power of two, so activation * (scale * half), the portable
// kernel's order before, rounds to the same float unless a product leaves
// the normal range.
struct ActiveBasis {
  float activation = 0;
  float weight[3] = {0, 0, 0};
};

// A driver's window this frame. Table driver: the entries of the two keys
// around its value, group_entry + offset and group_entry + offset + step,
// activations 1 - t and t (at an end of its range or exactly on a key, one
// of them 0). Linear driver: offset 0, basis[0] its value (step and
// basis[1] unused). Set per driver by the Evaluator each frame.
struct DriverWindow {
  uint32_t offset = 0;
  uint32_t step = 0;
  ActiveBasis basis[2];
};

struct Args {
  uint32_t vertex_count = 0;
  uint32_t influences = 0;  // K, 1..8
  const float* positions = nullptr;
  const uint32_t* normals_xy = nullptr;  // null: no normal output
  const int16_t* normals_z = nullptr;
  // Tangents as the normals (null: no tangent output; needs normals), and
  // per block a u16 of handedness signs (bit i: lane i's w is -1).
  const uint32_t* tangents_xy = nullptr;
  const int16_t* tangents_z = nullptr;
  const uint16_t* tangent_signs = nullptr;
  const uint32_t* joints = nullptr;
  uint32_t joint_bits = 8;  // 8 (J <= 256) or 16
  const uint32_t* weights = nullptr;
  // FFD (see above): per block, its groups; of a group, only the entries of
  // its driver's window are read (ForEachActiveEntry).
  // The layout, stated (not inferred from which pointer is set): floats in
  // `deltas`, or binary16 halves in `deltas_half`, whose group scales are
  // in the windows' weights (ActiveBasis).
  bool half_deltas = false;
  const float* deltas = nullptr;
  const uint16_t* deltas_half = nullptr;
  const uint32_t* group_start = nullptr;   // block count + 1
  const uint32_t* table_start = nullptr;   // block count: its first table group
  const uint32_t* group_driver = nullptr;  // per group
  const uint32_t* group_entry = nullptr;   // per group: its first entry
  bool delta_normals = false;              // entries hold normal deltas after positions
  bool delta_tangents = false;             // ... and tangent deltas after the normals
  const DriverWindow* windows = nullptr;   // per driver, this frame
  bool ffd_active = false;                 // some activation is not 0 (else no group is visited)
  // Skin tables (see above): the one the kernel reads is set.
  const float* skin = nullptr;
  const float* skin_columns = nullptr;
  uint32_t joint_count = 0;
  // Output.
  float* out_positions = nullptr;
  size_t position_stride = 3;
  float* out_normals = nullptr;
  size_t normal_stride = 3;
  float* out_tangents = nullptr;  // x, y, z, w per vertex
  size_t tangent_stride = 4;
  // Packed outputs (DirectionEncoding of deformer.h, 1 or 2), instead of
  // out_normals / out_tangents when the encoding is not 0: element v at
  // bytes [stride * v, stride * v + 8 or 4).
  uint32_t normal_encoding = 0, tangent_encoding = 0;
  uint8_t* out_normals_packed = nullptr;
  size_t normal_packed_stride = 0;
  uint8_t* out_tangents_packed = nullptr;
  size_t tangent_packed_stride = 0;
  // Non-temporal stores, for outputs that are contiguous and 64-byte
  // aligned: positions at stride 3; normals and tangents at stride 3 and 4
  // as floats, or packed in a stream of their own (stride 8 or 4), the flag
  // applying to whichever of the two is written.
  bool stream_positions = false;
  bool stream_normals = false;
  bool stream_tangents = false;
};

}  // namespace skinffd::runtime::kernel
