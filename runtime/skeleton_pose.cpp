// SPDX-License-Identifier: MIT
#include "runtime/skeleton_pose.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <string>

#include "runtime/float4.h"
#include "runtime/rig_math.h"

namespace skinffd::runtime {

namespace internal {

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
// on baseline x86-64 (round() is a libm call there without SSE4.1). Swing
// and twist drivers read from Euler poses take their joints' rotations
// with it too.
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

// atan2(y[i], x[i]) for n pairs, 4 at a time in generic vectors (as SinCos:
// no libm call, no branch). The octant's reduction: t = min / max in [0, 1],
// above tan(pi/8) u = (t - 1) / (t + 1) (from min and max, not from t rounded),
// else u = t; then the minimax polynomial of Cephes' atanf on u, and the
// angle as m pi/4 + -atan(u) for the octant's m in 0..4, m pi/4 added last
// as a float and its remainder (so an angle near 0.4 or a half turn is not
// off by pi's rounding). Within 2 ulp (tested); the signs of y and x (-0
// too) as atan2's, so atan2(+-0, -1) is +-pi and atan2(+-0, -0) +-pi.
// Driver values from rotations were most of their time in libm's atan2f and
// asinf, whose branches on the argument's range mispredict frame to frame.
// The arrays hold n rounded up to 4 pairs (the lanes past n are computed
// and ignored). Its domain is the drivers': finite pairs with |x| + |y|
// below FLT_MAX (a NaN beside a zero gives +-0, not NaN).
void Atan2(const float* y, const float* x, size_t n, float* out) {
  constexpr double kPiOver4Exact = 0.785398163397448309616;
  constexpr float kPiOver4 = float(kPiOver4Exact), kPiOver4Low = float(kPiOver4Exact - double(kPiOver4));
  constexpr float k3PiOver4 = 3.0f * kPiOver4, k3PiOver4Low = float(3 * kPiOver4Exact - double(k3PiOver4));
  constexpr float kTanPiOver8 = 0.414213562373095048802f;
  auto bits = [](Float4 v) { return std::bit_cast<Int4>(v); };
  auto floats = [](Int4 v) { return std::bit_cast<Float4>(v); };
  auto select = [&](Int4 mask, Float4 a, Float4 b) { return floats((mask & bits(a)) | (~mask & bits(b))); };
  const Int4 sign_bit = Int4{} + int32_t(0x80000000u);
  for (size_t i = 0; i < n; i += 4) {
    const Float4 yv = LoadFloat4(y + i), xv = LoadFloat4(x + i);
    const Float4 ay = floats(bits(yv) & ~sign_bit), ax = floats(bits(xv) & ~sign_bit);
    const Int4 steep = ay > ax;                    // |angle| in (pi/4, 3pi/4): pi/2 - atan(|x| / |y|)
    const Int4 west = (bits(xv) & sign_bit) != 0;  // x < 0 or -0: pi - the angle
    const Float4 num = select(steep, ax, ay), den = select(steep, ay, ax);  // num <= den
    const Int4 upper = num > kTanPiOver8 * den;
    const Float4 quotient = select(upper, num - den, num) / select(upper, num + den, den);
    const Float4 u = floats(bits(quotient) & (den != 0.0f)), z = u * u;  // 0 / 0 (both zero) as 0
    const Float4 p = (((8.05374449538e-2f * z - 1.38776856032e-1f) * z + 1.99777106478e-1f) * z - 3.33329491539e-1f);
    const Float4 atan_u = p * z * u + u;
    Int4 m = upper & 1;
    m = (steep & (2 - m)) | (~steep & m);
    m = (west & (4 - m)) | (~west & m);
    const Int4 negate = (steep ^ west) & sign_bit;
    const Float4 mf = __builtin_convertvector(m, Float4);
    // m pi/4 as a float (exact for m = 0, 1, 2, 4) plus its remainder.
    const Float4 base = select(m == 3, Float4{} + k3PiOver4, mf * kPiOver4);
    const Float4 base_low = select(m == 3, Float4{} + k3PiOver4Low, mf * kPiOver4Low);
    const Float4 r = base + (floats(bits(atan_u) ^ negate) + base_low);  // in [0, pi]: y's sign ORed in
    StoreFloat4(out + i, floats(bits(r) | (bits(yv) & sign_bit)));
  }
}

}  // namespace internal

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
    internal::SinCos(half, 3 * count, sines, cosines);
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

namespace {
// The rotation taken with w >= 0: q and -q are one rotation, so the twist's
// half angle atan2(q_axis, w) is in [-pi/2, pi/2]; at w = 0 (a half turn)
// the first non-zero of x, y, z positive, so the two encodings of a half
// turn give one twist and one swing, not +-pi.
void CanonicalHemisphere(const float* rotation, float* q) {
  float lead = rotation[3];
  for (int c = 0; c < 3 && lead == 0.0f; ++c) lead = rotation[c];
  const float sign = lead < 0.0f ? -1.0f : 1.0f;
  for (int c = 0; c < 4; ++c) q[c] = sign * rotation[c];
}

// The swing part of a canonical q (q = swing * twist about `axis`) as a
// quaternion; its vector part has no component along `axis` and its w is
// |twist's half-angle vector| >= 0.
void SwingQuaternion(const float* q, uint32_t axis, float* s) {
  const float norm = std::sqrt(q[axis] * q[axis] + q[3] * q[3]);
  float twist[4] = {0.0f, 0.0f, 0.0f, 1.0f};
  if (norm > 1e-12f) {  // else a half turn of pure swing: no twist
    twist[axis] = q[axis] / norm;
    twist[3] = q[3] / norm;
  }
  float twist_inverse[4];
  rigmath::QuatConjugate(twist, twist_inverse);
  rigmath::QuatMultiply(q, twist_inverse, s);
  s[axis] = 0.0f;  // zero in exact arithmetic; rounding only
}

// A driver's value from its joint's rotation relative to rest, in two steps
// so that many drivers' atan2s run 4 at a time (Atan2): StageRead writes the
// (y, x) pairs the value needs and returns how many (three for an Euler
// angle, one for a swing-twist coordinate), keeping in `aux` what
// FinishRead takes besides their angles.
uint32_t StageRead(const Driver& d, const float* relative, float* y, float* x, float* aux) {
  if (d.coordinate == DriverCoordinate::kEuler) {
    float r[9];
    rigmath::QuatToMatrix(relative, r);
    rigmath::EulerXyzAtan2Arguments(r, y, x);  // rigmath::EulerXyzFromMatrix's first half
    return 3;
  }
  float q[4];
  CanonicalHemisphere(relative, q);
  if (d.coordinate == DriverCoordinate::kTwist) {
    const float norm = std::sqrt(q[d.axis] * q[d.axis] + q[3] * q[3]);
    const bool twisted = norm > 1e-12f;  // else a half turn of pure swing: atan2(0, 1), no twist
    y[0] = twisted ? q[d.axis] : 0.0f, x[0] = twisted ? q[3] : 1.0f;
    return 1;
  }
  float s[4];
  SwingQuaternion(q, d.axis, s);
  // s_w >= 0: the swing angle 2 atan2(|v|, w) is in [0, pi].
  const float sin_half = std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
  aux[0] = sin_half;
  aux[1] = s[(d.axis + (d.coordinate == DriverCoordinate::kSwingA ? 1 : 2)) % 3];
  y[0] = sin_half, x[0] = s[3];
  return 1;
}

float FinishRead(const Driver& d, const float* angle, const float* aux) {
  switch (d.coordinate) {
    case DriverCoordinate::kEuler: {
      float e[3] = {angle[0], angle[1], angle[2]};
      rigmath::EulerXyzNearestRest(e);  // and its second
      return e[d.axis];
    }
    case DriverCoordinate::kTwist:
      return rigmath::WrapAngle(2.0f * angle[0]);  // at w = 0 it can be -pi
    case DriverCoordinate::kSwingA:
    case DriverCoordinate::kSwingB: {
      // The swing's rotation vector: its angle 2 atan2(|v|, w) along v / |v|.
      const float sin_half = aux[0];
      return (sin_half > 1e-12f ? 2.0f * angle[0] / sin_half : 2.0f) * aux[1];
    }
  }
  return 0.0f;
}

// Every driver's value, a chunk of drivers at a time (on the stack: no
// allocation). read_relative(d, relative, value) writes driver d's rotation
// relative to rest and returns true, or writes its value itself and returns
// false (an Euler angle of an Euler pose needs no rotation).
template <typename Read>
void ReadDriverValues(std::span<const Driver> drivers, std::span<float> values, Read read_relative) {
  constexpr size_t kChunk = 32;
  float y[3 * kChunk + 4], x[3 * kChunk + 4], angle[3 * kChunk + 4], aux[2 * kChunk];
  uint32_t first_pair[kChunk + 1];
  for (size_t first = 0; first < drivers.size(); first += kChunk) {
    const size_t count = std::min(kChunk, drivers.size() - first);
    uint32_t pairs = 0;
    for (size_t i = 0; i < count; ++i) {
      first_pair[i] = pairs;
      float relative[4];
      if (read_relative(first + i, relative, &values[first + i]))
        pairs += StageRead(drivers[first + i], relative, &y[pairs], &x[pairs], &aux[2 * i]);
    }
    first_pair[count] = pairs;
    for (uint32_t k = pairs; k % 4 != 0; ++k) y[k] = 0.0f, x[k] = 1.0f;  // Atan2's last vector
    internal::Atan2(y, x, pairs, angle);
    for (size_t i = 0; i < count; ++i)
      if (first_pair[i + 1] != first_pair[i])
        values[first + i] = FinishRead(drivers[first + i], &angle[first_pair[i]], &aux[2 * i]);
  }
}

// The rotation of Euler angles (relative to rest), the angles modulo a full
// turn and a half turn's quaternion exact: float pi is not pi, so cos(pi / 2)
// would be -4e-8 and the two half turns +-pi would give quaternions on
// either side of w = 0 (twists -pi and +pi). Sines and cosines by SinCos, as
// forward kinematics takes them.
void RelativeRotationOfEuler(const float* euler_rad, float* relative) {
  float half[4], half_sin[4], half_cos[4];
  for (int c = 0; c < 3; ++c) half[c] = 0.5f * rigmath::WrapAngle(euler_rad[c]);
  half[3] = 0.0f;
  internal::SinCos(half, 4, half_sin, half_cos);
  for (int c = 0; c < 3; ++c)
    if (half[c] == 0.5f * kPi) half_sin[c] = 1.0f, half_cos[c] = 0.0f;
  rigmath::QuatFromHalfAngles(half_sin, half_cos, relative);  // as QuatFromEulerXyz
}

// An Euler driver's value from its Euler angles themselves: the rotation's
// angle, not its encoding's. Each angle is taken modulo a full turn
// (remainder: minus the nearest multiple), and every rotation has two XYZ
// triples, (x, y, z) and (x + pi, pi - y, z + pi): the one read is the one
// EulerXyzFromMatrix gives a quaternion pose (the branch |y| <= pi/2 unless
// its |x| + |z| passes pi, then the other), so Euler [170, 20, 170] reads y =
// 160 degrees, as its quaternion does. Within gimbal lock (|sin y| >= 1 -
// 1e-6, where only x -+ z is the rotation's) the two encodings may still
// differ. A triple already in that branch is returned as it is, bit for bit.
float EulerAngleOfEuler(const Driver& d, const float* euler_rad) {
  float e[3];
  for (int c = 0; c < 3; ++c) e[c] = rigmath::WrapAngle(euler_rad[c]);
  const float sum = std::abs(e[0]) + std::abs(e[2]);
  const bool switch_branch = std::abs(e[1]) <= kPi / 2 ? sum > kPi : sum >= kPi;
  if (switch_branch) rigmath::OtherEulerTriple(e);
  // Wrapped again: the switch can make a 0 into -pi.
  return rigmath::WrapAngle(e[d.axis]);
}
}  // namespace

void SwingTwist(const float* rotation, uint32_t axis, float* twist_rad, float swing[3]) {
  Driver d[3];
  for (uint32_t c = 0; c < 3; ++c) d[c].axis = axis;
  d[0].coordinate = DriverCoordinate::kTwist;
  d[1].coordinate = DriverCoordinate::kSwingA;
  d[2].coordinate = DriverCoordinate::kSwingB;
  float values[3];
  ReadDriverValues(d, values, [&](size_t, float* relative, float*) {
    std::copy(rotation, rotation + 4, relative);
    return true;
  });
  *twist_rad = values[0];
  swing[axis] = 0.0f;
  swing[(axis + 1) % 3] = values[1];
  swing[(axis + 2) % 3] = values[2];
}

float WrapDriverValue(const Driver& d, float value) {
  if (d.coordinate != DriverCoordinate::kEuler && d.coordinate != DriverCoordinate::kTwist) return value;
  return rigmath::WrapAngle(value);
}

void DriverValuesFromEuler(std::span<const Driver> drivers, std::span<const float> euler_rad,
                           std::span<float> values) {
  ReadDriverValues(drivers, values, [&](size_t d, float* relative, float* value) {
    const float* angles = &euler_rad[3 * size_t(drivers[d].joint)];
    if (drivers[d].coordinate == DriverCoordinate::kEuler) {
      *value = EulerAngleOfEuler(drivers[d], angles);
      return false;
    }
    RelativeRotationOfEuler(angles, relative);
    return true;
  });
}

void DriverValuesFromLocalRotations(const Skeleton& skeleton, std::span<const Driver> drivers,
                                    std::span<const float> local_rotations, std::span<float> values) {
  ReadDriverValues(drivers, values, [&](size_t d, float* relative, float*) {
    const uint32_t joint = drivers[d].joint;
    RotationRelativeToRest(skeleton, joint, &local_rotations[4 * size_t(joint)], relative);
    return true;
  });
}

float DriverValueFromEuler(const Driver& d, const float* euler_rad) {
  if (d.coordinate == DriverCoordinate::kEuler) return EulerAngleOfEuler(d, euler_rad);
  float value;
  ReadDriverValues(std::span<const Driver>(&d, 1), std::span<float>(&value, 1), [&](size_t, float* relative, float*) {
    RelativeRotationOfEuler(euler_rad, relative);
    return true;
  });
  return value;
}

float DriverValueFromRelativeRotation(const Driver& d, const float* relative) {
  float value;
  ReadDriverValues(std::span<const Driver>(&d, 1), std::span<float>(&value, 1), [&](size_t, float* q, float*) {
    std::copy(relative, relative + 4, q);
    return true;
  });
  return value;
}

}  // namespace skinffd::runtime
