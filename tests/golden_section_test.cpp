// SPDX-License-Identifier: MIT
#include <cmath>
#include <numbers>

#include <gtest/gtest.h>

#include "fitter/golden_section.h"

namespace skinffd::fitter {
namespace {

TEST(GoldenSection, FindsMinimumOfParabola) {
  uint32_t calls = 0;
  const auto r = GoldenSectionMinimize([&](double x) { ++calls; return (x - 2.0) * (x - 2.0) + 1.0; }, -10, 10, 1e-9);
  // Near the minimum f changes by (x - 2)^2, below double rounding of f = 1
  // once |x - 2| < 1e-8: no 1-D search on f alone resolves x finer.
  EXPECT_NEAR(r.x, 2.0, 1e-7);
  EXPECT_NEAR(r.fx, 1.0, 1e-12);
  EXPECT_EQ(r.evaluations, calls);
  // log(20 / 1e-9) / log(phi) ~ 49: one evaluation per bracket shrink.
  EXPECT_LE(calls, 52u);
}

TEST(GoldenSection, FindsKinkOfAbsoluteValue) {
  const auto r = GoldenSectionMinimize([](double x) { return std::abs(x + 1.0); }, -4, 3, 1e-10);
  EXPECT_NEAR(r.x, -1.0, 1e-9);
}

TEST(GoldenSection, FindsMinimumOfCosineOnOnePeriod) {
  const auto r = GoldenSectionMinimize([](double x) { return std::cos(x); }, 0, 2 * std::numbers::pi, 1e-10);
  EXPECT_NEAR(r.x, std::numbers::pi, 1e-6);
}

TEST(GoldenSection, MinimumAtBracketEdge) {
  const auto r = GoldenSectionMinimize([](double x) { return x; }, 0.5, 1.5, 1e-10);
  EXPECT_NEAR(r.x, 0.5, 1e-9);
}

TEST(GoldenSection, StopsAtEvaluationCap) {
  const auto r = GoldenSectionMinimize([](double x) { return x * x; }, -1, 1, 0.0, 20);
  EXPECT_EQ(r.evaluations, 20u);
}

}  // namespace
}  // namespace skinffd::fitter
