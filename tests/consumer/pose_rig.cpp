// SPDX-License-Identifier: MIT
// Poses an installed skinffd rig from C++: `pose_rig RIG JOINT X Y Z OUT.obj`
// sets one joint's Euler angles (degrees, relative to rest; the others at
// rest) and writes the deformed positions as OBJ vertex lines. It evaluates
// twice, through the FK entry (EulerPose) and through the engine entry
// (SkinnedPose, with the matrices and driver values computed outside the
// evaluator, as an engine would), and fails if the two differ.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <numbers>
#include <vector>

#include <skinffd/formats/rig_file.h>
#include <skinffd/runtime/deformer.h>
#include <skinffd/runtime/rig_math.h>
#include <skinffd/runtime/skeleton_pose.h>

namespace sr = skinffd::runtime;

int main(int argc, char** argv) {
  if (argc != 7) {
    std::fprintf(stderr, "usage: pose_rig RIG JOINT X Y Z OUT.obj\n");
    return 2;
  }
  skinffd::formats::RigFile file;
  if (skinffd::Status s = skinffd::formats::RigFile::Load(argv[1], &file); !s.ok()) {
    std::fprintf(stderr, "pose_rig: %s\n", s.message().c_str());
    return 1;
  }
  std::unique_ptr<sr::Deformer> deformer;
  if (skinffd::Status s = sr::Deformer::Create(file.rig(), &deformer); !s.ok()) {
    std::fprintf(stderr, "pose_rig: %s\n", s.message().c_str());
    return 1;
  }
  const sr::Rig& rig = file.rig();
  const uint32_t J = rig.skeleton.joint_count, V = rig.vertex_count;
  uint32_t joint = J;
  for (uint32_t j = 0; j < J && j < file.extras().joint_names.size(); ++j)
    if (file.extras().joint_names[j] == argv[2]) joint = j;
  if (joint == J) {
    std::fprintf(stderr, "pose_rig: %s: no joint named %s\n", argv[1], argv[2]);
    return 1;
  }
  std::vector<float> euler(3 * size_t(J), 0.0f);
  for (int c = 0; c < 3; ++c) euler[3 * joint + c] = float(std::atof(argv[3 + c]) * std::numbers::pi / 180.0);

  sr::Evaluator evaluator(*deformer);
  std::vector<float> a(3 * size_t(V)), b(3 * size_t(V));
  sr::MeshOutput out_a, out_b;  // packed xyz, no normals
  out_a.positions = a;
  out_b.positions = b;
  const sr::EulerPose pose{euler, {}};
  if (skinffd::Status s = evaluator.Run(pose, out_a); !s.ok()) {
    std::fprintf(stderr, "pose_rig: %s\n", s.message().c_str());
    return 1;
  }

  // The engine's way: local rotations as quaternions, its own FK (here the
  // runtime's helper standing in for it), driver values from the rotations.
  std::vector<float> rotations(4 * size_t(J));
  for (uint32_t j = 0; j < J; ++j) {
    float relative[4];
    skinffd::rigmath::QuatFromEulerXyz(&euler[3 * j], relative);
    skinffd::rigmath::QuatMultiply(&rig.skeleton.rest_rotations[4 * j], relative, &rotations[4 * j]);
  }
  std::vector<sr::Affine3f> globals(J), skin(J);
  sr::ComputeSkinMatrices(rig.skeleton, sr::QuaternionPose{rotations, {}}, globals, skin);
  std::vector<float> values(rig.drivers.size());
  sr::ComputeDriverValues(rig, rotations, values);
  const sr::SkinnedPose engine_pose{skin, values};
  if (skinffd::Status s = evaluator.Run(engine_pose, out_b); !s.ok()) {
    std::fprintf(stderr, "pose_rig: %s\n", s.message().c_str());
    return 1;
  }
  for (size_t i = 0; i < a.size(); ++i)
    if (std::abs(a[i] - b[i]) > 1e-5f * (1.0f + std::abs(a[i]))) {
      std::fprintf(stderr, "pose_rig: the engine entry differs at float %zu: %.9g vs %.9g\n", i, a[i], b[i]);
      return 1;
    }

  FILE* out = std::fopen(argv[6], "w");
  if (out == nullptr) {
    std::fprintf(stderr, "pose_rig: cannot write %s\n", argv[6]);
    return 1;
  }
  for (uint32_t v = 0; v < V; ++v) std::fprintf(out, "v %.9g %.9g %.9g\n", a[3 * v], a[3 * v + 1], a[3 * v + 2]);
  return std::fclose(out) == 0 ? 0 : 1;
}
