// SPDX-License-Identifier: MIT
#include "runtime/rig_arrays.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace skinffd::runtime {

Rig RigArrays::view() const {
  Rig rig;
  rig.vertex_count = vertex_count;
  rig.skeleton.joint_count = uint32_t(parents.size());
  rig.skeleton.parents = parents;
  rig.skeleton.rest_translations = rest_translations;
  rig.skeleton.rest_rotations = rest_rotations;
  rig.skeleton.rest_scales = rest_scales;
  rig.skeleton.parent_offsets = parent_offsets;
  rig.skeleton.inverse_bind = inverse_bind;
  rig.rest_positions = rest_positions;
  rig.rest_normals = rest_normals;
  rig.rest_tangents = rest_tangents;
  rig.weights.influences = influences;
  rig.weights.joints = joints;
  rig.weights.joints8 = joints8;
  rig.weights.weights = weights;
  rig.lattices = lattices;
  rig.drivers = drivers;
  rig.driver_keys = driver_keys;
  rig.coefficients = coefficients;
  return rig;
}

void QuantiseWeights(uint32_t K, std::span<const uint32_t> joints, std::span<const double> weights, RigArrays* rig) {
  const uint32_t V = rig->vertex_count;
  rig->influences = K;
  const bool u8 = rig->parents.size() <= 256;
  rig->joints.assign(u8 ? 0 : size_t(V) * K, 0);
  rig->joints8.assign(u8 ? size_t(V) * K : 0, 0);
  rig->weights.assign(size_t(V) * K, 0);
  std::vector<uint32_t> order(K);
  for (uint32_t v = 0; v < V; ++v) {
    const size_t base = size_t(v) * K;
    uint32_t units[kMaxInfluences] = {};
    double remainder[kMaxInfluences] = {};
    uint32_t total = 0;
    for (uint32_t k = 0; k < K; ++k) {
      const double scaled = std::max(0.0, weights[base + k]) * 65535.0;
      units[k] = uint32_t(std::floor(scaled));
      remainder[k] = scaled - units[k];
      total += units[k];
    }
    // Hand the missing units to the largest remainders (ties: lower slot).
    std::iota(order.begin(), order.end(), 0u);
    std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return remainder[a] > remainder[b]; });
    for (uint32_t i = 0; total < 65535; i = (i + 1) % K, ++total) ++units[order[i]];
    for (uint32_t k = 0; k < K && total > 65535; ++k) {  // only if the input summed above 1
      const uint32_t take = std::min(units[order[K - 1 - k]], total - 65535);
      units[order[K - 1 - k]] -= take;
      total -= take;
    }
    for (uint32_t k = 0; k < K; ++k) {
      rig->weights[base + k] = uint16_t(units[k]);
      const uint32_t joint = units[k] > 0 ? joints[base + k] : 0;
      if (u8) rig->joints8[base + k] = uint8_t(joint);
      else rig->joints[base + k] = uint16_t(joint);
    }
  }
}

}  // namespace skinffd::runtime
