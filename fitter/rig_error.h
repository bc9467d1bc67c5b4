// SPDX-License-Identifier: MIT
// RigError: how far a rig's runtime evaluation is from example meshes.
//
// Evaluated with the runtime's own Deformer/Evaluator, so the figure the
// fitter reports is the one `skinffd eval` reproduces from the rig file.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "formats/example_set.h"
#include "runtime/deformer.h"

namespace skinffd::fitter {

struct ExampleError {
  std::string name;
  double rmse = 0;          // model units
  double max_distance = 0;  // the farthest vertex's distance from its target, model units
  uint32_t worst_vertex = 0;
};

struct RigErrorReport {
  std::vector<ExampleError> examples;
  // sqrt(sum_e sum_v |x - x*|^2 / (E V)) over all examples given.
  double rmse = 0;
};

// The runtime's pose arrays (float) of an example's pose.
void ToRuntimePose(const formats::Pose& pose, std::vector<float>* euler_rad, std::vector<float>* translations);

// Evaluates `deformer` at every example's pose. If `positions` is not null it
// receives each example's evaluated positions (3V floats each); if `normals`
// is not null and the rig has normals, each example's unit normals (3V).
Status MeasureRigError(const runtime::Deformer& deformer, const std::vector<formats::Example>& examples,
                       RigErrorReport* report, std::vector<std::vector<float>>* positions = nullptr,
                       std::vector<std::vector<float>>* normals = nullptr);

// Bounding-box diagonal of 3V positions: the scale relative errors use.
double BoundingBoxDiagonal(const std::vector<double>& positions);

}  // namespace skinffd::fitter
