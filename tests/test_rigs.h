// SPDX-License-Identifier: MIT
// Synthetic rigs for the fitter's and formats' tests: tests/runtime_rigs.h's
// rigs as the fitter's BakedRig, and examples evaluated on them.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "fitter/bake.h"
#include "formats/example_set.h"
#include "runtime/deformer.h"
#include "runtime_rigs.h"

namespace skinffd::testing {

// A TestRig as the fitter's BakedRig (joint names and skin indices in the
// extras, as fitter::BakeRestModel gives them).
inline fitter::BakedRig ToBakedRig(const TestRig& t) {
  fitter::BakedRig rig;
  static_cast<runtime::RigArrays&>(rig) = t;
  rig.extras.joint_names = t.joint_names;
  for (uint32_t j = 0; j < t.parents.size(); ++j) rig.extras.skin_indices.push_back(j);
  return rig;
}

inline fitter::BakedRig MakeSyntheticBakedRig(const SyntheticRigOptions& o) { return ToBakedRig(MakeSyntheticRig(o)); }
inline fitter::BakedRig MakeRegionBakedRig(const RegionRigOptions& o) { return ToBakedRig(MakeRegionRig(o)); }

// Examples evaluated by the runtime on `rig` (its FFD included): random
// poses (seeds `seed`, `seed` + 1, ...), each edited by `pose(e, euler)`
// when given (to put a driver at a chosen angle) before it is evaluated.
inline std::vector<formats::Example> ExamplesFromRig(
    const fitter::BakedRig& rig, uint32_t count, uint32_t seed = 100,
    const std::function<void(uint32_t, std::vector<float>&)>& pose = {}) {
  std::unique_ptr<runtime::Deformer> deformer;
  if (!runtime::Deformer::Create(rig.view(), &deformer).ok()) return {};
  runtime::Evaluator evaluator(*deformer);
  std::vector<formats::Example> examples;
  for (uint32_t e = 0; e < count; ++e) {
    std::vector<float> euler, translations;
    MakeRandomPose(rig, seed + e, &euler, &translations);
    if (pose) pose(e, euler);
    std::vector<float> out(3 * size_t(rig.vertex_count));
    if (!evaluator.Run(runtime::EulerPose{euler, translations}, runtime::MeshOutput{out, 3, {}, 3}).ok()) return {};
    formats::Example ex;
    ex.name = "e";
    ex.name += std::to_string(e);
    ex.pose.euler_rad.assign(euler.begin(), euler.end());
    ex.pose.translations.assign(translations.begin(), translations.end());
    ex.positions.assign(out.begin(), out.end());
    examples.push_back(std::move(ex));
  }
  return examples;
}

}  // namespace skinffd::testing
