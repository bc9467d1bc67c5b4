// SPDX-License-Identifier: MIT
#include "runtime/rig.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "runtime/rig_math.h"

namespace skinffd::runtime {

namespace {

// Finite and at most kMaxMagnitude in magnitude (NaN fails the comparison).
bool AllWithinMagnitude(std::span<const float> values) {
  for (float v : values)
    if (!(std::abs(v) <= kMaxMagnitude)) return false;
  return true;
}

bool AllWithinMagnitude(std::span<const Affine3f> values) {
  for (const Affine3f& a : values)
    if (!AllWithinMagnitude(std::span<const float>(&a.m[0][0], 12))) return false;
  return true;
}

// A bound on the largest factor by which the linear part A of `a`
// stretches a vector (its spectral norm): ||A||_2^2 = rho(A^T A) <=
// ||A^T A||_inf, the largest row sum of |A^T A|. Exact for a rotation (1)
// or a rotation times a uniform scale.
double StretchBound(const Affine3f& a) {
  double largest = 0;
  for (int r = 0; r < 3; ++r) {
    double row = 0;
    for (int c = 0; c < 3; ++c) {
      double ata = 0;
      for (int k = 0; k < 3; ++k) ata += double(a.m[k][r]) * double(a.m[k][c]);
      row += std::abs(ata);
    }
    largest = std::max(largest, row);
  }
  return std::sqrt(largest);
}

Status CheckSize(const char* what, size_t actual, size_t expected) {
  if (actual == expected) return Status::Ok();
  return Status::Error(std::string(what) + ": " + std::to_string(actual) +
                       " values, expected " + std::to_string(expected));
}

Status ValidateSkeleton(const Skeleton& s) {
  const size_t J = s.joint_count;
  if (J == 0) return Status::Error("skeleton has no joints");
  if (J > kMaxJoints) return Status::Error("skeleton has " + std::to_string(J) + " joints, limit " + std::to_string(kMaxJoints));
  SKINFFD_RETURN_IF_ERROR(CheckSize("joint parents", s.parents.size(), J));
  SKINFFD_RETURN_IF_ERROR(CheckSize("rest translations", s.rest_translations.size(), 3 * J));
  SKINFFD_RETURN_IF_ERROR(CheckSize("rest rotations", s.rest_rotations.size(), 4 * J));
  SKINFFD_RETURN_IF_ERROR(CheckSize("rest scales", s.rest_scales.size(), 3 * J));
  SKINFFD_RETURN_IF_ERROR(CheckSize("parent offsets", s.parent_offsets.size(), J));
  SKINFFD_RETURN_IF_ERROR(CheckSize("inverse bind matrices", s.inverse_bind.size(), J));
  for (size_t j = 0; j < J; ++j) {
    // Parents first also rules out cycles: every chain strictly decreases.
    const int32_t p = s.parents[j];
    if (p < -1 || p >= static_cast<int32_t>(j))
      return Status::Error("joint " + std::to_string(j) + " has parent " + std::to_string(p) +
                           ": joints must be ordered parents first (no cycles)");
  }
  if (!AllWithinMagnitude(s.rest_translations) || !AllWithinMagnitude(s.rest_rotations) || !AllWithinMagnitude(s.rest_scales) ||
      !AllWithinMagnitude(s.parent_offsets) || !AllWithinMagnitude(s.inverse_bind))
    return Status::Error("skeleton holds a NaN or infinite value (or one beyond 1e8 in magnitude)");
  // The largest stretch a joint's chain can compose (G_j = G_parent *
  // parent_offset_j * L_j: each offset's linear part and each rest scale):
  // bounded, so that no product of rest transforms overflows.
  std::vector<double> chain(J, 1.0);
  for (size_t j = 0; j < J; ++j) {
    double largest = 0;
    for (int c = 0; c < 3; ++c) largest = std::max(largest, double(std::abs(s.rest_scales[3 * j + c])));
    if (largest > kMaxRestScale)
      return Status::Error("joint " + std::to_string(j) + " rest scale is beyond " + std::to_string(int(kMaxRestScale)));
    chain[j] = largest * StretchBound(s.parent_offsets[j]) * (s.parents[j] < 0 ? 1.0 : chain[size_t(s.parents[j])]);
    if (chain[j] > kMaxChainScale)
      return Status::Error("joint " + std::to_string(j) +
                           ": its chain's rest scales and parent offsets multiply to beyond 1e6");
  }
  for (size_t j = 0; j < J; ++j) {
    const float* q = &s.rest_rotations[4 * j];
    const float n = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    if (std::abs(n - 1.0f) > 1e-3f)
      return Status::Error("joint " + std::to_string(j) + " rest rotation is not a unit quaternion");
  }
  return Status::Ok();
}

Status ValidateWeights(const SkinWeights& w, uint32_t V, uint32_t J) {
  if (w.influences < 1 || w.influences > kMaxInfluences)
    return Status::Error("influences per vertex is " + std::to_string(w.influences) + ", must be 1.." +
                         std::to_string(kMaxInfluences));
  const size_t n = size_t(V) * w.influences;
  if (w.joints.empty() == w.joints8.empty())
    return Status::Error(w.joints.empty() ? "skin joint indices are missing"
                                          : "skin joint indices are given both as u8 and as u16");
  SKINFFD_RETURN_IF_ERROR(CheckSize("skin joint indices", w.joints.empty() ? w.joints8.size() : w.joints.size(), n));
  SKINFFD_RETURN_IF_ERROR(CheckSize("skin weights", w.weights.size(), n));
  for (uint32_t v = 0; v < V; ++v) {
    uint32_t sum = 0;
    for (uint32_t k = 0; k < w.influences; ++k) {
      const size_t i = size_t(v) * w.influences + k;
      const uint32_t joint = JointIndex(w, i);
      if (joint >= J)
        return Status::Error("vertex " + std::to_string(v) + " names joint " + std::to_string(joint) +
                             ", the skeleton has " + std::to_string(J));
      sum += w.weights[i];
    }
    if (sum != 65535)
      return Status::Error("vertex " + std::to_string(v) + " weights sum to " + std::to_string(sum) +
                           "/65535, not 1");
  }
  return Status::Ok();
}

Status ValidateFfd(const Rig& rig) {
  // The rig file's reader refuses more; so does this, so that no rig is
  // fitted and written that its own file could not load.
  if (rig.lattices.size() > kMaxLattices)
    return Status::Error("rig has " + std::to_string(rig.lattices.size()) + " lattices, limit " +
                         std::to_string(kMaxLattices));
  if (rig.drivers.size() > kMaxDrivers)
    return Status::Error("rig has " + std::to_string(rig.drivers.size()) + " drivers, limit " +
                         std::to_string(kMaxDrivers));
  for (size_t l = 0; l < rig.lattices.size(); ++l) {
    const Lattice& lat = rig.lattices[l];
    for (uint32_t d : lat.divisions)
      if (d < 1 || d > kMaxLatticeDivisions)
        return Status::Error("lattice " + std::to_string(l) + " has " + std::to_string(d) +
                             " divisions on an axis, must be 1.." + std::to_string(kMaxLatticeDivisions));
    if (lat.basis != LatticeBasis::kBernstein && lat.basis != LatticeBasis::kCubicBSpline)
      return Status::Error("lattice " + std::to_string(l) + " has unknown basis " +
                           std::to_string(uint32_t(lat.basis)));
    if (!AllWithinMagnitude(std::span<const float>(&lat.frame.m[0][0], 12)))
      return Status::Error("lattice " + std::to_string(l) + " frame holds a NaN or infinite value (or one beyond 1e8 in magnitude)");
    Affine3f inverse;
    if (!rigmath::AffineInverse(&lat.frame.m[0][0], &inverse.m[0][0]) ||
        !AllWithinMagnitude(std::span<const float>(&inverse.m[0][0], 12)))
      return Status::Error("lattice " + std::to_string(l) + " frame is singular (or its inverse beyond 1e8)");
  }
  // Every key, a driver's or not (a file's unused key is still a value in it).
  if (!AllWithinMagnitude(rig.driver_keys)) return Status::Error("table keys hold a NaN or infinite value (or one beyond 1e8 in magnitude)");
  size_t expected_coefficients = 0;
  for (size_t d = 0; d < rig.drivers.size(); ++d) {
    const Driver& drv = rig.drivers[d];
    const std::string name = "driver " + std::to_string(d);
    if (drv.joint >= rig.skeleton.joint_count) return Status::Error(name + " names a joint out of range");
    if (drv.axis > 2) return Status::Error(name + " has axis " + std::to_string(drv.axis) + ", must be 0..2");
    if (drv.lattice >= rig.lattices.size()) return Status::Error(name + " names a lattice out of range");
    if (uint32_t(drv.coordinate) > uint32_t(DriverCoordinate::kSwingB))
      return Status::Error(name + " has unknown coordinate " + std::to_string(uint32_t(drv.coordinate)));
    if (drv.model == DriverModel::kTable) {
      if (drv.key_count < 2 || drv.key_count > kMaxDriverKeys)
        return Status::Error(name + " has " + std::to_string(drv.key_count) + " table keys, must be 2.." +
                             std::to_string(kMaxDriverKeys));
      if (size_t(drv.key_offset) + drv.key_count > rig.driver_keys.size())
        return Status::Error(name + " table keys lie outside the key array");
      for (uint32_t i = 0; i < drv.key_count; ++i) {
        const float key = rig.driver_keys[drv.key_offset + i];
        if (i > 0 && !(key > rig.driver_keys[drv.key_offset + i - 1]))
          return Status::Error(name + " table keys are not strictly increasing");
      }
    } else if (drv.model != DriverModel::kLinear) {
      return Status::Error(name + " has unknown model " + std::to_string(uint32_t(drv.model)));
    } else if (drv.key_count != 0) {
      return Status::Error(name + " is linear but has table keys");
    }
    const size_t count = 3 * size_t(ControlPointCount(rig.lattices[drv.lattice])) * DriverBasisCount(drv);
    if (drv.coefficient_offset != expected_coefficients)
      return Status::Error(name + " coefficients do not follow the previous driver's");
    expected_coefficients += count;
  }
  SKINFFD_RETURN_IF_ERROR(CheckSize("FFD coefficients", rig.coefficients.size(), expected_coefficients));
  if (!AllWithinMagnitude(rig.coefficients)) return Status::Error("FFD coefficients hold a NaN or infinite value (or one beyond 1e8 in magnitude)");
  return Status::Ok();
}

}  // namespace

Status ValidateRig(const Rig& rig) {
  const uint32_t V = rig.vertex_count;
  if (V == 0) return Status::Error("rig has no vertices");
  if (V > kMaxVertices)
    return Status::Error("rig has " + std::to_string(V) + " vertices, limit " + std::to_string(kMaxVertices));
  SKINFFD_RETURN_IF_ERROR(ValidateSkeleton(rig.skeleton));
  SKINFFD_RETURN_IF_ERROR(CheckSize("rest positions", rig.rest_positions.size(), 3 * size_t(V)));
  if (!rig.rest_normals.empty())
    SKINFFD_RETURN_IF_ERROR(CheckSize("rest normals", rig.rest_normals.size(), 3 * size_t(V)));
  if (!rig.rest_tangents.empty()) {
    if (rig.rest_normals.empty()) return Status::Error("rig has tangents but no normals");
    SKINFFD_RETURN_IF_ERROR(CheckSize("rest tangents", rig.rest_tangents.size(), 4 * size_t(V)));
    for (size_t v = 0; v < V; ++v)
      if (rig.rest_tangents[4 * v + 3] != 1.0f && rig.rest_tangents[4 * v + 3] != -1.0f)
        return Status::Error("tangent " + std::to_string(v) + "'s handedness is not +1 or -1");
  }
  if (!AllWithinMagnitude(rig.rest_positions) || !AllWithinMagnitude(rig.rest_normals) || !AllWithinMagnitude(rig.rest_tangents))
    return Status::Error("rest geometry holds a NaN or infinite value (or one beyond 1e8 in magnitude)");
  SKINFFD_RETURN_IF_ERROR(ValidateWeights(rig.weights, V, rig.skeleton.joint_count));
  return ValidateFfd(rig);
}

const char* DriverModelName(DriverModel model) {
  switch (model) {
    case DriverModel::kLinear: return "linear";
    case DriverModel::kTable: return "table";
  }
  return "unknown";
}

const char* LatticeBasisName(LatticeBasis basis) {
  switch (basis) {
    case LatticeBasis::kBernstein: return "bernstein";
    case LatticeBasis::kCubicBSpline: return "bspline";
  }
  return "unknown";
}

namespace {
constexpr const char* kAxisNames[3] = {"x", "y", "z"};
}  // namespace

std::string DriverCoordinateName(DriverCoordinate coordinate, uint32_t axis) {
  if (axis > 2) return "unknown";
  const std::string a = kAxisNames[axis];
  switch (coordinate) {
    case DriverCoordinate::kEuler: return a;
    case DriverCoordinate::kTwist: return "twist-" + a;
    case DriverCoordinate::kSwingA: return "swing-" + a + "." + kAxisNames[(axis + 1) % 3];
    case DriverCoordinate::kSwingB: return "swing-" + a + "." + kAxisNames[(axis + 2) % 3];
  }
  return "unknown";
}

bool ParseDriverModel(std::string_view name, DriverModel* model) {
  for (DriverModel m : {DriverModel::kLinear, DriverModel::kTable})
    if (name == DriverModelName(m)) return *model = m, true;
  return false;
}

bool ParseLatticeBasis(std::string_view name, LatticeBasis* basis) {
  for (LatticeBasis b : {LatticeBasis::kBernstein, LatticeBasis::kCubicBSpline})
    if (name == LatticeBasisName(b)) return *basis = b, true;
  return false;
}

bool ParseDriverCoordinate(std::string_view name, DriverCoordinate* coordinate, uint32_t* axis) {
  for (uint32_t a = 0; a < 3; ++a)
    for (DriverCoordinate c : {DriverCoordinate::kEuler, DriverCoordinate::kTwist, DriverCoordinate::kSwingA,
                               DriverCoordinate::kSwingB})
      if (name == DriverCoordinateName(c, a)) {
        *coordinate = c;
        *axis = a;
        return true;
      }
  return false;
}

}  // namespace skinffd::runtime
