// SPDX-License-Identifier: MIT
// glTF 2.0 reading for the fitter: the rest model (skinned mesh + skeleton)
// and plain positions of example meshes. Accepts .gltf (embedded data URIs or
// external buffers) and .glb. tinygltf stays an implementation detail.
#pragma once

#include <string>
#include <vector>

#include "formats/example_set.h"
#include "runtime/status.h"

namespace skinffd::formats {

// Reads the first node that has both a mesh and a skin and that the default
// scene shows (else the first in the file): all primitives of its mesh
// concatenated in order, as the file shows them (its default morph weights
// applied), its skeleton ordered parents first, inverse bind matrices and
// normalised initial weights. Repaired defects (weights not summing to 1,
// dropped normals, skipped non-triangle primitives) and what was left out
// (other skinned meshes, applied morph weights) are listed in
// model->warnings. Errors are prefixed by `path`.
Status ReadSkinnedGltf(const std::string& path, RestModel* model);

// The positions (3 per vertex) of the mesh ReadSkinnedGltf would read (or,
// in a file without a skin, of the first node with a mesh): every primitive
// in order, default morph weights applied. The example-set format's own
// reading, POSITION of the first primitive of the first mesh, is taken in a
// file without nodes, and when that mesh has `expected_vertices` (non-zero)
// where the node's does not (a helper primitive beside the mesh). For a
// one-primitive mesh the two are one. What was chosen or applied (the node
// read, other meshes left out, morph weights, that fallback) is appended to
// `warnings` (when given), each prefixed by `path`.
Status ReadGltfPositions(const std::string& path, std::vector<double>* positions, size_t expected_vertices = 0,
                         std::vector<std::string>* warnings = nullptr);

}  // namespace skinffd::formats
