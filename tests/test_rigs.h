// Synthetic rigs for tests: a random joint chain, random skinning weights,
// one lattice and drivers with random coefficients. Deterministic per seed.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "fitter/bake.h"
#include "fitter/fit_pipeline.h"
#include "formats/example_set.h"
#include "runtime/deformer.h"
#include "runtime/rig_math.h"

namespace skinffd::testing {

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
  uint32_t seed = 1;
};

// A random joint tree (parents first, small rest rotations, bones of length
// 0.5 along y) and inverse bind matrices inverting the rest globals.
inline void AddRandomJoints(uint32_t joint_count, bool non_uniform_scale, std::mt19937& rng,
                            formats::RestModel* out) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  formats::RestModel& rest = *out;
  for (uint32_t j = 0; j < joint_count; ++j) {
    formats::RestJoint joint;
    joint.name = "j";
    joint.name += std::to_string(j);
    joint.skin_index = j;
    joint.parent = j == 0 ? -1 : int32_t(rng() % j);
    joint.translation = {0.1 * unit(rng), j == 0 ? 0.0 : 0.5, 0.1 * unit(rng)};
    double euler[3] = {0.3 * unit(rng), 0.3 * unit(rng), 0.3 * unit(rng)};
    rigmath::QuatFromEulerXyz(euler, joint.rotation.data());
    if (non_uniform_scale) joint.scale = {1.0 + 0.3 * unit(rng), 1.0 + 0.3 * unit(rng), 1.0 + 0.3 * unit(rng)};
    rest.joints.push_back(joint);
  }
  // Inverse bind matrices: inverses of the rest globals (as a DCC exports them).
  std::vector<formats::Affine3d> globals(joint_count);
  for (uint32_t j = 0; j < joint_count; ++j) {
    const formats::RestJoint& joint = rest.joints[j];
    formats::Affine3d local;
    rigmath::AffineFromTrs(joint.translation.data(), joint.rotation.data(), joint.scale.data(), local.data());
    if (joint.parent < 0) globals[j] = local;
    else rigmath::AffineMultiply(globals[joint.parent].data(), local.data(), globals[j].data());
    rigmath::AffineInverse(globals[j].data(), rest.joints[j].inverse_bind.data());
  }
}

inline fitter::BakedRig MakeSyntheticRig(const SyntheticRigOptions& o) {
  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  formats::RestModel rest;
  AddRandomJoints(o.joints, o.non_uniform_scale, rng, &rest);
  for (uint32_t v = 0; v < o.vertices; ++v) {
    rest.positions.insert(rest.positions.end(), {0.3 * unit(rng), 1.0 + unit(rng), 0.3 * unit(rng)});
    double n[3] = {unit(rng), unit(rng), unit(rng)};
    const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) + 1e-9;
    rest.normals.insert(rest.normals.end(), {n[0] / len, n[1] / len, n[2] / len});
  }
  fitter::BakedRig rig = fitter::BakeRestModel(rest);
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
  fitter::BakeWeights(o.influences, joints, weights, &rig);
  if (o.drivers > 0) {
    const runtime::Lattice lattice = fitter::LatticeAroundMesh(
        rest.positions, o.divisions, 0.01, o.bspline ? runtime::LatticeBasis::kCubicBSpline : runtime::LatticeBasis::kBernstein);
    const uint32_t P = runtime::ControlPointCount(lattice);
    std::vector<runtime::Driver> drivers;
    std::vector<float> keys;
    std::vector<double> coefficients;
    for (uint32_t d = 0; d < o.drivers; ++d) {
      runtime::Driver drv;
      drv.joint = d % o.joints;
      drv.axis = d % 3;
      drv.coefficient_offset = uint32_t(coefficients.size());
      if (!o.table_keys.empty()) {
        drv.model = runtime::DriverModel::kTable;
        drv.key_offset = uint32_t(keys.size());
        drv.key_count = uint32_t(o.table_keys.size());
        keys.insert(keys.end(), o.table_keys.begin(), o.table_keys.end());
      }
      drivers.push_back(drv);
      for (uint32_t i = 0; i < 3 * P * runtime::DriverBasisCount(drv); ++i) coefficients.push_back(0.05 * unit(rng));
    }
    fitter::BakeFfd(lattice, drivers, keys, coefficients, &rig);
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
  uint32_t seed = 1;
};

inline fitter::BakedRig MakeRegionRig(const RegionRigOptions& o) {
  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const uint32_t cx = o.cells[0], cy = o.cells[1], cz = o.cells[2], cell_count = cx * cy * cz, n = o.cell_vertices;
  formats::RestModel rest;
  AddRandomJoints(cell_count, false, rng, &rest);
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
      for (int a = 0; a < 3; ++a) rest.positions.push_back(cell[a] + (ijk[a] + 0.5 + 0.3 * unit(rng)) / n);
      double nrm[3] = {unit(rng), unit(rng), unit(rng)};
      const double len = std::sqrt(nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]) + 1e-9;
      for (double x : nrm) rest.normals.push_back(x / len);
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
  fitter::BakedRig rig = fitter::BakeRestModel(rest);
  fitter::BakeWeights(o.influences, joints, weights, &rig);
  for (uint32_t d = 0; d < o.drivers && d < cell_count; ++d) {
    const uint32_t cell[3] = {d % cx, d / cx % cy, d / (cx * cy)};
    runtime::Lattice lattice{};
    for (int r = 0; r < 3; ++r) {
      lattice.frame.m[r][r] = float(1 + 2 * o.overlap);
      lattice.frame.m[r][3] = float(cell[r] - o.overlap);
      lattice.divisions[r] = 3;
    }
    lattice.basis = runtime::LatticeBasis::kBernstein;
    runtime::Driver drv;
    drv.joint = d;
    drv.axis = d % 3;
    drv.lattice = d;
    drv.coefficient_offset = uint32_t(rig.coefficients.size());
    if (!o.table_keys.empty()) {
      drv.model = runtime::DriverModel::kTable;
      drv.key_offset = uint32_t(rig.driver_keys.size());
      drv.key_count = uint32_t(o.table_keys.size());
      rig.driver_keys.insert(rig.driver_keys.end(), o.table_keys.begin(), o.table_keys.end());
    }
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

// A random pose: small Euler angles, translations near rest.
inline void MakeRandomPose(const fitter::BakedRig& rig, uint32_t seed, std::vector<float>* euler,
                           std::vector<float>* translations) {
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

// Examples evaluated by the runtime on `rig` (its FFD included): random
// poses (seeds `seed`, `seed` + 1, ...), each edited by `pose(e, euler)`
// when given (to put a driver at a chosen angle) before it is evaluated.
inline std::vector<formats::Example> ExamplesFromRig(
    const fitter::BakedRig& rig, uint32_t count, uint32_t seed = 100,
    const std::function<void(uint32_t, std::vector<float>&)>& pose = {}) {
  std::unique_ptr<runtime::Deformer> deformer;
  if (!runtime::Deformer::Create(rig.view(), &deformer).ok()) return {};
  runtime::Evaluator evaluator(*deformer);
  std::vector<formats::Example> examples;
  for (uint32_t e = 0; e < count; ++e) {
    std::vector<float> euler, translations;
    MakeRandomPose(rig, seed + e, &euler, &translations);
    if (pose) pose(e, euler);
    std::vector<float> out(3 * size_t(rig.vertex_count));
    evaluator.Run(runtime::EulerPose{euler, translations}, runtime::MeshOutput{out, 3, {}, 3});
    formats::Example ex;
    ex.name = "e";
    ex.name += std::to_string(e);
    ex.pose.euler_rad.assign(euler.begin(), euler.end());
    ex.pose.translations.assign(translations.begin(), translations.end());
    ex.positions.assign(out.begin(), out.end());
    examples.push_back(std::move(ex));
  }
  return examples;
}

}  // namespace skinffd::testing
