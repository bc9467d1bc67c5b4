// SPDX-License-Identifier: MIT
// Forward kinematics: joint angles -> global joint matrices -> skin matrices.
#pragma once

#include <bit>
#include <cstdint>
#include <span>

#include "rig.h"

namespace skinffd::runtime {

// A pose as the runtime takes it: every joint's local rotation relative to its
// rest rotation as Euler angles in radians (posed local rotation =
// R_rest * Rz(z) * Ry(y) * Rx(x)), and optionally every joint's local
// translation (empty: the rest translations).
struct EulerPose {
  std::span<const float> euler_rad;     // 3J
  std::span<const float> translations;  // 3J, or empty
};

// A pose as engines usually hold it: every joint's absolute local rotation
// (unit quaternion x, y, z, w; a squared length within 1e-3 of 1 is
// accepted and normalised) and optionally its local translation.
struct QuaternionPose {
  std::span<const float> rotations;     // 4J
  std::span<const float> translations;  // 3J, or empty
};

Status ValidatePose(const Skeleton& skeleton, const EulerPose& pose);
Status ValidatePose(const Skeleton& skeleton, const QuaternionPose& pose);

// 1 when v is a NaN or an infinity (exponent bits all ones), else 0. For the
// per-frame checks, which OR it over every value and branch once: that loop
// vectorises, where GCC 12 keeps a loop with an early exit scalar (500
// poses of 32 joints took 76 us to validate that way, 32 us this way).
inline uint32_t NotFinite(float v) { return uint32_t((std::bit_cast<uint32_t>(v) & 0x7f800000u) == 0x7f800000u); }

// Skin matrices skin[j] = G_j * IBM_j, G_j = G_parent * parent_offset_j * L_j.
// `globals` receives G_j. Both spans hold J entries. Cost O(J); no allocation.
void ComputeSkinMatrices(const Skeleton& skeleton, const EulerPose& pose,
                         std::span<Affine3f> globals, std::span<Affine3f> skin);
void ComputeSkinMatrices(const Skeleton& skeleton, const QuaternionPose& pose,
                         std::span<Affine3f> globals, std::span<Affine3f> skin);

// Swing-twist decomposition of a rotation (unit quaternion x, y, z, w) about
// its own `axis`: q = swing * twist, twist about `axis` by `twist_rad` in
// (-pi, pi], swing about an axis perpendicular to it, returned as its rotation
// vector (axis times angle, zero along `axis`). Cost O(1).
void SwingTwist(const float* rotation, uint32_t axis, float* twist_rad, float swing[3]);

// A driver value as given (an engine's, SkinnedPose) brought to the range
// the runtime's own readings have: an Euler angle or a twist modulo a full
// turn into (-pi, pi]; a swing component (a rotation vector's, within
// [-pi, pi] already) as it is. Cost O(1).
float WrapDriverValue(const Driver& driver, float value);

// The value driver `driver` reads (runtime/rig.h, DriverCoordinate), from its
// joint's Euler angles relative to rest (3 floats, as EulerPose holds them),
// or from the joint's rotation relative to rest (R_rest^-1 * R, a unit
// quaternion). The two agree on the same rotation however its Euler angles
// are written (plus or minus full turns, either of its two XYZ triples):
// both read the decomposition nearest rest (rigmath::EulerXyzFromMatrix),
// except within gimbal lock (|sin y| >= 1 - 1e-6), where an Euler triple is
// read as given.
float DriverValueFromEuler(const Driver& driver, const float* euler_rad);
float DriverValueFromRelativeRotation(const Driver& driver, const float* relative_rotation);

// Every driver's value at once, the same floats as the one-driver functions
// above give each: from an Euler pose's angles (3J), or from the joints'
// local rotations (4J, as QuaternionPose holds them; relative to rest is
// taken here). The atan2s of many drivers run 4 at a time. Cost O(drivers);
// no allocation.
void DriverValuesFromEuler(std::span<const Driver> drivers, std::span<const float> euler_rad,
                           std::span<float> values);
void DriverValuesFromLocalRotations(const Skeleton& skeleton, std::span<const Driver> drivers,
                                    std::span<const float> local_rotations, std::span<float> values);

namespace internal {
// sin and cos, and atan2, of n floats 4 at a time without libm (forward
// kinematics and driver values; skeleton_pose.cpp says how, and how
// accurate). Arrays hold n rounded up to a multiple of 4. Declared for the
// tests.
void SinCos(const float* x, size_t n, float* s, float* c);
void Atan2(const float* y, const float* x, size_t n, float* out);
}  // namespace internal

// R_rest^-1 * R for one joint's absolute local rotation R.
void RotationRelativeToRest(const Skeleton& skeleton, uint32_t joint, const float* rotation, float* relative);

}  // namespace skinffd::runtime
