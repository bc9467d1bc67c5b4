// SPDX-License-Identifier: MIT
// WeightSolver: see weight_solver.h for the problem and the method.
//
// Notation follows the header: for one vertex, A is the 3E x J matrix whose
// column j stacks q_evj over the examples e, b stacks the targets x*_ev, and
// the solver minimises  f(w) = w^T H w - 2 g^T w  over the simplex
// {w >= 0, 1^T w = 1}, with H = A^T A + prior and g = A^T b + prior.
#include "fitter/weight_solver.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <span>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include <Eigen/Cholesky>

namespace skinffd::fitter {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

// Weights below this are not influences: they move a vertex by less than a
// float ulp of the joint's displacement (the runtime skins in float), and the
// default prior alone spreads ~1e-9 weights over many joints, which would
// otherwise count against K. They are dropped and the rest re-solved.
constexpr double kTinyWeight = 1e-7;

// KKT tolerance on the bound multipliers, relative to the scale of H and g.
// Rounding in H w - g is about J * 1e-16 of that scale; the default prior
// (1e-9 of it) must stay well above the tolerance to pick ties.
constexpr double kRelativeKktTolerance = 1e-12;

// Ridge retries (x100 each, from the KKT tolerance) when a free-set system is
// numerically singular: 6 reach the scale of H itself, 8 is a hard stop.
constexpr int kMaxRidgeAttempts = 8;

// C(n, k), or cap + 1 as soon as it exceeds cap (no overflow: every partial
// product C(n - k + i, i) * (n - k + i + 1) <= (cap + 1) * n fits in 64 bits).
uint64_t BinomialCapped(int n, int k, uint64_t cap) {
  if (k < 0 || k > n) return 0;
  uint64_t c = 1;
  for (int i = 1; i <= k; ++i) {
    c = c * static_cast<uint64_t>(n - k + i) / static_cast<uint64_t>(i);
    if (c > cap) return cap + 1;
  }
  return c;
}

// The simplex QP of one vertex, with its workspace. One instance per thread:
// every buffer is sized for `capacity` joints up front, so solving a vertex
// does not touch the heap.
class SimplexQp {
 public:
  explicit SimplexQp(int capacity)
      : reduced_(std::max(capacity - 1, 1), std::max(capacity - 1, 1)),
        reduced_rhs_(std::max(capacity - 1, 1)),
        x_eq_(capacity),
        trial_(capacity),
        in_free_(capacity, 0) {
    for (auto* list : {&all_, &free_, &pruned_, &support_, &subset_, &combination_}) {
      list->reserve(capacity);
    }
  }

  // Minimises f over the simplex with at most `max_influences` non-zero
  // weights (the full method of the header). `w` must have H.rows() entries.
  CardinalityOutcome Solve(const MatrixXd& H, const VectorXd& g,
                           int max_influences, uint32_t max_subsets,
                           VectorXd& w) {
    const int n = static_cast<int>(H.rows());
    const int K = std::clamp(max_influences, 1, n);
    SetTolerance(H, g);

    // 1. No cardinality limit.
    all_.clear();
    for (int j = 0; j < n; ++j) all_.push_back(j);
    SolveWithoutTinyWeights(H, g, all_, w);
    support_.clear();
    for (int j = 0; j < n; ++j) {
      if (w[j] > 0) support_.push_back(j);
    }
    const int support_size = static_cast<int>(support_.size());
    if (support_size <= K) return CardinalityOutcome::kInactive;

    // 2. Cardinality limit: the best K-subset of all candidates where there
    // are few enough subsets (exact), else of the support, else keep-largest.
    CardinalityOutcome outcome;
    if (K == 1) {
      // A single influence is a vertex of the simplex: the best one over all
      // joints (not only the support) is exact and costs O(J).
      w.setZero();
      w[BestVertex(H, g, all_)] = 1;
      outcome = CardinalityOutcome::kSubsetSearch;
    } else if (BinomialCapped(n, K, max_subsets) <= max_subsets) {
      SearchSubsets(H, g, all_, K, w);
      outcome = CardinalityOutcome::kSubsetSearch;
    } else if (BinomialCapped(support_size, K, max_subsets) <= max_subsets) {
      SearchSubsets(H, g, support_, K, w);
      outcome = CardinalityOutcome::kSupportSearch;
    } else {
      KeepLargest(H, g, K, w);
      outcome = CardinalityOutcome::kKeepLargest;
    }
    return outcome;
  }

 private:
  void SetTolerance(const MatrixXd& H, const VectorXd& g) {
    const double scale = std::max(H.diagonal().cwiseAbs().maxCoeff(),
                                  g.cwiseAbs().maxCoeff());
    kkt_tolerance_ = kRelativeKktTolerance * scale;
  }

  // The joint among `candidates` whose rigid weight (a simplex vertex) has the
  // lowest f(e_j) = H_jj - 2 g_j; ties go to the lowest index.
  static int BestVertex(const MatrixXd& H, const VectorXd& g,
                        std::span<const int> candidates) {
    int best = candidates[0];
    double best_value = H(best, best) - 2 * g[best];
    for (int j : candidates.subspan(1)) {
      const double value = H(j, j) - 2 * g[j];
      if (value < best_value) {
        best = j;
        best_value = value;
      }
    }
    return best;
  }

  // Best K-subset of `pool`, each subset solved exactly (its optimum may use
  // fewer than K joints). Subsets in lexicographic order, strict improvement
  // only, so ties resolve the same way on every run.
  void SearchSubsets(const MatrixXd& H, const VectorXd& g, std::span<const int> pool, int K,
                     VectorXd& w) {
    const int s = static_cast<int>(pool.size());
    combination_.clear();
    for (int i = 0; i < K; ++i) combination_.push_back(i);
    double best_objective = std::numeric_limits<double>::infinity();
    while (true) {
      subset_.clear();
      for (int i : combination_) subset_.push_back(pool[i]);
      const double objective = SolveWithoutTinyWeights(H, g, subset_, trial_);
      if (objective < best_objective) {
        best_objective = objective;
        w = trial_;
      }
      // Next combination: bump the rightmost index that can still move.
      int i = K - 1;
      while (i >= 0 && combination_[i] == s - K + i) --i;
      if (i < 0) break;
      ++combination_[i];
      for (int k = i + 1; k < K; ++k) combination_[k] = combination_[k - 1] + 1;
    }
  }

  // Too many subsets to search: keep the K largest weights of the
  // cardinality-free optimum (ties to the lower joint) and re-solve on them.
  void KeepLargest(const MatrixXd& H, const VectorXd& g, int K, VectorXd& w) {
    subset_.assign(support_.begin(), support_.end());
    std::partial_sort(subset_.begin(), subset_.begin() + K, subset_.end(),
                      [&w](int a, int b) {
                        return w[a] != w[b] ? w[a] > w[b] : a < b;
                      });
    subset_.resize(K);
    std::sort(subset_.begin(), subset_.end());
    SolveWithoutTinyWeights(H, g, subset_, w);
  }

  // The optimum on `candidates`, re-solved without the joints it gives less
  // than kTinyWeight (an exact optimum on the smaller support, not just a
  // rescaling). Returns f(x).
  double SolveWithoutTinyWeights(const MatrixXd& H, const VectorXd& g,
                                 std::span<const int> candidates, VectorXd& x) {
    double objective = SolveOnCandidates(H, g, candidates, x);
    pruned_.clear();
    bool has_tiny = false;
    for (int j : candidates) {
      if (x[j] >= kTinyWeight) pruned_.push_back(j);
      if (x[j] > 0 && x[j] < kTinyWeight) has_tiny = true;
    }
    if (!has_tiny) return objective;
    objective = SolveOnCandidates(H, g, pruned_, x);
    // Rarely the re-solve leaves new tiny weights; those are simply zeroed.
    double sum = 0;
    for (int j : pruned_) {
      if (x[j] < kTinyWeight) x[j] = 0;
      sum += x[j];
    }
    x /= sum;
    return Objective(H, g, x, pruned_);
  }

  // f(x) = x^T H x - 2 g^T x, with x zero outside `support`.
  static double Objective(const MatrixXd& H, const VectorXd& g,
                          const VectorXd& x, std::span<const int> support) {
    double f = 0;
    for (int i : support) {
      double hx = 0;
      for (int k : support) hx += H(i, k) * x[k];
      f += x[i] * (hx - 2 * g[i]);
    }
    return f;
  }

  // Primal active-set method for  min f(x)  s.t. x >= 0, 1^T x = 1 and
  // x_j = 0 outside `candidates`. Returns f(x). The iterate stays feasible;
  // free_ holds the joints not held at their bound x_j = 0.
  double SolveOnCandidates(const MatrixXd& H, const VectorXd& g,
                           std::span<const int> candidates, VectorXd& x) {
    x.setZero();
    const int start = BestVertex(H, g, candidates);
    x[start] = 1;
    free_.clear();
    free_.push_back(start);
    in_free_[start] = 1;

    // Each iteration either adds a joint (strictly decreasing f) or drops
    // one; without degeneracy this ends long before the cap, which only
    // guards against rounding-level cycling.
    const int max_iterations = 4 * static_cast<int>(candidates.size()) + 16;
    int just_added = -1;
    for (int iteration = 0; iteration < max_iterations; ++iteration) {
      SolveEqualityConstrained(H, g);

      // Ratio test: the largest step toward the free-set optimum that keeps
      // x >= 0. Any negative x_eq gives a step below 1.
      double step = 1;
      int blocking = -1;
      for (int p = 0; p < static_cast<int>(free_.size()); ++p) {
        const int i = free_[p];
        if (x_eq_[i] < 0) {
          const double step_i = x[i] / (x[i] - x_eq_[i]);
          if (step_i < step) {
            step = step_i;
            blocking = p;
          }
        }
      }
      if (blocking >= 0) {
        const int dropped = free_[blocking];
        // The multiplier said "enter" but the free-set optimum says "leave":
        // the two disagree only at rounding level, and x is optimal to it.
        if (step <= 0 && dropped == just_added) break;
        for (int i : free_) x[i] = std::max(x[i] + step * (x_eq_[i] - x[i]), 0.0);
        x[dropped] = 0;
        in_free_[dropped] = 0;
        free_.erase(free_.begin() + blocking);
        just_added = -1;
        continue;
      }
      for (int i : free_) x[i] = x_eq_[i];

      // Feasible free-set optimum: check the multipliers of the bounds.
      // Half the gradient is r = H x - g; on the free set it equals -mu (the
      // multiplier of the sum), and a bound x_j = 0 is correctly held iff
      // nu_j = r_j + mu >= 0. mu is averaged over the free set (equal there
      // up to rounding).
      double mean_free_residual = 0;
      for (int i : free_) mean_free_residual += HalfGradient(H, g, x, i);
      mean_free_residual /= static_cast<double>(free_.size());
      int entering = -1;
      double most_negative = -kkt_tolerance_;
      for (int j : candidates) {
        if (in_free_[j]) continue;
        const double nu = HalfGradient(H, g, x, j) - mean_free_residual;
        if (nu < most_negative) {
          most_negative = nu;
          entering = j;
        }
      }
      if (entering < 0) break;  // KKT holds
      free_.push_back(entering);
      in_free_[entering] = 1;
      just_added = entering;
    }

    for (int i : free_) in_free_[i] = 0;
    return Objective(H, g, x, free_);
  }

  // (H x - g)_j, with x non-zero only on the free set.
  double HalfGradient(const MatrixXd& H, const VectorXd& g, const VectorXd& x,
                      int j) const {
    double r = -g[j];
    for (int i : free_) r += H(j, i) * x[i];
    return r;
  }

  // Minimises f on the free set F subject only to 1^T x_F = 1, into x_eq_.
  // The sum constraint is eliminated with the pivot r = F[0],
  // x_r = 1 - sum_{i != r} x_i, which leaves the SPD system
  //   (H_ik - H_ir - H_rk + H_rr) y_k = (g_i - g_r) - (H_ir - H_rr)
  // over i, k in F \ {r}: the curvature along simplex edges from r. Unlike
  // H^{-1} 1 / (1^T H^{-1} 1), it stays well scaled when joints move almost
  // identically (H nearly singular but still SPD on the simplex's plane).
  void SolveEqualityConstrained(const MatrixXd& H, const VectorXd& g) {
    const int m = static_cast<int>(free_.size()) - 1;
    const int r = free_[0];
    if (m == 0) {
      x_eq_[r] = 1;
      return;
    }
    auto rhs = reduced_rhs_.head(m);
    double ridge = 0;
    for (int attempt = 0;; ++attempt) {
      for (int a = 0; a < m; ++a) {
        const int i = free_[a + 1];
        rhs[a] = (g[i] - g[r]) - (H(i, r) - H(r, r));
        for (int b = 0; b <= a; ++b) {
          const int k = free_[b + 1];
          reduced_(a, b) = H(i, k) - H(i, r) - H(r, k) + H(r, r);
        }
        reduced_(a, a) += ridge;
      }
      // In-place Cholesky on the workspace block: no allocation.
      Eigen::Ref<MatrixXd> block = reduced_.topLeftCorner(m, m);
      Eigen::LLT<Eigen::Ref<MatrixXd>, Eigen::Lower> cholesky(block);
      if (cholesky.info() == Eigen::Success) {
        cholesky.solveInPlace(rhs);
        break;
      }
      // Only reached with prior_weight = 0 and joints that move identically:
      // a growing ridge picks one of the equally good answers. Non-finite
      // input never factors; give up and stay at the pivot's vertex.
      if (attempt == kMaxRidgeAttempts) {
        rhs.setZero();
        break;
      }
      ridge = ridge == 0 ? std::max(kkt_tolerance_, 1e-300) : ridge * 100;
    }
    double rest = 0;
    for (int a = 0; a < m; ++a) {
      x_eq_[free_[a + 1]] = rhs[a];
      rest += rhs[a];
    }
    x_eq_[r] = 1 - rest;
  }

  double kkt_tolerance_ = 0;
  MatrixXd reduced_;
  VectorXd reduced_rhs_;
  VectorXd x_eq_;   // free-set optimum (valid on free_)
  VectorXd trial_;  // subset search candidate
  std::vector<char> in_free_;
  std::vector<int> all_, free_, pruned_, support_, subset_, combination_;
};

// ---------------------------------------------------------------------------
// Validation.

template <typename T>
Status CheckSize(const char* name, std::span<const T> values, size_t expected,
                 const char* expected_text) {
  if (values.size() == expected) return Status::Ok();
  return Status::Error("WeightProblem: " + std::string(name) + " has " +
                       std::to_string(values.size()) + " entries, expected " +
                       expected_text + " = " + std::to_string(expected));
}

Status CheckFinite(const char* name, std::span<const double> values) {
  for (size_t i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i])) {
      return Status::Error("WeightProblem: " + std::string(name) + "[" +
                           std::to_string(i) + "] is not finite");
    }
  }
  return Status::Ok();
}

Status Validate(const WeightProblem& p, const WeightSolverOptions& options) {
  const size_t V = p.vertex_count, J = p.joint_count, E = p.example_count;
  if (J == 0) return Status::Error("WeightProblem: joint_count is 0");
  if (E == 0) return Status::Error("WeightProblem: example_count is 0");
  if (options.max_influences < 1 || options.max_influences > 8) {
    return Status::Error("WeightSolverOptions: max_influences must be in 1..8, got " +
                         std::to_string(options.max_influences));
  }
  if (options.max_influences > J) {
    return Status::Error("WeightSolverOptions: max_influences (" +
                         std::to_string(options.max_influences) +
                         ") exceeds joint_count (" + std::to_string(J) + ")");
  }
  if (!std::isfinite(options.prior_weight) || options.prior_weight < 0) {
    return Status::Error("WeightSolverOptions: prior_weight must be finite and >= 0");
  }

  if (!std::isfinite(options.smooth_weight) || options.smooth_weight < 0) {
    return Status::Error("WeightSolverOptions: smooth_weight must be finite and >= 0");
  }
  if (options.smooth_weight > 0) {
    SKINFFD_RETURN_IF_ERROR(
        CheckSize("neighbour_offsets", p.neighbour_offsets, V + 1, "V+1 (smoothing)"));
    for (size_t v = 0; v < V; ++v) {
      if (p.neighbour_offsets[v] > p.neighbour_offsets[v + 1] ||
          p.neighbour_offsets[v + 1] > p.neighbours.size()) {
        return Status::Error("WeightProblem: neighbour_offsets are not a valid CSR index");
      }
    }
    for (uint32_t u : p.neighbours) {
      if (u >= V) return Status::Error("WeightProblem: a neighbour index is not a vertex");
    }
  }
  SKINFFD_RETURN_IF_ERROR(CheckSize("skin_matrices", p.skin_matrices, E * J, "E*J"));
  SKINFFD_RETURN_IF_ERROR(CheckSize("rest_positions", p.rest_positions, 3 * V, "3V"));
  SKINFFD_RETURN_IF_ERROR(CheckSize("targets", p.targets, E * 3 * V, "E*3V"));
  if (!p.rest_offsets.empty()) {
    SKINFFD_RETURN_IF_ERROR(
        CheckSize("rest_offsets", p.rest_offsets, E * 3 * V, "E*3V (or empty)"));
  }
  // Both prior arrays empty: rigid prior. Otherwise both V*K0.
  const bool has_prior = !p.prior_joints.empty() || !p.prior_weights.empty();
  if (has_prior) {
    if (p.prior_influences == 0) {
      return Status::Error("WeightProblem: prior arrays given but prior_influences is 0");
    }
    const size_t slots = V * p.prior_influences;
    SKINFFD_RETURN_IF_ERROR(CheckSize("prior_joints", p.prior_joints, slots, "V*K0"));
    SKINFFD_RETURN_IF_ERROR(CheckSize("prior_weights", p.prior_weights, slots, "V*K0"));
    for (size_t i = 0; i < slots; ++i) {
      if (p.prior_joints[i] >= J) {
        return Status::Error("WeightProblem: prior_joints[" + std::to_string(i) +
                             "] = " + std::to_string(p.prior_joints[i]) +
                             " is not a joint (joint_count " + std::to_string(J) + ")");
      }
    }
    SKINFFD_RETURN_IF_ERROR(CheckFinite("prior_weights", p.prior_weights));
  }

  for (size_t i = 0; i < p.skin_matrices.size(); ++i) {
    for (double m : p.skin_matrices[i]) {
      if (!std::isfinite(m)) {
        return Status::Error("WeightProblem: skin_matrices[" + std::to_string(i) +
                             "] is not finite");
      }
    }
  }
  SKINFFD_RETURN_IF_ERROR(CheckFinite("rest_positions", p.rest_positions));
  SKINFFD_RETURN_IF_ERROR(CheckFinite("rest_offsets", p.rest_offsets));
  SKINFFD_RETURN_IF_ERROR(CheckFinite("targets", p.targets));
  return Status::Ok();
}

// ---------------------------------------------------------------------------
// Per-vertex problem.

// Per-thread buffers for one vertex. The candidate-space matrices are kept
// per size, so after warm-up solving a vertex does not touch the heap.
struct VertexWorkspace {
  VertexWorkspace(int examples, int joints)
      : A(3 * examples, joints),
        b(3 * examples),
        residual(3 * examples),
        fit(3 * examples),
        centre(3 * examples),
        rigid_error(joints),
        w0(joints),
        smooth_target(joints),
        w(joints),
        H_by_size(joints + 1),
        g_by_size(joints + 1),
        w_by_size(joints + 1),
        qp(joints) {
    order.reserve(joints);
    candidates.reserve(joints);
    is_candidate.assign(joints, 0);
  }

  MatrixXd A;  // column j: q_evj stacked over e
  VectorXd b;  // x*_ev stacked over e
  VectorXd residual, fit;
  VectorXd centre;         // mean of A's columns, taken out of A and b
  VectorXd rigid_error;    // |A_j - b|^2
  VectorXd w0;             // prior weights (dense)
  VectorXd smooth_target;  // neighbours' mean weights (dense), when smoothing
  VectorXd w;              // solution (dense)
  std::vector<MatrixXd> H_by_size;
  std::vector<VectorXd> g_by_size, w_by_size;
  std::vector<int> order, candidates;
  std::vector<char> is_candidate;
  SimplexQp qp;
};

// Fills A and b of vertex v.
void BuildLeastSquares(const WeightProblem& p, size_t v, VertexWorkspace& ws) {
  const size_t J = p.joint_count, E = p.example_count, V = p.vertex_count;
  const double* rest = &p.rest_positions[3 * v];
  for (size_t e = 0; e < E; ++e) {
    double y[3] = {rest[0], rest[1], rest[2]};  // p_v + d_ev
    if (!p.rest_offsets.empty()) {
      const double* d = &p.rest_offsets[e * 3 * V + 3 * v];
      for (int c = 0; c < 3; ++c) y[c] += d[c];
    }
    for (size_t j = 0; j < J; ++j) {
      const Affine3d& M = p.skin_matrices[e * J + j];
      for (int c = 0; c < 3; ++c) {
        ws.A(3 * e + c, j) =
            M[4 * c] * y[0] + M[4 * c + 1] * y[1] + M[4 * c + 2] * y[2] + M[4 * c + 3];
      }
    }
    const double* target = &p.targets[e * 3 * V + 3 * v];
    for (int c = 0; c < 3; ++c) ws.b(3 * e + c) = target[c];
  }
  for (Eigen::Index j = 0; j < ws.A.cols(); ++j) ws.rigid_error[j] = (ws.A.col(j) - ws.b).squaredNorm();
  // Centre A and b on the joints' mean position. Since sum_j w_j = 1, A w - b
  // is unchanged on the simplex, but H = A^T A no longer carries |x|^2: a
  // character 1e4 units from the origin would otherwise lose ~8 of double's
  // 16 digits of curvature to cancellation.
  ws.centre = ws.A.rowwise().mean();
  ws.A.colwise() -= ws.centre;
  ws.b -= ws.centre;
}

// The mesh's scale: E times the rest mesh's mean squared distance from its
// centroid. It has the units of |A w - b|^2, so prior_weight is
// dimensionless, and it does not change when the character is moved or
// turned. Each vertex uses the larger of it and its own spread (SolveVertex).
double PriorScale(const WeightProblem& p) {
  const size_t V = p.vertex_count;
  if (V == 0) return 0;
  double centroid[3] = {0, 0, 0};
  for (size_t v = 0; v < V; ++v)
    for (int c = 0; c < 3; ++c) centroid[c] += p.rest_positions[3 * v + c];
  for (double& c : centroid) c /= static_cast<double>(V);
  double spread = 0;
  for (size_t v = 0; v < V; ++v)
    for (int c = 0; c < 3; ++c) spread += (p.rest_positions[3 * v + c] - centroid[c]) * (p.rest_positions[3 * v + c] - centroid[c]);
  return static_cast<double>(p.example_count) * spread / static_cast<double>(V);
}

// The prior weights w0_v: the given ones, or the joint that alone fits best.
void BuildPrior(const WeightProblem& p, size_t v, VertexWorkspace& ws) {
  ws.w0.setZero();
  if (!p.prior_joints.empty()) {
    const size_t K0 = p.prior_influences;
    for (size_t s = 0; s < K0; ++s) {
      ws.w0[p.prior_joints[v * K0 + s]] += p.prior_weights[v * K0 + s];
    }
    return;
  }
  Eigen::Index best = 0;
  ws.rigid_error.minCoeff(&best);  // first minimum: ties to the lower joint
  ws.w0[best] = 1;
}

// The candidates: the `count` joints with the smallest rigid error (ties to
// the lower joint), plus every joint the prior or the smoothing target uses;
// sorted by joint index so that the solve does not depend on the ranking's
// order.
void ChooseCandidates(int count, bool smoothing, VertexWorkspace& ws) {
  const int J = static_cast<int>(ws.A.cols());
  ws.order.resize(J);
  for (int j = 0; j < J; ++j) ws.order[j] = j;
  std::partial_sort(ws.order.begin(), ws.order.begin() + count, ws.order.end(), [&](int a, int b) {
    return ws.rigid_error[a] != ws.rigid_error[b] ? ws.rigid_error[a] < ws.rigid_error[b] : a < b;
  });
  ws.candidates.clear();
  for (int j = 0; j < J; ++j) {
    const bool chosen = ws.w0[j] > 0 || (smoothing && ws.smooth_target[j] > 0);
    ws.is_candidate[j] = chosen;
  }
  for (int i = 0; i < count; ++i) ws.is_candidate[ws.order[i]] = 1;
  for (int j = 0; j < J; ++j)
    if (ws.is_candidate[j]) ws.candidates.push_back(j);
}

// Solves vertex v on its candidates, growing them until no other joint's KKT
// multiplier asks to enter. The quadratic is
//   |A w - b|^2 + s (lp |w - w0|^2 + ls |w - m|^2)
// with lp, ls the prior and smoothing weights and m the smoothing target.
// Returns the cardinality outcome; ws.w holds the dense solution.
CardinalityOutcome SolveVertex(const WeightSolverOptions& options, int K, double smooth_weight,
                               double prior_scale, uint32_t* candidates_added, VertexWorkspace& ws) {
  const int J = static_cast<int>(ws.A.cols());
  // The larger of the mesh's scale and the vertex's own spread trace(H) / J
  // (of the centred A): the prior then stays at least prior_weight of the
  // curvature, above the KKT tolerance (kRelativeKktTolerance), on a small
  // mesh whose joints move it very differently too.
  double spread = 0;
  for (int j = 0; j < J; ++j) spread += ws.A.col(j).squaredNorm();
  spread /= J;
  double s = std::max(prior_scale, spread);
  if (!(s > 0)) s = 1;
  const double ridge = s * (options.prior_weight + smooth_weight);
  auto g_full = [&](int j) {
    return ws.A.col(j).dot(ws.b) + s * (options.prior_weight * ws.w0[j] + smooth_weight * ws.smooth_target[j]);
  };

  // Grow the candidates on the cardinality-free optimum, then meet the limit
  // on the final candidates.
  for (;;) {
    const int n = static_cast<int>(ws.candidates.size());
    MatrixXd& H = ws.H_by_size[n];
    VectorXd& g = ws.g_by_size[n];
    VectorXd& x = ws.w_by_size[n];
    if (H.rows() != n) {
      H.resize(n, n);
      g.resize(n);
      x.resize(n);
    }
    // Symmetric half by explicit dot products: no Eigen GEMM, whose code
    // path may depend on the thread count under OpenMP.
    for (int a = 0; a < n; ++a) {
      const int ja = ws.candidates[a];
      for (int c = 0; c <= a; ++c) {
        const double h = ws.A.col(ja).dot(ws.A.col(ws.candidates[c]));
        H(a, c) = h;
        H(c, a) = h;
      }
      H(a, a) += ridge;
      g[a] = g_full(ja);
    }
    ws.qp.Solve(H, g, n, options.max_subsets, x);
    ws.w.setZero();
    int support = 0;
    for (int a = 0; a < n; ++a) {
      ws.w[ws.candidates[a]] = x[a];
      support += x[a] > 0;
    }
    auto limited = [&]() {
      if (support <= K) return CardinalityOutcome::kInactive;
      const CardinalityOutcome outcome = ws.qp.Solve(H, g, K, options.max_subsets, x);
      ws.w.setZero();
      for (int a = 0; a < n; ++a) ws.w[ws.candidates[a]] = x[a];
      return outcome;
    };
    if (n == J) return limited();

    // KKT against the joints left out: half the gradient r_j = (H w - g)_j;
    // a bound w_j = 0 holds iff r_j - mu >= 0, mu = mean r_i on the support.
    ws.fit.noalias() = ws.A * ws.w;
    double mu = 0, scale = 0;
    for (int j = 0; j < J; ++j) {
      scale = std::max(scale, ws.A.col(j).squaredNorm() + ridge);
      if (ws.w[j] > 0) mu += ws.A.col(j).dot(ws.fit) + ridge * ws.w[j] - g_full(j);
    }
    mu /= support;
    // Every joint whose multiplier asks to enter joins at once (one re-solve
    // per round rather than per joint).
    bool grown = false;
    for (int j = 0; j < J; ++j) {
      if (ws.is_candidate[j]) continue;
      const double nu = ws.A.col(j).dot(ws.fit) - g_full(j) - mu;
      if (nu < -1e-10 * scale) {
        ws.is_candidate[j] = 1;
        ws.candidates.insert(std::upper_bound(ws.candidates.begin(), ws.candidates.end(), j), j);
        ++*candidates_added;
        grown = true;
      }
    }
    if (!grown) return limited();
  }
}

// Below kAllCandidatesUpTo joints the full QP over every joint costs less
// than ranking plus KKT growth (measured on cesium_man, 19 joints: 33 ms
// against 59 ms with 8 candidates), so every joint is a candidate.
constexpr int kAllCandidatesUpTo = 24;

int AutomaticCandidates(int J, int K) { return J <= kAllCandidatesUpTo ? J : std::max(2 * K, K + 4); }

}  // namespace

void BuildVertexNeighbours(std::span<const double> positions, std::span<const uint32_t> triangles,
                           std::vector<uint32_t>* offsets, std::vector<uint32_t>* neighbours) {
  const uint32_t V = static_cast<uint32_t>(positions.size() / 3);
  // Weld: every vertex maps to the first vertex at exactly its position.
  std::vector<uint32_t> order(V), weld(V);
  for (uint32_t v = 0; v < V; ++v) order[v] = v;
  auto key = [&](uint32_t v) {
    return std::tuple(positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]);
  };
  std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return key(a) < key(b); });
  for (uint32_t i = 0; i < V; ++i)
    weld[order[i]] = (i > 0 && key(order[i]) == key(order[i - 1])) ? weld[order[i - 1]] : order[i];
  // Edges between welded vertices, each stored at its welded vertex.
  std::vector<std::pair<uint32_t, uint32_t>> edges;
  for (size_t t = 0; t + 2 < triangles.size(); t += 3) {
    for (int e = 0; e < 3; ++e) {
      const uint32_t a = weld[triangles[t + e]], b = weld[triangles[t + (e + 1) % 3]];
      if (a == b) continue;
      edges.emplace_back(a, b);
      edges.emplace_back(b, a);
    }
  }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  // Every vertex gets its welded vertex's neighbours.
  std::vector<uint32_t> first(V + 1, 0);
  for (const auto& e : edges) ++first[e.first + 1];
  for (uint32_t v = 0; v < V; ++v) first[v + 1] += first[v];
  offsets->assign(V + 1, 0);
  neighbours->clear();
  for (uint32_t v = 0; v < V; ++v) {
    const uint32_t w = weld[v];
    for (uint32_t i = first[w]; i < first[w + 1]; ++i) neighbours->push_back(edges[i].second);
    (*offsets)[v + 1] = static_cast<uint32_t>(neighbours->size());
  }
}

void SolveSimplexQp(const Eigen::MatrixXd& H, const Eigen::VectorXd& g,
                    uint32_t max_influences, uint32_t max_subsets,
                    Eigen::VectorXd* w, CardinalityOutcome* outcome) {
  const int n = static_cast<int>(H.rows());
  w->setZero(n);
  CardinalityOutcome result = CardinalityOutcome::kInactive;
  if (n > 0) {
    SimplexQp qp(n);
    const int K = static_cast<int>(std::min<uint32_t>(max_influences, n));
    result = qp.Solve(H, g, K, max_subsets, *w);
  }
  if (outcome != nullptr) *outcome = result;
}

Status WeightSolver::Solve(const WeightProblem& problem,
                           WeightSolution* solution) const {
  SKINFFD_RETURN_IF_ERROR(Validate(problem, options_));

  const int J = static_cast<int>(problem.joint_count);
  const int E = static_cast<int>(problem.example_count);
  const int K = static_cast<int>(options_.max_influences);
  const int64_t V = problem.vertex_count;
  const int candidate_count =
      std::min(J, options_.candidates > 0 ? static_cast<int>(options_.candidates) : AutomaticCandidates(J, K));
  const bool smoothing = options_.smooth_weight > 0;
  const double prior_scale = PriorScale(problem);
  const int sweeps = smoothing ? 1 + static_cast<int>(options_.smooth_sweeps) : 1;

  WeightSolution& out = *solution;
  out.influences = static_cast<uint32_t>(K);
  out.outcome.assign(static_cast<size_t>(V), CardinalityOutcome::kInactive);
  std::vector<double> vertex_objective(static_cast<size_t>(V), 0.0);
  std::vector<uint32_t> vertex_added(static_cast<size_t>(V), 0);
  std::vector<uint32_t> previous_joints;
  std::vector<double> previous_weights;

  // Sweep 0 fits the examples alone; each smoothing sweep pulls every vertex
  // toward its neighbours' weights from the sweep before (Jacobi).
  for (int sweep = 0; sweep < sweeps; ++sweep) {
    const double smooth_weight = sweep == 0 ? 0.0 : options_.smooth_weight;
    std::swap(previous_joints, out.joints);
    std::swap(previous_weights, out.weights);
    out.joints.assign(static_cast<size_t>(V) * K, 0);
    out.weights.assign(static_cast<size_t>(V) * K, 0.0);
#pragma omp parallel
    {
      VertexWorkspace ws(E, J);
#pragma omp for schedule(dynamic, 64)
      for (int64_t v = 0; v < V; ++v) {
        const size_t vi = static_cast<size_t>(v);
        BuildLeastSquares(problem, vi, ws);
        BuildPrior(problem, vi, ws);
        ws.smooth_target.setZero();
        if (sweep > 0) {
          const uint32_t begin = problem.neighbour_offsets[vi], end = problem.neighbour_offsets[vi + 1];
          for (uint32_t i = begin; i < end; ++i)
            for (int k = 0; k < K; ++k) {
              const size_t slot = size_t(problem.neighbours[i]) * K + k;
              ws.smooth_target[previous_joints[slot]] += previous_weights[slot];
            }
          if (end > begin) ws.smooth_target /= double(end - begin);
          else ws.smooth_target = ws.w0;  // an isolated vertex: no smoothness pull
        }
        ChooseCandidates(candidate_count, sweep > 0, ws);
        uint32_t added = 0;
        out.outcome[vi] = SolveVertex(options_, K, smooth_weight, prior_scale, &added, ws);
        vertex_added[vi] = added;

        // Slots by decreasing weight (ties: lower joint first); the solve left
        // at most K non-zero weights.
        uint32_t* joints = &out.joints[vi * K];
        double* weights = &out.weights[vi * K];
        int used = 0;
        for (int j = 0; j < J && used < K; ++j) {
          if (ws.w[j] <= 0) continue;
          int slot = used++;
          while (slot > 0 && weights[slot - 1] < ws.w[j]) {
            weights[slot] = weights[slot - 1];
            joints[slot] = joints[slot - 1];
            --slot;
          }
          weights[slot] = ws.w[j];
          joints[slot] = static_cast<uint32_t>(j);
        }
        double sum = 0;
        for (int slot = 0; slot < used; ++slot) sum += weights[slot];
        for (int slot = 0; slot < used; ++slot) weights[slot] /= sum;

        // Example term of the objective, from the weights actually output.
        ws.residual = -ws.b;
        for (int slot = 0; slot < used; ++slot) {
          ws.residual += weights[slot] * ws.A.col(joints[slot]);
        }
        vertex_objective[vi] = ws.residual.squaredNorm();
      }
    }
  }

  out.limited_by_subset_search = 0;
  out.limited_by_support_search = 0;
  out.limited_by_keep_largest = 0;
  out.candidates_added = 0;
  out.objective = 0;
  for (size_t v = 0; v < static_cast<size_t>(V); ++v) {
    out.objective += vertex_objective[v];  // serial: thread-count independent
    out.candidates_added += vertex_added[v];
    if (out.outcome[v] == CardinalityOutcome::kSubsetSearch) ++out.limited_by_subset_search;
    if (out.outcome[v] == CardinalityOutcome::kSupportSearch) ++out.limited_by_support_search;
    if (out.outcome[v] == CardinalityOutcome::kKeepLargest) ++out.limited_by_keep_largest;
  }
  return Status::Ok();
}

}  // namespace skinffd::fitter
