// The portable kernel (baseline x86-64 or any other target): the same blocked
// layout and arithmetic as the SIMD kernels, one lane at a time. It is the
// reference the SIMD levels are tested against.
#include <cmath>

#include "runtime/kernel.h"

namespace skinffd::runtime::kernel {

void RunScalar(const Args& a, uint32_t block_begin, uint32_t block_end) {
  const size_t delta_block = a.DeltaBlockFloats();
  const uint32_t delta_attr = a.delta_normals ? 6 : 3;
  const float* skin = a.skin;
  const size_t ss = a.skin_stride;
  const uint32_t per_row = a.joints_per_row(), joint_mask = (1u << a.joint_bits) - 1;
  for (uint32_t b = block_begin; b < block_end; ++b) {
    const uint32_t* jb = a.joints + size_t(b) * a.joint_rows() * kBlock;
    const uint32_t* wb = a.weights + size_t(b) * a.weight_rows() * kBlock;
    const float* pb = a.positions + size_t(b) * 3 * kBlock;
    const float* db = a.deltas + b * delta_block;
    float ox[kBlock], oy[kBlock], oz[kBlock], nx[kBlock], ny[kBlock], nz[kBlock];
    for (uint32_t i = 0; i < kBlock; ++i) {
      float m[12] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
      for (uint32_t s = 0; s < a.influences; ++s) {
        const uint32_t row = jb[s / per_row * kBlock + i] >> (a.joint_bits * (s % per_row));
        const uint32_t j = row & joint_mask;
        const float w = float((wb[s / 2 * kBlock + i] >> (16 * (s % 2))) & 0xffffu);
        for (int e = 0; e < 12; ++e) m[e] += w * skin[e * ss + j];
      }
      float q[3] = {pb[i], pb[kBlock + i], pb[2 * kBlock + i]};
      for (uint32_t d = 0; d < a.active_count; ++d) {
        const float* dd = db + a.active[d] * delta_attr * kBlock;
        for (int c = 0; c < 3; ++c) q[c] += a.active_angles[d] * dd[c * kBlock + i];
      }
      ox[i] = m[0] * q[0] + m[1] * q[1] + m[2] * q[2] + m[3];
      oy[i] = m[4] * q[0] + m[5] * q[1] + m[6] * q[2] + m[7];
      oz[i] = m[8] * q[0] + m[9] * q[1] + m[10] * q[2] + m[11];
      if (a.normals_xy != nullptr) {
        const uint32_t xy = a.normals_xy[size_t(b) * kBlock + i];
        float n[3] = {float(int16_t(xy & 0xffffu)), float(int16_t(xy >> 16)), float(a.normals_z[size_t(b) * kBlock + i])};
        for (uint32_t d = 0; d < a.active_count; ++d) {
          const float* dd = db + a.active[d] * delta_attr * kBlock + 3 * kBlock;
          for (int c = 0; c < 3; ++c) n[c] += a.active_angles[d] * dd[c * kBlock + i];
        }
        const float r0 = m[0] * n[0] + m[1] * n[1] + m[2] * n[2];
        const float r1 = m[4] * n[0] + m[5] * n[1] + m[6] * n[2];
        const float r2 = m[8] * n[0] + m[9] * n[1] + m[10] * n[2];
        const float len2 = r0 * r0 + r1 * r1 + r2 * r2;
        const float inv = len2 > 0 ? 1.0f / std::sqrt(len2) : 0.0f;
        nx[i] = r0 * inv;
        ny[i] = r1 * inv;
        nz[i] = r2 * inv;
      }
    }
    const uint32_t first = b * kBlock;
    const uint32_t count = a.vertex_count - first < kBlock ? a.vertex_count - first : kBlock;
    StoreStrided(ox, oy, oz, count, a.out_positions + a.position_stride * first, a.position_stride);
    if (a.normals_xy != nullptr)
      StoreStrided(nx, ny, nz, count, a.out_normals + a.normal_stride * first, a.normal_stride);
  }
}

}  // namespace skinffd::runtime::kernel
