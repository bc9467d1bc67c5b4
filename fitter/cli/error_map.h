// SPDX-License-Identifier: MIT
// ErrorMap: where a fit fails, per vertex, as numbers and as colours on a
// perceptual scale (viridis: dark blue-violet for no error through green to
// yellow for the largest), for `export --error-map` (glTF COLOR_0) and
// `eval --error-map` (coloured OBJs). Presentation, so it lives with the
// program, not in the fitter library.
#pragma once

#include <span>
#include <vector>

namespace skinffd::cli {

// Per vertex, the distance |x - x*| between evaluated and target positions
// (3V each). Cost O(V).
std::vector<double> VertexDistances(std::span<const float> evaluated, std::span<const double> target);

// Per vertex, the root mean square over poses of those distances:
// sqrt(sum_p d_pv^2 / P). Expects P >= 1 equal-length rows. Cost O(PV).
std::vector<double> VertexRmsOverPoses(const std::vector<std::vector<double>>& distances);

// The scale's sRGB colour at t in [0, 1] (clamped): linear between ten
// samples of viridis.
void ViridisSrgb(double t, float rgb[3]);

// sRGB-encoded component to linear (IEC 61966-2-1), as glTF's COLOR_0 wants.
float SrgbToLinear(float c);

// 3V colours of `errors` on the scale from 0 to `high` (> 0; errors above it
// get the top colour): sRGB-encoded, or linear when `linear` is set.
std::vector<float> ErrorColors(std::span<const double> errors, double high, bool linear);

}  // namespace skinffd::cli
