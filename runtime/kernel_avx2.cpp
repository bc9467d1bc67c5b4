// SPDX-License-Identifier: MIT
// AVX2 + FMA kernel, compiled with -mavx2 -mfma (see runtime/CMakeLists.txt)
// and only called after a CPU feature check.
//
// Unlike the AVX-512 kernel it blends one vertex at a time ("AoS"): AVX2 has
// no two-source permute and its gathers are slow (the SoA kernel with
// gathers ran at 115 M vertices/s at J = 32, K = 4 on the development
// machine), while here every fetch is a plain load, for any J:
//  - the skin table is per joint: 16 floats, columns c0 | c1 and c2 | c3 of
//    the 3x4 matrix (each (m0c, m1c, m2c, 0)) in two 8-float halves;
//  - per influence: A += w * [c0 | c1], B += w * [c2 | c3] (2 FMAs, the
//    table as memory operand, the weight a broadcast load);
//  - position: A * [x x x x | y y y y] + B * [z z z z | 1 1 1 1], then the
//    two 128-bit halves added: (x', y', z', 0). The normal likewise, with 0
//    for the translation column; normals are then normalised 8 at a time in
//    SoA (transpose, rsqrt and one Newton step, interleave);
//  - per block, weights are converted to floats and the FFD deltas of the
//    block's entries added in SoA first, 16 lanes (two halves) at a time in
//    registers, into small stack buffers.
// Output: positions by one 16-byte store per vertex for packed xyz (the 4th
// float is overwritten by the next vertex) and a 3-float masked store for the
// last vertex of a block and other strides, so nothing outside a vertex's own
// 3 floats is ever written; normals as 8-vertex lines. No streaming stores at
// this level.
#include <immintrin.h>

#include "runtime/kernel.h"

namespace skinffd::runtime::kernel {
namespace {

// Joint index of slot s of lane i: a byte load (u8 indices; bytes may alias
// anything), or a shift of the u32 (u16 indices).
template <uint32_t kJointBits>
inline uint32_t JointAt(const uint32_t* jb, uint32_t s, uint32_t i) {
  constexpr uint32_t kPerRow = 32 / kJointBits;
  const uint32_t* word = jb + s / kPerRow * kBlock + i;
  if constexpr (kJointBits == 8) return reinterpret_cast<const uint8_t*>(word)[s % kPerRow];
  else return (*word >> (16 * (s % kPerRow))) & 0xffffu;
}

inline __m128 SumHalves(__m256 v) { return _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1)); }

// The block's FFD: moved[r] = src_r + sum_e a_e * delta_e row r over entries
// [entry_begin, entry_end) with a_e != 0, for rows [kFirst, kFirst + kRows);
// rows 0..2 (positions) from `positions`, rows 3..5 (normals) and 6..8
// (tangents) from moved itself. All rows of both halves are accumulated at
// once (12 registers at kRows = 6), so an entry's activation is looked up
// and tested once per call; tangents take a second call, since 9 rows would
// not fit the 16 registers.
template <uint32_t kFirst, uint32_t kRows>
inline void AddDeltas(const Args& a, uint32_t entry_begin, uint32_t entry_end, const float* positions,
                      float (*moved)[kBlock]) {
  const size_t delta_entry = a.DeltaEntryFloats();
  __m256 v[kRows][2];
  for (uint32_t r = 0; r < kRows; ++r)
    for (uint32_t h = 0; h < 2; ++h)
      v[r][h] = _mm256_load_ps((kFirst + r < 3 ? positions + (kFirst + r) * kBlock : moved[kFirst + r]) + 8 * h);
  for (uint32_t e = entry_begin; e < entry_end; ++e) {
    const float angle = a.activations[a.delta_basis[e]];
    if (angle == 0.0f) continue;
    const __m256 w = _mm256_set1_ps(angle);
    const float* dd = a.deltas + e * delta_entry + kFirst * kBlock;
    for (uint32_t r = 0; r < kRows; ++r)
      for (uint32_t h = 0; h < 2; ++h) v[r][h] = _mm256_fmadd_ps(w, _mm256_load_ps(dd + r * kBlock + 8 * h), v[r][h]);
  }
  for (uint32_t r = 0; r < kRows; ++r)
    for (uint32_t h = 0; h < 2; ++h) _mm256_store_ps(moved[kFirst + r] + 8 * h, v[r][h]);
}

// snorm16 x | y pairs split by shifts (sign-extending), z widened: rows
// x, y, z of a block's normals or tangents as floats.
inline void DecodeSnorm16(const uint32_t* xy_row, const int16_t* z_row, float (*rows)[kBlock]) {
  for (uint32_t h = 0; h < kBlock; h += 8) {
    const __m256i xy = _mm256_load_si256(reinterpret_cast<const __m256i*>(xy_row + h));
    _mm256_store_ps(&rows[0][h], _mm256_cvtepi32_ps(_mm256_srai_epi32(_mm256_slli_epi32(xy, 16), 16)));
    _mm256_store_ps(&rows[1][h], _mm256_cvtepi32_ps(_mm256_srai_epi32(xy, 16)));
    _mm256_store_ps(&rows[2][h],
                    _mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(_mm_load_si128(reinterpret_cast<const __m128i*>(z_row + h)))));
  }
}

// Normalises 8 normals held as (x, y, z, 0) rows and writes `count` of them
// to a strided output: a transpose to SoA, rsqrt and one Newton step (~22
// bits; 0 for a zero normal), and for packed xyz the 9-shuffle interleave.
// 8 vectors held as (x, y, z, 0) rows, transposed to SoA and normalised:
// rsqrt and one Newton step (~22 bits; 0 for a zero vector).
inline void UnitSoa(const float (*rows)[4], __m256* xo, __m256* yo, __m256* zo) {
  const __m256 r0 = _mm256_loadu2_m128(rows[4], rows[0]), r1 = _mm256_loadu2_m128(rows[5], rows[1]);
  const __m256 r2 = _mm256_loadu2_m128(rows[6], rows[2]), r3 = _mm256_loadu2_m128(rows[7], rows[3]);
  const __m256 t0 = _mm256_unpacklo_ps(r0, r1), t1 = _mm256_unpackhi_ps(r0, r1);
  const __m256 t2 = _mm256_unpacklo_ps(r2, r3), t3 = _mm256_unpackhi_ps(r2, r3);
  const __m256 x = _mm256_shuffle_ps(t0, t2, 0x44), y = _mm256_shuffle_ps(t0, t2, 0xee),
               z = _mm256_shuffle_ps(t1, t3, 0x44);
  const __m256 len2 = _mm256_fmadd_ps(z, z, _mm256_fmadd_ps(y, y, _mm256_mul_ps(x, x)));
  const __m256 y0 = _mm256_and_ps(_mm256_rsqrt_ps(len2), _mm256_cmp_ps(len2, _mm256_setzero_ps(), _CMP_GT_OQ));
  const __m256 half_len2_y0 = _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(0.5f), len2), y0);
  const __m256 inv = _mm256_mul_ps(y0, _mm256_fnmadd_ps(half_len2_y0, y0, _mm256_set1_ps(1.5f)));
  *xo = _mm256_mul_ps(x, inv);
  *yo = _mm256_mul_ps(y, inv);
  *zo = _mm256_mul_ps(z, inv);
}

// Quantises 8 SoA unit vectors (w: null for normals) in a packed encoding
// and stores `count` (kernel.h, StorePackedWords).
inline void StorePacked8(__m256 x, __m256 y, __m256 z, const __m256* w, uint32_t encoding, uint8_t* out,
                         size_t stride, uint32_t count) {
  const __m256 one = _mm256_set1_ps(1.0f), minus_one = _mm256_set1_ps(-1.0f);
  const __m256 scale = _mm256_set1_ps(encoding == 1 ? 32767.0f : 511.0f);
  auto q = [&](__m256 v, __m256 s) {
    return _mm256_cvtps_epi32(_mm256_mul_ps(_mm256_max_ps(_mm256_min_ps(v, one), minus_one), s));
  };
  const __m256i qx = q(x, scale), qy = q(y, scale), qz = q(z, scale);
  const __m256i qw = w != nullptr ? q(*w, encoding == 1 ? scale : one) : _mm256_setzero_si256();
  alignas(32) uint32_t word0[8], word1[8];
  if (encoding == 1) {
    const __m256i low16 = _mm256_set1_epi32(0xffff);
    _mm256_store_si256(reinterpret_cast<__m256i*>(word0),
                       _mm256_or_si256(_mm256_and_si256(qx, low16), _mm256_slli_epi32(qy, 16)));
    _mm256_store_si256(reinterpret_cast<__m256i*>(word1),
                       _mm256_or_si256(_mm256_and_si256(qz, low16), _mm256_slli_epi32(qw, 16)));
  } else {
    const __m256i low10 = _mm256_set1_epi32(0x3ff);
    const __m256i xy =
        _mm256_or_si256(_mm256_and_si256(qx, low10), _mm256_slli_epi32(_mm256_and_si256(qy, low10), 10));
    const __m256i zw =
        _mm256_or_si256(_mm256_slli_epi32(_mm256_and_si256(qz, low10), 20), _mm256_slli_epi32(qw, 30));
    _mm256_store_si256(reinterpret_cast<__m256i*>(word0), _mm256_or_si256(xy, zw));
  }
  StorePackedWords(word0, word1, count, encoding, out, stride);
}

// Normalises 8 tangents held as (x, y, z, 0) rows and writes `count` of them
// with their handedness (bit i of `signs`: -1) as x, y, z, w: packed when
// `encoding` is not 0, for contiguous xyzw the 4x8 transpose back, else a
// strided scalar store.
inline void StoreUnitTangents(const float (*rows)[4], uint32_t signs, float* out, size_t stride, uint32_t count,
                              uint32_t encoding, uint8_t* packed, size_t packed_stride) {
  __m256 x, y, z;
  UnitSoa(rows, &x, &y, &z);
  const __m256i bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
  const __m256i set = _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32(int(signs)), bit), bit);
  const __m256 w = _mm256_blendv_ps(_mm256_set1_ps(1.0f), _mm256_set1_ps(-1.0f), _mm256_castsi256_ps(set));
  if (encoding != 0) {
    StorePacked8(x, y, z, &w, encoding, packed, packed_stride, count);
    return;
  }
  if (stride == 4 && count == 8) {
    const __m256 t0 = _mm256_unpacklo_ps(x, y), t1 = _mm256_unpackhi_ps(x, y);
    const __m256 t2 = _mm256_unpacklo_ps(z, w), t3 = _mm256_unpackhi_ps(z, w);
    const __m256 v0 = _mm256_shuffle_ps(t0, t2, 0x44), v1 = _mm256_shuffle_ps(t0, t2, 0xee);
    const __m256 v2 = _mm256_shuffle_ps(t1, t3, 0x44), v3 = _mm256_shuffle_ps(t1, t3, 0xee);
    // v0 = vertices 0 | 4, v1 = 1 | 5, v2 = 2 | 6, v3 = 3 | 7.
    _mm256_storeu_ps(out, _mm256_permute2f128_ps(v0, v1, 0x20));
    _mm256_storeu_ps(out + 8, _mm256_permute2f128_ps(v2, v3, 0x20));
    _mm256_storeu_ps(out + 16, _mm256_permute2f128_ps(v0, v1, 0x31));
    _mm256_storeu_ps(out + 24, _mm256_permute2f128_ps(v2, v3, 0x31));
    return;
  }
  alignas(32) float bx[8], by[8], bz[8], bw[8];
  _mm256_store_ps(bx, x);
  _mm256_store_ps(by, y);
  _mm256_store_ps(bz, z);
  _mm256_store_ps(bw, w);
  for (uint32_t i = 0; i < count; ++i) {
    out[stride * i + 0] = bx[i];
    out[stride * i + 1] = by[i];
    out[stride * i + 2] = bz[i];
    out[stride * i + 3] = bw[i];
  }
}

inline void StoreUnitNormals(const float (*rows)[4], float* out, size_t stride, uint32_t count, uint32_t encoding,
                             uint8_t* packed, size_t packed_stride) {
  __m256 x, y, z;
  UnitSoa(rows, &x, &y, &z);
  if (encoding != 0) {
    StorePacked8(x, y, z, nullptr, encoding, packed, packed_stride, count);
    return;
  }
  if (stride == 3 && count == 8) {
    const __m256 rxy = _mm256_shuffle_ps(x, y, _MM_SHUFFLE(2, 0, 2, 0));
    const __m256 ryz = _mm256_shuffle_ps(y, z, _MM_SHUFFLE(3, 1, 3, 1));
    const __m256 rzx = _mm256_shuffle_ps(z, x, _MM_SHUFFLE(3, 1, 2, 0));
    const __m256 r03 = _mm256_shuffle_ps(rxy, rzx, _MM_SHUFFLE(2, 0, 2, 0));
    const __m256 r14 = _mm256_shuffle_ps(ryz, rxy, _MM_SHUFFLE(3, 1, 2, 0));
    const __m256 r25 = _mm256_shuffle_ps(rzx, ryz, _MM_SHUFFLE(3, 1, 3, 1));
    _mm256_storeu_ps(out, _mm256_permute2f128_ps(r03, r14, 0x20));
    _mm256_storeu_ps(out + 8, _mm256_permute2f128_ps(r25, r03, 0x30));
    _mm256_storeu_ps(out + 16, _mm256_permute2f128_ps(r14, r25, 0x31));
    return;
  }
  alignas(32) float bx[8], by[8], bz[8];
  _mm256_store_ps(bx, x);
  _mm256_store_ps(by, y);
  _mm256_store_ps(bz, z);
  StoreStrided(bx, by, bz, count, out, stride);
}

template <bool kNormals, bool kTangents, uint32_t kK, uint32_t kJointBits>
void Run(const Args& a, uint32_t block_begin, uint32_t block_end) {
  constexpr uint32_t kPerRow = 32 / kJointBits;
  constexpr uint32_t kJointRows = (kK + kPerRow - 1) / kPerRow, kWeightRows = (kK + 1) / 2;
  const __m256i low16 = _mm256_set1_epi32(0xffff);
  const __m256 one_high = _mm256_setr_ps(0, 0, 0, 0, 1, 1, 1, 1);
  const __m128i xyz_mask = _mm_setr_epi32(-1, -1, -1, 0);
  alignas(32) float weights[kK][kBlock];
  alignas(32) float moved[9][kBlock];  // positions, normals, tangents after the FFD (SoA)
  // Skinned normals (x, y, z, 0) per vertex, normalised 8 at a time in SoA:
  // a dot product per vertex would sit on a long latency chain.
  alignas(32) float normals[kBlock][4] = {};
  alignas(32) float tangents[kBlock][4] = {};
  for (uint32_t b = block_begin; b < block_end; ++b) {
    const uint32_t* jb = a.joints + size_t(b) * kJointRows * kBlock;
    const uint32_t* wb = a.weights + size_t(b) * kWeightRows * kBlock;
    for (uint32_t s = 0; s < kK; s += 2)
      for (uint32_t h = 0; h < kBlock; h += 8) {
        const __m256i pair = _mm256_load_si256(reinterpret_cast<const __m256i*>(wb + s / 2 * kBlock + h));
        _mm256_store_ps(&weights[s][h], _mm256_cvtepi32_ps(_mm256_and_si256(pair, low16)));
        if (s + 1 < kK) _mm256_store_ps(&weights[s + 1][h], _mm256_cvtepi32_ps(_mm256_srli_epi32(pair, 16)));
      }
    const float* pb = a.positions + size_t(b) * 3 * kBlock;
    uint32_t entry_begin, entry_end;
    a.DeltaEntries(b, &entry_begin, &entry_end);
    // A block no basis function moves reads its positions in place.
    const float* px = entry_begin < entry_end ? moved[0] : pb;
    const float* py = px + kBlock;
    const float* pz = px + 2 * kBlock;
    if constexpr (kNormals) DecodeSnorm16(a.normals_xy + size_t(b) * kBlock, a.normals_z + size_t(b) * kBlock, moved + 3);
    if constexpr (kTangents)
      DecodeSnorm16(a.tangents_xy + size_t(b) * kBlock, a.tangents_z + size_t(b) * kBlock, moved + 6);
    if (entry_begin < entry_end) {
      AddDeltas<0, kNormals ? 6 : 3>(a, entry_begin, entry_end, pb, moved);
      if constexpr (kTangents) AddDeltas<6, 3>(a, entry_begin, entry_end, pb, moved);
    }

    const uint32_t first = b * kBlock;
    const uint32_t count = a.vertex_count - first < kBlock ? a.vertex_count - first : kBlock;
    float* out_p = a.out_positions + a.position_stride * first;
    float* out_n = kNormals && a.out_normals != nullptr ? a.out_normals + a.normal_stride * first : nullptr;
    for (uint32_t i = 0; i < count; ++i) {
      __m256 m01 = _mm256_setzero_ps(), m23 = _mm256_setzero_ps();
#pragma GCC unroll 8
      for (uint32_t s = 0; s < kK; ++s) {
        const float* column = a.skin_columns + 16 * size_t(JointAt<kJointBits>(jb, s, i));
        const __m256 w = _mm256_broadcast_ss(&weights[s][i]);
        m01 = _mm256_fmadd_ps(w, _mm256_load_ps(column), m01);
        m23 = _mm256_fmadd_ps(w, _mm256_load_ps(column + 8), m23);
      }
      const __m256 xy = _mm256_blend_ps(_mm256_broadcast_ss(px + i), _mm256_broadcast_ss(py + i), 0xf0);
      const __m256 z1 = _mm256_blend_ps(_mm256_broadcast_ss(pz + i), one_high, 0xf0);
      const __m128 p = SumHalves(_mm256_fmadd_ps(m23, z1, _mm256_mul_ps(m01, xy)));
      // Packed output: the 4th float lands on the next vertex's x, which that
      // vertex then writes; the block's last vertex writes exactly 3.
      const bool whole = a.position_stride == 3 && i + 1 < count;
      if (whole) _mm_storeu_ps(out_p + 3 * i, p);
      else _mm_maskstore_ps(out_p + a.position_stride * i, xyz_mask, p);

      if constexpr (kNormals) {
        const __m256 nxy = _mm256_blend_ps(_mm256_broadcast_ss(&moved[3][i]), _mm256_broadcast_ss(&moved[4][i]), 0xf0);
        const __m256 nz0 = _mm256_blend_ps(_mm256_broadcast_ss(&moved[5][i]), _mm256_setzero_ps(), 0xf0);
        _mm_store_ps(normals[i], SumHalves(_mm256_fmadd_ps(m23, nz0, _mm256_mul_ps(m01, nxy))));
      }
      if constexpr (kTangents) {
        const __m256 txy = _mm256_blend_ps(_mm256_broadcast_ss(&moved[6][i]), _mm256_broadcast_ss(&moved[7][i]), 0xf0);
        const __m256 tz0 = _mm256_blend_ps(_mm256_broadcast_ss(&moved[8][i]), _mm256_setzero_ps(), 0xf0);
        _mm_store_ps(tangents[i], SumHalves(_mm256_fmadd_ps(m23, tz0, _mm256_mul_ps(m01, txy))));
      }
    }
    if constexpr (kNormals)
      for (uint32_t h = 0; h < count; h += 8)
        StoreUnitNormals(normals + h, out_n != nullptr ? out_n + a.normal_stride * h : nullptr, a.normal_stride,
                         count - h < 8 ? count - h : 8, a.normal_encoding,
                         a.normal_encoding != 0 ? a.out_normals_packed + a.normal_packed_stride * (first + h) : nullptr,
                         a.normal_packed_stride);
    if constexpr (kTangents)
      for (uint32_t h = 0; h < count; h += 8)
        StoreUnitTangents(tangents + h, uint32_t(a.tangent_signs[b]) >> h,
                          a.out_tangents != nullptr ? a.out_tangents + a.tangent_stride * (first + h) : nullptr,
                          a.tangent_stride, count - h < 8 ? count - h : 8, a.tangent_encoding,
                          a.tangent_encoding != 0 ? a.out_tangents_packed + a.tangent_packed_stride * (first + h) : nullptr,
                          a.tangent_packed_stride);
  }
}

}  // namespace

void RunAvx2(const Args& a, uint32_t block_begin, uint32_t block_end) {
  DispatchInfluences(a.influences, [&](auto k) {
    constexpr uint32_t kK = decltype(k)::value;
    if (a.tangents_xy != nullptr) {  // tangents come with normals (Evaluator::Validate)
      if (a.joint_bits == 8) Run<true, true, kK, 8>(a, block_begin, block_end);
      else Run<true, true, kK, 16>(a, block_begin, block_end);
    } else if (a.normals_xy != nullptr) {
      if (a.joint_bits == 8) Run<true, false, kK, 8>(a, block_begin, block_end);
      else Run<true, false, kK, 16>(a, block_begin, block_end);
    } else {
      if (a.joint_bits == 8) Run<false, false, kK, 8>(a, block_begin, block_end);
      else Run<false, false, kK, 16>(a, block_begin, block_end);
    }
  });
}

}  // namespace skinffd::runtime::kernel
