// SPDX-License-Identifier: MIT
// The portable kernel (baseline x86-64 or any other target): the same blocked
// layout as the SIMD kernels, one vertex at a time, blending the per-joint
// column table's 4 columns as 4-float generic vectors (with the transposed
// table and scalar code it ran at 0.45x the plain reference loop). It is the
// reference the SIMD levels are tested against.
#include <cmath>
#include <type_traits>

#include "runtime/float4.h"
#include "runtime/kernel.h"

namespace skinffd::runtime::kernel {

using runtime::Float4;
using runtime::LoadFloat4;

namespace {

// Unit length in place, 0 for a zero vector. In a loop of its own, which the
// compiler vectorises (this file has -fno-math-errno): a sqrt and a divide
// per vertex inside the vertex loop were half the kernel's time.
void Normalise(float* x, float* y, float* z) {
  for (uint32_t i = 0; i < kBlock; ++i) {
    const float len2 = x[i] * x[i] + y[i] * y[i] + z[i] * z[i];
    const float inv = len2 > 0 ? 1.0f / std::sqrt(len2) : 0.0f;
    x[i] *= inv;
    y[i] *= inv;
    z[i] *= inv;
  }
}

// Quantises and packs lanes [0, kBlock) (kernel.h, StorePackedWords), w
// null for normals, then stores `count` of them.
void StorePacked(const float* x, const float* y, const float* z, const float* w, uint32_t count, uint32_t encoding,
                 uint8_t* out, size_t stride) {
  const float scale = encoding == 1 ? 32767.0f : 511.0f, w_scale = encoding == 1 ? 32767.0f : 1.0f;
  uint32_t word0[kBlock], word1[kBlock];
  auto q = [](float v, float s) {
    v = v > 1.0f ? 1.0f : v;
    v = v < -1.0f ? -1.0f : v;
    return uint32_t(int32_t(__builtin_lrintf(v * s)));  // to nearest, ties to even, as cvtps2dq
  };
  for (uint32_t i = 0; i < kBlock; ++i) {
    const uint32_t qx = q(x[i], scale), qy = q(y[i], scale), qz = q(z[i], scale);
    const uint32_t qw = w != nullptr ? q(w[i], w_scale) : 0u;
    if (encoding == 1) {
      word0[i] = (qx & 0xffffu) | qy << 16;
      word1[i] = (qz & 0xffffu) | qw << 16;
    } else {
      word0[i] = (qx & 0x3ffu) | (qy & 0x3ffu) << 10 | (qz & 0x3ffu) << 20 | qw << 30;
    }
  }
  StorePackedWords(word0, word1, count, encoding, out, stride);
}

// Adds `rows` rows of an entry's deltas times their group's weight (3 rows
// a group: positions, normals, tangents) to the block's rows: floats times
// the activation, or halves times the activation times the group's scale
// (ActiveBasis::weight, the product the SIMD kernels take too). One plain 16-lane loop
// per row, which the compiler vectorises. With the precision tested and the
// scale multiplied per delta, GCC vectorised half of each row and left the
// rest scalar: halves added about 22.6 us to the fitted Cesium Man rig's
// 42.5 us of LBS, floats about 8.5; now about 11 (runtime/README.md,
// Half-precision deltas).
template <typename Delta>
inline void AddEntry(const Delta* deltas, const float* weight, uint32_t rows, float (*moved)[kBlock]) {
  for (uint32_t r = 0; r < rows; ++r) {
    const float w = weight[r / 3];
    const Delta* d = deltas + r * kBlock;
    for (uint32_t i = 0; i < kBlock; ++i) {
      if constexpr (std::is_same_v<Delta, float>)
        moved[r][i] += w * d[i];
      else
        moved[r][i] += w * FloatFromHalf(d[i]);
    }
  }
}

}  // namespace

void RunScalar(const Args& a, uint32_t block_begin, uint32_t block_end) {
  const size_t delta_entry = DeltaEntryValues(a);
  const float* columns = a.skin_columns;
  const uint32_t per_row = JointsPerRow(a), joint_mask = (1u << a.joint_bits) - 1;
  for (uint32_t b = block_begin; b < block_end; ++b) {
    const uint32_t* jb = a.joints + size_t(b) * JointRows(a) * kBlock;
    const uint32_t* wb = a.weights + size_t(b) * WeightRows(a) * kBlock;
    const float* pb = a.positions + size_t(b) * 3 * kBlock;
    // The block's FFD first, row by row (positions, normals, tangents, each
    // x, y, z): the rest values plus each active entry's deltas, in the
    // SIMD kernels' order.
    float moved[9][kBlock];
    for (uint32_t i = 0; i < kBlock; ++i) {
      for (int c = 0; c < 3; ++c) moved[c][i] = pb[c * kBlock + i];
      if (a.normals_xy != nullptr) {
        const uint32_t xy = a.normals_xy[size_t(b) * kBlock + i];
        moved[3][i] = float(int16_t(xy & 0xffffu));
        moved[4][i] = float(int16_t(xy >> 16));
        moved[5][i] = float(a.normals_z[size_t(b) * kBlock + i]);
      }
      if (a.tangents_xy != nullptr) {
        const uint32_t xy = a.tangents_xy[size_t(b) * kBlock + i];
        moved[6][i] = float(int16_t(xy & 0xffffu));
        moved[7][i] = float(int16_t(xy >> 16));
        moved[8][i] = float(a.tangents_z[size_t(b) * kBlock + i]);
      }
    }
    const uint32_t rows = a.tangents_xy != nullptr ? 9 : a.normals_xy != nullptr ? 6 : 3;
    if (a.half_deltas) {
      ForEachActiveEntry(a, b, [&](uint32_t e, const ActiveBasis& basis) {
        AddEntry(a.deltas_half + e * delta_entry, basis.weight, rows, moved);
      });
    } else {
      ForEachActiveEntry(a, b, [&](uint32_t e, const ActiveBasis& basis) {
        const float activation[3] = {basis.activation, basis.activation, basis.activation};
        AddEntry(a.deltas + e * delta_entry, activation, rows, moved);
      });
    }
    float ox[kBlock], oy[kBlock], oz[kBlock], nx[kBlock], ny[kBlock], nz[kBlock], tx[kBlock], ty[kBlock], tz[kBlock];
    for (uint32_t i = 0; i < kBlock; ++i) {
      Float4 column[4] = {};  // the blended matrix's columns (m0c, m1c, m2c, 0)
      for (uint32_t s = 0; s < a.influences; ++s) {
        const uint32_t row = jb[s / per_row * kBlock + i] >> (a.joint_bits * (s % per_row));
        const float* joint = columns + 16 * size_t(row & joint_mask);
        const float w = float((wb[s / 2 * kBlock + i] >> (16 * (s % 2))) & 0xffffu);
        for (int c = 0; c < 4; ++c) column[c] += w * LoadFloat4(joint + 4 * c);
      }
      const Float4 p = column[0] * moved[0][i] + column[1] * moved[1][i] + column[2] * moved[2][i] + column[3];
      ox[i] = p[0];
      oy[i] = p[1];
      oz[i] = p[2];
      if (a.normals_xy != nullptr) {
        const Float4 r = column[0] * moved[3][i] + column[1] * moved[4][i] + column[2] * moved[5][i];
        nx[i] = r[0];
        ny[i] = r[1];
        nz[i] = r[2];
      }
      if (a.tangents_xy != nullptr) {
        const Float4 r = column[0] * moved[6][i] + column[1] * moved[7][i] + column[2] * moved[8][i];
        tx[i] = r[0];
        ty[i] = r[1];
        tz[i] = r[2];
      }
    }
    if (a.normals_xy != nullptr) Normalise(nx, ny, nz);
    if (a.tangents_xy != nullptr) Normalise(tx, ty, tz);
    const uint32_t first = b * kBlock;
    const uint32_t count = a.vertex_count - first < kBlock ? a.vertex_count - first : kBlock;
    StoreStrided(ox, oy, oz, count, a.out_positions + a.position_stride * first, a.position_stride);
    if (a.normals_xy != nullptr) {
      if (a.normal_encoding != 0)
        StorePacked(nx, ny, nz, nullptr, count, a.normal_encoding, a.out_normals_packed + a.normal_packed_stride * first,
                    a.normal_packed_stride);
      else
        StoreStrided(nx, ny, nz, count, a.out_normals + a.normal_stride * first, a.normal_stride);
    }
    if (a.tangents_xy != nullptr) {
      float tw[kBlock];
      for (uint32_t i = 0; i < kBlock; ++i) tw[i] = (a.tangent_signs[b] >> i & 1u) != 0 ? -1.0f : 1.0f;
      if (a.tangent_encoding != 0) {
        StorePacked(tx, ty, tz, tw, count, a.tangent_encoding, a.out_tangents_packed + a.tangent_packed_stride * first,
                    a.tangent_packed_stride);
      } else {
        float* out = a.out_tangents + a.tangent_stride * first;
        for (uint32_t i = 0; i < count; ++i) {
          out[a.tangent_stride * i + 0] = tx[i];
          out[a.tangent_stride * i + 1] = ty[i];
          out[a.tangent_stride * i + 2] = tz[i];
          out[a.tangent_stride * i + 3] = tw[i];
        }
      }
    }
  }
}

}  // namespace skinffd::runtime::kernel
