// AVX2 + FMA kernel, compiled with -mavx2 -mfma (see runtime/CMakeLists.txt)
// and only called after a CPU feature check. Same algorithm as the AVX-512
// kernel on 8 lanes (each 16-vertex block in two halves): skin entries by
// register permute for J <= 8 / 16, else by gather from the transposed skin
// table; rsqrt + one Newton step for normals; SoA -> packed xyz by the
// 9-shuffle transpose; optional non-temporal stores.
#include <immintrin.h>

#include "runtime/kernel.h"

namespace skinffd::runtime::kernel {
namespace {

// kGather: u8 joint indices (J <= 256); kGatherWide: u16.
enum FetchMode { kPermute8, kPermute16, kGather, kGatherWide };

template <int kMode>
struct Fetch {
  const float* skin;
  size_t stride;

  inline __m256 operator()(int e, __m256i idx) const {
    const float* row = skin + size_t(e) * stride;
    if constexpr (kMode == kPermute8) {
      return _mm256_permutevar8x32_ps(_mm256_load_ps(row), idx);
    } else if constexpr (kMode == kPermute16) {
      const __m256 lo = _mm256_permutevar8x32_ps(_mm256_load_ps(row), idx);
      const __m256 hi = _mm256_permutevar8x32_ps(_mm256_load_ps(row + 8), idx);
      // blendv selects by each lane's sign bit: index bit 3 moved there.
      return _mm256_blendv_ps(lo, hi, _mm256_castsi256_ps(_mm256_slli_epi32(idx, 28)));
    } else {
      const __m256i mask = _mm256_set1_epi32(kMode == kGather ? 0xff : 0xffff);
      return _mm256_i32gather_ps(row, _mm256_and_si256(idx, mask), 4);
    }
  }
};

inline void StoreHalf(__m256 x, __m256 y, __m256 z, float* out, size_t stride, uint32_t count, bool stream) {
  if (stride == 3 && count == 8) {
    const __m256 rxy = _mm256_shuffle_ps(x, y, _MM_SHUFFLE(2, 0, 2, 0));
    const __m256 ryz = _mm256_shuffle_ps(y, z, _MM_SHUFFLE(3, 1, 3, 1));
    const __m256 rzx = _mm256_shuffle_ps(z, x, _MM_SHUFFLE(3, 1, 2, 0));
    const __m256 r03 = _mm256_shuffle_ps(rxy, rzx, _MM_SHUFFLE(2, 0, 2, 0));
    const __m256 r14 = _mm256_shuffle_ps(ryz, rxy, _MM_SHUFFLE(3, 1, 2, 0));
    const __m256 r25 = _mm256_shuffle_ps(rzx, ryz, _MM_SHUFFLE(3, 1, 3, 1));
    const __m256 o0 = _mm256_permute2f128_ps(r03, r14, 0x20);
    const __m256 o1 = _mm256_permute2f128_ps(r25, r03, 0x30);
    const __m256 o2 = _mm256_permute2f128_ps(r14, r25, 0x31);
    if (stream) {
      _mm256_stream_ps(out, o0);
      _mm256_stream_ps(out + 8, o1);
      _mm256_stream_ps(out + 16, o2);
    } else {
      _mm256_storeu_ps(out, o0);
      _mm256_storeu_ps(out + 8, o1);
      _mm256_storeu_ps(out + 16, o2);
    }
    return;
  }
  alignas(32) float bx[8], by[8], bz[8];
  _mm256_store_ps(bx, x);
  _mm256_store_ps(by, y);
  _mm256_store_ps(bz, z);
  StoreStrided(bx, by, bz, count, out, stride);
}

template <int kMode, bool kNormals, uint32_t kK>
void Run(const Args& a, uint32_t block_begin, uint32_t block_end) {
  constexpr uint32_t kJointBits = kMode == kGatherWide ? 16 : 8, kPerRow = 32 / kJointBits;
  constexpr uint32_t kJointRows = (kK + kPerRow - 1) / kPerRow, kWeightRows = (kK + 1) / 2;
  const Fetch<kMode> fetch{a.skin, a.skin_stride};
  const size_t delta_block = a.DeltaBlockFloats();
  const uint32_t delta_attr = a.delta_normals ? 6 : 3;
  const __m256i low16 = _mm256_set1_epi32(0xffff);
  for (uint32_t b = block_begin; b < block_end; ++b) {
    for (uint32_t h = 0; h < 2; ++h) {
      const uint32_t first = b * kBlock + 8 * h;
      if (first >= a.vertex_count) break;
      const uint32_t count = a.vertex_count - first < 8 ? a.vertex_count - first : 8;
      const uint32_t* jb = a.joints + size_t(b) * kJointRows * kBlock + 8 * h;
      const uint32_t* wb = a.weights + size_t(b) * kWeightRows * kBlock + 8 * h;
      __m256 m[12] = {};  // (all set at s = 0; zeroed for the compiler)
      __m256i joint_row = _mm256_setzero_si256(), weight_row = _mm256_setzero_si256();
#pragma GCC unroll 8
      for (uint32_t s = 0; s < kK; ++s) {  // unrolled: kK is a constant
        if (s % kPerRow == 0)
          joint_row = _mm256_load_si256(reinterpret_cast<const __m256i*>(jb + s / kPerRow * kBlock));
        if (s % 2 == 0) weight_row = _mm256_load_si256(reinterpret_cast<const __m256i*>(wb + s / 2 * kBlock));
        const __m256i j =
            s % kPerRow == 0 ? joint_row : _mm256_srli_epi32(joint_row, kJointBits * (s % kPerRow));
        const __m256 w = _mm256_cvtepi32_ps(s % 2 == 0 ? _mm256_and_si256(weight_row, low16)
                                                       : _mm256_srli_epi32(weight_row, 16));
        for (int e = 0; e < 12; ++e)
          m[e] = s == 0 ? _mm256_mul_ps(w, fetch(e, j)) : _mm256_fmadd_ps(w, fetch(e, j), m[e]);
      }

      const float* pb = a.positions + size_t(b) * 3 * kBlock + 8 * h;
      const float* db = a.deltas + b * delta_block + 8 * h;
      __m256 px = _mm256_load_ps(pb), py = _mm256_load_ps(pb + kBlock), pz = _mm256_load_ps(pb + 2 * kBlock);
      for (uint32_t d = 0; d < a.active_count; ++d) {
        const float* dd = db + a.active[d] * delta_attr * kBlock;
        const __m256 angle = _mm256_set1_ps(a.active_angles[d]);
        px = _mm256_fmadd_ps(angle, _mm256_load_ps(dd), px);
        py = _mm256_fmadd_ps(angle, _mm256_load_ps(dd + kBlock), py);
        pz = _mm256_fmadd_ps(angle, _mm256_load_ps(dd + 2 * kBlock), pz);
      }
      const __m256 ox = _mm256_fmadd_ps(m[2], pz, _mm256_fmadd_ps(m[1], py, _mm256_fmadd_ps(m[0], px, m[3])));
      const __m256 oy = _mm256_fmadd_ps(m[6], pz, _mm256_fmadd_ps(m[5], py, _mm256_fmadd_ps(m[4], px, m[7])));
      const __m256 oz = _mm256_fmadd_ps(m[10], pz, _mm256_fmadd_ps(m[9], py, _mm256_fmadd_ps(m[8], px, m[11])));
      StoreHalf(ox, oy, oz, a.out_positions + a.position_stride * first, a.position_stride, count,
                a.stream_positions);

      if constexpr (kNormals) {
        // snorm16 x | y pairs split by shifts (sign-extending), z widened.
        const __m256i xy =
            _mm256_load_si256(reinterpret_cast<const __m256i*>(a.normals_xy + size_t(b) * kBlock + 8 * h));
        __m256 nx = _mm256_cvtepi32_ps(_mm256_srai_epi32(_mm256_slli_epi32(xy, 16), 16));
        __m256 ny = _mm256_cvtepi32_ps(_mm256_srai_epi32(xy, 16));
        __m256 nz = _mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(
            _mm_load_si128(reinterpret_cast<const __m128i*>(a.normals_z + size_t(b) * kBlock + 8 * h))));
        for (uint32_t d = 0; d < a.active_count; ++d) {
          const float* dd = db + a.active[d] * delta_attr * kBlock + 3 * kBlock;
          const __m256 angle = _mm256_set1_ps(a.active_angles[d]);
          nx = _mm256_fmadd_ps(angle, _mm256_load_ps(dd), nx);
          ny = _mm256_fmadd_ps(angle, _mm256_load_ps(dd + kBlock), ny);
          nz = _mm256_fmadd_ps(angle, _mm256_load_ps(dd + 2 * kBlock), nz);
        }
        const __m256 rx = _mm256_fmadd_ps(m[2], nz, _mm256_fmadd_ps(m[1], ny, _mm256_mul_ps(m[0], nx)));
        const __m256 ry = _mm256_fmadd_ps(m[6], nz, _mm256_fmadd_ps(m[5], ny, _mm256_mul_ps(m[4], nx)));
        const __m256 rz = _mm256_fmadd_ps(m[10], nz, _mm256_fmadd_ps(m[9], ny, _mm256_mul_ps(m[8], nx)));
        const __m256 len2 = _mm256_fmadd_ps(rz, rz, _mm256_fmadd_ps(ry, ry, _mm256_mul_ps(rx, rx)));
        // 1/sqrt: 12-bit estimate and one Newton step (~22 bits); 0 for a zero normal.
        const __m256 nonzero = _mm256_cmp_ps(len2, _mm256_setzero_ps(), _CMP_GT_OQ);
        const __m256 y0 = _mm256_and_ps(_mm256_rsqrt_ps(len2), nonzero);
        const __m256 half_len2_y0 = _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(0.5f), len2), y0);
        const __m256 inv = _mm256_mul_ps(y0, _mm256_fnmadd_ps(half_len2_y0, y0, _mm256_set1_ps(1.5f)));
        StoreHalf(_mm256_mul_ps(rx, inv), _mm256_mul_ps(ry, inv), _mm256_mul_ps(rz, inv),
                  a.out_normals + a.normal_stride * first, a.normal_stride, count, a.stream_normals);
      }
    }
  }
}

template <int kMode>
void RunMode(const Args& a, uint32_t block_begin, uint32_t block_end) {
  DispatchInfluences(a.influences, [&](auto k) {
    if (a.normals_xy != nullptr) Run<kMode, true, decltype(k)::value>(a, block_begin, block_end);
    else Run<kMode, false, decltype(k)::value>(a, block_begin, block_end);
  });
}

}  // namespace

void RunAvx2(const Args& a, uint32_t block_begin, uint32_t block_end) {
  if (a.joint_count <= 8) RunMode<kPermute8>(a, block_begin, block_end);
  else if (a.joint_count <= 16) RunMode<kPermute16>(a, block_begin, block_end);
  else if (a.joint_bits == 8) RunMode<kGather>(a, block_begin, block_end);
  else RunMode<kGatherWide>(a, block_begin, block_end);
  if (a.stream_positions || a.stream_normals) _mm_sfence();
}

}  // namespace skinffd::runtime::kernel
