// SPDX-License-Identifier: MIT
// Example-manifest reader: the input is examples.json in a folder holding a
// small rest model (rest.gltf, 160 vertices) and example meshes (a.obj,
// b.obj); any manifest is read or refused.
#include <cstdint>
#include <filesystem>

#include "formats/example_manifest.h"
#include "fuzz_file.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace fs = std::filesystem;
  static const bool ready = [] {
    for (const char* name : {"rest.gltf", "a.obj", "b.obj"})
      fs::copy_file(fs::path(SKINFFD_FUZZ_DATA) / name, fs::path(skinffd::fuzz::ScratchDir()) / name,
                    fs::copy_options::overwrite_existing);
    return true;
  }();
  (void)ready;
  const std::string path = skinffd::fuzz::WriteInput("examples.json", data, size);
  skinffd::formats::ExampleSet set;
  (void)skinffd::formats::ReadExampleSet(path, &set);
  return 0;
}
