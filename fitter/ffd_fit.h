// FfdFit: the lattice's coefficient tables, with the skinning weights fixed.
//
// For example e, vertex v and coefficient i = (driver d, control point k,
// axis a) the skinned, FFD-corrected position is
//   x_ev(c) = x0_ev + sum_i c_i * col_i,ev,   col_i,ev = theta_ed * b_vk * A_ev[:, a]
// where x0_ev is the plain LBS result, theta_ed the driver's angle (radians),
// b_vk the Bernstein weight of control point k at the rest vertex and A_ev the
// linear part of the vertex's blended skin matrix. The result is linear in c,
// so the squared error is a quadratic in c:
// - SolveExact finds its minimum with one regularised linear solve (default);
// - SolveGolden is the paper's method: golden-section search on one
//   coefficient at a time (coordinate descent on the same quadratic).
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "fitter/bake.h"
#include "formats/example_set.h"
#include "runtime/rig.h"

namespace skinffd::fitter {

struct GoldenStage {
  std::string name;           // "each alone", "sweep 1", ...
  std::vector<double> coefficients;
  uint32_t evaluations = 0;  // objective evaluations in this stage
  double seconds = 0;        // time of this stage's searches
};

class FfdProblem {
 public:
  // `rig` supplies the skeleton and the (baked, dequantised) weights: what the
  // runtime will evaluate. `axes_mask` frees displacement axes (bit 0 = x,
  // 1 = y, 2 = z); coefficients of other axes, and of control points no
  // vertex feels, stay zero. Cost O(E*V*(J + P)).
  static Status Build(const BakedRig& rig, const runtime::Lattice& lattice,
                      std::span<const runtime::Driver> drivers, const std::vector<formats::Example>& examples,
                      uint32_t axes_mask, FfdProblem* out);

  // All coefficients in the runtime's layout: 3 per control point per driver.
  size_t coefficient_count() const { return free_.size(); }
  // Indices of the coefficients being fitted.
  const std::vector<uint32_t>& free_coefficients() const { return free_index_; }

  // sum_e sum_v |x_ev(c) - x*_ev|^2. Cost O(E*V*|c != 0|).
  double Objective(std::span<const double> coefficients) const;

  // Minimises Objective(c) + lambda * m * |c|^2, m the mean diagonal of the
  // normal matrix (so `regularization` is dimensionless): one LDLT solve of
  // the normal equations on the free coefficients. Cost O(E*V*P^2 + F^3).
  Status SolveExact(double regularization, std::vector<double>* coefficients) const;

  // The paper's schedules, each coefficient searched by golden section on
  // [-bracket, bracket] (bracket: a displacement of one bounding-box diagonal
  // at the largest example angle):
  //  "each alone": every coefficient searched with the others at zero, then
  //  all applied together; "sweep s": coefficients searched in turn, each kept
  //  once found, starting from sweep s-1's values (zero for sweep 1).
  std::vector<GoldenStage> SolveGolden(uint32_t sweeps, double relative_tolerance = 1e-7) const;

 private:
  // col_i,ev = theta_ed * b_vk * A_ev[:, a], applied as a scaled update.
  template <typename F>
  void ForEachColumnEntry(uint32_t i, F&& f) const;

  uint32_t E_ = 0, V_ = 0, P_ = 0, D_ = 0;
  std::vector<double> linear_;     // E*V*9: A_ev row-major
  std::vector<double> residual0_;  // E*V*3: x0_ev - x*_ev
  std::vector<double> basis_;      // V*P: b_vk
  std::vector<double> angles_;     // E*D: theta_ed
  std::vector<bool> free_;         // per coefficient
  std::vector<uint32_t> free_index_;
  double bracket_ = 1;
};

}  // namespace skinffd::fitter
