// SPDX-License-Identifier: MIT
#include "fitter/rig_error.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace skinffd::fitter {

void ToRuntimePose(const formats::Pose& pose, std::vector<float>* euler_rad, std::vector<float>* translations) {
  euler_rad->assign(pose.euler_rad.begin(), pose.euler_rad.end());
  translations->assign(pose.translations.begin(), pose.translations.end());
}

Status MeasureRigError(const runtime::Deformer& deformer, const std::vector<formats::Example>& examples,
                       RigErrorReport* report, std::vector<std::vector<float>>* positions,
                       std::vector<std::vector<float>>* normals) {
  const uint32_t V = deformer.vertex_count();
  runtime::Evaluator evaluator(deformer);
  std::vector<float> euler, translations, out(3 * size_t(V));
  std::vector<float> out_normals(normals != nullptr && deformer.has_normals() ? 3 * size_t(V) : 0);
  report->examples.clear();
  double total = 0;
  for (const formats::Example& example : examples) {
    if (example.positions.size() != out.size())
      return Status::Error("example " + example.name + " has " + std::to_string(example.positions.size() / 3) +
                           " vertices, the rig has " + std::to_string(V));
    ToRuntimePose(example.pose, &euler, &translations);
    const runtime::EulerPose pose{euler, translations};
    const runtime::MeshOutput output{out, 3, out_normals, 3};
    SKINFFD_RETURN_IF_ERROR(evaluator.Run(pose, output).WithContext("example " + example.name));
    double sum = 0, worst = -1;
    uint32_t worst_vertex = 0;
    for (uint32_t v = 0; v < V; ++v) {
      double d2 = 0;
      for (int c = 0; c < 3; ++c) {
        const double d = double(out[3 * size_t(v) + c]) - example.positions[3 * size_t(v) + c];
        d2 += d * d;
      }
      sum += d2;
      if (d2 > worst) worst = d2, worst_vertex = v;
    }
    total += sum;
    report->examples.push_back({example.name, std::sqrt(sum / V), std::sqrt(std::max(worst, 0.0)), worst_vertex});
    if (positions != nullptr) positions->push_back(out);
    if (!out_normals.empty()) normals->push_back(out_normals);
  }
  report->rmse = examples.empty() ? std::numeric_limits<double>::quiet_NaN()
                                  : std::sqrt(total / (double(V) * double(examples.size())));
  return Status::Ok();
}

double BoundingBoxDiagonal(const std::vector<double>& positions) {
  double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (size_t i = 0; i + 2 < positions.size(); i += 3)
    for (int c = 0; c < 3; ++c) {
      lo[c] = std::min(lo[c], positions[i + c]);
      hi[c] = std::max(hi[c], positions[i + c]);
    }
  double d2 = 0;
  for (int c = 0; c < 3; ++c) d2 += (hi[c] - lo[c]) * (hi[c] - lo[c]);
  return positions.empty() ? 0.0 : std::sqrt(d2);
}

}  // namespace skinffd::fitter
