// SPDX-License-Identifier: MIT
// glTF importer: .gltf text or .glb bytes (by magic) are read or refused.
#include <cstdint>
#include <cstring>
#include <vector>

#include "formats/example_set.h"
#include "formats/gltf_skin.h"
#include "fuzz_file.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const bool binary = size >= 4 && std::memcmp(data, "glTF", 4) == 0;
  const std::string path = skinffd::fuzz::WriteInput(binary ? "input.glb" : "input.gltf", data, size);
  skinffd::formats::RestModel model;
  (void)skinffd::formats::ReadSkinnedGltf(path, &model);
  std::vector<double> positions;
  (void)skinffd::formats::ReadGltfPositions(path, &positions);
  return 0;
}
