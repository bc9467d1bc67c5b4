// SPDX-License-Identifier: MIT
// glTF animation sampler: an animated skinned .gltf/.glb is read or refused;
// one that is read is sampled at its ends, its middle and outside its range,
// and every sampled transform must be finite with a unit rotation (the
// harness aborts otherwise), as `skinffd examples` relies on.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "formats/gltf_animation.h"
#include "fuzz_file.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const bool binary = size >= 4 && std::memcmp(data, "glTF", 4) == 0;
  const std::string path = skinffd::fuzz::WriteInput(binary ? "input.glb" : "input.gltf", data, size);
  skinffd::formats::SkinAnimation animation;
  if (!skinffd::formats::SkinAnimation::Load(path, 0, &animation).ok()) return 0;
  const double start = animation.start_time(), end = animation.end_time();
  std::vector<skinffd::formats::LocalTrs> locals;
  for (const double t : {start, end, 0.5 * (start + end), start - 1, end + 1}) {
    animation.Sample(t, &locals);
    if (locals.size() != animation.rest().joints.size()) std::abort();
    for (const skinffd::formats::LocalTrs& l : locals) {
      double q = 0;
      for (int i = 0; i < 4; ++i) q += l.rotation[i] * l.rotation[i];
      for (int i = 0; i < 3; ++i)
        if (!std::isfinite(l.translation[i]) || !std::isfinite(l.scale[i])) std::abort();
      if (!(std::abs(q - 1) < 1e-6)) std::abort();
    }
    (void)animation.CheckManifestCompatible(t, locals);
  }
  return 0;
}
