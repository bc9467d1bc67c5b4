// SPDX-License-Identifier: MIT
// Small rotation and affine helpers shared by the runtime (float) and the
// tools (double). Header-only templates so both precisions use one definition.
//
// Conventions (those of the example-set manifest and of glTF):
// - column vectors, right-handed; quaternions are (x, y, z, w), Hamilton;
// - an affine is 12 scalars, row-major 3x4: m[4*r + c], c = 3 the translation;
// - Euler angles are XYZ: R = Rz(z) * Ry(y) * Rx(x), X applied first.
#pragma once

#include <algorithm>
#include <cmath>

namespace skinffd::rigmath {

// The helpers forward kinematics calls per joint are forced inline
// ([[gnu::always_inline]], GCC and Clang): GCC kept QuatToMatrix and
// QuatMultiply out of line, and the calls, with the results stored and
// reloaded, were 30% of a 32-joint pose's time.
template <typename T>
[[gnu::always_inline]] inline void QuatMultiply(const T* a, const T* b, T* out) {
  const T x = a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1];
  const T y = a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0];
  const T z = a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3];
  const T w = a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2];
  out[0] = x;
  out[1] = y;
  out[2] = z;
  out[3] = w;
}

template <typename T>
void QuatConjugate(const T* q, T* out) {
  out[0] = -q[0];
  out[1] = -q[1];
  out[2] = -q[2];
  out[3] = q[3];
}

// q = qz * qy * qx, the quaternion of Rz(z) * Ry(y) * Rx(x).
template <typename T>
void QuatFromEulerXyz(const T* euler, T* out);

// The same quaternion from the half angles' sines (s) and cosines (c), for
// callers that compute them in bulk (ComputeSkinMatrices).
template <typename T>
[[gnu::always_inline]] inline void QuatFromHalfAngles(const T* s, const T* c, T* out) {
  const T sx = s[0], sy = s[1], sz = s[2], cx = c[0], cy = c[1], cz = c[2];
  out[0] = sx * cy * cz - cx * sy * sz;
  out[1] = cx * sy * cz + sx * cy * sz;
  out[2] = cx * cy * sz - sx * sy * cz;
  out[3] = cx * cy * cz + sx * sy * sz;
}

template <typename T>
void QuatFromEulerXyz(const T* euler, T* out) {
  const T s[3] = {std::sin(euler[0] * T(0.5)), std::sin(euler[1] * T(0.5)), std::sin(euler[2] * T(0.5))};
  const T c[3] = {std::cos(euler[0] * T(0.5)), std::cos(euler[1] * T(0.5)), std::cos(euler[2] * T(0.5))};
  QuatFromHalfAngles(s, c, out);
}

// Row-major 3x3 rotation matrix of a unit quaternion.
template <typename T>
[[gnu::always_inline]] inline void QuatToMatrix(const T* q, T* r) {
  const T x = q[0], y = q[1], z = q[2], w = q[3];
  r[0] = 1 - 2 * (y * y + z * z);
  r[1] = 2 * (x * y - z * w);
  r[2] = 2 * (x * z + y * w);
  r[3] = 2 * (x * y + z * w);
  r[4] = 1 - 2 * (x * x + z * z);
  r[5] = 2 * (y * z - x * w);
  r[6] = 2 * (x * z - y * w);
  r[7] = 2 * (y * z + x * w);
  r[8] = 1 - 2 * (x * x + y * y);
}

// An angle modulo a full turn, in (-pi, pi]: -pi is the half turn +pi is,
// so the two read alike (a table driver would read its two ends). Exact for
// an angle already in [-pi, pi] (remainder is). An angle inside (-pi, pi),
// nearly every one a pose holds, is returned before the libm call: it is
// remainder's own result there, and the call was most of an Euler driver's
// cost (four a driver a frame).
template <typename T>
T WrapAngle(T a) {
  const T pi = T(3.14159265358979323846);
  if (std::abs(a) < pi) return a;
  a = std::remainder(a, 2 * pi);
  return a <= -pi ? a + 2 * pi : a;
}

// A rotation's other XYZ triple, (x - pi s(x), pi s(y) - y, z - pi s(z)),
// with s(v) = -1 below 0 and +1 otherwise (-0 as +0, so the sign of a zero
// does not choose the result).
template <typename T>
void OtherEulerTriple(T* e) {
  const T pi = T(3.14159265358979323846);
  auto half_turn = [pi](T v) { return v < T(0) ? -pi : pi; };
  e[0] -= half_turn(e[0]);
  e[1] = half_turn(e[1]) - e[1];
  e[2] -= half_turn(e[2]);
}

// Euler XYZ angles of a row-major rotation matrix R = Rz(z) Ry(y) Rx(x),
// in two halves that the runtime's driver reader runs with many drivers'
// atan2s between them (skeleton_pose.cpp, StageRead / FinishRead).
// Every rotation has two triples, (x, y, z) and (x - pi sgn x, sgn(y) pi - y,
// z - pi sgn z); the one read is the one nearest rest, |x| + |z| <= pi, so y
// may pass a quarter turn. A twist of 100 degrees about y then reads back as
// (0, 100, 0), not as (180, 80, 180): a driver on the middle axis sees the
// same value whether the pose came as Euler angles or as a quaternion.
// At the singularity |y| = pi/2 the split between x and z is arbitrary; x = 0.
//
// First half: angle c is atan2(y[c], x[c]) (y's asin(s) as atan2(s,
// sqrt(1 - s^2)), which needs no branch on |s| near 1).
template <typename T>
void EulerXyzAtan2Arguments(const T* r, T* y, T* x) {
  const T s = std::clamp(-r[6], T(-1), T(1));
  y[1] = s, x[1] = std::sqrt((T(1) - s) * (T(1) + s));
  if (std::abs(s) < T(1) - T(1e-6)) {
    y[0] = r[7], x[0] = r[8], y[2] = r[3], x[2] = r[0];
  } else {  // gimbal lock: x = 0 (atan2(0, 1))
    y[0] = 0, x[0] = 1, y[2] = -r[1], x[2] = r[4];
  }
}

// Second half: the atan2s' triple made the one nearest rest, each angle in
// [-pi, pi] wrapped into (-pi, pi] (atan2(-0, -1) is -pi).
template <typename T>
void EulerXyzNearestRest(T* euler) {
  if (std::abs(euler[0]) + std::abs(euler[2]) > T(3.14159265358979323846)) OtherEulerTriple(euler);
  for (int c = 0; c < 3; ++c) euler[c] = WrapAngle(euler[c]);
}

template <typename T>
void EulerXyzFromMatrix(const T* r, T* euler) {
  T y[3], x[3];
  EulerXyzAtan2Arguments(r, y, x);
  for (int c = 0; c < 3; ++c) euler[c] = std::atan2(y[c], x[c]);
  EulerXyzNearestRest(euler);
}

template <typename T>
void EulerXyzFromQuat(const T* q, T* euler) {
  T r[9];
  QuatToMatrix(q, r);
  EulerXyzFromMatrix(r, euler);
}

// Affine of translation * rotation * scale (glTF's TRS order).
template <typename T>
[[gnu::always_inline]] inline void AffineFromTrs(const T* t, const T* q, const T* s, T* m) {
  T r[9];
  QuatToMatrix(q, r);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) m[4 * i + j] = r[3 * i + j] * s[j];
    m[4 * i + 3] = t[i];
  }
}

template <typename T>
void AffineIdentity(T* m) {
  for (int i = 0; i < 12; ++i) m[i] = T(0);
  m[0] = m[5] = m[10] = T(1);
}

// out = a * b. `out` may not alias a or b.
template <typename T>
void AffineMultiply(const T* a, const T* b, T* out) {
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 4; ++j) {
      T v = a[4 * i + 0] * b[j] + a[4 * i + 1] * b[4 + j] + a[4 * i + 2] * b[8 + j];
      if (j == 3) v += a[4 * i + 3];
      out[4 * i + j] = v;
    }
  }
}

template <typename T>
void AffineTransformPoint(const T* m, const T* p, T* out) {
  for (int i = 0; i < 3; ++i)
    out[i] = m[4 * i] * p[0] + m[4 * i + 1] * p[1] + m[4 * i + 2] * p[2] + m[4 * i + 3];
}

template <typename T>
void AffineTransformVector(const T* m, const T* v, T* out) {
  for (int i = 0; i < 3; ++i)
    out[i] = m[4 * i] * v[0] + m[4 * i + 1] * v[1] + m[4 * i + 2] * v[2];
}

// Determinant of the linear part.
template <typename T>
T AffineDeterminant(const T* m) {
  return m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
         m[2] * (m[4] * m[9] - m[5] * m[8]);
}

// Inverse of an affine; returns false (out untouched) if the linear part is
// singular relative to its scale.
template <typename T>
bool AffineInverse(const T* m, T* out) {
  const T det = AffineDeterminant(m);
  T scale = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) scale = std::max(scale, std::abs(m[4 * i + j]));
  if (!(std::abs(det) > scale * scale * scale * T(1e-12))) return false;
  const T inv = T(1) / det;
  T r[9];
  r[0] = (m[5] * m[10] - m[6] * m[9]) * inv;
  r[1] = (m[2] * m[9] - m[1] * m[10]) * inv;
  r[2] = (m[1] * m[6] - m[2] * m[5]) * inv;
  r[3] = (m[6] * m[8] - m[4] * m[10]) * inv;
  r[4] = (m[0] * m[10] - m[2] * m[8]) * inv;
  r[5] = (m[2] * m[4] - m[0] * m[6]) * inv;
  r[6] = (m[4] * m[9] - m[5] * m[8]) * inv;
  r[7] = (m[1] * m[8] - m[0] * m[9]) * inv;
  r[8] = (m[0] * m[5] - m[1] * m[4]) * inv;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out[4 * i + j] = r[3 * i + j];
    out[4 * i + 3] = -(r[3 * i] * m[3] + r[3 * i + 1] * m[7] + r[3 * i + 2] * m[11]);
  }
  return true;
}

}  // namespace skinffd::rigmath
