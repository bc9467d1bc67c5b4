// SPDX-License-Identifier: MIT
// FfdFit: the lattice's coefficient tables, with the skinning weights fixed.
//
// For example e, vertex v and coefficient i = (basis function f, control
// point k, axis a) the skinned, FFD-corrected position is
//   x_ev(c) = x0_ev + sum_i c_i * col_i,ev,   col_i,ev = alpha_ef * b_vk * A_ev[:, a]
// where x0_ev is the plain LBS result, alpha_ef the activation of basis
// function f (of its driver's angle: the angle itself for a linear driver, a
// hat function of the table's keys for a table driver; runtime/rig.h),
// b_vk the lattice basis weight of control point k at the rest vertex and
// A_ev the linear part of the vertex's blended skin matrix. The result is
// linear in c, so the squared error is a quadratic in c:
// - SolveExact finds its minimum with one regularised sparse Cholesky solve
//   (default);
// - SolveGolden is the paper's method: golden-section search on one
//   coefficient at a time (coordinate descent on the same quadratic).
//
// Storage is O(E*V + V*s + E*G): per example and vertex the skin matrix's
// linear part and the LBS residual; per vertex the s control points whose
// basis is non-zero there (64 for a cubic B-spline lattice, all of them for a
// Bernstein one); and per example the lattice Gram matrix on its sparsity
// pattern (G non-zeros), kept while they fit `FfdBuildOptions::gram_cache_bytes`
// and otherwise recomputed when the normal equations are assembled.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <Eigen/SparseCore>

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

// Every term is dimensionless: scaled by the mean diagonal of the normal
// matrix (and, for the smoothness terms, divided by their own matrix's).
struct FfdRegularization {
  // lambda * |c|^2: keeps coefficients the examples cannot see at zero.
  double ridge = 1e-6;
  // lambda * sum over lattice edges and axes of (c_k - c_k')^2, per basis
  // function: smooth across neighbouring control points.
  double smoothness = 0;
  // lambda * sum over consecutive table keys of the squared second divided
  // difference, scaled by the driver's mean key spacing squared (uniform
  // keys: 1, -2, 1): smooth across keys. It couples a table's keys into one
  // solve; at 0 each key whose examples touch no other key solves alone.
  double key_smoothness = 0;
};

// Where a driver's corrective may move the mesh.
enum class DriverSupport {
  kGlobal,  // every control point of the lattice
  // The control points whose basis meets the vertices that the driver's
  // joint or its parent weights at `FfdSupport::min_weight` or more (the
  // flesh the joint bends): the corrective moves those vertices and, through
  // a B-spline's reach, at most two lattice spans around them; every other
  // vertex is exactly unmoved by it. With a Bernstein lattice (every control
  // point felt everywhere) this is no restriction.
  kJointRegion,
};

struct FfdSupport {
  DriverSupport kind = DriverSupport::kGlobal;
  // Also what bounds a region's lattice (region_ffd.h). 0.2 rather than the
  // faintest influence: on Cesium Man's sculpted walk it leaves 3.0 drivers
  // on a vertex instead of 3.9, so the runtime reads 24% fewer corrective
  // entries a frame, for a holdout RMSE of 0.000319 against 0.000296 at
  // 0.05 (and a faster fit); the limb sets' fits are the same at both
  // (README, "A whole character").
  double min_weight = 0.2;
};

// Whether a baked unorm16 weight reaches `min_weight`: weight >= min_weight *
// 65535, the threshold in unorm16 units rounded once, so a threshold typed as
// a short decimal means that decimal (0.2 takes 13107 = 0.2 * 65535 in,
// although the double 0.2 is a little above 13107 / 65535). O(1).
inline bool WeightReaches(uint16_t weight, double min_weight) { return double(weight) >= min_weight * 65535.0; }

// Whether a vertex lies in `joint`'s region: the joint or its parent
// (`parent`, -1 for none) weights it at `min_weight` or more. `slot_joint(k)`
// is the joint of the vertex's weight slot k, `weights` its K baked weights.
// The one rule for a region's lattice box (region_ffd.cpp) and its drivers'
// supports (FfdProblem::SetDrivers). O(K).
template <class SlotJoint>
bool InJointRegion(uint32_t joint, int32_t parent, uint32_t K, SlotJoint&& slot_joint, const uint16_t* weights,
                   double min_weight) {
  for (uint32_t k = 0; k < K; ++k) {
    const uint32_t j = slot_joint(k);
    if ((j == joint || int32_t(j) == parent) && WeightReaches(weights[k], min_weight)) return true;
  }
  return false;
}

struct FfdBuildOptions {
  // Per-example Gram matrices are kept while all of them fit in this many
  // bytes; beyond it each assembly recomputes them (O(V*s^2) per example).
  size_t gram_cache_bytes = size_t(512) << 20;
  // The Gram matrices by BLAS products per cell of vertices sharing a box;
  // false: vertex by vertex, the definition (also what runs when an
  // address-space limit leaves BLAS no room).
  bool gram_by_blas = true;
};

// An upper bound on what one FfdProblem::Build allocates for `lattice` on V
// vertices and E examples (`options` as Build gets them): the basis and its
// transpose (V x box), the control-point pattern, the per-example Gram
// matrices (as far as they are cached) and the skinning parts. Checked against a memory
// limit before building, since the support grows with V x box (a Bernstein
// lattice's box is all of it). Cost O(1).
size_t FfdBuildBytesBound(const runtime::Lattice& lattice, uint32_t V, uint32_t E, const FfdBuildOptions& options = {});

// Solutions of independent blocks of the normal equations, keyed by what
// determines them (the block's signature: its basis functions by driver and
// key, the examples that touch them, the regularisation scales; then the
// regularisation), so cross-validation folds neither assemble nor factorise
// the blocks a left-out example does not touch. Read concurrently once
// filled; written by one thread.
struct FfdSolutionCache {
  std::map<std::string, std::map<std::string, std::vector<double>>> blocks;
};

// The normal equations of the quadratic on some examples, assembled once and
// solved for any regularisation. They split into independent blocks (sets of
// basis functions no example or key smoothness couples, e.g. the keys of one
// table driver); each block's sparsity pattern, ordering and symbolic
// factorisation are computed once and reused by every Solve.
class FfdNormalEquations {
 public:
  FfdNormalEquations();
  ~FfdNormalEquations();
  FfdNormalEquations(FfdNormalEquations&&) noexcept;
  FfdNormalEquations& operator=(FfdNormalEquations&&) noexcept;

  size_t unknowns() const { return free_index_.size(); }
  // Whether Assemble stopped before building anything because its estimate
  // exceeded the byte limit; bytes() is then that estimate.
  bool over_limit() const { return over_limit_; }
  size_t blocks() const { return blocks_.size(); }
  // Whether the last Assemble refilled equations of the same structure.
  bool refilled() const { return refilled_; }
  // Stored non-zeros of the regularised normal matrix (lower triangle).
  size_t nonzeros() const;
  // The symbolic factorisation of every block (fill-reducing order, elimination
  // tree, column counts): after it, factor_nonzeros() and bytes() are known.
  Status Analyze();
  size_t factor_nonzeros() const;
  // Floating-point operations one Solve's factorisations take (CHOLMOD's
  // count; blocks left to the cache count none), after Analyze: what the
  // selection's work budget counts (EstimatedSeconds, ffd_selection.cpp).
  double factor_flops() const;
  // Memory the solve holds: the matrices and the factors (after Analyze).
  size_t bytes() const;
  // The scales the dimensionless regularisation is measured against.
  double data_scale() const { return data_scale_; }
  double smooth_scale() const { return smooth_scale_; }
  double key_scale() const { return key_scale_; }
  // Minimises the quadratic plus the regularisation; `coefficients` gets all
  // coefficients (fixed ones zero). Cost: one supernodal sparse numeric
  // factorisation per assembled block (blocks in parallel); blocks left to
  // the cache given to Assemble are copied from it. Solved blocks are added
  // to `store` when given.
  Status Solve(const FfdRegularization& regularization, std::vector<double>* coefficients,
               FfdSolutionCache* store = nullptr);
  // The reference: the same equations as one dense matrix, factorised by
  // dense Cholesky (the fitter's previous path), for benchmarks and tests.
  // O(n^2) memory, O(n^3) time. Needs every block assembled.
  Status SolveDense(const FfdRegularization& regularization, std::vector<double>* coefficients) const;

 private:
  friend class FfdProblem;
  friend class FfdAssembly;  // FfdProblem::Assemble's steps (ffd_fit.cpp)
  struct Factor;
  struct Block {
    std::vector<uint32_t> unknowns;  // indices into free_index_, ascending
    std::string signature;
    bool cached = false;  // solutions come from reuse_; nothing below is built
    // The regularised matrix's pattern (lower triangle; data, identity,
    // smoothness and key smoothness together) and each term on it, so a
    // solve fills `matrix` in place for any weights: the data term's values
    // on the whole pattern, the diagonal's positions (the ridge), and the
    // smoothness terms' (position, value) pairs (MergeTerms).
    Eigen::SparseMatrix<double> matrix;
    std::vector<double> data;
    std::vector<int> diagonal;
    std::vector<std::pair<int, double>> smooth, key;
    Eigen::VectorXd rhs;
    std::unique_ptr<Factor> factor;
    // The matrix's, right-hand side's and solve's order: index x is unknown
    // unknowns[order[x]] (the band order, Assemble).
    std::vector<uint32_t> order;
    // Per entry of the block's data term as the assembly produces it
    // (column by column, in the unknowns' order), its position in `data`:
    // where a refill of the same structure writes the new values.
    std::vector<int> data_target;
  };
  static void PermuteToOrder(Block* block);
  static void MergeTerms(const Eigen::SparseMatrix<double>& data, const Eigen::SparseMatrix<double>& smooth,
                         const Eigen::SparseMatrix<double>& key, Block* block);
  // The absolute weights of the regularisation terms.
  struct Weights {
    double ridge = 0, smooth = 0, key = 0;
  };
  Weights WeightsOf(const FfdRegularization& regularization) const;
  // Frees the blocks' numeric factors, keeping their symbolic ones.
  void ReleaseFactorValues();
  std::vector<Block> blocks_;
  std::vector<uint32_t> free_index_;
  size_t coefficient_count_ = 0;
  bool couple_keys_ = false;
  double data_scale_ = 0, smooth_scale_ = 0, key_scale_ = 0;  // mean diagonals
  const FfdSolutionCache* reuse_ = nullptr;
  bool over_limit_ = false;
  size_t estimated_bytes_ = 0;
  // A fingerprint of what determines the blocks' patterns (Assemble): an
  // assembly into equations of the same structure refills their values and
  // keeps their orders and symbolic factors.
  uint64_t structure_ = 0;
  bool refilled_ = false;
};

// Scales to measure the regularisation against, when several assemblies
// (cross-validation folds) must regularise alike: the full problem's.
struct FfdScales {
  double data = 0, smooth = 0, key = 0;
};

struct FfdLatticeSupport;  // ffd_fit.cpp: the basis and pattern of a lattice on a rest mesh

class FfdProblem {
 public:
  // The geometry of the fit, independent of drivers and model: the basis at
  // every rest vertex, every vertex's blended skin matrix in every example
  // (from the runtime's FK and `rig`'s baked weights: what ships), and the
  // per-example Gram matrices of the basis. Cost O(E*V*(K + s^2)). Copies of
  // the problem share the geometry (immutable), so a copy with other drivers
  // is cheap.
  static Status Build(const BakedRig& rig, const runtime::Lattice& lattice,
                      const std::vector<formats::Example>& examples, FfdProblem* out,
                      const FfdBuildOptions& options = {});

  // The same on `same_lattice`'s lattice and rest mesh, its basis and
  // pattern copied rather than computed: for another weighting of one rest
  // mesh (a refinement round), where only the skinning parts change. Cost
  // O(E*V*(K + s^2)) with no pattern construction.
  static Status Build(const BakedRig& rig, const FfdProblem& same_lattice,
                      const std::vector<formats::Example>& examples, FfdProblem* out,
                      const FfdBuildOptions& options = {});

  // Build, then SetDrivers.
  static Status Build(const BakedRig& rig, const runtime::Lattice& lattice,
                      std::span<const runtime::Driver> drivers, std::span<const float> keys,
                      const std::vector<formats::Example>& examples, uint32_t axes_mask, FfdProblem* out,
                      const FfdSupport& support = {});

  // The drivers (their activations at every example, from the values the
  // runtime reads: runtime::DriverValueFromEuler) and which coefficients are
  // fitted: enabled axes (bit 0 = x, 1 = y, 2 = z) of control points some
  // vertex feels and the driver's support allows; a table driver's basis at a
  // key of 0 (the rest angle) stays zero, so there is no correction at rest.
  // `keys` are Rig::driver_keys. Cost O(E*D + D*V*s).
  Status SetDrivers(std::span<const runtime::Driver> drivers, std::span<const float> keys, uint32_t axes_mask,
                    const FfdSupport& support = {});
  // Per driver, whether each control point may move (SetDrivers' support).
  bool ControlPointFree(uint32_t driver, uint32_t control_point) const {
    return masks_[driver].empty() || masks_[driver][control_point] != 0;
  }

  uint32_t example_count() const;
  uint32_t control_point_count() const;
  // Bytes held by the geometry (shared by copies).
  size_t geometry_bytes() const;
  // All coefficients in the runtime's layout: 3 per control point per basis
  // function, drivers in order.
  size_t coefficient_count() const { return free_.size(); }
  const std::vector<uint32_t>& free_coefficients() const { return free_index_; }

  // sum over the examples in `use` (empty: all) of sum_v |x_ev(c) - x*_ev|^2.
  // Cost O(E*V*s*active basis functions).
  // With `inside_only`, only the vertices inside the lattice count (the
  // others' error is a constant the coefficients cannot change).
  double Objective(std::span<const double> coefficients, std::span<const uint8_t> use = {},
                   bool inside_only = false) const;
  // Vertices inside the lattice.
  uint32_t inside_count() const;
  // The bind-space displacement of every vertex (3V) that would make example
  // e exact: -A_ev^-1 r0_ev (least squares where A_ev is singular). Cost O(V).
  void ExactDisplacements(uint32_t e, std::vector<double>* out) const;
  // Example e's squared error against a bind-space target displacement
  // (3V) instead of its mesh: sum_v |A_ev (d_ev(c) - target_v)|^2. Against
  // ExactDisplacements(e) it is Objective(c) over e alone. Cost as Objective
  // for one example.
  double ObjectiveAgainst(uint32_t e, std::span<const double> coefficients, std::span<const double> target,
                          bool inside_only = false) const;

  // The normal equations on the examples in `use` (empty: all), with key
  // smoothness terms when `couple_keys`; regularisation scaled by `scales`
  // when given, else by this assembly's own. Blocks whose signature `reuse`
  // holds are not built (needs `scales`; `reuse` must outlive `out`). Two
  // basis functions couple only where some used example activates both and
  // some vertex feels control points of both. Memory O(nonzeros): when the
  // estimate (matrices and the moments they are summed from, before the
  // factor) exceeds `byte_limit`, nothing is built and out->over_limit() is
  // set. Cost O(E * co-active pairs * their shared pattern) plus O(nonzeros).
  // When `out` holds an assembly of the same structure (the same lattice
  // support, free coefficients, co-active basis functions and examples, no
  // reuse), as in a refinement round where only the weights changed, its
  // blocks keep their patterns, orders and symbolic factors and only the
  // values are written.
  Status Assemble(std::span<const uint8_t> use, bool couple_keys, FfdNormalEquations* out,
                  const FfdScales* scales = nullptr, const FfdSolutionCache* reuse = nullptr,
                  size_t byte_limit = SIZE_MAX) const;

  // Assemble, then Solve: the minimum of Objective(c, use) + regularisation.
  // `normal`, when given, holds the equations (and can be refilled by the
  // next call on a problem of the same structure, see Assemble).
  Status SolveExact(const FfdRegularization& regularization, std::vector<double>* coefficients,
                    std::span<const uint8_t> use = {}, FfdNormalEquations* normal = nullptr) const;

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
  // The same offsets as the skinned mesh sees them: A_ev * offset, per
  // example, vertex and model-space axis (out[e * 3V + 3v + r]).
  void SkinnedOffsets(std::span<const double> coefficients, std::vector<double>* out) const;

 private:
  friend class FfdAssembly;  // Assemble's steps (ffd_fit.cpp)
  struct Geometry;
  // col_i,ev = alpha_ef * b_vk * A_ev[:, a], applied as a scaled update.
  template <typename F>
  void ForEachColumnEntry(uint32_t i, F&& f) const;
  // The displacement sum_f alpha_ef sum_k b_vk c_fk of every vertex in example e.
  void Displacements(uint32_t e, std::span<const double> c, double* out) const;
  void SmoothnessTriplets(const std::vector<int64_t>& slot, std::vector<Eigen::Triplet<double>>* lattice,
                          std::vector<Eigen::Triplet<double>>* keys) const;

  static Status BuildOnSupport(const BakedRig& rig, std::shared_ptr<FfdLatticeSupport> support,
                               const std::vector<formats::Example>& examples, FfdProblem* out,
                               const FfdBuildOptions& options);
  std::shared_ptr<const Geometry> g_;
  // Set by SetDrivers.
  uint32_t F_ = 0;  // basis functions, all drivers
  std::vector<runtime::Driver> drivers_;
  std::vector<float> keys_;
  std::vector<double> activations_;  // E*F: alpha_ef
  std::vector<uint32_t> driver_of_;  // F: the driver of each basis function
  std::vector<std::vector<uint8_t>> masks_;  // per driver: P flags, or empty (every control point)
  std::vector<bool> free_;           // per coefficient
  std::vector<uint32_t> free_index_;
  double bracket_ = 1;
};

}  // namespace skinffd::fitter
