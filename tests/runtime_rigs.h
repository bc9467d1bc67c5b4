// SPDX-License-Identifier: MIT
// Synthetic rigs for the runtime's tests and benchmarks, built without the
// fitter (the runtime is tested as an engine gets it): a random joint tree,
// random skinning weights, lattices and drivers with random coefficients.
// Deterministic per seed. tests/test_rigs.h converts them to the fitter's
// BakedRig for the fitter's tests.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "runtime/rig.h"
#include "runtime/rig_arrays.h"
#include "runtime/rig_math.h"

namespace skinffd::testing {

// A synthetic rig: the runtime's RigArrays and the joints' names.
struct TestRig : runtime::RigArrays {
  std::vector<std::string> joint_names;
};

struct SyntheticRigOptions {
  uint32_t vertices = 500;
  uint32_t joints = 5;
  uint32_t influences = 4;
  uint32_t drivers = 1;
  bool non_uniform_scale = false;
  bool sparse_weights = true;  // some slots zero
  std::array<uint32_t, 3> divisions{2, 3, 2};
  std::vector<float> table_keys;  // empty: linear drivers; else every driver a table over these keys
  bool bspline = false;           // lattice basis: cubic B-spline instead of Bernstein
  bool tangents = false;          // unit tangents orthogonal to the normals, random handedness
  uint32_t seed = 1;
};

// A random joint tree (parents first, small rest rotations, bones of length
// 0.5 along y, joints named j0, j1, ...) and inverse bind matrices inverting
// the rest globals (as a DCC exports them), computed in double.
inline void AddRandomJoints(uint32_t joint_count, bool non_uniform_scale, std::mt19937& rng, TestRig* rig) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::vector<std::array<double, 12>> globals(joint_count);
  for (uint32_t j = 0; j < joint_count; ++j) {
    const int32_t parent = j == 0 ? -1 : int32_t(rng() % j);
    const double translation[3] = {0.1 * unit(rng), j == 0 ? 0.0 : 0.5, 0.1 * unit(rng)};
    const double euler[3] = {0.3 * unit(rng), 0.3 * unit(rng), 0.3 * unit(rng)};
    double rotation[4], scale[3] = {1, 1, 1};
    rigmath::QuatFromEulerXyz(euler, rotation);
    if (non_uniform_scale)
      for (double& s : scale) s = 1.0 + 0.3 * unit(rng);
    rig->parents.push_back(parent);
    rig->rest_translations.insert(rig->rest_translations.end(), translation, translation + 3);
    rig->rest_rotations.insert(rig->rest_rotations.end(), rotation, rotation + 4);
    rig->rest_scales.insert(rig->rest_scales.end(), scale, scale + 3);
    rig->parent_offsets.push_back(runtime::Affine3f{{{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}}});
    std::string name = "j";  // (not "j" + to_string: GCC 12's -Wrestrict false positive)
    name += std::to_string(j);
    rig->joint_names.push_back(name);
    std::array<double, 12> local{}, inverse{};
    rigmath::AffineFromTrs(translation, rotation, scale, local.data());
    if (parent < 0) globals[j] = local;
    else rigmath::AffineMultiply(globals[parent].data(), local.data(), globals[j].data());
    rigmath::AffineInverse(globals[j].data(), inverse.data());
    runtime::Affine3f ibm;
    for (int i = 0; i < 12; ++i) (&ibm.m[0][0])[i] = float(inverse[i]);
    rig->inverse_bind.push_back(ibm);
  }
}

inline void SetRestGeometry(const std::vector<double>& positions, const std::vector<double>& normals, TestRig* rig) {
  rig->vertex_count = uint32_t(positions.size() / 3);
  rig->rest_positions.assign(positions.begin(), positions.end());
  rig->rest_normals.assign(normals.begin(), normals.end());
}

// Unit tangents perpendicular to the rig's normals (n x a random direction,
// normalised) with handedness +1 or -1 at random: glTF TANGENT's layout.
inline void AddRandomTangents(uint32_t seed, TestRig* rig) {
  std::mt19937 rng(seed * 7919u + 13u);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  rig->rest_tangents.resize(4 * size_t(rig->vertex_count));
  for (size_t v = 0; v < rig->vertex_count; ++v) {
    const double n[3] = {rig->rest_normals[3 * v], rig->rest_normals[3 * v + 1], rig->rest_normals[3 * v + 2]};
    double t[3] = {0, 0, 0}, len = 0;
    while (len < 1e-3) {
      const double r[3] = {unit(rng), unit(rng), unit(rng)};
      t[0] = n[1] * r[2] - n[2] * r[1], t[1] = n[2] * r[0] - n[0] * r[2], t[2] = n[0] * r[1] - n[1] * r[0];
      len = std::sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]);
    }
    for (int c = 0; c < 3; ++c) rig->rest_tangents[4 * v + c] = float(t[c] / len);
    rig->rest_tangents[4 * v + 3] = rng() % 2 ? 1.0f : -1.0f;
  }
}

// An axis-aligned lattice around `positions`, padded by `padding` x the
// bounding-box diagonal on each side.
inline runtime::Lattice LatticeAround(const std::vector<double>& positions, std::array<uint32_t, 3> divisions,
                                      double padding, runtime::LatticeBasis basis) {
  double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (size_t i = 0; i + 2 < positions.size(); i += 3)
    for (int c = 0; c < 3; ++c) lo[c] = std::min(lo[c], positions[i + c]), hi[c] = std::max(hi[c], positions[i + c]);
  const double diagonal = std::sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                                    (hi[2] - lo[2]) * (hi[2] - lo[2]));
  const double pad = std::max(padding * diagonal, 1e-6);
  runtime::Lattice lattice{};
  for (int r = 0; r < 3; ++r) {
    lattice.frame.m[r][r] = float(hi[r] - lo[r] + 2 * pad);
    lattice.frame.m[r][3] = float(lo[r] - pad);
    lattice.divisions[r] = divisions[r];
  }
  lattice.basis = basis;
  return lattice;
}

// A driver whose coefficients start at the rig's next one: linear, or a
// table over `table_keys` (appended to the rig's keys) if there are any.
inline runtime::Driver NextDriver(uint32_t joint, uint32_t axis, uint32_t lattice,
                                  const std::vector<float>& table_keys, TestRig* rig) {
  runtime::Driver drv;
  drv.joint = joint;
  drv.axis = axis;
  drv.lattice = lattice;
  drv.coefficient_offset = uint32_t(rig->coefficients.size());
  if (!table_keys.empty()) {
    drv.model = runtime::DriverModel::kTable;
    drv.key_offset = uint32_t(rig->driver_keys.size());
    drv.key_count = uint32_t(table_keys.size());
    rig->driver_keys.insert(rig->driver_keys.end(), table_keys.begin(), table_keys.end());
  }
  return drv;
}

inline TestRig MakeSyntheticRig(const SyntheticRigOptions& o) {
  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  TestRig rig;
  AddRandomJoints(o.joints, o.non_uniform_scale, rng, &rig);
  std::vector<double> positions, normals;
  for (uint32_t v = 0; v < o.vertices; ++v) {
    positions.insert(positions.end(), {0.3 * unit(rng), 1.0 + unit(rng), 0.3 * unit(rng)});
    double n[3] = {unit(rng), unit(rng), unit(rng)};
    const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) + 1e-9;
    normals.insert(normals.end(), {n[0] / len, n[1] / len, n[2] / len});
  }
  SetRestGeometry(positions, normals, &rig);
  if (o.tangents) AddRandomTangents(o.seed, &rig);
  std::vector<uint32_t> joints(size_t(o.vertices) * o.influences);
  std::vector<double> weights(joints.size());
  for (uint32_t v = 0; v < o.vertices; ++v) {
    double sum = 0;
    for (uint32_t k = 0; k < o.influences; ++k) {
      joints[v * o.influences + k] = rng() % o.joints;
      const bool zero = o.sparse_weights && k > 0 && rng() % 3 == 0;
      weights[v * o.influences + k] = zero ? 0.0 : 0.05 + std::abs(unit(rng));
      sum += weights[v * o.influences + k];
    }
    for (uint32_t k = 0; k < o.influences; ++k) weights[v * o.influences + k] /= sum;
  }
  runtime::QuantiseWeights(o.influences, joints, weights, &rig);
  if (o.drivers > 0) {
    const runtime::Lattice lattice = LatticeAround(
        positions, o.divisions, 0.01, o.bspline ? runtime::LatticeBasis::kCubicBSpline : runtime::LatticeBasis::kBernstein);
    const uint32_t P = runtime::ControlPointCount(lattice);
    rig.lattices = {lattice};
    for (uint32_t d = 0; d < o.drivers; ++d) {
      const runtime::Driver drv = NextDriver(d % o.joints, d % 3, 0, o.table_keys, &rig);
      rig.drivers.push_back(drv);
      for (uint32_t i = 0; i < 3 * P * runtime::DriverBasisCount(drv); ++i)
        rig.coefficients.push_back(float(0.05 * unit(rng)));
    }
  }
  return rig;
}

// A rig shaped like a character's for local drivers: the box [0, cells) is
// split into unit cells, one per joint (cell index x + cx*(y + cy*z)), and
// each cell holds n^3 vertices on a jittered grid. Vertices are stored cell
// by cell, in Morton order within a cell, so consecutive vertices are close
// in space, as in a real mesh's vertex buffer (a body part's vertices
// together, strips and vertex-cache order keeping neighbours near). Each
// vertex is skinned to its cell's joint and K-1 neighbouring cells' joints.
// Driver d (one for each of the first `drivers` cells, cell d's joint, axis
// d % 3) has a lattice of its own: Bernstein 3x3x3 over its cell grown by
// `overlap` cells on each side, with random coefficients on the 8 interior
// control points only, so its deltas are non-zero exactly inside that box
// (and vanish on its faces) and zero on every vertex outside it.
struct RegionRigOptions {
  std::array<uint32_t, 3> cells{3, 4, 5};
  uint32_t cell_vertices = 7;  // n: n^3 vertices per cell
  uint32_t influences = 4;
  uint32_t drivers = 60;  // at most the cell count
  double overlap = 0.5;
  std::vector<float> table_keys;  // empty: linear drivers; else every driver a table over these keys
  bool mixed = false;             // with table_keys: the odd drivers linear
  uint32_t seed = 1;
};

inline TestRig MakeRegionRig(const RegionRigOptions& o) {
  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const uint32_t cx = o.cells[0], cy = o.cells[1], cz = o.cells[2], cell_count = cx * cy * cz, n = o.cell_vertices;
  TestRig rig;
  AddRandomJoints(cell_count, false, rng, &rig);
  std::vector<double> positions, normals;
  // Grid points of one cell in Morton order (interleaved bits of i, j, k).
  std::vector<std::pair<uint64_t, std::array<uint32_t, 3>>> order;
  for (uint32_t k = 0; k < n; ++k)
    for (uint32_t j = 0; j < n; ++j)
      for (uint32_t i = 0; i < n; ++i) {
        uint64_t code = 0;
        for (uint32_t bit = 0; bit < 10; ++bit)
          code |= uint64_t((i >> bit) & 1) << (3 * bit) | uint64_t((j >> bit) & 1) << (3 * bit + 1) |
                  uint64_t((k >> bit) & 1) << (3 * bit + 2);
        order.push_back({code, {i, j, k}});
      }
  std::sort(order.begin(), order.end());
  std::vector<uint32_t> joints;
  std::vector<double> weights;
  for (uint32_t c = 0; c < cell_count; ++c) {
    const uint32_t cell[3] = {c % cx, c / cx % cy, c / (cx * cy)};
    for (const auto& [code, ijk] : order) {
      for (int a = 0; a < 3; ++a) positions.push_back(cell[a] + (ijk[a] + 0.5 + 0.3 * unit(rng)) / n);
      double nrm[3] = {unit(rng), unit(rng), unit(rng)};
      const double len = std::sqrt(nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]) + 1e-9;
      for (double x : nrm) normals.push_back(x / len);
      double sum = 0;
      for (uint32_t k = 0; k < o.influences; ++k) {
        uint32_t joint = c;
        if (k > 0) {  // a neighbouring cell's joint, along a random axis
          const int a = int(rng() % 3), dir = rng() % 2 ? 1 : -1;
          uint32_t neighbour[3] = {cell[0], cell[1], cell[2]};
          const int moved = int(neighbour[a]) + dir;
          if (moved >= 0 && moved < int(o.cells[a])) neighbour[a] = uint32_t(moved);
          joint = neighbour[0] + cx * (neighbour[1] + cy * neighbour[2]);
        }
        joints.push_back(joint);
        weights.push_back(k == 0 ? 1.0 : 0.05 + 0.3 * std::abs(unit(rng)));
        sum += weights.back();
      }
      for (uint32_t k = 0; k < o.influences; ++k) weights[weights.size() - o.influences + k] /= sum;
    }
  }
  SetRestGeometry(positions, normals, &rig);
  runtime::QuantiseWeights(o.influences, joints, weights, &rig);
  for (uint32_t d = 0; d < o.drivers && d < cell_count; ++d) {
    const uint32_t cell[3] = {d % cx, d / cx % cy, d / (cx * cy)};
    runtime::Lattice lattice{};
    for (int r = 0; r < 3; ++r) {
      lattice.frame.m[r][r] = float(1 + 2 * o.overlap);
      lattice.frame.m[r][3] = float(cell[r] - o.overlap);
      lattice.divisions[r] = 3;
    }
    lattice.basis = runtime::LatticeBasis::kBernstein;
    const runtime::Driver drv = NextDriver(d, d % 3, d, o.mixed && d % 2 ? std::vector<float>{} : o.table_keys, &rig);
    for (uint32_t f = 0; f < runtime::DriverBasisCount(drv); ++f)
      for (uint32_t k = 0; k < 4; ++k)
        for (uint32_t j = 0; j < 4; ++j)
          for (uint32_t i = 0; i < 4; ++i) {
            const bool interior = i % 3 != 0 && j % 3 != 0 && k % 3 != 0;
            for (int r = 0; r < 3; ++r) rig.coefficients.push_back(interior ? float(0.05 * unit(rng)) : 0.0f);
          }
    rig.lattices.push_back(lattice);
    rig.drivers.push_back(drv);
  }
  return rig;
}

// A random pose: small Euler angles, translations near rest. For a TestRig
// or a fitter::BakedRig (the same field names).
template <typename RigArrays>
void MakeRandomPose(const RigArrays& rig, uint32_t seed, std::vector<float>* euler, std::vector<float>* translations) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> unit(-1.0f, 1.0f);
  const size_t J = rig.parents.size();
  euler->resize(3 * J);
  translations->resize(3 * J);
  for (size_t i = 0; i < 3 * J; ++i) {
    (*euler)[i] = 0.8f * unit(rng);
    (*translations)[i] = rig.rest_translations[i] + 0.05f * unit(rng);
  }
}

}  // namespace skinffd::testing
