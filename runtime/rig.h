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

#include "status.h"

namespace skinffd::runtime {

// Limits of this runtime (also enforced by the rig-file reader).
inline constexpr uint32_t kMaxInfluences = 8;
inline constexpr uint32_t kMaxJoints = 65535;
inline constexpr uint32_t kMaxVertices = 1u << 26;  // 67M vertices
inline constexpr uint32_t kMaxLatticeDivisions = 16;  // per axis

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
// joint 0.
struct SkinWeights {
  uint32_t influences = 0;          // K, 1..kMaxInfluences
  std::span<const uint16_t> joints;   // V*K
  std::span<const uint16_t> weights;  // V*K
};

// A Sederberg-Parry lattice: trivariate Bernstein polynomials of degree
// (l, m, n) over a parallelepiped in bind space.
struct Lattice {
  // Lattice coordinates (s, t, u) in [0,1]^3 -> bind space:
  // p = origin + s*axis_s + t*axis_t + u*axis_u, stored as an affine whose
  // columns are axis_s, axis_t, axis_u and whose translation is the origin.
  Affine3f frame;
  uint32_t divisions[3];  // l, m, n; (l+1)(m+1)(n+1) control points
  uint32_t reserved = 0;
};
static_assert(sizeof(Lattice) == 64);

inline uint32_t ControlPointCount(const Lattice& lattice) {
  return (lattice.divisions[0] + 1) * (lattice.divisions[1] + 1) *
         (lattice.divisions[2] + 1);
}

enum class DriverModel : uint32_t {
  // The paper's model: control point displacement = angle * coefficient.
  kLinear = 0,
};

// A driver is one joint's local rotation angle about one of its own axes,
// relative to rest (the Euler angle of the rig's rotation order). It moves the
// control points of one lattice.
struct Driver {
  uint32_t joint = 0;
  uint32_t axis = 0;     // 0 = x, 1 = y, 2 = z
  uint32_t lattice = 0;  // index into Rig::lattices
  uint32_t model = 0;    // DriverModel
  // First of this driver's coefficients in Rig::coefficients: 3 floats
  // (bind-space x, y, z displacement per radian) per control point of its
  // lattice, control point index i + (l+1)*(j + (m+1)*k).
  uint32_t coefficient_offset = 0;
  uint32_t reserved[3] = {0, 0, 0};
};
static_assert(sizeof(Driver) == 32);

struct Rig {
  uint32_t vertex_count = 0;
  Skeleton skeleton;
  std::span<const float> rest_positions;  // 3V, bind space
  std::span<const float> rest_normals;    // 3V, bind space, or empty
  SkinWeights weights;
  std::span<const Lattice> lattices;
  std::span<const Driver> drivers;
  std::span<const float> coefficients;
};

// Checks every count, index and value the evaluator relies on: array sizes,
// parents first, joint indices in range, weights summing to 65535, finite
// floats, lattice frames invertible, drivers in range. Cost O(V*K + J).
Status ValidateRig(const Rig& rig);

}  // namespace skinffd::runtime
