// SPDX-License-Identifier: MIT
// Golden-section search: the paper's 1-D minimiser.
//
// Finds the minimum of f on [lo, hi], assuming f has a single minimum there
// (unimodal). Each step shrinks the bracket by 1/phi ~ 0.618 and costs one
// evaluation of f, reusing the interior point of the previous step.
#pragma once

#include <cmath>
#include <cstdint>

namespace skinffd::fitter {

struct GoldenSectionResult {
  double x = 0;   // best point found
  double fx = 0;  // f(x)
  uint32_t evaluations = 0;
};

// Stops when the bracket is narrower than `tolerance` or after
// `max_evaluations`. Cost: about log(range/tolerance)/log(phi) evaluations.
template <typename F>
GoldenSectionResult GoldenSectionMinimize(F&& f, double lo, double hi, double tolerance,
                                          uint32_t max_evaluations = 200) {
  const double inv_phi = (std::sqrt(5.0) - 1.0) / 2.0;  // 0.618...
  double a = lo, b = hi;
  double c = b - inv_phi * (b - a), d = a + inv_phi * (b - a);
  double fc = f(c), fd = f(d);
  uint32_t evaluations = 2;
  while (b - a > tolerance && evaluations < max_evaluations) {
    if (fc <= fd) {  // minimum in [a, d]
      b = d;
      d = c;
      fd = fc;
      c = b - inv_phi * (b - a);
      fc = f(c);
    } else {  // minimum in [c, b]
      a = c;
      c = d;
      fc = fd;
      d = a + inv_phi * (b - a);
      fd = f(d);
    }
    ++evaluations;
  }
  return fc <= fd ? GoldenSectionResult{c, fc, evaluations} : GoldenSectionResult{d, fd, evaluations};
}

}  // namespace skinffd::fitter
