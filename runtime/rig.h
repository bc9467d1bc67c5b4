// SPDX-License-Identifier: MIT
// Rig: the immutable data the runtime evaluates, as a view over arrays it
// does not own.
//
// A Rig is produced by the fitter's bake (arrays owned by a BakedRig) or by the
// rig-file reader (arrays pointing straight into the loaded file). Either way
// the runtime only reads it; many Evaluators may share one Rig across threads.
//
// Spaces: "bind space" is the space of the rest mesh's POSITION attribute.
// Skinning maps bind space to model space with sum_j w_j * (G_j * IBM_j), G_j
// the joint's global matrix. The FFD lattice lives in bind space and is applied
// before skinning, so its correction moves with the skeleton.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <string_view>

#include "status.h"

namespace skinffd::runtime {

// Limits of this runtime (also enforced by the rig-file reader).
inline constexpr uint32_t kMaxInfluences = 8;
inline constexpr uint32_t kMaxJoints = 65535;
inline constexpr uint32_t kMaxVertices = 1u << 26;  // 67M vertices
inline constexpr uint32_t kMaxLatticeDivisions = 16;  // per axis
inline constexpr uint32_t kMaxDriverKeys = 64;        // per table driver
inline constexpr uint32_t kMaxLattices = 256;
inline constexpr uint32_t kMaxDrivers = 1024;
// Bounds on stored values that keep every evaluation finite in float (a
// value of 3e38 is finite, but its products are not): positions,
// translations, matrix entries and coefficients at most kMaxMagnitude in
// magnitude; each rest scale component at most kMaxRestScale, and the product
// of the largest scale components along any chain of joints at most
// kMaxChainScale. Evaluation still checks (Deformer::Create refuses a rig
// whose precomputed corrections are not finite).
inline constexpr float kMaxMagnitude = 1e8f;
inline constexpr float kMaxRestScale = 1e3f;
inline constexpr double kMaxChainScale = 1e6;
// The default memory budget of what a rig's load builds (the Deformer's
// corrective deltas, DeformerOptions; the vertex order's pairs,
// vertex_order.h): 4 GiB, or all a 32-bit address space holds.
inline constexpr size_t kDefaultLoadMemoryBytes =
    size_t(uint64_t(4) << 30 < uint64_t(SIZE_MAX) ? uint64_t(4) << 30 : uint64_t(SIZE_MAX));

// Row-major 3x4 affine transform: m[r][0..2] linear part, m[r][3] translation.
struct Affine3f {
  float m[3][4];
};
static_assert(sizeof(Affine3f) == 48);

// Joints are ordered parents first: parents[j] < j, or -1 for a root.
struct Skeleton {
  uint32_t joint_count = 0;
  std::span<const int32_t> parents;          // J
  std::span<const float> rest_translations;  // 3J, local
  std::span<const float> rest_rotations;     // 4J, local unit quaternion (x, y, z, w)
  std::span<const float> rest_scales;        // 3J, local
  // Fixed transform from the parent joint's frame (or the model root, for a
  // root joint) to the frame this joint's local TRS is expressed in: the
  // product of any non-joint nodes in between. Identity for most joints.
  std::span<const Affine3f> parent_offsets;  // J
  std::span<const Affine3f> inverse_bind;    // J, bind space -> joint space
};

// K weight slots per vertex. Weights are unorm16 (value / 65535); each
// vertex's weights sum to exactly 65535. Unused slots have weight 0 and
// joint 0. Joint indices are u8 (joints8) or u16 (joints): exactly one of the
// two spans is non-empty (the rig file and the bake use u8 when the skeleton
// has at most 256 joints). Read them with JointIndex.
struct SkinWeights {
  uint32_t influences = 0;            // K, 1..kMaxInfluences
  std::span<const uint16_t> joints;   // V*K u16 joint indices, or empty
  std::span<const uint8_t> joints8;   // V*K u8 joint indices, or empty
  std::span<const uint16_t> weights;  // V*K
};

// Bytes per joint index: 1 (u8) or 2 (u16).
inline uint32_t JointIndexBytes(const SkinWeights& w) { return w.joints8.empty() ? 2 : 1; }

// The joint index of weight slot `slot` (v*K + k), whichever the encoding.
inline uint32_t JointIndex(const SkinWeights& w, size_t slot) {
  return w.joints8.empty() ? uint32_t(w.joints[slot]) : uint32_t(w.joints8[slot]);
}

enum class LatticeBasis : uint32_t {
  // Sederberg-Parry: trivariate Bernstein polynomials of degree (l, m, n);
  // (l+1)(m+1)(n+1) control points, each felt by every point inside.
  kBernstein = 0,
  // Uniform cubic B-splines with (l, m, n) spans per axis; (l+3)(m+3)(n+3)
  // control points, each felt only near it (local support: 64 per point).
  kCubicBSpline = 1,
};

// A free-form deformation lattice over a parallelepiped in bind space.
struct Lattice {
  // Lattice coordinates (s, t, u) in [0,1]^3 -> bind space:
  // p = origin + s*axis_s + t*axis_t + u*axis_u, stored as an affine whose
  // columns are axis_s, axis_t, axis_u and whose translation is the origin.
  Affine3f frame;
  uint32_t divisions[3];  // l, m, n: polynomial degrees (Bernstein) or spans (B-spline)
  LatticeBasis basis = LatticeBasis::kBernstein;
};
static_assert(sizeof(Lattice) == 64);

// Control points per axis; point (i, j, k) has index i + nx*(j + ny*k).
inline uint32_t ControlPointsAlong(const Lattice& lattice, int axis) {
  return lattice.divisions[axis] + (lattice.basis == LatticeBasis::kCubicBSpline ? 3 : 1);
}

inline uint32_t ControlPointCount(const Lattice& lattice) {
  return ControlPointsAlong(lattice, 0) * ControlPointsAlong(lattice, 1) * ControlPointsAlong(lattice, 2);
}

enum class DriverModel : uint32_t {
  // The paper's model: control point displacement = angle * coefficient.
  // One basis function, a(angle) = angle; coefficients are per radian.
  kLinear = 0,
  // A coefficient table over keys k_0 < ... < k_{n-1} (radians): the
  // displacement is piecewise linear in the angle, interpolating the table's
  // value at each key, and held at the end keys' values outside [k_0, k_n-1].
  // n basis functions (hat functions a_i(angle)); the coefficients of basis i
  // are the displacement at key i.
  kTable = 1,
};

// Which coordinate of a joint's rotation relative to rest a driver reads.
// Every coordinate is a function of the rotation, not of its encoding: a
// rotation and the same rotation plus a full turn give the same value.
enum class DriverCoordinate : uint32_t {
  // The Euler angle about `axis` (the rig's rotation order, posed local
  // rotation = R_rest * Rz(z) * Ry(y) * Rx(x)), wrapped to (-pi, pi]. From a
  // quaternion pose: the decomposition nearest rest, |x| + |z| <= pi
  // (rigmath::EulerXyzFromMatrix), so a twist of 100 degrees about y reads
  // 100 either way.
  kEuler = 0,
  // Swing-twist about the joint's own `axis` (the bone axis): relative
  // rotation = swing * twist, twist a rotation about `axis`, swing about an
  // axis perpendicular to it. kTwist reads the twist angle in [-pi, pi];
  // kSwingA and kSwingB the swing's rotation vector (axis times angle)
  // along the next axes, (axis + 1) % 3 and (axis + 2) % 3.
  kTwist = 1,
  kSwingA = 2,
  kSwingB = 3,
};

// A driver is one coordinate of one joint's local rotation relative to rest.
// It moves the control points of one lattice through its basis functions:
//   displacement of control point k = sum_i a_i(value) * c_ik.
struct Driver {
  uint32_t joint = 0;
  uint32_t axis = 0;     // 0 = x, 1 = y, 2 = z: the Euler axis, or the twist axis
  uint32_t lattice = 0;  // index into Rig::lattices
  DriverModel model = DriverModel::kLinear;
  // First of this driver's coefficients in Rig::coefficients: for each basis
  // function in turn, 3 floats (bind-space x, y, z) per control point of its
  // lattice, control point index i + nx*(j + ny*k) (n the lattice's control
  // points along each axis, ControlPointsAlong).
  uint32_t coefficient_offset = 0;
  uint32_t key_offset = 0;  // table: first key in Rig::driver_keys
  uint32_t key_count = 0;   // table: n >= 2; linear: 0
  DriverCoordinate coordinate = DriverCoordinate::kEuler;
};
static_assert(sizeof(Driver) == 32);

inline uint32_t DriverBasisCount(const Driver& driver) {
  return driver.model == DriverModel::kTable ? driver.key_count : 1;
}

// The activations a_i(angle) of a driver's basis functions (DriverBasisCount
// entries). Linear: {angle}. Table: the hat functions of the keys, at most
// two non-zero, summing to 1 inside the keys' range. Cost O(log n).
template <typename T>
void DriverBasisActivations(const Driver& driver, const float* keys, T angle, T* activations) {
  if (driver.model != DriverModel::kTable) {
    activations[0] = angle;
    return;
  }
  const uint32_t n = driver.key_count;
  const float* k = keys + driver.key_offset;
  for (uint32_t i = 0; i < n; ++i) activations[i] = T(0);
  if (!(angle > T(k[0]))) {  // also NaN: the first key
    activations[0] = T(1);
    return;
  }
  if (angle >= T(k[n - 1])) {
    activations[n - 1] = T(1);
    return;
  }
  uint32_t lo = 0, hi = n - 1;  // k[lo] < angle < k[hi]
  while (hi - lo > 1) {
    const uint32_t mid = (lo + hi) / 2;
    (angle >= T(k[mid]) ? lo : hi) = mid;
  }
  const T t = (angle - T(k[lo])) / (T(k[hi]) - T(k[lo]));
  activations[lo] = T(1) - t;
  activations[hi] = t;
}

// Names, as the command line and the report spell them: "linear" / "table",
// "bernstein" / "bspline", and a driver's coordinate: "x", "y", "z" (Euler),
// "twist-y", "swing-y.z", "swing-y.x" (twist axis y, swing components z, x).
const char* DriverModelName(DriverModel model);
const char* LatticeBasisName(LatticeBasis basis);
std::string DriverCoordinateName(DriverCoordinate coordinate, uint32_t axis);
// The inverse of the names above; false for an unknown name.
bool ParseDriverModel(std::string_view name, DriverModel* model);
bool ParseLatticeBasis(std::string_view name, LatticeBasis* basis);
bool ParseDriverCoordinate(std::string_view name, DriverCoordinate* coordinate, uint32_t* axis);

struct Rig {
  uint32_t vertex_count = 0;
  Skeleton skeleton;
  std::span<const float> rest_positions;  // 3V, bind space
  std::span<const float> rest_normals;    // 3V, bind space, or empty
  // 4V, or empty (only with normals): bind-space tangent x, y, z and its
  // handedness w = +1 or -1 (glTF TANGENT: bitangent = w * cross(n, t)).
  std::span<const float> rest_tangents;
  SkinWeights weights;
  std::span<const Lattice> lattices;
  std::span<const Driver> drivers;
  std::span<const float> driver_keys;  // table drivers' keys, radians
  std::span<const float> coefficients;
};

// Checks every count, index and value the evaluator relies on: array sizes,
// parents first, joint indices in range, weights summing to 65535, finite
// floats, lattice frames invertible, drivers in range. Cost O(V*K + J).
Status ValidateRig(const Rig& rig);

}  // namespace skinffd::runtime
