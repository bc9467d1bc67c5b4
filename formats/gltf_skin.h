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

// Reads the first node that has both a mesh and a skin: all primitives of its
// mesh concatenated in order, its skeleton ordered parents first, inverse bind
// matrices and normalised initial weights. Repaired defects (weights not
// summing to 1, dropped normals, skipped non-triangle primitives) are listed
// in model->warnings. Errors are prefixed by `path`.
Status ReadSkinnedGltf(const std::string& path, RestModel* model);

// POSITION of the first primitive of the first mesh (3 per vertex).
Status ReadGltfPositions(const std::string& path, std::vector<double>* positions);

}  // namespace skinffd::formats
