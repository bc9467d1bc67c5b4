// SPDX-License-Identifier: MIT
#include "runtime/lattice_ffd.h"

#include <vector>

#include "runtime/rig_math.h"

namespace skinffd::runtime {

void ComputeCorrectiveDeltas(const Rig& rig, uint32_t driver, uint32_t basis, std::span<float> delta_positions,
                             std::span<float> delta_normals, std::span<float> delta_tangents) {
  const Driver& drv = rig.drivers[driver];
  const Lattice& lattice = rig.lattices[drv.lattice];
  const uint32_t cp_count = ControlPointCount(lattice);
  const float* coefficients = &rig.coefficients[drv.coefficient_offset + size_t(basis) * 3 * cp_count];
  // Basis and deltas in double: done once per rig, and keeps the float deltas
  // as close as possible to the fitter's double-precision model.
  double frame[12], to_lattice[12];
  for (int i = 0; i < 12; ++i) frame[i] = (&lattice.frame.m[0][0])[i];
  rigmath::AffineInverse(frame, to_lattice);  // ValidateRig checked invertibility
  const bool want_normals = !delta_normals.empty() && !rig.rest_normals.empty();
  const bool want_tangents = !delta_tangents.empty() && !rig.rest_tangents.empty();
  const bool want_gradient = want_normals || want_tangents;
  std::vector<double> weights(cp_count), gradients(want_gradient ? 3 * cp_count : 0);

#pragma omp parallel for schedule(static) firstprivate(weights, gradients)
  for (int64_t v = 0; v < int64_t(rig.vertex_count); ++v) {
    const double p[3] = {rig.rest_positions[3 * v], rig.rest_positions[3 * v + 1], rig.rest_positions[3 * v + 2]};
    double d[3] = {0, 0, 0}, g[3][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
    if (LatticeBasisWeights<double>(lattice, to_lattice, p, weights, gradients)) {
      for (uint32_t k = 0; k < cp_count; ++k) {
        for (int r = 0; r < 3; ++r) {
          const double c = coefficients[3 * k + r];
          d[r] += weights[k] * c;
          if (want_gradient)
            for (int col = 0; col < 3; ++col) g[r][col] += c * gradients[3 * k + col];
        }
      }
    }
    for (int r = 0; r < 3; ++r) delta_positions[3 * v + r] = float(d[r]);
    if (want_normals) {
      const double n[3] = {rig.rest_normals[3 * v], rig.rest_normals[3 * v + 1], rig.rest_normals[3 * v + 2]};
      for (int c = 0; c < 3; ++c)
        delta_normals[3 * v + c] = float(-(g[0][c] * n[0] + g[1][c] * n[1] + g[2][c] * n[2]));
    }
    if (want_tangents) {  // a surface direction maps by F = I + a G: G t per unit activation
      const double t[3] = {rig.rest_tangents[4 * v], rig.rest_tangents[4 * v + 1], rig.rest_tangents[4 * v + 2]};
      for (int r = 0; r < 3; ++r) delta_tangents[3 * v + r] = float(g[r][0] * t[0] + g[r][1] * t[1] + g[r][2] * t[2]);
    }
  }
}

}  // namespace skinffd::runtime
