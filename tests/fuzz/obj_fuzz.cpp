// SPDX-License-Identifier: MIT
// OBJ reader: any text is read or refused, never a crash.
#include <cstdint>
#include <vector>

#include "formats/obj_mesh.h"
#include "fuzz_file.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = skinffd::fuzz::WriteInput("input.obj", data, size);
  std::vector<double> positions;
  (void)skinffd::formats::ReadObjPositions(path, &positions);
  return 0;
}
