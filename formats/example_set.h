// SPDX-License-Identifier: MIT
// ExampleSet: what the user gives the fitter, read from an example-set folder
// (manifest, rest glTF, example meshes), in double precision.
//
// Joints are stored parents first (parents[j] < j), whatever order the glTF
// skin lists them in; `skin_index` keeps the skin's own index of each joint.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace skinffd::formats {

// Row-major 3x4 affine, as runtime::Affine3f but in double.
using Affine3d = std::array<double, 12>;

struct RestJoint {
  std::string name;       // node name; "#k" (k = skin index) when unnamed
  uint32_t skin_index = 0;  // index in the glTF skin's `joints` array
  int32_t parent = -1;    // index into RestModel::joints (parents first), -1 root
  std::array<double, 3> translation{0, 0, 0};  // rest local TRS
  std::array<double, 4> rotation{0, 0, 0, 1};  // unit quaternion x, y, z, w
  std::array<double, 3> scale{1, 1, 1};
  // Product of the local matrices of non-joint nodes between the parent joint
  // (or the scene root, for a root joint) and this joint's node.
  Affine3d parent_offset{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
  Affine3d inverse_bind{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
};

// The rest model: one skinned mesh (all primitives of the mesh, concatenated
// in order) and its skeleton.
struct RestModel {
  std::string source;  // file it came from
  int32_t gltf_node = -1;  // the skinned node read (ReadSkinnedGltf); the animation sampler uses it too
  // The files `source` refers to (a .gltf's external buffers and images), as
  // paths (its folder joined with each URI).
  std::vector<std::string> resources;
  std::vector<RestJoint> joints;
  std::vector<double> positions;  // 3V, bind space
  std::vector<double> normals;    // 3V, or empty when the file has none
  std::vector<double> tangents;   // 4V (xyz, handedness w = +-1), or empty (then, or without normals)
  std::vector<uint32_t> triangles;  // 3T vertex indices (for export, smoothing)
  // Initial weights from JOINTS_0/WEIGHTS_0 (normalised; joint indices into
  // `joints`), `initial_influences` slots per vertex. Empty if absent.
  uint32_t initial_influences = 0;
  std::vector<uint32_t> initial_joints;  // V*K0
  std::vector<double> initial_weights;   // V*K0
  std::vector<std::string> warnings;     // defects found and repaired

  uint32_t vertex_count() const { return static_cast<uint32_t>(positions.size() / 3); }
  uint32_t joint_count() const { return static_cast<uint32_t>(joints.size()); }
};

// A pose: every joint's local rotation relative to rest, as Euler angles in
// radians (posed local rotation = R_rest * Rz(z) * Ry(y) * Rx(x)), and its
// local translation (the rest translation where the manifest gives none).
// Each angle is in (-pi, pi] (the manifest's 410 degrees reads as 50).
struct Pose {
  std::vector<double> euler_rad;     // 3J
  std::vector<double> translations;  // 3J
};

struct Example {
  std::string name;
  Pose pose;
  std::string mesh_path;
  std::vector<double> positions;  // 3V, model space (the skinned result's space)
};

struct ExampleSet {
  std::string manifest_path;
  RestModel rest;
  std::vector<Example> examples;  // fitted
  std::vector<Example> holdout;   // never fitted; measure generalisation
  // What reading the example meshes repaired or chose (which node of a glTF
  // was read, morph weights applied), each prefixed by its file; the rest's
  // are in rest.warnings.
  std::vector<std::string> warnings;
};

}  // namespace skinffd::formats
