// SPDX-License-Identifier: MIT
#include "runtime/lattice_ffd.h"

#include <vector>

#ifdef _OPENMP
#include <omp.h>
#endif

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
  const uint32_t nx = ControlPointsAlong(lattice, 0), ny = ControlPointsAlong(lattice, 1);

  // Load time, once per basis function. Inside an engine's OpenMP region it
  // stays on the calling thread, as Run does (Evaluator::RegionThreads).
#pragma omp parallel for schedule(static) if (omp_get_level() == 0)
  for (int64_t v = 0; v < int64_t(rig.vertex_count); ++v) {
    const double p[3] = {rig.rest_positions[3 * v], rig.rest_positions[3 * v + 1], rig.rest_positions[3 * v + 2]};
    double d[3] = {0, 0, 0}, g[3][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
    double stu[3];
    LatticeCoordinates(to_lattice, p, stu);
    if (InsideLattice(stu)) {
      // Only the vertex's box: every other control point's weight and
      // gradient are exactly zero, so the sums (in ascending control-point
      // order, as over the whole lattice) are the same.
      double basis[3][kMaxLatticeDivisions + 3], derivative[3][kMaxLatticeDivisions + 3];
      uint32_t first[3], count[3];
      LatticeAxisBases<double>(lattice, stu, basis, want_gradient ? derivative : nullptr, first, count);
      const double *bs = basis[0], *bt = basis[1], *bu = basis[2];
      const double *ds = derivative[0], *dt = derivative[1], *du = derivative[2];
      for (uint32_t k = first[2]; k < first[2] + count[2]; ++k)
        for (uint32_t j = first[1]; j < first[1] + count[1]; ++j)
          for (uint32_t i = first[0]; i < first[0] + count[0]; ++i) {
            const float* c = &coefficients[3 * (i + nx * (j + ny * size_t(k)))];
            const double w = bs[i] * bt[j] * bu[k];
            double grad[3] = {0, 0, 0};
            if (want_gradient) {
              // d/dstu, then the chain rule through the linear part of to_lattice.
              const double g_stu[3] = {ds[i] * bt[j] * bu[k], bs[i] * dt[j] * bu[k], bs[i] * bt[j] * du[k]};
              for (int col = 0; col < 3; ++col)
                grad[col] = g_stu[0] * to_lattice[col] + g_stu[1] * to_lattice[4 + col] + g_stu[2] * to_lattice[8 + col];
            }
            for (int r = 0; r < 3; ++r) {
              d[r] += w * double(c[r]);
              if (want_gradient)
                for (int col = 0; col < 3; ++col) g[r][col] += double(c[r]) * grad[col];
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
