// SPDX-License-Identifier: MIT
// glTF exporter: any rig file the reader accepts is exported (JSON and GLB,
// with poses and the sweep animation), and the export must read back through
// the glTF reader with the rig's vertex and joint counts (the harness aborts
// otherwise): an accepted rig never makes an export that fails or crashes.
#include <cstdint>
#include <cstdlib>
#include <span>
#include <string>
#include <vector>

#include "formats/gltf_export.h"
#include "formats/gltf_skin.h"
#include "formats/rig_file.h"
#include "fuzz_file.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  skinffd::formats::RigFile file;
  if (!skinffd::formats::RigFile::LoadFromMemory(std::as_bytes(std::span<const uint8_t>(data, size)), &file).ok())
    return 0;
  const skinffd::runtime::Rig& rig = file.rig();
  skinffd::formats::GltfExportOptions options;
  options.joint_names = file.extras().joint_names;
  options.sweep = true;
  // Two poses from the input's last bytes: angles within a turn either way.
  for (int p = 0; p < 2; ++p) {
    skinffd::formats::GltfExportPose pose;
    pose.name = "p" + std::to_string(p);
    pose.euler_rad.resize(3 * size_t(rig.skeleton.joint_count));
    for (size_t i = 0; i < pose.euler_rad.size(); ++i)
      pose.euler_rad[i] = (double(data[(i * 7 + p) % size]) - 128) / 20;
    options.poses.push_back(std::move(pose));
  }
  for (const bool binary : {true, false}) {
    std::string bytes;
    if (!skinffd::formats::SerializeRigAsGltf(rig, options, binary, &bytes).ok()) std::abort();
    const std::string path = skinffd::fuzz::WriteInput(binary ? "export.glb" : "export.gltf",
                                                       reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
    skinffd::formats::RestModel model;
    if (!skinffd::formats::ReadSkinnedGltf(path, &model).ok()) std::abort();
    if (model.vertex_count() != rig.vertex_count || model.joint_count() != rig.skeleton.joint_count) std::abort();
  }
  return 0;
}
