// Internal: the vertex kernels of the Evaluator and the blocked layout the
// Deformer repacks the rig into. Not part of the public API.
//
// Layout (built once by Deformer::Create): vertices in blocks of kBlock = 16,
// the last block padded (position 0, weight 0, joint 0). Per block b:
//   positions  [b][c][16] floats, c = x, y, z           (SoA within the block)
//   normals    [b][c][16] floats                          (if the rig has normals)
//   joints     [b][pair][16] u32, pair = K/2 rounded up: u32 lane i holds
//   weights    [b][pair][16] u32   slot 2*pair in its low 16 bits and slot
//                                  2*pair+1 in its high 16 bits (0 if K odd)
//   deltas     [b][d][c][16] floats, positions then normals per driver d
// The u16 pairs are split in-register with an AND and a shift (no shuffle),
// and the weights stay unorm16 in memory: the per-frame skin table is
// pre-scaled by 1/65535 so the weight needs only an int->float convert.
//
// The skin table (built per frame by the Evaluator): the J skin matrices
// transposed, row e = 0..11 (row-major 3x4 entry) holding entry e of every
// joint, each row padded to `skin_stride` floats (a multiple of 16, 64-byte
// aligned), already multiplied by 1/65535.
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

struct Args {
  uint32_t vertex_count = 0;
  uint32_t pairs = 0;        // ceil(K / 2)
  bool odd_k = false;        // K odd: the last pair's high half is padding
  const float* positions = nullptr;
  const float* normals = nullptr;  // null: no normal output
  const uint32_t* joints = nullptr;
  const uint32_t* weights = nullptr;
  // FFD: blocks of `driver_count` drivers; only the active ones (angle != 0)
  // are read, in increasing driver order.
  const float* deltas = nullptr;
  uint32_t driver_count = 0;
  bool delta_normals = false;  // deltas hold normal deltas after positions
  const uint32_t* active = nullptr;
  const float* active_angles = nullptr;
  uint32_t active_count = 0;
  // Skin table.
  const float* skin = nullptr;
  uint32_t skin_stride = 0;
  uint32_t joint_count = 0;
  // Output.
  float* out_positions = nullptr;
  size_t position_stride = 3;
  float* out_normals = nullptr;
  size_t normal_stride = 3;
  bool stream_positions = false;  // non-temporal stores (stride 3, 64-byte aligned)
  bool stream_normals = false;

  // Floats per block of the delta array.
  size_t DeltaBlockFloats() const { return size_t(driver_count) * (delta_normals ? 6 : 3) * kBlock; }
};

// Evaluate blocks [block_begin, block_end). Each vertex's result depends on
// nothing but its own data, so any partition of blocks gives the same bits.
void RunScalar(const Args& args, uint32_t block_begin, uint32_t block_end);
void RunAvx2(const Args& args, uint32_t block_begin, uint32_t block_end);
void RunAvx512(const Args& args, uint32_t block_begin, uint32_t block_end);

// Writes lanes [0, count) of a block's SoA x/y/z to a strided output.
inline void StoreStrided(const float* x, const float* y, const float* z, uint32_t count, float* out,
                         size_t stride) {
  for (uint32_t i = 0; i < count; ++i) {
    out[stride * i + 0] = x[i];
    out[stride * i + 1] = y[i];
    out[stride * i + 2] = z[i];
  }
}

}  // namespace skinffd::runtime::kernel
