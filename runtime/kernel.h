// SPDX-License-Identifier: MIT
// Internal: the vertex kernels of the Evaluator and the blocked layout the
// Deformer repacks the rig into. Not part of the public API, nor installed:
// the types the public headers hold (Args, DriverWindow) are kernel_args.h.
//
// Layout (built once by Deformer::Create): vertices in blocks of kBlock = 16,
// the last block padded (position 0, weight 0, joint 0). Per block b:
//   positions   [b][c][16] floats, c = x, y, z          (SoA within the block)
//   normals_xy  [b][16] u32: x in the low, y in the high 16 bits, snorm16
//   normals_z   [b][16] i16                              (if the rig has normals)
//   tangents_xy, tangents_z  as the normals               (if the rig has tangents)
//   tangent_signs [b] u16: bit i set when lane i's handedness w is -1
//   joints      [b][row][16] u32: 4 u8 joint indices per lane (J <= 256), slot
//               4*row + s in bits 8s..8s+7; or 2 u16 (J > 256), slot 2*row + s
//               in bits 16s..16s+15
//   weights     [b][pair][16] u32: slot 2*pair in the low 16 bits, 2*pair+1
//               in the high 16 bits (0 if K is odd), unorm16
//   FFD, sparse per block (CSR): block b's groups are
//   [group_start[b], group_start[b + 1]), one per driver with a non-zero
//   (exactly) delta at some vertex of the block, positions or normals: the
//   linear drivers' [group_start[b], table_start[b]), then the table
//   drivers', each part in ascending driver order. Group g is driver
//   group_driver[g]. A linear group's entry is group_entry[g], stored block
//   by block. A table driver's entries are stored key by key: all its
//   groups' entries of key 0 (in block order), then of key 1, ... (a key
//   zero in a block as zeros), so key k of group g is entry group_entry[g] +
//   k * the driver's group count, and the two keys a frame reads lie in two
//   contiguous runs whatever the key count. Entry e's deltas are
//   deltas      [e][c][16] floats, c = x, y, z of positions, then (if the
//               rig has normals) of normals, then (if it has tangents) of
//               tangents; or, with DeltaPrecision::kHalf, the same as IEEE
//               binary16 values (deltas_half), group g (positions, normals,
//               tangents) stored divided by its scale (Deformer::delta_scales_), a power of two
//               (exact) that puts the group's largest magnitude in
//               [2^14, 2^15), so none overflows and each keeps 11
//               significant bits: relative error at most 2^-11 per delta
//   so a block reads only the drivers that move it: a driver over a local
//   part of the mesh costs nothing in the blocks it does not touch. Per
//   frame, each driver's window (DriverWindow) picks the group's entries to
//   read (ForEachActiveEntry): a linear group's one, a table group's two,
//   whatever its key count, with no test per key.
//   A vertex whose deltas are all zero in a block that has entries gets
//   p + a * 0 = p: the same bits as without the FFD.
// Bytes per vertex at K = 4: 12 + 6 + 4 + 8 = 30, against 40 with float normals
// and u16 joints. The FFD adds 24 (12 without normals; half that as halves)
// per entry read per vertex of its block, and 8 bytes per group and 8 per
// block of indices (the starts are not read when no basis function is
// active). The
// 100k-vertex benchmark is bound by the last-level cache's bandwidth on the
// development machine, so bytes are time there; so is the FFD of the
// Character benchmark's 60 local drivers (9 entries per block, 216 bytes of
// float deltas per vertex): reading half of them cut the FFD's time by 45%
// (measured), which is what the half-precision layout is for.
// Joints and weights are split in registers by shifts and an AND (no
// shuffle: the vector permute port is the AVX-512 kernel's bottleneck).
// Permute indices ignore the bits above the joint, so they are not masked.
// Weights stay unorm16: the per-frame skin table is pre-scaled by 1/65535, so
// a weight needs only an int->float convert. A normal is stored scaled so its
// largest component is +-32767 (its FFD deltas scaled by the same factor), so
// its direction keeps 15 bits; the kernel renormalises after skinning anyway.
//
// The skin tables (built per frame by the Evaluator, one of the two, both
// pre-scaled by 1/65535):
//   skin          AVX-512 kernel: the J skin matrices transposed, row e = 0..11
//                 (row-major 3x4 entry) holding entry e of every joint, rows
//                 of 16, 32 or 64 floats for J <= 16, 32, 64, 64-byte aligned
//   skin_columns  AVX2 and scalar kernels: per joint 16 floats, the matrix
//                 column by column: for the scalar kernel 4 columns (m0c,
//                 m1c, m2c, 0), for the AVX2 kernel the 12 entries packed
//                 (m00 m10 m20 m01 ... m23) and 4 zeros, which it loads
//                 with entries 8..11 and drops (zeros: no NaN or denormal
//                 in the lanes it computes and discards)
#pragma once

#include "kernel_args.h"

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <new>
#include <type_traits>

// The AVX2 and AVX-512 kernels exist only in an x86-64 build (the build
// compiles their files only there); elsewhere the portable kernel runs.
#if defined(__x86_64__) || defined(_M_X64)
#define SKINFFD_X86_KERNELS 1
#else
#define SKINFFD_X86_KERNELS 0
#endif

// Forces a per-block helper (SKINFFD_HOT) or lambda (SKINFFD_LAMBDA_HOT)
// inline into its kernel, so the block's values stay in registers across
// the call (the kernel files say what GCC did otherwise).
#if defined(__GNUC__)
#define SKINFFD_HOT inline __attribute__((always_inline))
#define SKINFFD_LAMBDA_HOT __attribute__((always_inline))
#else
#define SKINFFD_HOT inline
#define SKINFFD_LAMBDA_HOT
#endif

namespace skinffd::runtime::kernel {

// What the kernels derive from Args. Free `static` functions, not members:
// a member function defined in the class is inline with external linkage,
// so the linker could keep one kernel file's copy, compiled for its
// instruction set, for all (see below).
// Joint indices per u32 lane, and u32 rows of joints / weights per block.
static inline uint32_t JointsPerRow(const Args& a) { return 32 / a.joint_bits; }
static inline uint32_t JointRows(const Args& a) { return (a.influences + JointsPerRow(a) - 1) / JointsPerRow(a); }
static inline uint32_t WeightRows(const Args& a) { return (a.influences + 1) / 2; }
// Values (floats or halves) per entry of the delta array.
static inline size_t DeltaEntryValues(const Args& a) {
  return size_t(3 + (a.delta_normals ? 3 : 0) + (a.delta_tangents ? 3 : 0)) * kBlock;
}
// Whether block b has FFD groups to visit this frame.
static inline bool BlockMoves(const Args& a, uint32_t b) {
  return a.ffd_active && a.group_start[b] < a.group_start[b + 1];
}

// Calls add(entry, basis) for the entries of block b that this frame's
// windows select (kernel.h layout), basis the entry's ActiveBasis: each
// linear group's entry, unless its activation is 0; each table group's two,
// branch-free (one may have activation 0: p + 0 * delta = p). Cost O(groups
// of the block), with no test per key: a table of 17 keys reads 2 entries,
// not 17.
template <typename Add>
static SKINFFD_HOT void ForEachActiveEntry(const Args& a, uint32_t b, Add&& add) {
  if (!a.ffd_active) return;
  const uint32_t begin = a.group_start[b], tables = a.table_start[b], end = a.group_start[b + 1];
  for (uint32_t g = begin; g < tables; ++g) {
    const ActiveBasis& basis = a.windows[a.group_driver[g]].basis[0];
    if (basis.activation != 0.0f) add(a.group_entry[g], basis);
  }
  for (uint32_t g = tables; g < end; ++g) {
    const DriverWindow& w = a.windows[a.group_driver[g]];
    const uint32_t e = a.group_entry[g] + w.offset;
    add(e, w.basis[0]);
    add(e + w.step, w.basis[1]);
  }
}

// Evaluate blocks [block_begin, block_end). Each vertex's result depends on
// nothing but its own data, so any partition of blocks gives the same bits.
void RunScalar(const Args& args, uint32_t block_begin, uint32_t block_end);
#if SKINFFD_X86_KERNELS
void RunAvx2(const Args& args, uint32_t block_begin, uint32_t block_end);
void RunAvx512(const Args& args, uint32_t block_begin, uint32_t block_end);
#endif

// Calls fn(std::integral_constant<uint32_t, K>) for K = influences (1..8),
// so the SIMD kernels get K at compile time: their pair loop unrolls into
// straight-line code the scheduler sees whole (about 10% faster at K = 4
// with AVX-512 than a run-time loop, measured).
template <typename Fn>
static inline void DispatchInfluences(uint32_t influences, Fn&& fn) {
  switch (influences) {
    case 1: return fn(std::integral_constant<uint32_t, 1>{});
    case 2: return fn(std::integral_constant<uint32_t, 2>{});
    case 3: return fn(std::integral_constant<uint32_t, 3>{});
    case 4: return fn(std::integral_constant<uint32_t, 4>{});
    case 5: return fn(std::integral_constant<uint32_t, 5>{});
    case 6: return fn(std::integral_constant<uint32_t, 6>{});
    case 7: return fn(std::integral_constant<uint32_t, 7>{});
    case 8: return fn(std::integral_constant<uint32_t, 8>{});
  }
}

// The helpers below are `static`: each kernel file compiles them with its
// own instruction set, and an `inline` function's copies would be merged
// at link time, so the AVX-512 file's copy could run on a CPU without it.

// The rule of StreamingStoresPayOff (deformer.h, where it is measured), for a
// CPU that is AMD's or not: streaming pays except on AMD past 16 MiB of
// output written by one thread.
static inline bool StreamingPaysOn(bool amd, size_t output_bytes, int threads) {
  return !amd || output_bytes < (size_t(16) << 20) || threads >= 2;
}

// binary16 (IEEE half) from a double, rounded to nearest, ties to even, for
// |x| below 65520 (larger magnitudes give the largest finite half); no NaN.
// The Deformer stores the FFD deltas with it (offline: speed is no concern).
static inline uint16_t HalfFromDouble(double x) {
  const uint16_t sign = std::signbit(x) ? 0x8000u : 0u;
  double m = std::fabs(x);
  if (!(m < 65520.0)) return uint16_t(sign | 0x7bffu);
  if (m < 0x1p-14) return uint16_t(sign | uint16_t(std::nearbyint(m * 0x1p24)));  // subnormal (0x400: the smallest normal)
  int e = 0;
  m = std::frexp(m, &e);  // m in [0.5, 1), x = m 2^e
  uint32_t q = uint32_t(std::nearbyint((2 * m - 1) * 1024));
  if (q == 1024) q = 0, ++e;  // rounded up to the next power of two
  return uint16_t(sign | uint32_t(e - 1 + 15) << 10 | q);
}

// The float a binary16 holds (finite: what HalfFromDouble writes): the
// portable kernel's decode. On ARM64 the hardware's convert; elsewhere the
// half's bits moved into a float's, then the exponent bias fixed by 2^112
// (exact, subnormals included).
static inline float FloatFromHalf(uint16_t h) {
#if defined(__aarch64__)
  __fp16 v;
  __builtin_memcpy(&v, &h, 2);
  return float(v);
#else
  // Sign-extended, the sign lands in bit 31 (bits 28-30 cleared by the mask).
  const uint32_t bits = uint32_t(int32_t(int16_t(h)) << 13) & 0x8fffe000u;
  float f;
  __builtin_memcpy(&f, &bits, 4);
  return f * 0x1p112f;
#endif
}

// Writes lanes [0, count) of a block's SoA x/y/z to a strided output.
static inline void StoreStrided(const float* x, const float* y, const float* z, uint32_t count, float* out,
                         size_t stride) {
  for (uint32_t i = 0; i < count; ++i) {
    out[stride * i + 0] = x[i];
    out[stride * i + 1] = y[i];
    out[stride * i + 2] = z[i];
  }
}

// Packed directions (DirectionEncoding, deformer.h): each kernel quantises
// its unit vectors in its own registers, c clamped to [-1, 1] and rounded
// to nearest (ties to even), c * 32767 (snorm16) or c * 511 (10:10:10:2),
// and packs them per lane into 32-bit words:
//   snorm16:    word0 = x | y << 16, word1 = z | w << 16 (w: 0 for normals,
//               +-32767 for tangents)
//   10:10:10:2: word0 = x | y << 10 | z << 20 | w << 30 (w: 0 or +-1)
// then writes lanes [0, count) here: 8 or 4 bytes per vertex, `stride`
// bytes apart (one copy of the 16 words when they are contiguous).
static inline void StorePackedWords(const uint32_t* word0, const uint32_t* word1, uint32_t count, uint32_t encoding,
                                    uint8_t* out, size_t stride) {
  if (encoding == 1) {
    for (uint32_t i = 0; i < count; ++i) {
      __builtin_memcpy(out + stride * i, &word0[i], 4);
      __builtin_memcpy(out + stride * i + 4, &word1[i], 4);
    }
  } else if (stride == 4) {
    __builtin_memcpy(out, word0, 4 * size_t(count));
  } else {
    for (uint32_t i = 0; i < count; ++i) __builtin_memcpy(out + stride * i, &word0[i], 4);
  }
}

}  // namespace skinffd::runtime::kernel
