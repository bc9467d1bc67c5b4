// Bake: turns fitted values (double) into the runtime's immutable Rig data
// (float, unorm16 weights), owned by a BakedRig.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "formats/example_set.h"
#include "formats/rig_file.h"
#include "runtime/rig.h"

namespace skinffd::fitter {

struct BakedRig {
  uint32_t vertex_count = 0;
  std::vector<int32_t> parents;
  std::vector<float> rest_translations, rest_rotations, rest_scales;
  std::vector<runtime::Affine3f> parent_offsets, inverse_bind;
  std::vector<float> rest_positions, rest_normals;
  uint32_t influences = 0;
  // Joint indices: u8 (joints8) when the skeleton has at most 256 joints,
  // else u16 (joints); exactly one is non-empty once weights are baked. Read
  // them with runtime::JointIndex(view().weights, slot) or joint(slot).
  std::vector<uint16_t> joints;
  std::vector<uint8_t> joints8;
  std::vector<uint16_t> weights;
  std::vector<runtime::Lattice> lattices;
  std::vector<runtime::Driver> drivers;
  std::vector<float> driver_keys;
  std::vector<float> coefficients;
  formats::RigFileExtras extras;

  // A view of the arrays above; valid while this BakedRig is alive and unchanged.
  runtime::Rig view() const;
  // The joint index of weight slot v*K + k, whichever the encoding.
  uint32_t joint(size_t slot) const { return joints8.empty() ? uint32_t(joints[slot]) : uint32_t(joints8[slot]); }
};

// Skeleton, rest geometry and joint names of the rest model; no weights yet.
BakedRig BakeRestModel(const formats::RestModel& rest);

// Quantises K-slot weights (each vertex summing to 1) to unorm16 summing to
// exactly 65535 (largest-remainder rounding: per-weight error <= 1/65535).
// Joint indices (< the rig's joint count) are stored as u8 when the rig has at
// most 256 joints (parents.size()), else as u16.
void BakeWeights(uint32_t influences, std::span<const uint32_t> joints, std::span<const double> weights,
                 BakedRig* rig);

// One lattice shared by `drivers`; table keys and coefficients as the runtime
// expects them (3 per control point per basis function, drivers in order).
void BakeFfd(const runtime::Lattice& lattice, std::span<const runtime::Driver> drivers,
             std::span<const float> driver_keys, std::span<const double> coefficients, BakedRig* rig);

// The dequantised weights of a baked rig, as the runtime sees them.
void DequantisedWeights(const BakedRig& rig, std::vector<uint32_t>* joints, std::vector<double>* weights);

}  // namespace skinffd::fitter
