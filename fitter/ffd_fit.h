// FfdFit: the lattice's coefficient tables, with the skinning weights fixed.
//
// For example e, vertex v and coefficient i = (basis function f, control
// point k, axis a) the skinned, FFD-corrected position is
//   x_ev(c) = x0_ev + sum_i c_i * col_i,ev,   col_i,ev = alpha_ef * b_vk * A_ev[:, a]
// where x0_ev is the plain LBS result, alpha_ef the activation of basis
// function f (of its driver's angle: the angle itself for a linear driver, a
// hat function of the table's keys for a table driver; runtime/rig.h),
// b_vk the Bernstein weight of control point k at the rest vertex and A_ev the
// linear part of the vertex's blended skin matrix. The result is linear in c,
// so the squared error is a quadratic in c:
// - SolveExact finds its minimum with one regularised linear solve (default);
// - SolveGolden is the paper's method: golden-section search on one
//   coefficient at a time (coordinate descent on the same quadratic).
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "fitter/bake.h"
#include "formats/example_set.h"
#include "runtime/rig.h"

namespace skinffd::fitter {

// The exact solve factorises a dense n x n normal matrix (8 n^2 bytes,
// n^3 / 3 flops): beyond this many free coefficients it refuses.
inline constexpr size_t kMaxExactCoefficients = 12000;

struct GoldenStage {
  std::string name;           // "each alone", "sweep 1", ...
  std::vector<double> coefficients;
  uint32_t evaluations = 0;  // objective evaluations in this stage
  double seconds = 0;        // time of this stage's searches
};

// Both terms are dimensionless: scaled by the mean diagonal of the normal
// matrix (and, for smoothness, divided by the smoothness matrix's own).
struct FfdRegularization {
  // lambda * |c|^2: keeps coefficients the examples cannot see at zero.
  double ridge = 1e-6;
  // lambda * (sum over lattice edges and axes of (c_k - c_k')^2 + sum over
  // consecutive table keys of the second difference squared): smooth across
  // neighbouring control points and across keys, so tables do not overfit.
  double smoothness = 0;
};

class FfdProblem {
 public:
  // The geometry of the fit, independent of drivers and model: the Bernstein
  // basis at every rest vertex, every vertex's blended skin matrix in every
  // example (from the runtime's FK and `rig`'s baked weights: what ships),
  // and per example the weighted Gram matrices of the basis. Cost
  // O(E*V*(K + P^2)).
  static Status Build(const BakedRig& rig, const runtime::Lattice& lattice,
                      const std::vector<formats::Example>& examples, FfdProblem* out);

  // Build, then SetDrivers.
  static Status Build(const BakedRig& rig, const runtime::Lattice& lattice,
                      std::span<const runtime::Driver> drivers, std::span<const float> keys,
                      const std::vector<formats::Example>& examples, uint32_t axes_mask, FfdProblem* out);

  // The drivers (their activations at every example) and which coefficients
  // are fitted: enabled axes (bit 0 = x, 1 = y, 2 = z) of control points some
  // vertex feels; a table driver's basis at a key of 0 (the rest angle) stays
  // zero, so there is no correction at rest. `keys` are Rig::driver_keys.
  Status SetDrivers(std::span<const runtime::Driver> drivers, std::span<const float> keys, uint32_t axes_mask);

  uint32_t example_count() const { return E_; }
  // All coefficients in the runtime's layout: 3 per control point per basis
  // function, drivers in order.
  size_t coefficient_count() const { return free_.size(); }
  const std::vector<uint32_t>& free_coefficients() const { return free_index_; }

  // sum over the examples in `use` (empty: all) of sum_v |x_ev(c) - x*_ev|^2.
  // Cost O(E*V*|c != 0|).
  double Objective(std::span<const double> coefficients, std::span<const uint8_t> use = {}) const;

  // Minimises Objective(c, use) + the regularisation, with one LDLT solve of
  // the normal equations on the free coefficients. Cost O(E*F^2*P^2 + n^3),
  // F basis functions, n free coefficients.
  Status SolveExact(const FfdRegularization& regularization, std::vector<double>* coefficients,
                    std::span<const uint8_t> use = {}) const;

  // The paper's schedules, each coefficient searched by golden section on
  // [-bracket, bracket] (bracket: a displacement of one bounding-box diagonal
  // at the largest example activation), minimising the plain squared error:
  //  "each alone": every coefficient searched with the others at zero, then
  //  all applied together; "sweep s": coefficients searched in turn, each kept
  //  once found, starting from sweep s-1's values (zero for sweep 1).
  std::vector<GoldenStage> SolveGolden(uint32_t sweeps, double relative_tolerance = 1e-7) const;

  // Bind-space FFD offsets of every vertex in every example under c:
  // offsets[e * 3V + 3v + i] (the weight solver's rest_offsets).
  void RestOffsets(std::span<const double> coefficients, std::vector<double>* offsets) const;

 private:
  // col_i,ev = alpha_ef * b_vk * A_ev[:, a], applied as a scaled update.
  template <typename F>
  void ForEachColumnEntry(uint32_t i, F&& f) const;
  Eigen::MatrixXd SmoothnessMatrix() const;

  uint32_t E_ = 0, V_ = 0, P_ = 0, F_ = 0, J_ = 0;  // F_: basis functions, all drivers
  std::vector<float> euler_;         // E*3J: the examples' angles, as the runtime reads them
  std::array<uint32_t, 3> grid_{};  // control points per axis
  std::vector<double> linear_;       // E*V*9: A_ev row-major
  std::vector<double> residual0_;    // E*V*3: x0_ev - x*_ev
  std::vector<double> basis_;        // V*P: b_vk
  std::vector<Eigen::MatrixXd> gram_;       // E*6: U^T diag(S_e,ab) U, pairs (a <= b)
  std::vector<Eigen::MatrixXd> projected_;  // E: U^T (A_ev^T r0_ev), P x 3
  std::vector<bool> felt_;                  // per control point
  double diagonal_ = 1;
  // Set by SetDrivers.
  std::vector<runtime::Driver> drivers_;
  std::vector<double> activations_;  // E*F: alpha_ef
  std::vector<bool> free_;           // per coefficient
  std::vector<uint32_t> free_index_;
  double bracket_ = 1;
};

}  // namespace skinffd::fitter
