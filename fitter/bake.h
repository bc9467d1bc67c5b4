// SPDX-License-Identifier: MIT
// Bake: turns fitted values (double) into the runtime's immutable Rig data
// (float, unorm16 weights), owned by a BakedRig.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "formats/example_set.h"
#include "formats/rig_file.h"
#include "runtime/rig.h"
#include "runtime/rig_arrays.h"

namespace skinffd::fitter {

// The rig's arrays (runtime::RigArrays) and what the rig file carries
// beside them (joint names, skin indices, report, triangles).
struct BakedRig : runtime::RigArrays {
  formats::RigFileExtras extras;
};

// Skeleton, rest geometry and joint names of the rest model; no weights yet.
BakedRig BakeRestModel(const formats::RestModel& rest);

// Quantises K-slot weights (each vertex summing to 1) to unorm16 summing to
// exactly 65535 (runtime::QuantiseWeights: largest-remainder rounding,
// per-weight error <= 1/65535; u8 joint indices up to 256 joints, else u16).
void BakeWeights(uint32_t influences, std::span<const uint32_t> joints, std::span<const double> weights,
                 BakedRig* rig);

// One lattice shared by `drivers`; table keys and coefficients as the runtime
// expects them (3 per control point per basis function, drivers in order).
void BakeFfd(const runtime::Lattice& lattice, std::span<const runtime::Driver> drivers,
             std::span<const float> driver_keys, std::span<const double> coefficients, BakedRig* rig);

// The dequantised weights of a baked rig, as the runtime sees them.
void DequantisedWeights(const BakedRig& rig, std::vector<uint32_t>* joints, std::vector<double>* weights);

}  // namespace skinffd::fitter
