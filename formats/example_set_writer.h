// SPDX-License-Identifier: MIT
// Writes an example set (shared/data/README.md's manifest format) sampled
// from a skinned, animated glTF, with the file's own skinning as the target:
// how a user re-fits an existing character.
//
// Output folder: examples.json, the rest file (a byte copy of the source,
// named rest.gltf or rest.glb, with the external buffers/images a .gltf
// refers to copied beside it; or, with `reference_rest`, no copy and the
// manifest naming the source by absolute path), and one OBJ per example and
// holdout pose (positions + the rest triangles). Every file is written
// atomically, the manifest last, so a manifest on disk means a complete set.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "formats/example_set.h"
#include "formats/gltf_animation.h"
#include "runtime/status.h"

namespace skinffd::formats {

struct ExamplesFromGltfOptions {
  std::string gltf_path;
  int animation = 0;
  uint32_t frames = 0;   // N >= 1 examples
  uint32_t holdout = 0;  // M holdout poses, between the examples
  std::string out_dir;
  bool reference_rest = false;  // refer to the source instead of copying it
};

struct ExamplesFromGltfResult {
  std::string manifest_path;
  std::string rest;  // the manifest's "rest" entry
  bool looping = false;
  double start_time = 0, end_time = 0;
  std::vector<double> example_times, holdout_times;
  uint32_t vertex_count = 0, joint_count = 0;
  std::vector<std::string> warnings;  // each names the source file
};

// Times of N examples and M holdouts over [start, end]. Not looping: the
// examples at start + i*T/(N-1) (N = 1: start), N-1 gaps between them.
// Looping (the last pose equals the first): start + i*T/N, N gaps, the last
// one wrapping to `end`. Holdout k goes to gap floor((k + 1/2) * gaps / M);
// the c holdouts of one gap split it evenly (c = 1: its midpoint), so a
// holdout never coincides with an example. Fails when M > 0 and there is no
// gap, or when T = 0 and N + M > 1.
Status PlanFrameTimes(double start, double end, bool looping, uint32_t frames, uint32_t holdout,
                      std::vector<double>* example_times, std::vector<double>* holdout_times);

// The file's own skinning at the given local joint transforms (J entries, as
// rest.joints): sum_k w_k * (G_j * IBM_j) * v with the rest model's normalised
// JOINTS_n/WEIGHTS_n, G_j = G_parent * parent_offset_j * T*R*S. Fails if the
// rest model has no weights.
Status SkinRestModel(const RestModel& rest, const std::vector<LocalTrs>& locals,
                     std::vector<double>* positions);

// Samples animation `options.animation` and writes the set. Errors name the
// source or the output file concerned; warnings (weights normalised, channels
// ignored, loop detected) are returned in `result`.
Status WriteExamplesFromGltf(const ExamplesFromGltfOptions& options, ExamplesFromGltfResult* result);

}  // namespace skinffd::formats
