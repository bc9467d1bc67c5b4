// SPDX-License-Identifier: MIT
#include "fitter/cli/error_map.h"

#include <algorithm>
#include <cmath>

namespace skinffd::cli {

std::vector<double> VertexDistances(std::span<const float> evaluated, std::span<const double> target) {
  std::vector<double> d(target.size() / 3);
  for (size_t v = 0; v < d.size(); ++v) {
    const double dx = double(evaluated[3 * v]) - target[3 * v], dy = double(evaluated[3 * v + 1]) - target[3 * v + 1],
                 dz = double(evaluated[3 * v + 2]) - target[3 * v + 2];
    d[v] = std::sqrt(dx * dx + dy * dy + dz * dz);
  }
  return d;
}

std::vector<double> VertexRmsOverPoses(const std::vector<std::vector<double>>& distances) {
  std::vector<double> rms(distances.empty() ? 0 : distances[0].size(), 0.0);
  for (const std::vector<double>& pose : distances)
    for (size_t v = 0; v < rms.size(); ++v) rms[v] += pose[v] * pose[v];
  for (double& r : rms) r = std::sqrt(r / double(distances.size()));
  return rms;
}

void ViridisSrgb(double t, float rgb[3]) {
  // viridis at t = 0, 1/9, ..., 1 (sRGB bytes).
  static constexpr unsigned char kSamples[10][3] = {{0x44, 0x01, 0x54}, {0x48, 0x28, 0x78}, {0x3e, 0x49, 0x89},
                                                    {0x31, 0x68, 0x8e}, {0x26, 0x82, 0x8e}, {0x1f, 0x9e, 0x89},
                                                    {0x35, 0xb7, 0x79}, {0x6e, 0xce, 0x58}, {0xb5, 0xde, 0x2b},
                                                    {0xfd, 0xe7, 0x25}};
  if (!(t > 0)) t = 0;  // also NaN
  t = std::min(t, 1.0) * 9;
  const int i = std::min(int(t), 8);
  const double f = t - i;
  for (int c = 0; c < 3; ++c)
    rgb[c] = float(((1 - f) * kSamples[i][c] + f * kSamples[i + 1][c]) / 255.0);
}

float SrgbToLinear(float c) {
  return c <= 0.04045f ? c / 12.92f : float(std::pow((double(c) + 0.055) / 1.055, 2.4));
}

std::vector<float> ErrorColors(std::span<const double> errors, double high, bool linear) {
  std::vector<float> colors(3 * errors.size());
  for (size_t v = 0; v < errors.size(); ++v) {
    ViridisSrgb(errors[v] / high, &colors[3 * v]);
    if (linear)
      for (int c = 0; c < 3; ++c) colors[3 * v + c] = SrgbToLinear(colors[3 * v + c]);
  }
  return colors;
}

}  // namespace skinffd::cli
