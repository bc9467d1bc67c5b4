// SPDX-License-Identifier: MIT
// LatticeFfd: free-form deformation with a trivariate lattice, evaluated in
// bind space: Sederberg-Parry's Bernstein polynomials, or uniform cubic
// B-splines (local support).
//
// A point p with lattice coordinates (s, t, u) in [0,1]^3 moves by
//   D(p) = sum_{ijk} B_i(s) B_j(t) B_k(u) d_ijk
// where d_ijk is the displacement of control point ijk. Both bases reproduce
// the undisplaced lattice exactly, so zero displacements are the identity.
// Points outside the lattice are not moved.
//
// Templates so the fitter (double) and the runtime (float) share one
// definition of the basis.
#pragma once

#include <cstdint>
#include <span>

#include "rig.h"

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

// The span of s in [0, 1] over `spans` spans, clamped to [0, spans - 1]:
// the basis is non-zero at control points span .. span + 3.
template <typename T>
int CubicBSplineSpan(uint32_t spans, T s) {
  const int j = static_cast<int>(s * T(spans));
  return j < 0 ? 0 : (j > int(spans) - 1 ? int(spans) - 1 : j);
}

// Uniform cubic B-spline basis over `spans` spans at s in [0, 1]: spans+3
// values b[i], at most four non-zero, and d/ds in db if not null. Control
// point i sits at lattice coordinate (i - 1) / spans (its Greville abscissa),
// so the basis reproduces linear functions, as Bernstein's does.
template <typename T>
void CubicBSplineBasis(uint32_t spans, T s, T* b, T* db) {
  const T u = s * T(spans);
  const int j = CubicBSplineSpan(spans, s);
  const T t = u - T(j), t2 = t * t, t3 = t2 * t, r = T(1) - t;
  for (uint32_t i = 0; i < spans + 3; ++i) b[i] = T(0);
  b[j] = r * r * r / T(6);
  b[j + 1] = (T(3) * t3 - T(6) * t2 + T(4)) / T(6);
  b[j + 2] = (T(-3) * t3 + T(3) * t2 + T(3) * t + T(1)) / T(6);
  b[j + 3] = t3 / T(6);
  if (db == nullptr) return;
  for (uint32_t i = 0; i < spans + 3; ++i) db[i] = T(0);
  const T n = T(spans);
  db[j] = -n * r * r / T(2);
  db[j + 1] = n * (T(3) * t2 - T(4) * t) / T(2);
  db[j + 2] = n * (T(-3) * t2 + T(2) * t + T(1)) / T(2);
  db[j + 3] = n * t2 / T(2);
}

// Lattice coordinate along one axis of control point i (Bernstein: i / l;
// B-spline: the Greville abscissa (i - 1) / l).
inline double ControlPointCoordinate(const Lattice& lattice, int axis, uint32_t i) {
  const double d = lattice.divisions[axis];
  return lattice.basis == LatticeBasis::kCubicBSpline ? (double(i) - 1.0) / d : double(i) / d;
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

// The basis along each axis at lattice coordinates stu (inside the
// lattice), with the range of control points where it can be non-zero:
// first[a] .. first[a] + count[a] - 1 (4 for a cubic B-spline, from the span
// index; every control point for Bernstein, whose support is global).
// basis[a] and derivative[a] (if not null) hold ControlPointsAlong(a)
// entries, zero outside the range. The basis of p's box is the tensor
// product over the three ranges: O(64) terms for a B-spline lattice of any
// size. Cost O(l + m + n) (Bernstein O(l^2 + m^2 + n^2)).
template <typename T>
void LatticeAxisBases(const Lattice& lattice, const T* stu, T (*basis)[kMaxLatticeDivisions + 3],
                      T (*derivative)[kMaxLatticeDivisions + 3], uint32_t first[3], uint32_t count[3]) {
  for (int a = 0; a < 3; ++a) {
    const uint32_t l = lattice.divisions[a];
    if (lattice.basis == LatticeBasis::kCubicBSpline) {
      CubicBSplineBasis(l, stu[a], basis[a], derivative != nullptr ? derivative[a] : nullptr);
      first[a] = uint32_t(CubicBSplineSpan(l, stu[a]));
      count[a] = 4;
    } else {
      BernsteinBasis(l, stu[a], basis[a], derivative != nullptr ? derivative[a] : nullptr);
      first[a] = 0;
      count[a] = l + 1;
    }
  }
}

// Basis weight of every control point at p (ControlPointCount entries, index
// i + nx*(j + ny*k), ControlPointsAlong) and, if `gradients` is not null, each weight's
// gradient with respect to bind-space p (3 per control point). Returns false,
// with all weights zero, when p lies outside the lattice.
// Cost O((l+1)(m+1)(n+1)).
template <typename T>
bool LatticeBasisWeights(const Lattice& lattice, const T* to_lattice, const T* p, std::span<T> weights,
                         std::span<T> gradients) {
  T stu[3];
  LatticeCoordinates(to_lattice, p, stu);
  if (!InsideLattice(stu)) {
    for (T& w : weights) w = T(0);
    for (T& g : gradients) g = T(0);
    return false;
  }
  constexpr uint32_t kMax = kMaxLatticeDivisions + 3;
  T basis[3][kMax], derivative[3][kMax];
  const bool want_gradients = !gradients.empty();
  const bool bspline = lattice.basis == LatticeBasis::kCubicBSpline;
  for (int a = 0; a < 3; ++a) {
    if (bspline)
      CubicBSplineBasis(lattice.divisions[a], stu[a], basis[a], want_gradients ? derivative[a] : nullptr);
    else
      BernsteinBasis(lattice.divisions[a], stu[a], basis[a], want_gradients ? derivative[a] : nullptr);
  }
  const T *bs = basis[0], *bt = basis[1], *bu = basis[2];
  const T *ds = derivative[0], *dt = derivative[1], *du = derivative[2];
  const uint32_t nx = ControlPointsAlong(lattice, 0), ny = ControlPointsAlong(lattice, 1),
                 nz = ControlPointsAlong(lattice, 2);
  uint32_t index = 0;
  for (uint32_t k = 0; k < nz; ++k) {
    for (uint32_t j = 0; j < ny; ++j) {
      for (uint32_t i = 0; i < nx; ++i, ++index) {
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
// multiply-adds per output attribute (position, normal, tangent), vertex
// and active basis function. delta_normals may be
// empty (rig without normals). delta_tangents (3V, may be empty) is the
// first-order change of the rest tangent, a direction in the surface, which
// maps by F itself: G t. Cost O(V * control points of a vertex's box): 64
// per vertex for a B-spline lattice of any size, all for Bernstein.
void ComputeCorrectiveDeltas(const Rig& rig, uint32_t driver, uint32_t basis, std::span<float> delta_positions,
                             std::span<float> delta_normals, std::span<float> delta_tangents = {});

}  // namespace skinffd::runtime
