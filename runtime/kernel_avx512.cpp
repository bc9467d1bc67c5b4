// SPDX-License-Identifier: MIT
// AVX-512 (F, BW, DQ, VL) kernel, compiled with its own -mavx512* flags (see
// runtime/CMakeLists.txt) and only called after a CPU feature check, for
// J <= 64 (above, the Evaluator runs the per-vertex AVX2 kernel, which needs
// no gathers).
//
// One block of 16 vertices per iteration, 16 lanes = 16 vertices, so every
// value below is SoA and no horizontal operation is needed:
//  - joints: one u32 load per 4 slots, split by shifts; weights: one per 2
//    slots, split by AND/shift; K is a template parameter, so all unrolls;
//  - skin matrix entries: 12 per influence, fetched from the transposed skin
//    table. With J <= 16 / 32 / 64 the table rows live in 1 / 2 / 4 registers
//    and a fetch is a register permute (vpermps / vpermt2ps). The permute port
//    is the bottleneck: 48 permutes and about as many FMAs per block at K = 4;
//  - FFD: p += a_e * delta_p, n += a_e * delta_n over the block's entries
//    whose activation is non-zero (each group's driver window, kernel.h),
//    positions and normals in one pass;
//  - normal: snorm16 decoded by shifts, linear part of the blended matrix,
//    rsqrt14 + one Newton step;
//  - output: SoA -> packed xyz with 6 two-source permutes per attribute, then
//    3 full-line stores (non-temporal when requested), or a strided scalar
//    store for other strides and the last partial block.
// GCC 12's own AVX-512 headers trip -Wmaybe-uninitialized through
// _mm512_undefined_* (GCC PR 105593), a false positive: silenced here only
// (-Wuninitialized too, for the masked min/max intrinsics).
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#endif
#include <immintrin.h>

#include <array>

#include "runtime/kernel.h"

namespace skinffd::runtime::kernel {
namespace {

// The per-block helpers are forced inline (SKINFFD_HOT, kernel.h): GCC kept
// the stores out of line, and every call then spilled and reloaded the
// block's live zmm registers (all are caller-saved).

enum FetchMode { kPermute16, kPermute32, kPermute64 };

template <int kMode>
struct Fetch {
  const float* skin;  // rows of 16, 32, 64 floats for kPermute16, 32, 64

  // Entry e of the skin matrix of joint idx (per lane). Permutes use only the
  // low index bits, so idx may carry the other slots' bytes above them. The
  // table rows are left to the compiler to keep or reload (loading them per
  // influence through an opaque pointer measured 5-15% slower).
  inline __m512 operator()(int e, __m512i idx) const {
    if constexpr (kMode == kPermute16) {
      return _mm512_permutexvar_ps(idx, _mm512_load_ps(skin + 16 * e));
    } else if constexpr (kMode == kPermute32) {
      const float* row = skin + 32 * e;
      return _mm512_permutex2var_ps(_mm512_load_ps(row), idx, _mm512_load_ps(row + 16));
    } else {
      const float* row = skin + 64 * e;
      const __m512 lo = _mm512_permutex2var_ps(_mm512_load_ps(row), idx, _mm512_load_ps(row + 16));
      const __m512 hi = _mm512_permutex2var_ps(_mm512_load_ps(row + 32), idx, _mm512_load_ps(row + 48));
      return _mm512_mask_blend_ps(_mm512_test_epi32_mask(idx, _mm512_set1_epi32(32)), lo, hi);
    }
  }
};

// Permute indices for SoA x, y, z (16 each) -> packed xyz (48 floats):
// output vector k, lane l is component (16k + l) % 3 of vertex (16k + l) / 3.
struct InterleaveIndices {
  std::array<std::array<int, 16>, 3> xy, z;
};
constexpr InterleaveIndices MakeInterleave() {
  InterleaveIndices t{};
  for (int k = 0; k < 3; ++k)
    for (int l = 0; l < 16; ++l) {
      const int f = 16 * k + l, v = f / 3, c = f % 3;
      t.xy[k][l] = c == 0 ? v : c == 1 ? 16 + v : 0;
      t.z[k][l] = c == 2 ? 16 + v : l;
    }
  return t;
}
constexpr InterleaveIndices kInterleave = MakeInterleave();

SKINFFD_HOT void StoreBlock(__m512 x, __m512 y, __m512 z, float* out, size_t stride, uint32_t count, bool stream) {
  if (stride == 3 && count == kBlock) {
    for (int k = 0; k < 3; ++k) {
      const __m512i ixy = _mm512_loadu_si512(kInterleave.xy[k].data());
      const __m512i iz = _mm512_loadu_si512(kInterleave.z[k].data());
      const __m512 v = _mm512_permutex2var_ps(_mm512_permutex2var_ps(x, ixy, y), iz, z);
      if (stream) _mm512_stream_ps(out + 16 * k, v);
      else _mm512_storeu_ps(out + 16 * k, v);
    }
    return;
  }
  alignas(64) float bx[kBlock], by[kBlock], bz[kBlock];
  _mm512_store_ps(bx, x);
  _mm512_store_ps(by, y);
  _mm512_store_ps(bz, z);
  StoreStrided(bx, by, bz, count, out, stride);
}

// x, y, z, w (16 lanes each) -> 16 packed xyzw vertices: a 4x4 transpose per
// 128-bit lane (unpack, shuffle), then the lanes put in vertex order (two
// rounds of 128-bit shuffles); 4 full-line stores, or a strided scalar store
// for other strides and the last partial block.
SKINFFD_HOT void StoreBlock4(__m512 x, __m512 y, __m512 z, __m512 w, float* out, size_t stride, uint32_t count,
                             bool stream) {
  if (stride == 4 && count == kBlock) {
    const __m512 t0 = _mm512_unpacklo_ps(x, y), t1 = _mm512_unpackhi_ps(x, y);
    const __m512 t2 = _mm512_unpacklo_ps(z, w), t3 = _mm512_unpackhi_ps(z, w);
    // u0 holds vertices 0, 4, 8, 12 (one per lane), u1 1, 5, 9, 13, ...
    const __m512 u0 = _mm512_shuffle_ps(t0, t2, 0x44), u1 = _mm512_shuffle_ps(t0, t2, 0xee);
    const __m512 u2 = _mm512_shuffle_ps(t1, t3, 0x44), u3 = _mm512_shuffle_ps(t1, t3, 0xee);
    const __m512 a = _mm512_shuffle_f32x4(u0, u1, 0x88), b = _mm512_shuffle_f32x4(u2, u3, 0x88);  // 0 8 1 9 | 2 10 3 11
    const __m512 c = _mm512_shuffle_f32x4(u0, u1, 0xdd), d = _mm512_shuffle_f32x4(u2, u3, 0xdd);  // 4 12 5 13 | 6 14 7 15
    const __m512 v[4] = {_mm512_shuffle_f32x4(a, b, 0x88), _mm512_shuffle_f32x4(c, d, 0x88),
                         _mm512_shuffle_f32x4(a, b, 0xdd), _mm512_shuffle_f32x4(c, d, 0xdd)};
    for (int k = 0; k < 4; ++k) {
      if (stream) _mm512_stream_ps(out + 16 * k, v[k]);
      else _mm512_storeu_ps(out + 16 * k, v[k]);
    }
    return;
  }
  alignas(64) float bx[kBlock], by[kBlock], bz[kBlock], bw[kBlock];
  _mm512_store_ps(bx, x);
  _mm512_store_ps(by, y);
  _mm512_store_ps(bz, z);
  _mm512_store_ps(bw, w);
  for (uint32_t i = 0; i < count; ++i) {
    out[stride * i + 0] = bx[i];
    out[stride * i + 1] = by[i];
    out[stride * i + 2] = bz[i];
    out[stride * i + 3] = bw[i];
  }
}

// Quantises 16 unit vectors (w: 0 for normals) in a packed encoding and
// stores `count` (kernel.h, StorePackedWords); `stream`: a contiguous
// stream, 64-byte aligned (Args), whose whole blocks are whole lines.
SKINFFD_HOT void StorePacked16(__m512 x, __m512 y, __m512 z, __m512 w, uint32_t encoding, uint8_t* out, size_t stride,
                               uint32_t count, bool stream) {
  auto store = [&](uint8_t* line, __m512i v) {
    if (stream) _mm512_stream_si512(reinterpret_cast<__m512i*>(line), v);
    else _mm512_storeu_si512(line, v);
  };
  // No clamp to [-1, 1]: the kernel's unit vectors are within 2^-22 of
  // length 1, so |v| * 32767 rounds to nearest at most 32767 (511 for 10
  // bits), whatever the caller's MXCSR rounding mode (rounding is fixed in
  // the instruction; rounded up, 32767.01 would wrap to -32768); w is +-1
  // exactly; a NaN converts to 0x80000000, whose field bits are 0.
  const __m512 one = _mm512_set1_ps(1.0f);
  const __m512 scale = _mm512_set1_ps(encoding == 1 ? 32767.0f : 511.0f);
  auto q = [&](__m512 v, __m512 s) {
    return _mm512_cvt_roundps_epi32(_mm512_mul_ps(v, s), _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  };
  const __m512i qx = q(x, scale), qy = q(y, scale), qz = q(z, scale);
  const __m512i qw = q(w, encoding == 1 ? scale : one);
  __m512i w0, w1 = _mm512_setzero_si512();
  if (encoding == 1) {
    const __m512i low16 = _mm512_set1_epi32(0xffff);
    w0 = _mm512_or_si512(_mm512_and_si512(qx, low16), _mm512_slli_epi32(qy, 16));
    w1 = _mm512_or_si512(_mm512_and_si512(qz, low16), _mm512_slli_epi32(qw, 16));
  } else {
    const __m512i low10 = _mm512_set1_epi32(0x3ff);
    const __m512i xy = _mm512_or_si512(_mm512_and_si512(qx, low10), _mm512_slli_epi32(_mm512_and_si512(qy, low10), 10));
    const __m512i zw = _mm512_or_si512(_mm512_slli_epi32(_mm512_and_si512(qz, low10), 20), _mm512_slli_epi32(qw, 30));
    w0 = _mm512_or_si512(xy, zw);
  }
  // A whole block into a stream of its own (8 or 4 bytes a vertex): whole
  // lines, the words interleaved in registers (2 permutes for snorm16 x 4).
  if (count == kBlock && encoding == 1 && stride == 8) {
    const __m512i lo = _mm512_set_epi32(23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
    const __m512i hi = _mm512_add_epi32(lo, _mm512_set1_epi32(8));
    store(out, _mm512_permutex2var_epi32(w0, lo, w1));
    store(out + 64, _mm512_permutex2var_epi32(w0, hi, w1));
    return;
  }
  if (count == kBlock && encoding == 2 && stride == 4) {
    store(out, w0);
    return;
  }
  alignas(64) uint32_t word0[kBlock], word1[kBlock];
  _mm512_store_si512(word0, w0);
  _mm512_store_si512(word1, w1);
  StorePackedWords(word0, word1, count, encoding, out, stride);
}

// snorm16 x | y pairs split by shifts (sign-extending), z widened.
SKINFFD_HOT void DecodeSnorm16(const uint32_t* xy_row, const int16_t* z_row, __m512* x, __m512* y, __m512* z) {
  const __m512i xy = _mm512_load_si512(xy_row);
  *x = _mm512_cvtepi32_ps(_mm512_srai_epi32(_mm512_slli_epi32(xy, 16), 16));
  *y = _mm512_cvtepi32_ps(_mm512_srai_epi32(xy, 16));
  *z = _mm512_cvtepi32_ps(_mm512_cvtepi16_epi32(_mm256_load_si256(reinterpret_cast<const __m256i*>(z_row))));
}

// 1/|v| for 16 vectors: 14-bit estimate and one Newton step (~23 bits); 0
// for a zero vector.
SKINFFD_HOT __m512 InverseLength(__m512 x, __m512 y, __m512 z) {
  const __m512 len2 = _mm512_fmadd_ps(z, z, _mm512_fmadd_ps(y, y, _mm512_mul_ps(x, x)));
  const __mmask16 nonzero = _mm512_cmp_ps_mask(len2, _mm512_setzero_ps(), _CMP_GT_OQ);
  const __m512 y0 = _mm512_maskz_rsqrt14_ps(nonzero, len2);
  const __m512 half_len2_y0 = _mm512_mul_ps(_mm512_mul_ps(_mm512_set1_ps(0.5f), len2), y0);
  return _mm512_mul_ps(y0, _mm512_fnmadd_ps(half_len2_y0, y0, _mm512_set1_ps(1.5f)));
}

// Block b's active FFD entries (ForEachActiveEntry) added to its positions,
// normals and tangents: float deltas, or halves (vcvtph2ps) times their
// group's scale (kernel.h).
template <bool kHalf, bool kNormals, bool kTangents>
SKINFFD_HOT void AddEntries(const Args& a, uint32_t b, __m512& px, __m512& py, __m512& pz, __m512& nx, __m512& ny,
                            __m512& nz, __m512& tx, __m512& ty, __m512& tz) {
  const size_t delta_entry = DeltaEntryValues(a);
  ForEachActiveEntry(a, b, [&](uint32_t e, const ActiveBasis& basis) SKINFFD_LAMBDA_HOT {
    const size_t first = e * delta_entry;
    auto row = [&](int r) {
      if constexpr (kHalf)
        return _mm512_cvtph_ps(_mm256_load_si256(reinterpret_cast<const __m256i*>(a.deltas_half + first + r * kBlock)));
      else
        return _mm512_load_ps(a.deltas + first + r * kBlock);
    };
    auto weight = [&](int group) { return _mm512_set1_ps(kHalf ? basis.weight[group] : basis.activation); };
    const __m512 ap = weight(0);
    px = _mm512_fmadd_ps(ap, row(0), px);
    py = _mm512_fmadd_ps(ap, row(1), py);
    pz = _mm512_fmadd_ps(ap, row(2), pz);
    if constexpr (kNormals) {
      const __m512 an = weight(1);
      nx = _mm512_fmadd_ps(an, row(3), nx);
      ny = _mm512_fmadd_ps(an, row(4), ny);
      nz = _mm512_fmadd_ps(an, row(5), nz);
    }
    if constexpr (kTangents) {
      const __m512 at = weight(2);
      tx = _mm512_fmadd_ps(at, row(6), tx);
      ty = _mm512_fmadd_ps(at, row(7), ty);
      tz = _mm512_fmadd_ps(at, row(8), tz);
    }
  });
}

template <int kMode, bool kNormals, bool kTangents, uint32_t kK>
void Run(const Args& a, uint32_t block_begin, uint32_t block_end) {
  constexpr uint32_t kJointBits = 8, kPerRow = 32 / kJointBits;  // J <= 64: u8 indices
  constexpr uint32_t kJointRows = (kK + kPerRow - 1) / kPerRow, kWeightRows = (kK + 1) / 2;
  const Fetch<kMode> fetch{a.skin};
  const __m512i low16 = _mm512_set1_epi32(0xffff);
  for (uint32_t b = block_begin; b < block_end; ++b) {
    const uint32_t* jb = a.joints + size_t(b) * kJointRows * kBlock;
    const uint32_t* wb = a.weights + size_t(b) * kWeightRows * kBlock;
    // Joints and weights of every slot first, then the blend entry by entry:
    // each accumulator finishes its K multiply-adds in a row, so the table
    // rows of one entry are live at a time, not all 12 (fewer spills; 9%
    // faster at J = 32, K = 4 than slot by slot, measured).
    __m512i j[kK];
    __m512 w[kK];
#pragma GCC unroll 8
    for (uint32_t s = 0; s < kK; ++s) {  // unrolled: kK is a constant
      const __m512i joint_row = _mm512_load_si512(jb + s / kPerRow * kBlock);
      j[s] = s % kPerRow == 0 ? joint_row : _mm512_srli_epi32(joint_row, kJointBits * (s % kPerRow));
      const __m512i weight_row = _mm512_load_si512(wb + s / 2 * kBlock);
      w[s] = _mm512_cvtepi32_ps(s % 2 == 0 ? _mm512_and_si512(weight_row, low16) : _mm512_srli_epi32(weight_row, 16));
    }
    __m512 m[12];
#pragma GCC unroll 12
    for (int e = 0; e < 12; ++e) {
      m[e] = _mm512_mul_ps(w[0], fetch(e, j[0]));
#pragma GCC unroll 8
      for (uint32_t s = 1; s < kK; ++s) m[e] = _mm512_fmadd_ps(w[s], fetch(e, j[s]), m[e]);
    }

    const float* pb = a.positions + size_t(b) * 3 * kBlock;
    __m512 px = _mm512_load_ps(pb), py = _mm512_load_ps(pb + kBlock), pz = _mm512_load_ps(pb + 2 * kBlock);
    __m512 nx = _mm512_setzero_ps(), ny = _mm512_setzero_ps(), nz = _mm512_setzero_ps();
    __m512 tx = _mm512_setzero_ps(), ty = _mm512_setzero_ps(), tz = _mm512_setzero_ps();
    if constexpr (kNormals) DecodeSnorm16(a.normals_xy + size_t(b) * kBlock, a.normals_z + size_t(b) * kBlock, &nx, &ny, &nz);
    if constexpr (kTangents)
      DecodeSnorm16(a.tangents_xy + size_t(b) * kBlock, a.tangents_z + size_t(b) * kBlock, &tx, &ty, &tz);
    if (a.half_deltas) AddEntries<true, kNormals, kTangents>(a, b, px, py, pz, nx, ny, nz, tx, ty, tz);
    else AddEntries<false, kNormals, kTangents>(a, b, px, py, pz, nx, ny, nz, tx, ty, tz);
    const __m512 ox = _mm512_fmadd_ps(m[2], pz, _mm512_fmadd_ps(m[1], py, _mm512_fmadd_ps(m[0], px, m[3])));
    const __m512 oy = _mm512_fmadd_ps(m[6], pz, _mm512_fmadd_ps(m[5], py, _mm512_fmadd_ps(m[4], px, m[7])));
    const __m512 oz = _mm512_fmadd_ps(m[10], pz, _mm512_fmadd_ps(m[9], py, _mm512_fmadd_ps(m[8], px, m[11])));
    const uint32_t first = b * kBlock;
    const uint32_t count = a.vertex_count - first < kBlock ? a.vertex_count - first : kBlock;
    StoreBlock(ox, oy, oz, a.out_positions + a.position_stride * first, a.position_stride, count,
               a.stream_positions);

    if constexpr (kNormals) {
      const __m512 rx = _mm512_fmadd_ps(m[2], nz, _mm512_fmadd_ps(m[1], ny, _mm512_mul_ps(m[0], nx)));
      const __m512 ry = _mm512_fmadd_ps(m[6], nz, _mm512_fmadd_ps(m[5], ny, _mm512_mul_ps(m[4], nx)));
      const __m512 rz = _mm512_fmadd_ps(m[10], nz, _mm512_fmadd_ps(m[9], ny, _mm512_mul_ps(m[8], nx)));
      const __m512 inv = InverseLength(rx, ry, rz);
      if (a.normal_encoding != 0) {
        StorePacked16(_mm512_mul_ps(rx, inv), _mm512_mul_ps(ry, inv), _mm512_mul_ps(rz, inv), _mm512_setzero_ps(),
                      a.normal_encoding, a.out_normals_packed + a.normal_packed_stride * first, a.normal_packed_stride,
                      count, a.stream_normals);
      } else {
        StoreBlock(_mm512_mul_ps(rx, inv), _mm512_mul_ps(ry, inv), _mm512_mul_ps(rz, inv),
                   a.out_normals + a.normal_stride * first, a.normal_stride, count, a.stream_normals);
      }
    }
    if constexpr (kTangents) {
      const __m512 rx = _mm512_fmadd_ps(m[2], tz, _mm512_fmadd_ps(m[1], ty, _mm512_mul_ps(m[0], tx)));
      const __m512 ry = _mm512_fmadd_ps(m[6], tz, _mm512_fmadd_ps(m[5], ty, _mm512_mul_ps(m[4], tx)));
      const __m512 rz = _mm512_fmadd_ps(m[10], tz, _mm512_fmadd_ps(m[9], ty, _mm512_mul_ps(m[8], tx)));
      const __m512 inv = InverseLength(rx, ry, rz);
      const __m512 w = _mm512_mask_blend_ps(__mmask16(a.tangent_signs[b]), _mm512_set1_ps(1.0f), _mm512_set1_ps(-1.0f));
      if (a.tangent_encoding != 0) {
        StorePacked16(_mm512_mul_ps(rx, inv), _mm512_mul_ps(ry, inv), _mm512_mul_ps(rz, inv), w, a.tangent_encoding,
                      a.out_tangents_packed + a.tangent_packed_stride * first, a.tangent_packed_stride, count,
                      a.stream_tangents);
      } else {
        StoreBlock4(_mm512_mul_ps(rx, inv), _mm512_mul_ps(ry, inv), _mm512_mul_ps(rz, inv), w,
                    a.out_tangents + a.tangent_stride * first, a.tangent_stride, count, a.stream_tangents);
      }
    }
  }
}

template <int kMode>
void RunMode(const Args& a, uint32_t block_begin, uint32_t block_end) {
  DispatchInfluences(a.influences, [&](auto k) {
    if (a.tangents_xy != nullptr) Run<kMode, true, true, decltype(k)::value>(a, block_begin, block_end);
    else if (a.normals_xy != nullptr) Run<kMode, true, false, decltype(k)::value>(a, block_begin, block_end);
    else Run<kMode, false, false, decltype(k)::value>(a, block_begin, block_end);
  });
}

// Zeroes zmm16-31 (which vzeroupper leaves alone) and the upper halves of
// zmm0-15. A nonzero upper zmm16-31 keeps the core in its "dirty upper"
// state, in which every legacy-SSE instruction afterwards pays a merge: the
// caller's own code ran about 6x slower after a Run (forward kinematics of
// 32 joints: 14.6 us instead of 1.6, measured), until this was added.
inline void ClearUpperState() {
  asm volatile(
      "vpxord %%xmm16, %%xmm16, %%xmm16\n\tvpxord %%xmm17, %%xmm17, %%xmm17\n\t"
      "vpxord %%xmm18, %%xmm18, %%xmm18\n\tvpxord %%xmm19, %%xmm19, %%xmm19\n\t"
      "vpxord %%xmm20, %%xmm20, %%xmm20\n\tvpxord %%xmm21, %%xmm21, %%xmm21\n\t"
      "vpxord %%xmm22, %%xmm22, %%xmm22\n\tvpxord %%xmm23, %%xmm23, %%xmm23\n\t"
      "vpxord %%xmm24, %%xmm24, %%xmm24\n\tvpxord %%xmm25, %%xmm25, %%xmm25\n\t"
      "vpxord %%xmm26, %%xmm26, %%xmm26\n\tvpxord %%xmm27, %%xmm27, %%xmm27\n\t"
      "vpxord %%xmm28, %%xmm28, %%xmm28\n\tvpxord %%xmm29, %%xmm29, %%xmm29\n\t"
      "vpxord %%xmm30, %%xmm30, %%xmm30\n\tvpxord %%xmm31, %%xmm31, %%xmm31\n\t"
      "vzeroupper" ::
          : "xmm16", "xmm17", "xmm18", "xmm19", "xmm20", "xmm21", "xmm22", "xmm23", "xmm24", "xmm25", "xmm26",
            "xmm27", "xmm28", "xmm29", "xmm30", "xmm31");
}

}  // namespace

void RunAvx512(const Args& a, uint32_t block_begin, uint32_t block_end) {
  if (a.joint_count <= 16) RunMode<kPermute16>(a, block_begin, block_end);
  else if (a.joint_count <= 32) RunMode<kPermute32>(a, block_begin, block_end);
  else RunMode<kPermute64>(a, block_begin, block_end);
  if (a.stream_positions || a.stream_normals || a.stream_tangents) _mm_sfence();
  ClearUpperState();
}

}  // namespace skinffd::runtime::kernel
