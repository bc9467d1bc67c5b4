// SPDX-License-Identifier: MIT
// The one glTF module every reader in formats/ uses (the rest model, the
// animation sampler): loading a document with tinygltf (.gltf or .glb told
// apart by the GLB magic, the JSON's depth bounded first, images never
// decoded, external buffers read as regular files only, required
// extensions checked), decoding accessors with every read bounds-checked
// and every count checked against its bytes before anything is allocated,
// and the node hierarchy. Errors name the path. Internal to formats/ (it
// includes tiny_gltf.h).
#pragma once

#include <cstddef>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <tiny_gltf.h>

#include "runtime/status.h"

namespace skinffd::formats {

Status LoadGltfDocument(const std::string& path, tinygltf::Model* gltf);

// The files a loaded document refers to (buffers and images that are not
// data: URIs), as paths relative to its folder, percent-decoded, each once,
// in the order the document lists them.
std::vector<std::string> ExternalUris(const tinygltf::Model& gltf);

// Whether `path` ends in .glb (any case): binary output.
bool HasGlbExtension(const std::string& path);

// ------------------------------------------------------- accessor decoding

constexpr int kByte = TINYGLTF_COMPONENT_TYPE_BYTE;
constexpr int kShort = TINYGLTF_COMPONENT_TYPE_SHORT;
constexpr int kUnsignedByte = TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE;
constexpr int kUnsignedShort = TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT;
constexpr int kUnsignedInt = TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT;
constexpr int kFloat = TINYGLTF_COMPONENT_TYPE_FLOAT;

// What an attribute may be stored as, per the glTF 2.0 specification.
struct AccessorRule {
  std::string_view what;  // for messages: "POSITION", "indices"...
  int type;               // TINYGLTF_TYPE_*
  std::span<const int> component_types;
  bool normalized_integers;  // integer components must (WEIGHTS) or must not (JOINTS) be normalized
  size_t max_count;          // elements accepted
  std::string_view limit;    // for messages: what max_count is
};

// Limits beyond runtime/rig.h's. An accessor without a bufferView is all
// zeros (plus any sparse substitutes): its count is not backed by bytes in the
// file, so it is bounded by a constant instead. Real exporters store vertex
// data in buffers; this only stops a tiny file from demanding gigabytes.
constexpr size_t kMaxZeroFilledElements = size_t{1} << 20;

// Decodes accessor `index` (components per element given by `rule.type`) to
// doubles: strided or packed buffer views, sparse substitution, and accessors
// without a buffer view (zeros unless sparse). Every read is bounds-checked,
// and the count is checked against the view's bytes (and `rule.max_count`)
// before `values` is allocated.
Status DecodeAccessor(const tinygltf::Model& gltf, int index, const AccessorRule& rule,
                      std::vector<double>* values);

// ------------------------------------------------------------------- nodes

// Parent node of every node (-1 for roots), from the children lists; a node
// with two parents, a missing child or a cycle is an error.
Status NodeParents(const tinygltf::Model& gltf, std::vector<int>* parents);

}  // namespace skinffd::formats
