// SPDX-License-Identifier: MIT
// Internal: a 4-float vector for the portable code paths (the scalar kernel,
// forward kinematics). GCC / Clang generic vectors: SSE2 on x86-64, NEON on
// ARM, plain code elsewhere; no intrinsics, so the files using it stay
// portable. Lanes are combined with the usual + - * and indexed with [].
#pragma once

#include <cstdint>
#include <cstring>

namespace skinffd::runtime {

using Float4 = float __attribute__((vector_size(16)));
using Int4 = int32_t __attribute__((vector_size(16)));

// Lane i of v in every lane.
template <int i>
inline Float4 Splat(Float4 v) {
  return __builtin_shufflevector(v, v, i, i, i, i);
}

// Unaligned load / store of 4 floats.
inline Float4 LoadFloat4(const float* p) {
  Float4 v;
  std::memcpy(&v, p, sizeof(v));
  return v;
}
inline void StoreFloat4(float* p, Float4 v) { std::memcpy(p, &v, sizeof(v)); }

}  // namespace skinffd::runtime
