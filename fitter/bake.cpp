// SPDX-License-Identifier: MIT
#include "fitter/bake.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace skinffd::fitter {

namespace {
runtime::Affine3f ToFloat(const formats::Affine3d& a) {
  runtime::Affine3f f;
  for (int i = 0; i < 12; ++i) (&f.m[0][0])[i] = float(a[i]);
  return f;
}
}  // namespace

BakedRig BakeRestModel(const formats::RestModel& rest) {
  BakedRig rig;
  rig.vertex_count = rest.vertex_count();
  for (const formats::RestJoint& j : rest.joints) {
    rig.parents.push_back(j.parent);
    for (double v : j.translation) rig.rest_translations.push_back(float(v));
    for (double v : j.rotation) rig.rest_rotations.push_back(float(v));
    for (double v : j.scale) rig.rest_scales.push_back(float(v));
    rig.parent_offsets.push_back(ToFloat(j.parent_offset));
    rig.inverse_bind.push_back(ToFloat(j.inverse_bind));
    rig.extras.joint_names.push_back(j.name);
    rig.extras.skin_indices.push_back(j.skin_index);
  }
  rig.rest_positions.assign(rest.positions.begin(), rest.positions.end());
  rig.rest_normals.assign(rest.normals.begin(), rest.normals.end());
  rig.rest_tangents.assign(rest.tangents.begin(), rest.tangents.end());
  rig.extras.triangles.assign(rest.triangles.begin(), rest.triangles.end());
  return rig;
}

void BakeWeights(uint32_t K, std::span<const uint32_t> joints, std::span<const double> weights, BakedRig* rig) {
  runtime::QuantiseWeights(K, joints, weights, rig);
}

void BakeFfd(const runtime::Lattice& lattice, std::span<const runtime::Driver> drivers,
             std::span<const float> driver_keys, std::span<const double> coefficients, BakedRig* rig) {
  rig->lattices = {lattice};
  rig->drivers.assign(drivers.begin(), drivers.end());
  rig->driver_keys.assign(driver_keys.begin(), driver_keys.end());
  rig->coefficients.assign(coefficients.begin(), coefficients.end());
}

void DequantisedWeights(const BakedRig& rig, std::vector<uint32_t>* joints, std::vector<double>* weights) {
  if (rig.joints8.empty()) joints->assign(rig.joints.begin(), rig.joints.end());
  else joints->assign(rig.joints8.begin(), rig.joints8.end());
  weights->resize(rig.weights.size());
  for (size_t i = 0; i < rig.weights.size(); ++i) (*weights)[i] = double(rig.weights[i]) / 65535.0;
}

}  // namespace skinffd::fitter
