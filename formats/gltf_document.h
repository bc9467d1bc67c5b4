// Loading a glTF document with tinygltf, the one way every reader in
// formats/ does it: .gltf or .glb told apart by the GLB magic, images never
// decoded, external buffers read as regular files only (a FIFO or device
// named by a "uri" must not block), errors naming the path. Internal to
// formats/ (it includes tiny_gltf.h).
#pragma once

#include <string>

#include <tiny_gltf.h>

#include "runtime/status.h"

namespace skinffd::formats {

Status LoadGltfDocument(const std::string& path, tinygltf::Model* gltf);

// Whether `path` ends in .glb (any case): binary output.
bool HasGlbExtension(const std::string& path);

}  // namespace skinffd::formats
