// SPDX-License-Identifier: MIT
#include "runtime/skeleton_pose.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <string>

#include "runtime/float4.h"
#include "runtime/rig_math.h"

namespace skinffd::runtime {

namespace {

constexpr float kPi = 3.14159265358979323846f;

Status CheckSpan(const char* what, size_t actual, size_t expected, bool optional) {
  if (actual == expected || (optional && actual == 0)) return Status::Ok();
  return Status::Error(std::string("pose ") + what + ": " + std::to_string(actual) + " values, expected " +
                       std::to_string(expected));
}

bool AllFinite(std::span<const float> values) {
  uint32_t not_finite = 0;
  for (float v : values) not_finite |= NotFinite(v);  // no early exit (NotFinite)
  return not_finite == 0;
}

// out = a * b for row-major 3x4 affines, a row at a time as 4-float vectors:
// row r = a_r0 b_0 + a_r1 b_1 + a_r2 b_2 + (0, 0, 0, a_r3). The same sums in
// the same order as rigmath::AffineMultiply (so the same bits, but for a
// -0 that the + 0 in lanes 0..2 makes +0), 3x faster; a_r3 is masked in,
// not inserted into lane 3 (an extract, add and insert per row were a
// quarter of forward kinematics' time).
inline void Multiply(const Affine3f& a, const Affine3f& b, Affine3f* out) {
  const Float4 b0 = LoadFloat4(b.m[0]), b1 = LoadFloat4(b.m[1]), b2 = LoadFloat4(b.m[2]);
  const Int4 last = {0, 0, 0, -1};
  for (int r = 0; r < 3; ++r) {
    const Float4 ar = LoadFloat4(a.m[r]);
    const Float4 row = Splat<0>(ar) * b0 + Splat<1>(ar) * b1 + Splat<2>(ar) * b2 +
                       std::bit_cast<Float4>(std::bit_cast<Int4>(ar) & last);
    StoreFloat4(out->m[r], row);
  }
}

// G_j and skin_j from joint j's posed local rotation (quaternion) and translation.
inline void ComposeJoint(const Skeleton& s, uint32_t j, const float* local_rotation,
                         const float* translation, std::span<Affine3f> globals, std::span<Affine3f> skin) {
  Affine3f local, parent_frame;
  rigmath::AffineFromTrs(translation, local_rotation, &s.rest_scales[3 * j], &local.m[0][0]);
  const int32_t parent = s.parents[j];
  if (parent < 0) {
    parent_frame = s.parent_offsets[j];
  } else {
    Multiply(globals[parent], s.parent_offsets[j], &parent_frame);
  }
  Multiply(parent_frame, local, &globals[j]);
  Multiply(globals[j], s.inverse_bind[j], &skin[j]);
}

// sin and cos of n angles at once, 4 at a time in generic vectors (SSE2 on
// x86-64, NEON on ARM64; no libm call, no branch): x = k pi/2 + r with
// k = round(2x / pi) and r in [-pi/4, pi/4] by a three-part Cody-Waite
// pi/2, then the minimax polynomials of Cephes' sinf/cosf on r (about 1 ulp)
// and the quadrant's swap and signs. Accurate to ~2 ulp for |x| < 8192;
// beyond, the reduction loses bits, and those angles are redone with
// std::sin/std::cos. The arrays hold n rounded up to 4 values (the lanes
// past n are computed and ignored). The Euler pose's 3J half-angle sines
// and cosines were most of forward kinematics' time through 6J libm calls;
// written as a scalar loop for the compiler to vectorise, it stayed scalar
// on baseline x86-64 (round() is a libm call there without SSE4.1).
void SinCos(const float* x, size_t n, float* s, float* c) {
  constexpr float kTwoOverPi = 0.636619772367581343f;
  constexpr float kPiOver2A = 1.5703125f, kPiOver2B = 4.837512969970703125e-4f, kPiOver2C = 7.54978995489188e-8f;
  auto bits = [](Float4 v) { return std::bit_cast<Int4>(v); };
  auto floats = [](Int4 v) { return std::bit_cast<Float4>(v); };
  auto select = [&](Int4 mask, Float4 a, Float4 b) { return floats((mask & bits(a)) | (~mask & bits(b))); };
  Int4 large = {0, 0, 0, 0};
  for (size_t i = 0; i < n; i += 4) {
    const Float4 xv = LoadFloat4(x + i);
    const Int4 in_range = floats(bits(xv) & 0x7fffffff) < 8192.0f;  // |x| < 8192 (false for NaN)
    large |= ~in_range;
    const Float4 v = floats(bits(xv) & in_range);  // the others are redone below (and the convert stays defined)
    // k rounded half away from zero by a truncating convert.
    const Float4 t = v * kTwoOverPi;
    const Int4 ki = __builtin_convertvector(t + floats((bits(t) & int32_t(0x80000000u)) | bits(Float4{} + 0.5f)), Int4);
    const Float4 k = __builtin_convertvector(ki, Float4);
    const Float4 r = ((v - k * kPiOver2A) - k * kPiOver2B) - k * kPiOver2C;
    const Float4 r2 = r * r;
    const Float4 sin_r = r + r * r2 * (-1.6666654611e-1f + r2 * (8.3321608736e-3f + r2 * -1.9515295891e-4f));
    const Float4 cos_r = 1.0f - 0.5f * r2 + r2 * r2 * (4.166664568298827e-2f + r2 * (-1.388731625493765e-3f + r2 * 2.443315711809948e-5f));
    const Int4 q = ki & 3;  // x = r + q pi/2: (sin, cos) = (s, c), (c, -s), (-s, -c), (-c, s)
    const Int4 odd = (q & 1) != 0;
    const Float4 sv = select(odd, cos_r, sin_r), cv = select(odd, sin_r, cos_r);
    StoreFloat4(s + i, sv * __builtin_convertvector(1 - (q & 2), Float4));  // products with +-1: exact
    StoreFloat4(c + i, cv * __builtin_convertvector(1 - ((q + 1) & 2), Float4));
  }
  if ((large[0] | large[1] | large[2] | large[3]) != 0)
    for (size_t i = 0; i < n; ++i)
      if (!(std::abs(x[i]) < 8192.0f)) s[i] = std::sin(x[i]), c[i] = std::cos(x[i]);
}

const float* TranslationOf(const Skeleton& s, std::span<const float> translations, uint32_t j) {
  return translations.empty() ? &s.rest_translations[3 * j] : &translations[3 * j];
}

}  // namespace

Status ValidatePose(const Skeleton& s, const EulerPose& pose) {
  SKINFFD_RETURN_IF_ERROR(CheckSpan("angles", pose.euler_rad.size(), 3 * size_t(s.joint_count), false));
  SKINFFD_RETURN_IF_ERROR(CheckSpan("translations", pose.translations.size(), 3 * size_t(s.joint_count), true));
  if (!AllFinite(pose.euler_rad) || !AllFinite(pose.translations))
    return Status::Error("pose holds a NaN or infinite value");
  return Status::Ok();
}

Status ValidatePose(const Skeleton& s, const QuaternionPose& pose) {
  SKINFFD_RETURN_IF_ERROR(CheckSpan("rotations", pose.rotations.size(), 4 * size_t(s.joint_count), false));
  SKINFFD_RETURN_IF_ERROR(CheckSpan("translations", pose.translations.size(), 3 * size_t(s.joint_count), true));
  if (!AllFinite(pose.rotations) || !AllFinite(pose.translations))
    return Status::Error("pose holds a NaN or infinite value");
  for (uint32_t j = 0; j < s.joint_count; ++j) {
    const float* q = &pose.rotations[4 * j];
    const float n = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    if (std::abs(n - 1.0f) > 1e-3f)
      return Status::Error("pose rotation of joint " + std::to_string(j) + " is not a unit quaternion");
  }
  return Status::Ok();
}

void ComputeSkinMatrices(const Skeleton& s, const EulerPose& pose, std::span<Affine3f> globals,
                         std::span<Affine3f> skin) {
  // The half angles' sines and cosines of every joint first, in blocks (on
  // the stack: no allocation), then the joints in order.
  constexpr uint32_t kJoints = 64;
  float half[3 * kJoints], sines[3 * kJoints], cosines[3 * kJoints];  // 3 * kJoints: a multiple of 4
  for (uint32_t first = 0; first < s.joint_count; first += kJoints) {
    const uint32_t count = std::min(kJoints, s.joint_count - first);
    for (uint32_t i = 0; i < 3 * count; ++i) half[i] = pose.euler_rad[3 * first + i] * 0.5f;
    for (uint32_t i = 3 * count; i % 4 != 0; ++i) half[i] = 0.0f;  // SinCos's last vector
    SinCos(half, 3 * count, sines, cosines);
    for (uint32_t j = first; j < first + count; ++j) {
      float relative[4], rotation[4];
      rigmath::QuatFromHalfAngles(&sines[3 * (j - first)], &cosines[3 * (j - first)], relative);
      rigmath::QuatMultiply(&s.rest_rotations[4 * j], relative, rotation);
      ComposeJoint(s, j, rotation, TranslationOf(s, pose.translations, j), globals, skin);
    }
  }
}

void ComputeSkinMatrices(const Skeleton& s, const QuaternionPose& pose, std::span<Affine3f> globals,
                         std::span<Affine3f> skin) {
  for (uint32_t j = 0; j < s.joint_count; ++j) {
    // Normalised: Validate accepts |q|^2 within 1e-3 of 1 (an engine's
    // blended, nlerped rotations), and the matrix of q / |q| is a rotation,
    // where that of q would scale the limb by up to 1e-3.
    const float* q = &pose.rotations[4 * j];
    const float inverse = 1.0f / std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    const float unit[4] = {q[0] * inverse, q[1] * inverse, q[2] * inverse, q[3] * inverse};
    ComposeJoint(s, j, unit, TranslationOf(s, pose.translations, j), globals, skin);
  }
}

void RotationRelativeToRest(const Skeleton& s, uint32_t joint, const float* rotation, float* relative) {
  float rest_inverse[4];
  rigmath::QuatConjugate(&s.rest_rotations[4 * joint], rest_inverse);
  rigmath::QuatMultiply(rest_inverse, rotation, relative);
}

void SwingTwist(const float* rotation, uint32_t axis, float* twist_rad, float swing[3]) {
  // q and -q are one rotation: take w >= 0, so the twist's half angle
  // atan2(q_axis, w) is in [-pi/2, pi/2]; at w = 0 (a half turn) the first
  // non-zero of x, y, z positive, so the two encodings of a half turn give
  // one twist and one swing, not +-pi.
  float lead = rotation[3];
  for (int c = 0; c < 3 && lead == 0.0f; ++c) lead = rotation[c];
  const float sign = lead < 0.0f ? -1.0f : 1.0f;
  const float q[4] = {sign * rotation[0], sign * rotation[1], sign * rotation[2], sign * rotation[3]};
  const float norm = std::sqrt(q[axis] * q[axis] + q[3] * q[3]);
  float twist[4] = {0.0f, 0.0f, 0.0f, 1.0f};
  *twist_rad = 0.0f;
  if (norm > 1e-12f) {  // else a half turn of pure swing: no twist
    twist[axis] = q[axis] / norm;
    twist[3] = q[3] / norm;
    *twist_rad = rigmath::WrapAngle(2.0f * std::atan2(q[axis], q[3]));  // at w = 0 it can be -pi
  }
  float twist_inverse[4], s[4];
  rigmath::QuatConjugate(twist, twist_inverse);
  rigmath::QuatMultiply(q, twist_inverse, s);
  s[axis] = 0.0f;  // zero in exact arithmetic; rounding only
  const float sin_half = std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
  // s_w = norm >= 0: the swing angle 2 atan2(|v|, w) is in [0, pi].
  const float scale = sin_half > 1e-12f ? 2.0f * std::atan2(sin_half, s[3]) / sin_half : 2.0f;
  for (int c = 0; c < 3; ++c) swing[c] = scale * s[c];
}

namespace {
float SwingTwistValue(const Driver& d, const float* relative) {
  float twist, swing[3];
  SwingTwist(relative, d.axis, &twist, swing);
  switch (d.coordinate) {
    case DriverCoordinate::kTwist: return twist;
    case DriverCoordinate::kSwingA: return swing[(d.axis + 1) % 3];
    case DriverCoordinate::kSwingB: return swing[(d.axis + 2) % 3];
    case DriverCoordinate::kEuler: break;
  }
  return 0.0f;
}
}  // namespace

float WrapDriverValue(const Driver& d, float value) {
  if (d.coordinate != DriverCoordinate::kEuler && d.coordinate != DriverCoordinate::kTwist) return value;
  return rigmath::WrapAngle(value);
}

float DriverValueFromEuler(const Driver& d, const float* euler_rad) {
  if (d.coordinate == DriverCoordinate::kEuler) {
    // The rotation's angle, not its encoding's. Each angle is taken modulo a
    // full turn (remainder: minus the nearest multiple), and every rotation
    // has two XYZ triples, (x, y, z) and (x + pi, pi - y, z + pi): the one
    // read is the one EulerXyzFromMatrix gives a quaternion pose (the
    // branch |y| <= pi/2 unless its |x| + |z| passes pi, then the other), so
    // Euler [170, 20, 170] reads y = 160 degrees, as its quaternion does.
    // Within gimbal lock (|sin y| >= 1 - 1e-6, where only x -+ z is the
    // rotation's) the two encodings may still differ. A triple already in that branch
    // is returned as it is, bit for bit.
    float e[3];
    for (int c = 0; c < 3; ++c) e[c] = rigmath::WrapAngle(euler_rad[c]);
    const float sum = std::abs(e[0]) + std::abs(e[2]);
    const bool switch_branch = std::abs(e[1]) <= kPi / 2 ? sum > kPi : sum >= kPi;
    if (switch_branch) rigmath::OtherEulerTriple(e);
    // Wrapped again: the switch can make a 0 into -pi.
    return rigmath::WrapAngle(e[d.axis]);
  }
  // The angles modulo a full turn, and a half turn's quaternion exact: float
  // pi is not pi, so cos(pi / 2) would be -4e-8 and the two half turns +-pi
  // would give quaternions on either side of w = 0 (twists -pi and +pi).
  float half_sin[3], half_cos[3];
  for (int c = 0; c < 3; ++c) {
    const float a = rigmath::WrapAngle(euler_rad[c]);
    if (a == kPi) {
      half_sin[c] = 1.0f, half_cos[c] = 0.0f;
    } else {
      half_sin[c] = std::sin(0.5f * a), half_cos[c] = std::cos(0.5f * a);
    }
  }
  float relative[4];
  rigmath::QuatFromHalfAngles(half_sin, half_cos, relative);  // as QuatFromEulerXyz
  return SwingTwistValue(d, relative);
}

float DriverValueFromRelativeRotation(const Driver& d, const float* relative) {
  if (d.coordinate == DriverCoordinate::kEuler) {
    float euler[3];
    rigmath::EulerXyzFromQuat(relative, euler);
    return euler[d.axis];
  }
  return SwingTwistValue(d, relative);
}

}  // namespace skinffd::runtime
