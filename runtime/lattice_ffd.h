// LatticeFfd: Sederberg-Parry free-form deformation with a trivariate
// Bernstein lattice, evaluated in bind space.
//
// A point p with lattice coordinates (s, t, u) in [0,1]^3 moves by
//   D(p) = sum_{ijk} B_i^l(s) B_j^m(t) B_k^n(u) d_ijk
// where d_ijk is the displacement of control point ijk. Bernstein polynomials
// reproduce the undisplaced lattice exactly, so zero displacements are the
// identity. Points outside the lattice are not moved.
//
// Templates so the fitter (double) and the runtime (float) share one
// definition of the basis.
#pragma once

#include <cstdint>
#include <span>

#include "runtime/rig.h"

namespace skinffd::runtime {

// Bernstein basis of degree n at s: b[i] = C(n,i) s^i (1-s)^(n-i), i = 0..n,
// and its derivative db[i] = n (B_{i-1}^{n-1}(s) - B_i^{n-1}(s)) if db is not
// null. Cost O(n^2), n <= kMaxLatticeDivisions.
template <typename T>
void BernsteinBasis(uint32_t n, T s, T* b, T* db) {
  // De Casteljau-style build-up: degree-r basis from degree r-1.
  T lower[kMaxLatticeDivisions + 1];
  b[0] = T(1);
  for (uint32_t r = 1; r <= n; ++r) {
    if (r == n && db != nullptr)
      for (uint32_t i = 0; i < r; ++i) lower[i] = b[i];
    T carry = T(0);
    for (uint32_t i = 0; i < r; ++i) {
      const T v = b[i];
      b[i] = carry + (T(1) - s) * v;
      carry = s * v;
    }
    b[r] = carry;
  }
  if (db != nullptr) {
    if (n == 0) {
      db[0] = T(0);
      return;
    }
    for (uint32_t i = 0; i <= n; ++i) {
      const T left = i > 0 ? lower[i - 1] : T(0);
      const T right = i < n ? lower[i] : T(0);
      db[i] = T(n) * (left - right);
    }
  }
}

// Lattice coordinates of bind-space point p; `to_lattice` is the inverse of
// Lattice::frame (12 scalars, row-major 3x4).
template <typename T>
void LatticeCoordinates(const T* to_lattice, const T* p, T* stu) {
  for (int r = 0; r < 3; ++r)
    stu[r] = to_lattice[4 * r] * p[0] + to_lattice[4 * r + 1] * p[1] + to_lattice[4 * r + 2] * p[2] +
             to_lattice[4 * r + 3];
}

template <typename T>
bool InsideLattice(const T* stu) {
  const T eps = T(1e-6);
  return stu[0] >= -eps && stu[0] <= 1 + eps && stu[1] >= -eps && stu[1] <= 1 + eps && stu[2] >= -eps &&
         stu[2] <= 1 + eps;
}

// Basis weight of every control point at p (ControlPointCount entries, index
// i + (l+1)*(j + (m+1)*k)) and, if `gradients` is not null, each weight's
// gradient with respect to bind-space p (3 per control point). Returns false,
// with all weights zero, when p lies outside the lattice.
// Cost O((l+1)(m+1)(n+1)).
template <typename T>
bool LatticeBasisWeights(const Lattice& lattice, const T* to_lattice, const T* p, std::span<T> weights,
                         std::span<T> gradients) {
  const uint32_t l = lattice.divisions[0], m = lattice.divisions[1], n = lattice.divisions[2];
  T stu[3];
  LatticeCoordinates(to_lattice, p, stu);
  if (!InsideLattice(stu)) {
    for (T& w : weights) w = T(0);
    for (T& g : gradients) g = T(0);
    return false;
  }
  T bs[kMaxLatticeDivisions + 1], bt[kMaxLatticeDivisions + 1], bu[kMaxLatticeDivisions + 1];
  T ds[kMaxLatticeDivisions + 1], dt[kMaxLatticeDivisions + 1], du[kMaxLatticeDivisions + 1];
  const bool want_gradients = !gradients.empty();
  BernsteinBasis(l, stu[0], bs, want_gradients ? ds : nullptr);
  BernsteinBasis(m, stu[1], bt, want_gradients ? dt : nullptr);
  BernsteinBasis(n, stu[2], bu, want_gradients ? du : nullptr);
  uint32_t index = 0;
  for (uint32_t k = 0; k <= n; ++k) {
    for (uint32_t j = 0; j <= m; ++j) {
      for (uint32_t i = 0; i <= l; ++i, ++index) {
        weights[index] = bs[i] * bt[j] * bu[k];
        if (want_gradients) {
          // d/dstu, then chain rule through the linear part of to_lattice.
          const T g_stu[3] = {ds[i] * bt[j] * bu[k], bs[i] * dt[j] * bu[k], bs[i] * bt[j] * du[k]};
          for (int c = 0; c < 3; ++c)
            gradients[3 * index + c] =
                g_stu[0] * to_lattice[c] + g_stu[1] * to_lattice[4 + c] + g_stu[2] * to_lattice[8 + c];
        }
      }
    }
  }
  return true;
}

// Per-vertex corrective deltas of one basis function of a driver: the FFD
// displacement per unit activation at every rest vertex,
// delta_positions[3v..3v+2], and the first-order change of the rest normal
// per unit activation, delta_normals: the deformation gradient is
// F = I + a * G, normals map by F^-T, which is I - a * G^T to first order.
// Both are pose-independent, so evaluating the FFD per frame costs 3
// multiply-adds per vertex and active basis function. delta_normals may be
// empty (rig without normals). Cost O(V * control points).
void ComputeCorrectiveDeltas(const Rig& rig, uint32_t driver, uint32_t basis, std::span<float> delta_positions,
                             std::span<float> delta_normals);

}  // namespace skinffd::runtime
