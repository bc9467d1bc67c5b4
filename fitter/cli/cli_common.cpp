#include "fitter/cli/cli_common.h"

#include <cstdio>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace skinffd::cli {

int Fail(const Status& status) {
  std::fprintf(stderr, "skinffd: error: %s\n", status.message().c_str());
  return 1;
}

void Progress(const std::string& text) { std::fprintf(stderr, "skinffd: %s\n", text.c_str()); }

void Warn(const std::string& text) { std::fprintf(stderr, "skinffd: warning: %s\n", text.c_str()); }

Status CheckRigMatchesSet(const formats::RigFile& file, const formats::ExampleSet& set) {
  const runtime::Rig& rig = file.rig();
  if (rig.vertex_count != set.rest.vertex_count())
    return Status::Error("the rig has " + std::to_string(rig.vertex_count) + " vertices, the example set's rest mesh " +
                         std::to_string(set.rest.vertex_count()));
  if (rig.skeleton.joint_count != set.rest.joint_count())
    return Status::Error("the rig has " + std::to_string(rig.skeleton.joint_count) + " joints, the example set " +
                         std::to_string(set.rest.joint_count()));
  const auto& names = file.extras().joint_names;
  for (uint32_t j = 0; j < names.size(); ++j)
    if (names[j] != set.rest.joints[j].name)
      return Status::Error("rig joint " + std::to_string(j) + " is '" + names[j] + "', the example set's is '" +
                           set.rest.joints[j].name + "'");
  return Status::Ok();
}

void KeepFreedMemoryForReuse() {
#if defined(__GLIBC__)
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
#endif
}

}  // namespace skinffd::cli
