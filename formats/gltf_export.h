// SPDX-License-Identifier: MIT
// glTF 2.0 export of a rig: what `skinffd export` writes. Any glTF engine
// evaluating the file gives the runtime's result (runtime::Evaluator):
//
// - mesh: one primitive, POSITION (+ NORMAL if the rig has normals, + TANGENT
//   if it has tangents),
//   JOINTS_0/WEIGHTS_0 (and JOINTS_1/WEIGHTS_1 when K > 4) from the rig's K
//   slots, unused slots padded with joint 0, weight 0. Joints are unsigned
//   byte (J <= 256) or short; weights are normalised unsigned short, i.e. the
//   rig's own unorm16 values, bit-exact, summing to 65535 per vertex.
//   Triangles when given (e.g. the example set's rest mesh), otherwise a
//   POINTS primitive (the rig file stores no faces).
// - skeleton: one node per joint with its rest TRS; a joint whose
//   parent_offset is not the identity gets an extra node (matrix = offset)
//   between it and its parent joint (or the scene root). The skin lists the
//   joint nodes in rig order with the rig's inverse bind matrices
//   (column-major MAT4 floats). The skinned mesh node is a scene root without
//   a transform, as the glTF specification recommends.
// - correctives: the Deformer's basis functions as morph targets, every
//   morph weight in [0, 1] over the range the rig is used in (engines such
//   as Blender and three.js clamp weights to that). A table driver has one
//   target per key (weight: the key's hat function of the driver value). A
//   linear driver has two: Deformer::ComputeBasisDeltas (positions,
//   normals, and tangents as the targets' TANGENT) times +s and
//   times -s, weighted max(v, 0)/s and max(-v, 0)/s, where s is the largest
//   |value| of the driver's range (driver_ranges; pi without one, the end of
//   every coordinate's range); past s a weight exceeds 1. glTF applies
//   morphs before skinning, as the runtime does. mesh.extras.targetNames
//   names each target "joint:coordinate@<value>deg" and
//   mesh.extras.targetDriverValues gives that value in radians: the driver
//   value at which the target's weight is 1.
// - animations: "examples", one keyframe per given pose at t = index seconds
//   (LINEAR; exact at the keys), channels for every joint's rotation and
//   translation and the mesh node's morph "weights"; and
//   "sweep", each driver in turn from 0 to its range's low end, to its high
//   end and back to 0 (the other joints at rest), keys at most 5 degrees
//   apart (single-axis slerp is linear in the angle, so it is exact between
//   keys too).
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "runtime/rig.h"
#include "runtime/status.h"

namespace skinffd::formats {

struct GltfExportPose {
  std::string name;
  std::vector<double> euler_rad;     // 3J, relative to rest (the runtime's EulerPose)
  std::vector<double> translations;  // 3J, or empty: the rest translations
};

struct GltfExportOptions {
  std::vector<uint32_t> triangles;        // 3T vertex indices; empty: POINTS primitive
  std::vector<std::string> joint_names;   // node names; empty or one per joint ("#k" default)
  std::vector<GltfExportPose> poses;      // empty: no "examples" animation
  bool sweep = false;                     // add the "sweep" animation
  // Per driver (low, high) angle in radians: the sweep's range and the
  // linear targets' scale; empty: +-sweep_default for the sweep, pi for scale.
  std::vector<std::pair<double, double>> driver_ranges;
  double sweep_default = 0.7853981633974483;  // 45 degrees
  std::string generator = "skinffd";
  // Optional error map (`export --error-map`): per vertex, `error_values`
  // (V floats, the application attribute _ERROR) and their colours
  // `error_colors` (3V linear RGB in [0, 1], COLOR_0). asset.extras
  // .skinffdErrorMap then says what they are: {quantity, scale, low: 0,
  // high: error_map_high (the value at the scale's top colour)}. Empty: none.
  std::vector<float> error_values, error_colors;
  std::string error_map_quantity, error_map_scale = "viridis";
  double error_map_high = 0;
};

// The glTF (`binary` false: JSON with the buffer embedded as a data URI) or
// GLB bytes of the rig. Fails if the rig is invalid or the options do not
// match it (triangle indices, pose sizes, ranges).
Status SerializeRigAsGltf(const runtime::Rig& rig, const GltfExportOptions& options, bool binary,
                          std::string* bytes);

// Serialises (GLB if `path` ends in .glb, case-insensitive) and writes
// atomically. Errors name `path`.
Status WriteRigAsGltf(const std::string& path, const runtime::Rig& rig,
                      const GltfExportOptions& options);

}  // namespace skinffd::formats
