// SPDX-License-Identifier: MIT
// Rig-file loader: any bytes either load as a valid rig, which then
// evaluates without fault, or are refused with a Status.
#include <cstdint>
#include <memory>
#include <vector>

#include "formats/rig_file.h"
#include "runtime/deformer.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace skinffd;
  formats::RigFile file;
  if (!formats::RigFile::LoadFromMemory(std::as_bytes(std::span<const uint8_t>(data, size)), &file).ok()) return 0;
  std::unique_ptr<runtime::Deformer> deformer;
  if (!runtime::Deformer::Create(file.rig(), &deformer).ok()) std::abort();  // the loader validated it
  runtime::Evaluator evaluator(*deformer);
  std::vector<float> euler(3 * size_t(deformer->joint_count()), 0.5f);
  std::vector<float> positions(3 * size_t(deformer->vertex_count())), normals;
  if (deformer->has_normals()) normals.resize(positions.size());
  const runtime::EulerPose pose{euler, {}};
  const runtime::MeshOutput out{positions, 3, normals, 3};
  if (!evaluator.Run(pose, out).ok()) std::abort();
  return 0;
}
