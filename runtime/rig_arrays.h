// SPDX-License-Identifier: MIT
// RigArrays: a rig's arrays, owned, and the Rig view over them. What a
// program that builds a rig in code (the fitter's bake, a tool, a test)
// holds; the rig file's reader keeps its own storage instead.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "rig.h"

namespace skinffd::runtime {

struct RigArrays {
  uint32_t vertex_count = 0;
  std::vector<int32_t> parents;
  std::vector<float> rest_translations, rest_rotations, rest_scales;
  std::vector<Affine3f> parent_offsets, inverse_bind;
  std::vector<float> rest_positions, rest_normals;
  std::vector<float> rest_tangents;  // 4V (xyz, handedness), or empty
  uint32_t influences = 0;
  // Joint indices: u8 (joints8) when the skeleton has at most 256 joints,
  // else u16 (joints); exactly one is non-empty once weights are set. Read
  // them with JointIndex(view().weights, slot) or joint(slot).
  std::vector<uint16_t> joints;
  std::vector<uint8_t> joints8;
  std::vector<uint16_t> weights;
  std::vector<Lattice> lattices;
  std::vector<Driver> drivers;
  std::vector<float> driver_keys;
  std::vector<float> coefficients;

  // A view of the arrays above; valid while this is alive and unchanged.
  // Cost O(1).
  Rig view() const;
  // The joint index of weight slot v*K + k, whichever the encoding.
  uint32_t joint(size_t slot) const { return joints8.empty() ? uint32_t(joints[slot]) : uint32_t(joints8[slot]); }
};

// Quantises K-slot weights (each vertex's summing to 1; negative ones count
// as 0) to unorm16 summing to exactly 65535 by largest-remainder rounding
// (per-weight error <= 1/65535), into `rig` (influences, weights, joints).
// Joint indices (< rig->parents.size()) are stored as u8 up to 256 joints,
// else u16; a zero weight's joint is stored as 0. Cost O(V K log K).
void QuantiseWeights(uint32_t influences, std::span<const uint32_t> joints, std::span<const double> weights,
                     RigArrays* rig);

}  // namespace skinffd::runtime
