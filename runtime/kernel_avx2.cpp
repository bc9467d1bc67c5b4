// SPDX-License-Identifier: MIT
// AVX2 + FMA kernel, compiled with -mavx2 -mfma (see runtime/CMakeLists.txt)
// and only called after a CPU feature check.
//
// Unlike the AVX-512 kernel it blends one vertex at a time ("AoS"): AVX2 has
// no two-source permute and its gathers are slow (the SoA kernel with
// gathers ran at 115 M vertices/s at J = 32, K = 4 on the development
// machine), while here every fetch is a plain load, for any J:
//  - the skin table is per joint: 16 floats, the 3x4 matrix's 12 entries
//    column by column (m00 m10 m20 m01 | m11 m21 m02 m12 | m22 m03 m13 m23)
//    and 4 zeros, so a joint is one cache line;
//  - per influence: w * entries 0..7 and w * entries 8..15 (two 8-lane
//    multiply-adds with the table as memory operand, one register holding
//    the weight for both; the zeros' lanes are dropped), a multiply for
//    the first influence, chained (BlendVertex). The weight is broadcast
//    from the 8 vertices' weights in a register by two shuffles
//    (BroadcastLane), not loaded: the blend is bound by loads (16 a vertex
//    at K = 4 with broadcast loads), and this took 100k vertices at
//    J = 32, K = 4 from 292-298 to 333-339 M/s (alternated with the
//    previous binary, shared AMD EPYC guest). Each joint index read as a
//    u32 word and split by shifts instead of a byte load each measured the
//    same;
//  - vertices j and j + 4 are blended together and stored as 3 pairs of
//    4-entry chunks, so the matrices come out of the block buffer as whole
//    vectors and 8 in-lane shuffles transpose a chunk for 8 vertices
//    (ChunkSoa); each column is then multiplied into the position, normal
//    and tangent at once, in SoA. Against (c0 | c1, c2 | c3) columns with a
//    padding lane each, stored per vertex and read back by two-lane loads,
//    the block buffer's round trip is 12 stores, 12 loads and 36 shuffles
//    for 8 vertices instead of 16, 32 (of 128 bits) and 44 (counting an
//    insert from memory as a shuffle). With the next point, this was 4-9%
//    faster on each AVX2 row measured against the padded columns
//    (runtime/README.md, Tried). Applying the matrices per vertex instead (broadcasts, blends
//    and a horizontal add per vector, then a transpose to SoA to
//    normalise) took 429 us for 100k vertices at J = 32, K = 4 against 378
//    for the column layout, and 596 against 469 with tangents (one run,
//    shared AMD EPYC guest);
//  - a block no driver moves is applied straight from the rig (positions
//    in place, normals and tangents decoded in registers: 3 stores fewer
//    for 8 vertices, 6 with tangents); a moved one has its FFD deltas
//    added in SoA first, 16 lanes (two halves) at a time in registers, its
//    normals and tangents decoded straight into them, then stored into a
//    small stack buffer.
// Output: 8-vertex lines (the 9-shuffle interleave for contiguous xyz, the
// 4x8 transpose for xyzw tangents, packed words), or one float (one packed
// word) at a time for other strides and the last partial lines, so nothing
// outside a vertex's own floats or words is ever written. Whole blocks into
// contiguous float buffers, all streamed or all cached, are compiled apart
// from the rest (OutputMode, ApplyBlock), with nothing tested per line, and
// whole blocks into contiguous streams some of which are packed apart again,
// with the encoding tested per line. The 8-vertex lines are streamed
// (non-temporal 32-byte stores) when the Evaluator asks, as the AVX-512
// kernel's are: with a 64-byte aligned output, a block's stores fill whole
// lines.
#include <immintrin.h>

#include <utility>

#include "runtime/kernel.h"

namespace skinffd::runtime::kernel {
namespace {

// The per-block helpers are forced inline (SKINFFD_HOT, kernel.h): GCC kept
// some out of line, and each call then paid a vzeroupper and lost the
// block's registers.

// Joint index of slot s of lane i: a byte load (u8 indices; bytes may alias
// anything), or a shift of the u32 (u16 indices).
template <uint32_t kJointBits>
inline uint32_t JointAt(const uint32_t* jb, uint32_t s, uint32_t i) {
  constexpr uint32_t kPerRow = 32 / kJointBits;
  const uint32_t* word = jb + s / kPerRow * kBlock + i;
  if constexpr (kJointBits == 8) return reinterpret_cast<const uint8_t*>(word)[s % kPerRow];
  else return (*word >> (16 * (s % kPerRow))) & 0xffffu;
}

// Row c (x, y or z) of 8 vertices' snorm16 normals or tangents as floats:
// x | y pairs split by shifts (sign-extending), z widened.
SKINFFD_HOT __m256 DecodedRow(const uint32_t* xy_row, const int16_t* z_row, uint32_t c) {
  if (c == 2)
    return _mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(_mm_load_si128(reinterpret_cast<const __m128i*>(z_row))));
  const __m256i xy = _mm256_load_si256(reinterpret_cast<const __m256i*>(xy_row));
  return _mm256_cvtepi32_ps(_mm256_srai_epi32(c == 0 ? _mm256_slli_epi32(xy, 16) : xy, 16));
}

// Block b's FFD: moved[r] = rig row r + sum_e a_e * delta_e row r over its
// active entries (ForEachActiveEntry), for rows [kFirst, kFirst + kRows):
// positions (0..2), normals (3..5), tangents (6..8), the directions decoded
// straight into the accumulators. All rows of both halves are accumulated
// at once (12 registers at kRows = 6); tangents take a second call, since
// 9 rows would not fit the 16 registers.
template <uint32_t kFirst, uint32_t kRows, bool kHalf>
SKINFFD_HOT void AddDeltas(const Args& a, uint32_t b, float (*moved)[kBlock]) {
  const size_t delta_entry = DeltaEntryValues(a);
  __m256 v[kRows][2];
  for (uint32_t r = 0; r < kRows; ++r)
    for (uint32_t h = 0; h < 2; ++h) {
      const uint32_t row = kFirst + r;
      const size_t vertex = size_t(b) * kBlock + 8 * h;  // the first of the 8
      if (row < 3) v[r][h] = _mm256_load_ps(a.positions + size_t(b) * 3 * kBlock + row * kBlock + 8 * h);
      else if (row < 6) v[r][h] = DecodedRow(a.normals_xy + vertex, a.normals_z + vertex, row - 3);
      else v[r][h] = DecodedRow(a.tangents_xy + vertex, a.tangents_z + vertex, row - 6);
    }
  ForEachActiveEntry(a, b, [&](uint32_t e, const ActiveBasis& basis) SKINFFD_LAMBDA_HOT {
    const size_t first = e * delta_entry + kFirst * kBlock;
    if constexpr (kHalf) {
      __m256 w[kRows / 3];  // per group of 3 rows: the activation times the group's scale
      for (uint32_t g = 0; g < kRows / 3; ++g) w[g] = _mm256_set1_ps(basis.weight[kFirst / 3 + g]);
      for (uint32_t r = 0; r < kRows; ++r)
        for (uint32_t h = 0; h < 2; ++h) {
          const __m128i halves =
              _mm_load_si128(reinterpret_cast<const __m128i*>(a.deltas_half + first + r * kBlock + 8 * h));
          v[r][h] = _mm256_fmadd_ps(w[r / 3], _mm256_cvtph_ps(halves), v[r][h]);
        }
    } else {
      const __m256 w = _mm256_set1_ps(basis.activation);
      for (uint32_t r = 0; r < kRows; ++r)
        for (uint32_t h = 0; h < 2; ++h)
          v[r][h] = _mm256_fmadd_ps(w, _mm256_load_ps(a.deltas + first + r * kBlock + 8 * h), v[r][h]);
    }
  });
  for (uint32_t r = 0; r < kRows; ++r)
    for (uint32_t h = 0; h < 2; ++h) _mm256_store_ps(moved[kFirst + r] + 8 * h, v[r][h]);
}

// Normalises 8 vectors in SoA: rsqrt and one Newton step (~22 bits; 0 for
// a zero vector).
SKINFFD_HOT void Normalise(__m256* x, __m256* y, __m256* z) {
  const __m256 len2 = _mm256_fmadd_ps(*z, *z, _mm256_fmadd_ps(*y, *y, _mm256_mul_ps(*x, *x)));
  const __m256 y0 = _mm256_and_ps(_mm256_rsqrt_ps(len2), _mm256_cmp_ps(len2, _mm256_setzero_ps(), _CMP_GT_OQ));
  const __m256 half_len2_y0 = _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(0.5f), len2), y0);
  const __m256 inv = _mm256_mul_ps(y0, _mm256_fnmadd_ps(half_len2_y0, y0, _mm256_set1_ps(1.5f)));
  *x = _mm256_mul_ps(*x, inv);
  *y = _mm256_mul_ps(*y, inv);
  *z = _mm256_mul_ps(*z, inv);
}

// A 32-byte store, non-temporal when `stream` (the output is then 64-byte
// aligned at each block, so every such store is 32-byte aligned and a
// block's stores fill whole lines).
SKINFFD_HOT void Store8(float* out, __m256 v, bool stream) {
  if (stream) _mm256_stream_ps(out, v);
  else _mm256_storeu_ps(out, v);
}

// Writes lanes [0, count) of 8 SoA 3-vectors to a strided output: for packed
// xyz and 8 lanes the 9-shuffle interleave and three 32-byte stores, else one
// float at a time. Nothing outside the lanes' own 3 floats is written.
SKINFFD_HOT void StoreXyz(__m256 x, __m256 y, __m256 z, float* out, size_t stride, uint32_t count, bool stream) {
  if (stride == 3 && count == 8) {
    const __m256 rxy = _mm256_shuffle_ps(x, y, _MM_SHUFFLE(2, 0, 2, 0));
    const __m256 ryz = _mm256_shuffle_ps(y, z, _MM_SHUFFLE(3, 1, 3, 1));
    const __m256 rzx = _mm256_shuffle_ps(z, x, _MM_SHUFFLE(3, 1, 2, 0));
    const __m256 r03 = _mm256_shuffle_ps(rxy, rzx, _MM_SHUFFLE(2, 0, 2, 0));
    const __m256 r14 = _mm256_shuffle_ps(ryz, rxy, _MM_SHUFFLE(3, 1, 2, 0));
    const __m256 r25 = _mm256_shuffle_ps(rzx, ryz, _MM_SHUFFLE(3, 1, 3, 1));
    Store8(out, _mm256_permute2f128_ps(r03, r14, 0x20), stream);
    Store8(out + 8, _mm256_permute2f128_ps(r25, r03, 0x30), stream);
    Store8(out + 16, _mm256_permute2f128_ps(r14, r25, 0x31), stream);
    return;
  }
  alignas(32) float bx[8], by[8], bz[8];
  _mm256_store_ps(bx, x);
  _mm256_store_ps(by, y);
  _mm256_store_ps(bz, z);
  StoreStrided(bx, by, bz, count, out, stride);
}

// A 32-byte integer store, non-temporal when `stream` (as Store8).
SKINFFD_HOT void Store8i(uint8_t* out, __m256i v, bool stream) {
  if (stream) _mm256_stream_si256(reinterpret_cast<__m256i*>(out), v);
  else _mm256_storeu_si256(reinterpret_cast<__m256i*>(out), v);
}

// Quantises 8 SoA unit vectors (w: null for normals) in a packed encoding
// and stores `count` (kernel.h, StorePackedWords); `stream`: a contiguous
// stream, 64-byte aligned at each block (Args), so its whole vectors are
// 32-byte aligned and a block's fill whole lines.
inline void StorePacked8(__m256 x, __m256 y, __m256 z, const __m256* w, uint32_t encoding, uint8_t* out,
                         size_t stride, uint32_t count, bool stream) {
  // Only the top is clamped (one min): the kernel's unit vectors are within
  // 2^-22 of length 1, so |v| * 32767 rounds to nearest at most 32767 (511
  // for 10 bits), but under a caller's round-up MXCSR mode 32767.01 would
  // become 32768 and wrap to -32768; the bottom needs nothing (-32768 decodes
  // as -1); a NaN converts to 0x80000000, whose field bits are 0.
  const __m256 one = _mm256_set1_ps(1.0f);
  const __m256 scale = _mm256_set1_ps(encoding == 1 ? 32767.0f : 511.0f);
  // min(s, v s): minps returns its second operand when either is NaN, so a
  // NaN stays NaN here (min(v s, s) had made it +1).
  auto q = [&](__m256 v, __m256 s) {
    return _mm256_cvtps_epi32(_mm256_min_ps(s, _mm256_mul_ps(v, s)));
  };
  const __m256i qx = q(x, scale), qy = q(y, scale), qz = q(z, scale);
  const __m256i qw = w != nullptr ? q(*w, encoding == 1 ? scale : one) : _mm256_setzero_si256();
  __m256i w0, w1 = _mm256_setzero_si256();
  if (encoding == 1) {
    const __m256i low16 = _mm256_set1_epi32(0xffff);
    w0 = _mm256_or_si256(_mm256_and_si256(qx, low16), _mm256_slli_epi32(qy, 16));
    w1 = _mm256_or_si256(_mm256_and_si256(qz, low16), _mm256_slli_epi32(qw, 16));
  } else {
    const __m256i low10 = _mm256_set1_epi32(0x3ff);
    const __m256i xy =
        _mm256_or_si256(_mm256_and_si256(qx, low10), _mm256_slli_epi32(_mm256_and_si256(qy, low10), 10));
    const __m256i zw =
        _mm256_or_si256(_mm256_slli_epi32(_mm256_and_si256(qz, low10), 20), _mm256_slli_epi32(qw, 30));
    w0 = _mm256_or_si256(xy, zw);
  }
  // 8 vertices into a stream of their own (8 or 4 bytes a vertex): whole
  // vectors, snorm16 x 4's words interleaved in lanes (unpack), then the
  // 128-bit halves put in vertex order.
  if (count == 8 && encoding == 1 && stride == 8) {
    const __m256i a = _mm256_unpacklo_epi32(w0, w1), b = _mm256_unpackhi_epi32(w0, w1);  // 0 1 | 4 5, 2 3 | 6 7
    Store8i(out, _mm256_permute2x128_si256(a, b, 0x20), stream);
    Store8i(out + 32, _mm256_permute2x128_si256(a, b, 0x31), stream);
    return;
  }
  if (count == 8 && encoding == 2 && stride == 4) {
    Store8i(out, w0, stream);
    return;
  }
  alignas(32) uint32_t word0[8], word1[8];
  _mm256_store_si256(reinterpret_cast<__m256i*>(word0), w0);
  _mm256_store_si256(reinterpret_cast<__m256i*>(word1), w1);
  StorePackedWords(word0, word1, count, encoding, out, stride);
}

// Normalises 8 SoA tangents and writes `count` of them with their
// handedness (bit i of `signs`: -1) as x, y, z, w: packed when `encoding` is
// not 0, for contiguous xyzw the 4x8 transpose, else a strided scalar store.
SKINFFD_HOT void StoreUnitTangents(__m256 x, __m256 y, __m256 z, uint32_t signs, float* out, size_t stride,
                                   uint32_t count, uint32_t encoding, uint8_t* packed, size_t packed_stride,
                                   bool stream) {
  Normalise(&x, &y, &z);
  const __m256i bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
  const __m256i set = _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32(int(signs)), bit), bit);
  const __m256 w = _mm256_blendv_ps(_mm256_set1_ps(1.0f), _mm256_set1_ps(-1.0f), _mm256_castsi256_ps(set));
  if (encoding != 0) {
    StorePacked8(x, y, z, &w, encoding, packed, packed_stride, count, stream);
    return;
  }
  if (stride == 4 && count == 8) {
    const __m256 t0 = _mm256_unpacklo_ps(x, y), t1 = _mm256_unpackhi_ps(x, y);
    const __m256 t2 = _mm256_unpacklo_ps(z, w), t3 = _mm256_unpackhi_ps(z, w);
    const __m256 v0 = _mm256_shuffle_ps(t0, t2, 0x44), v1 = _mm256_shuffle_ps(t0, t2, 0xee);
    const __m256 v2 = _mm256_shuffle_ps(t1, t3, 0x44), v3 = _mm256_shuffle_ps(t1, t3, 0xee);
    // v0 = vertices 0 | 4, v1 = 1 | 5, v2 = 2 | 6, v3 = 3 | 7.
    Store8(out, _mm256_permute2f128_ps(v0, v1, 0x20), stream);
    Store8(out + 8, _mm256_permute2f128_ps(v2, v3, 0x20), stream);
    Store8(out + 16, _mm256_permute2f128_ps(v0, v1, 0x31), stream);
    Store8(out + 24, _mm256_permute2f128_ps(v2, v3, 0x31), stream);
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

SKINFFD_HOT void StoreUnitNormals(__m256 x, __m256 y, __m256 z, float* out, size_t stride, uint32_t count,
                                  uint32_t encoding, uint8_t* packed, size_t packed_stride, bool stream) {
  Normalise(&x, &y, &z);
  if (encoding != 0) StorePacked8(x, y, z, nullptr, encoding, packed, packed_stride, count, stream);
  else StoreXyz(x, y, z, out, stride, count, stream);
}

// Lane kLane of v in every lane: its 128-bit half duplicated (vperm2f128,
// which the compiler shares among that half's 4 lanes), then the lane
// (vpermilps).
template <int kLane>
SKINFFD_HOT __m256 BroadcastLane(__m256 v) {
  const __m256 half = _mm256_permute2f128_ps(v, v, kLane < 4 ? 0x00 : 0x11);
  return _mm256_permute_ps(half, (kLane % 4) * 0x55);
}

// Vertex h + kLane's blended matrix, its 12 entries column by column
// (m00 m10 m20 m01 | m11 m21 m02 m12 in chunk01, m22 m03 m13 m23 in
// chunk2), from its K joints' table rows and its weights (lane kLane of
// ws): a multiply, then K - 1 multiply-adds, for each half. Entries 8..11
// are blended as 8 lanes too (with the table's 4 zeros, dropped at the
// end), so the weight's register serves both halves: a 4-lane product of
// its lower half made GCC copy the register first, one instruction more
// per influence. A chain of multiply-adds instead of pairs summed as a
// tree is one add fewer per pair of influences. Each was 2-3% of a frame
// (runtime/README.md, Tried).
template <int kLane, uint32_t kK, uint32_t kJointBits>
SKINFFD_HOT void BlendVertex(const Args& a, const uint32_t* jb, uint32_t h, const __m256* ws, __m256* chunk01,
                             __m128* chunk2) {
  __m256 p01, p2;
#pragma GCC unroll 8
  for (uint32_t s = 0; s < kK; ++s) {
    const float* row = a.skin_columns + 16 * size_t(JointAt<kJointBits>(jb, s, h + kLane));
    const __m256 w = BroadcastLane<kLane>(ws[s]);
    p01 = s == 0 ? _mm256_mul_ps(w, _mm256_load_ps(row)) : _mm256_fmadd_ps(w, _mm256_load_ps(row), p01);
    p2 = s == 0 ? _mm256_mul_ps(w, _mm256_load_ps(row + 8)) : _mm256_fmadd_ps(w, _mm256_load_ps(row + 8), p2);
  }
  *chunk01 = p01;
  *chunk2 = _mm256_castps256_ps128(p2);
}

// Vertices h + kLane and h + kLane + 4 blended and stored as pairs:
// chunks[k][kLane] = (entries 4k..4k + 3 of the first | of the second), so
// that ChunkSoa reads whole vectors: 3 stores for two vertices.
template <int kLane, uint32_t kK, uint32_t kJointBits>
SKINFFD_HOT void BlendPair(const Args& a, const uint32_t* jb, uint32_t h, const __m256* ws, float (*chunks)[4][8]) {
  __m256 a01, b01;
  __m128 a2, b2;
  BlendVertex<kLane, kK, kJointBits>(a, jb, h, ws, &a01, &a2);
  BlendVertex<kLane + 4, kK, kJointBits>(a, jb, h, ws, &b01, &b2);
  _mm256_store_ps(chunks[0][kLane], _mm256_permute2f128_ps(a01, b01, 0x20));
  _mm256_store_ps(chunks[1][kLane], _mm256_permute2f128_ps(a01, b01, 0x31));
  _mm256_store_ps(chunks[2][kLane], _mm256_set_m128(b2, a2));
}

// Entries 4k..4k + 3 of 8 vertices' blended matrices as SoA (e[i] = entry
// 4k + i of vertices 0..7): the pairs put vertices j and j + 4 in the two
// 128-bit lanes, so the 4x4 transposes need no lane crossing (8 in-lane
// shuffles for 4 entries, none of them padding).
SKINFFD_HOT void ChunkSoa(const float (*chunks)[4][8], uint32_t k, __m256* e) {
  const __m256 r0 = _mm256_load_ps(chunks[k][0]), r1 = _mm256_load_ps(chunks[k][1]);
  const __m256 r2 = _mm256_load_ps(chunks[k][2]), r3 = _mm256_load_ps(chunks[k][3]);
  const __m256 t0 = _mm256_unpacklo_ps(r0, r1), t1 = _mm256_unpackhi_ps(r0, r1);
  const __m256 t2 = _mm256_unpacklo_ps(r2, r3), t3 = _mm256_unpackhi_ps(r2, r3);
  e[0] = _mm256_shuffle_ps(t0, t2, 0x44);
  e[1] = _mm256_shuffle_ps(t0, t2, 0xee);
  e[2] = _mm256_shuffle_ps(t1, t3, 0x44);
  e[3] = _mm256_shuffle_ps(t1, t3, 0xee);
}

// How ApplyBlock writes a block's outputs. kAny tests at run time, per 8
// vertices, each stream's stride, encoding and streaming (a partial block,
// vertex structs, streams streamed differently). kDense and kDenseStreamed
// are the usual vertex buffers, whole 8-vertex lines of contiguous float
// xyz (xyzw tangents), all cached or all streamed, with nothing tested per
// line. Those tests and branches (about 4 instructions a vertex), with the
// staged-or-decoded test per column that ApplyBlock's kMoves removes, were
// 5-6% of a frame at 100k vertices, J = 32, K = 4, and the streaming flag
// as a constant another 0-3% (runtime/README.md, Tried). kDensePacked:
// whole lines of contiguous streams of which some are packed (normals or
// tangents in streams of their own, as a GPU takes them), the encoding and
// streaming tested per line; a mode of its own so the float modes carry no
// encoding branch (with it they ran 1.5% slower, 3-5% with a driver and
// tangents).
enum class OutputMode { kAny, kDense, kDenseStreamed, kDensePacked };

template <bool kNormals, bool kTangents>
OutputMode OutputModeOf(const Args& a) {
  // (Validate has checked that the stream written, float or packed, exists.)
  auto dense_direction = [](uint32_t encoding, size_t stride, size_t float_stride, size_t packed_stride) {
    return encoding == 0 ? stride == float_stride : packed_stride == PackedDirectionBytes(encoding);
  };
  const bool dense =
      a.position_stride == 3 &&
      (!kNormals || dense_direction(a.normal_encoding, a.normal_stride, 3, a.normal_packed_stride)) &&
      (!kTangents || dense_direction(a.tangent_encoding, a.tangent_stride, 4, a.tangent_packed_stride));
  if (!dense) return OutputMode::kAny;
  if ((kNormals && a.normal_encoding != 0) || (kTangents && a.tangent_encoding != 0)) return OutputMode::kDensePacked;
  const bool all = a.stream_positions && (!kNormals || a.stream_normals) && (!kTangents || a.stream_tangents);
  const bool none = !a.stream_positions && (!kNormals || !a.stream_normals) && (!kTangents || !a.stream_tangents);
  return all ? OutputMode::kDenseStreamed : none ? OutputMode::kDense : OutputMode::kAny;
}

// A normal or tangent output as ApplyBlock writes it: floats at `stride`
// (encoding 0), or packed at `packed_stride` bytes.
struct DirectionOut {
  uint32_t encoding;
  float* out;
  size_t stride;
  uint8_t* packed;
  size_t packed_stride;
};

// Calls store(out, stride, encoding, packed, packed_stride) with vertex v's
// place in `d` (the other stream's pointer null, its stride 0). The dense
// modes' streams are contiguous (floats at `dense_stride`, packed at the
// encoding's size: OutputModeOf): kDense and kDenseStreamed hold floats
// only; kDensePacked gives each encoding its own call, so the stores see
// constants.
template <OutputMode kMode, typename Store>
SKINFFD_HOT void WithDirectionStream(const DirectionOut& d, size_t dense_stride, size_t v, Store&& store) {
  if constexpr (kMode == OutputMode::kAny) {
    if (d.encoding == 0) store(d.out + d.stride * v, d.stride, 0, nullptr, 0);
    else store(nullptr, 0, d.encoding, d.packed + d.packed_stride * v, d.packed_stride);
  } else if (kMode != OutputMode::kDensePacked || d.encoding == 0) {
    store(d.out + dense_stride * v, dense_stride, 0, nullptr, 0);
  } else if (d.encoding == 1) {
    store(nullptr, 0, 1, d.packed + PackedDirectionBytes(1) * v, PackedDirectionBytes(1));
  } else {  // 2 (Validate refuses any other encoding)
    store(nullptr, 0, 2, d.packed + PackedDirectionBytes(2) * v, PackedDirectionBytes(2));
  }
}

// Block b's `count` vertices: their blended matrices (BlendPair) applied to
// the positions, normals and tangents, staged in `moved` when kMoves (the
// block's FFD), else read in place and decoded in registers; normalised and
// written as `kMode` says.
template <bool kNormals, bool kTangents, bool kMoves, OutputMode kMode>
SKINFFD_HOT void ApplyBlock(const Args& a, uint32_t b, uint32_t count, const float (*moved)[kBlock],
                            const float (*blended)[3][4][8]) {
  const uint32_t first = b * kBlock;
  const float* p_soa = kMoves ? moved[0] : a.positions + size_t(b) * 3 * kBlock;  // rows x, y, z, kBlock apart
  const uint32_t end = kMode == OutputMode::kAny ? count : kBlock;  // the dense lines: whole blocks only
  for (uint32_t h = 0; h < end; h += 8) {
    // Row c of the 8 vertices' normals (row0 = 3) or tangents (row0 = 6):
    // staged in moved, or decoded from the rig.
    auto direction = [&](uint32_t row0, const uint32_t* xy_rows, const int16_t* z_rows, uint32_t c)
                         SKINFFD_LAMBDA_HOT {
      if constexpr (kMoves) return _mm256_load_ps(moved[row0 + c] + h);
      else return DecodedRow(xy_rows + size_t(b) * kBlock + h, z_rows + size_t(b) * kBlock + h, c);
    };
    // Matrix column c (entries m0c, m1c, m2c in SoA) into the position,
    // normal and tangent at once; x, y, z start from the first column's
    // products.
    __m256 x, y, z, nx, ny, nz, tx, ty, tz;
    auto column = [&](uint32_t c, __m256 m0, __m256 m1, __m256 m2) SKINFFD_LAMBDA_HOT {
      const __m256 p = _mm256_load_ps(p_soa + c * kBlock + h);
      x = c == 0 ? _mm256_mul_ps(m0, p) : _mm256_fmadd_ps(m0, p, x);
      y = c == 0 ? _mm256_mul_ps(m1, p) : _mm256_fmadd_ps(m1, p, y);
      z = c == 0 ? _mm256_mul_ps(m2, p) : _mm256_fmadd_ps(m2, p, z);
      if constexpr (kNormals) {
        const __m256 n = direction(3, a.normals_xy, a.normals_z, c);
        nx = c == 0 ? _mm256_mul_ps(m0, n) : _mm256_fmadd_ps(m0, n, nx);
        ny = c == 0 ? _mm256_mul_ps(m1, n) : _mm256_fmadd_ps(m1, n, ny);
        nz = c == 0 ? _mm256_mul_ps(m2, n) : _mm256_fmadd_ps(m2, n, nz);
      }
      if constexpr (kTangents) {
        const __m256 t = direction(6, a.tangents_xy, a.tangents_z, c);
        tx = c == 0 ? _mm256_mul_ps(m0, t) : _mm256_fmadd_ps(m0, t, tx);
        ty = c == 0 ? _mm256_mul_ps(m1, t) : _mm256_fmadd_ps(m1, t, ty);
        tz = c == 0 ? _mm256_mul_ps(m2, t) : _mm256_fmadd_ps(m2, t, tz);
      }
    };
    // Chunk by chunk, each column applied as soon as its three entries
    // are out: chunk 0 is m00 m10 m20 m01, chunk 1 m11 m21 m02 m12,
    // chunk 2 m22 and the translation.
    __m256 e[4];
    ChunkSoa(blended[h / 8], 0, e);
    const __m256 m01 = e[3];
    column(0, e[0], e[1], e[2]);
    ChunkSoa(blended[h / 8], 1, e);
    const __m256 m02 = e[2], m12 = e[3];
    column(1, m01, e[0], e[1]);
    ChunkSoa(blended[h / 8], 2, e);
    column(2, m02, m12, e[0]);
    x = _mm256_add_ps(x, e[1]);
    y = _mm256_add_ps(y, e[2]);
    z = _mm256_add_ps(z, e[3]);
    // The dense modes' strides and line length are constants, and kDense's
    // and kDenseStreamed's streaming too; kAny reads them from the Args.
    constexpr bool kDense = kMode != OutputMode::kAny;
    auto stream = [&](bool flag) {
      if constexpr (kMode == OutputMode::kDense || kMode == OutputMode::kDenseStreamed)
        return kMode == OutputMode::kDenseStreamed;
      else
        return flag;
    };
    const size_t v = first + h;
    const uint32_t lanes = kDense ? 8 : count - h < 8 ? count - h : 8;
    const size_t position_stride = kDense ? 3 : a.position_stride;
    StoreXyz(x, y, z, a.out_positions + position_stride * v, position_stride, lanes, stream(a.stream_positions));
    if constexpr (kNormals) {
      const DirectionOut normals{a.normal_encoding, a.out_normals, a.normal_stride, a.out_normals_packed,
                                 a.normal_packed_stride};
      WithDirectionStream<kMode>(normals, 3, v,
                                 [&](float* out, size_t stride, uint32_t encoding, uint8_t* packed,
                                     size_t packed_stride) SKINFFD_LAMBDA_HOT {
                                   StoreUnitNormals(nx, ny, nz, out, stride, lanes, encoding, packed, packed_stride,
                                                    stream(a.stream_normals));
                                 });
    }
    if constexpr (kTangents) {
      const uint32_t signs = uint32_t(a.tangent_signs[b]) >> h;
      const DirectionOut tangents{a.tangent_encoding, a.out_tangents, a.tangent_stride, a.out_tangents_packed,
                                  a.tangent_packed_stride};
      WithDirectionStream<kMode>(tangents, 4, v,
                                 [&](float* out, size_t stride, uint32_t encoding, uint8_t* packed,
                                     size_t packed_stride) SKINFFD_LAMBDA_HOT {
                                   StoreUnitTangents(tx, ty, tz, signs, out, stride, lanes, encoding, packed,
                                                     packed_stride, stream(a.stream_tangents));
                                 });
    }
  }
}

// ApplyBlock with `mode` as a constant.
template <bool kNormals, bool kTangents, bool kMoves>
SKINFFD_HOT void ApplyBlockAs(OutputMode mode, const Args& a, uint32_t b, uint32_t count, const float (*moved)[kBlock],
                              const float (*blended)[3][4][8]) {
  switch (mode) {
    case OutputMode::kAny:
      return ApplyBlock<kNormals, kTangents, kMoves, OutputMode::kAny>(a, b, count, moved, blended);
    case OutputMode::kDense:
      return ApplyBlock<kNormals, kTangents, kMoves, OutputMode::kDense>(a, b, count, moved, blended);
    case OutputMode::kDenseStreamed:
      return ApplyBlock<kNormals, kTangents, kMoves, OutputMode::kDenseStreamed>(a, b, count, moved, blended);
    case OutputMode::kDensePacked:
      if constexpr (kNormals)  // packed directions need normals
        return ApplyBlock<kNormals, kTangents, kMoves, OutputMode::kDensePacked>(a, b, count, moved, blended);
      else
        return ApplyBlock<kNormals, kTangents, kMoves, OutputMode::kAny>(a, b, count, moved, blended);
  }
}

template <bool kNormals, bool kTangents, uint32_t kK, uint32_t kJointBits>
void Run(const Args& a, uint32_t block_begin, uint32_t block_end) {
  constexpr uint32_t kPerRow = 32 / kJointBits;
  constexpr uint32_t kJointRows = (kK + kPerRow - 1) / kPerRow, kWeightRows = (kK + 1) / 2;
  const __m256i low16 = _mm256_set1_epi32(0xffff);
  alignas(32) float moved[9][kBlock];  // positions, normals, tangents after the FFD (SoA)
  // Per 8 vertices, their blended matrices as pairs of chunks (BlendPair):
  // blended one vertex at a time, applied 8 at a time.
  alignas(32) float blended[kBlock / 8][3][4][8];
  const OutputMode mode = OutputModeOf<kNormals, kTangents>(a);
  for (uint32_t b = block_begin; b < block_end; ++b) {
    const uint32_t* jb = a.joints + size_t(b) * kJointRows * kBlock;
    const uint32_t* wb = a.weights + size_t(b) * kWeightRows * kBlock;
    // A block no driver moves reads its positions in place and decodes its
    // normals and tangents as it applies the matrices: nothing is staged
    // (stores are this kernel's dearest instructions: runtime/README.md,
    // Tried).
    const bool moves = BlockMoves(a, b);
    if (moves) {
      if (a.half_deltas) {
        AddDeltas<0, kNormals ? 6 : 3, true>(a, b, moved);
        if constexpr (kTangents) AddDeltas<6, 3, true>(a, b, moved);
      } else {
        AddDeltas<0, kNormals ? 6 : 3, false>(a, b, moved);
        if constexpr (kTangents) AddDeltas<6, 3, false>(a, b, moved);
      }
    }

    // The padded lanes of the last block have weight 0: blending all 16
    // keeps the loop's trip count a constant.
    // Per 8 vertices, the weights in registers; each vertex's weight is
    // broadcast from them by two shuffles (BroadcastLane), not loaded: the
    // blend is bound by loads, and the shuffle port has room.
    for (uint32_t h = 0; h < kBlock; h += 8) {
      __m256 ws[kK];
#pragma GCC unroll 8
      for (uint32_t s = 0; s < kK; s += 2) {
        const __m256i pair = _mm256_load_si256(reinterpret_cast<const __m256i*>(wb + s / 2 * kBlock + h));
        ws[s] = _mm256_cvtepi32_ps(_mm256_and_si256(pair, low16));
        if (s + 1 < kK) ws[s + 1] = _mm256_cvtepi32_ps(_mm256_srli_epi32(pair, 16));
      }
      [&]<int... kLane>(std::integer_sequence<int, kLane...>) SKINFFD_LAMBDA_HOT {
        (BlendPair<kLane, kK, kJointBits>(a, jb, h, ws, blended[h / 8]), ...);
      }(std::make_integer_sequence<int, 4>{});
    }

    const uint32_t count = a.vertex_count - b * kBlock < kBlock ? a.vertex_count - b * kBlock : kBlock;
    const OutputMode block_mode = count == kBlock ? mode : OutputMode::kAny;
    if (moves) ApplyBlockAs<kNormals, kTangents, true>(block_mode, a, b, count, moved, blended);
    else ApplyBlockAs<kNormals, kTangents, false>(block_mode, a, b, count, moved, blended);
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
  if (a.stream_positions || a.stream_normals || a.stream_tangents) _mm_sfence();
}

}  // namespace skinffd::runtime::kernel
