// SPDX-License-Identifier: MIT
// Tests of the LBS weight solver: the simplex QP against brute force and the
// KKT conditions, and WeightSolver::Solve on synthetic skinning problems.
#include "fitter/weight_solver.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <string>
#include <random>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

namespace skinffd::fitter {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

// ---------------------------------------------------------------------------
// Simplex QP helpers.

double Objective(const MatrixXd& H, const VectorXd& g, const VectorXd& w) {
  return w.dot(H * w) - 2 * g.dot(w);
}

// Scale of f for relative tolerances.
double Scale(const MatrixXd& H, const VectorXd& g, double objective) {
  return 1 + std::abs(objective) + H.diagonal().cwiseAbs().maxCoeff() +
         g.cwiseAbs().maxCoeff();
}

struct BruteForceResult {
  double objective = std::numeric_limits<double>::infinity();
  VectorXd w;
};

// Every support S within `candidates` with 1 <= |S| <= K: the optimum of f on
// {1^T w = 1, w_i = 0 off S} from the full KKT system (deliberately not the
// solver's elimination), kept if w >= 0; the best over all of them.
BruteForceResult BruteForce(const MatrixXd& H, const VectorXd& g, int K,
                            const std::vector<int>& candidates) {
  const int n = static_cast<int>(H.rows());
  const int c = static_cast<int>(candidates.size());
  BruteForceResult best;
  for (uint32_t mask = 1; mask < (1u << c); ++mask) {
    std::vector<int> S;
    for (int i = 0; i < c; ++i) {
      if (mask & (1u << i)) S.push_back(candidates[i]);
    }
    const int m = static_cast<int>(S.size());
    if (m > K) continue;
    MatrixXd kkt = MatrixXd::Zero(m + 1, m + 1);
    VectorXd rhs(m + 1);
    for (int a = 0; a < m; ++a) {
      for (int b = 0; b < m; ++b) kkt(a, b) = H(S[a], S[b]);
      kkt(a, m) = kkt(m, a) = 1;
      rhs[a] = g[S[a]];
    }
    rhs[m] = 1;
    const VectorXd solution = kkt.fullPivLu().solve(rhs);
    if (solution.head(m).minCoeff() < -1e-12) continue;
    VectorXd w = VectorXd::Zero(n);
    for (int a = 0; a < m; ++a) w[S[a]] = std::max(solution[a], 0.0);
    w /= w.sum();
    const double objective = Objective(H, g, w);
    if (objective < best.objective) {
      best.objective = objective;
      best.w = w;
    }
  }
  return best;
}

std::vector<int> AllJoints(int n) {
  std::vector<int> all(n);
  for (int i = 0; i < n; ++i) all[i] = i;
  return all;
}

int NonZeros(const VectorXd& w) { return static_cast<int>((w.array() != 0).count()); }

void ExpectFeasible(const VectorXd& w, int K) {
  EXPECT_GE(w.minCoeff(), -1e-12);
  EXPECT_NEAR(w.sum(), 1.0, 1e-12);
  EXPECT_LE(NonZeros(w), K);
  EXPECT_TRUE(w.allFinite());
}

// A random normal-equations problem of the kind the fitter produces. Kinds:
// 0: targets near a dense blend (many non-zero weights, so K binds),
// 1: random targets, 2: g unrelated to A.
struct QpProblem {
  MatrixXd H;
  VectorXd g;
};

QpProblem RandomQp(std::mt19937& rng, int n) {
  std::normal_distribution<double> normal;
  const int E = std::uniform_int_distribution<int>(2, 5)(rng);
  MatrixXd A(3 * E, n);
  for (double& a : A.reshaped()) a = normal(rng);
  VectorXd b(3 * E);
  const int kind = std::uniform_int_distribution<int>(0, 2)(rng);
  if (kind == 0) {
    VectorXd blend(n);
    for (double& x : blend) x = std::uniform_real_distribution<double>(0.05, 1)(rng);
    blend /= blend.sum();
    b = A * blend;
    for (double& x : b) x += 0.05 * normal(rng);
  } else {
    for (double& x : b) x = 2 * normal(rng);
  }
  QpProblem qp{A.transpose() * A, A.transpose() * b};
  if (kind == 2) {
    for (double& x : qp.g) x = 3 * normal(rng);
  }
  return qp;
}

// ---------------------------------------------------------------------------
// SolveSimplexQp.

TEST(SimplexQp, MatchesBruteForceWithSubsetSearch) {
  std::mt19937 rng(20240611);
  const int kTrials = 1000;
  int limited = 0;
  for (int trial = 0; trial < kTrials; ++trial) {
    const int n = std::uniform_int_distribution<int>(3, 6)(rng);
    const int K = std::uniform_int_distribution<int>(1, n)(rng);
    const QpProblem qp = RandomQp(rng, n);
    SCOPED_TRACE("trial " + std::to_string(trial) + " n=" + std::to_string(n) +
                 " K=" + std::to_string(K));

    VectorXd w;
    CardinalityOutcome outcome;
    SolveSimplexQp(qp.H, qp.g, K, /*max_subsets=*/128, &w, &outcome);
    ExpectFeasible(w, K);
    const double objective = Objective(qp.H, qp.g, w);

    const BruteForceResult global = BruteForce(qp.H, qp.g, K, AllJoints(n));
    const double tol = 1e-9 * Scale(qp.H, qp.g, global.objective);
    EXPECT_GE(objective, global.objective - tol);
    // H = A^T A is positive definite here, so the optimum is unique: the
    // weights themselves must match the brute force's, not only the
    // objective (which is flat to second order around the optimum: a step
    // that lets weights reach -1e-4 changes it by ~1e-8 only).
    if (outcome == CardinalityOutcome::kInactive || K == 1) {
      // Cardinality-free optimum within K, or K = 1 (every vertex searched):
      // exactly the global optimum.
      EXPECT_NEAR(objective, global.objective, tol);
      EXPECT_LT((w - global.w).cwiseAbs().maxCoeff(), 1e-8) << w.transpose() << " vs " << global.w.transpose();
      continue;
    }
    ASSERT_EQ(outcome, CardinalityOutcome::kSubsetSearch);  // C(6,K) <= 20
    ++limited;
    // Every K-subset of the candidates searched: the global optimum.
    EXPECT_NEAR(objective, global.objective, tol);
    EXPECT_LT((w - global.w).cwiseAbs().maxCoeff(), 1e-8) << w.transpose() << " vs " << global.w.transpose();
  }
  EXPECT_GT(limited, kTrials / 10);  // the test does exercise the subset search
}

// Problems whose optimum on the plane sum(w) = 1 has one weight just below
// zero (-1e-6 .. -1e-3): g = H w_plane makes w_plane that optimum, so the
// true optimum holds that weight at its bound, and the active-set path
// often meets it in its ratio test. The weights must match the brute
// force's: an objective comparison cannot see a weight let down to -1e-4
// (the objective is flat to second order there).
TEST(SimplexQp, OptimaJustInsideTheBoundMatchBruteForce) {
  std::mt19937 rng(5);
  std::normal_distribution<double> normal;
  for (int trial = 0; trial < 2000; ++trial) {
    const int n = std::uniform_int_distribution<int>(3, 6)(rng);
    MatrixXd A(3 * n, n);
    for (double& a : A.reshaped()) a = normal(rng);
    const MatrixXd H = A.transpose() * A;
    VectorXd plane(n);
    for (double& x : plane) x = std::uniform_real_distribution<double>(0.05, 1)(rng);
    plane /= plane.sum();
    const int low = std::uniform_int_distribution<int>(0, n - 1)(rng);
    plane[low] = -std::pow(10.0, std::uniform_real_distribution<double>(-6, -3)(rng));
    plane /= plane.sum();
    const VectorXd g = H * plane;
    SCOPED_TRACE("trial " + std::to_string(trial));
    VectorXd w;
    CardinalityOutcome outcome;
    SolveSimplexQp(H, g, n, 128, &w, &outcome);
    ExpectFeasible(w, n);
    const BruteForceResult global = BruteForce(H, g, n, AllJoints(n));
    ASSERT_LT((w - global.w).cwiseAbs().maxCoeff(), 1e-9) << w.transpose() << " vs " << global.w.transpose();
  }
}

TEST(SimplexQp, KeepLargestIsFeasibleAndNeverBeatsBruteForce) {
  std::mt19937 rng(7);
  int kept = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const int n = std::uniform_int_distribution<int>(3, 6)(rng);
    const int K = std::uniform_int_distribution<int>(2, n)(rng);
    const QpProblem qp = RandomQp(rng, n);
    SCOPED_TRACE("trial " + std::to_string(trial));

    VectorXd w;
    CardinalityOutcome outcome;
    SolveSimplexQp(qp.H, qp.g, K, /*max_subsets=*/0, &w, &outcome);
    ExpectFeasible(w, K);
    const BruteForceResult global = BruteForce(qp.H, qp.g, K, AllJoints(n));
    const double tol = 1e-9 * Scale(qp.H, qp.g, global.objective);
    const double objective = Objective(qp.H, qp.g, w);
    EXPECT_GE(objective, global.objective - tol);
    if (outcome == CardinalityOutcome::kInactive) {
      EXPECT_NEAR(objective, global.objective, tol);
    } else {
      EXPECT_EQ(outcome, CardinalityOutcome::kKeepLargest);
      ++kept;
    }
  }
  EXPECT_GT(kept, 30);
}

// Searching only the K-subsets of the cardinality-free support can miss the
// best K-sparse weights, which may use a joint outside the support (about
// 0.3% of limited random cases, ~1% objective). Found by random search. The
// solver therefore searches every K-subset of the candidates when that is
// affordable (here C(6,3) = 20), and falls back to the support only beyond
// max_subsets.
TEST(SimplexQp, SubsetSearchCoversAllCandidatesWhenAffordable) {
  MatrixXd H(6, 6);
  H << 4.0255911937300857, 2.3197194365548213, -1.0821831067904069,
      0.076517029209343917, -0.89900172590424143, 2.0533575984804893,
      2.3197194365548213, 8.9560956495227035, -0.65990087836799338,
      -0.057211335157465043, 4.8911578188663567, 1.5538190727616157,
      -1.0821831067904069, -0.65990087836799338, 3.2938156572412671,
      0.13333481492321159, -1.9529893966108491, 0.5191585279542057,
      0.076517029209343917, -0.057211335157465043, 0.13333481492321159,
      0.14782913324528307, -0.47763793844879149, -0.30331909594470641,
      -0.89900172590424143, 4.8911578188663567, -1.9529893966108491,
      -0.47763793844879149, 10.018184739919448, 3.7737083495991226,
      2.0533575984804893, 1.5538190727616157, 0.5191585279542057,
      -0.30331909594470641, 3.7737083495991226, 8.258588059398388;
  VectorXd g(6);
  g << 0.89326083928816213, 2.0451995353116552, 0.63065664333004112,
      -0.14613915888095735, 2.489719198205965, 3.7966348708818258;

  VectorXd unlimited, w, w_support;
  CardinalityOutcome outcome;
  SolveSimplexQp(H, g, 6, 128, &unlimited, nullptr);
  EXPECT_EQ(unlimited[3], 0.0);
  std::vector<int> support;
  for (int i = 0; i < 6; ++i) {
    if (unlimited[i] > 0) support.push_back(i);
  }
  EXPECT_GT(support.size(), 3u);
  const double tol = 1e-9 * Scale(H, g, 0);
  const BruteForceResult global = BruteForce(H, g, 3, AllJoints(6));
  EXPECT_GT(global.w[3], 0);  // the optimum uses a joint outside the support

  SolveSimplexQp(H, g, 3, 128, &w, &outcome);
  EXPECT_EQ(outcome, CardinalityOutcome::kSubsetSearch);
  EXPECT_NEAR(Objective(H, g, w), global.objective, tol);

  SolveSimplexQp(H, g, 3, 10, &w_support, &outcome);  // C(6,3) = 20 > 10 >= C(4,3)
  EXPECT_EQ(outcome, CardinalityOutcome::kSupportSearch);
  EXPECT_NEAR(Objective(H, g, w_support), BruteForce(H, g, 3, support).objective, tol);
  EXPECT_LT(global.objective, Objective(H, g, w_support) - 0.01);
}

// Without a cardinality limit the answer is the QP's unique optimum: with
// r = H w - g (half the gradient) and mu the sum's multiplier, r_i = -mu on
// the support and r_i >= -mu on the zeros.
TEST(SimplexQp, SatisfiesKktWithoutCardinalityLimit) {
  std::mt19937 rng(99);
  for (int trial = 0; trial < 300; ++trial) {
    const int n = std::uniform_int_distribution<int>(3, 30)(rng);
    const QpProblem qp = RandomQp(rng, n);
    SCOPED_TRACE("trial " + std::to_string(trial) + " n=" + std::to_string(n));

    VectorXd w;
    CardinalityOutcome outcome;
    SolveSimplexQp(qp.H, qp.g, n, 128, &w, &outcome);
    ExpectFeasible(w, n);
    EXPECT_EQ(outcome, CardinalityOutcome::kInactive);

    const VectorXd r = qp.H * w - qp.g;
    double mu = 0;
    for (int i = 0; i < n; ++i) {
      if (w[i] > 0) mu -= r[i];
    }
    mu /= NonZeros(w);
    const double tol = 1e-9 * Scale(qp.H, qp.g, 0);
    for (int i = 0; i < n; ++i) {
      if (w[i] > 0) {
        EXPECT_NEAR(r[i] + mu, 0, tol) << "stationarity, joint " << i;
      } else {
        EXPECT_GE(r[i] + mu, -tol) << "dual feasibility, joint " << i;
      }
    }
    if (n <= 10) {
      const BruteForceResult global = BruteForce(qp.H, qp.g, n, AllJoints(n));
      EXPECT_NEAR(Objective(qp.H, qp.g, w), global.objective,
                  1e-9 * Scale(qp.H, qp.g, global.objective));
    }
  }
}

// H = A^T A of rank 2 plus a 1e-9 relative prior: the QP is strictly convex
// only through the prior, which must then decide.
TEST(SimplexQp, NearlySingularFollowsPrior) {
  std::mt19937 rng(3);
  std::normal_distribution<double> normal;
  for (int trial = 0; trial < 50; ++trial) {
    const int n = 8;
    MatrixXd A(6, n);
    const VectorXd u = VectorXd::NullaryExpr(6, [&] { return normal(rng); });
    const VectorXd v = VectorXd::NullaryExpr(6, [&] { return normal(rng); });
    for (int j = 0; j < n; ++j) A.col(j) = u + (j % 2 == 0 ? 0.0 : 1.0) * v;
    VectorXd w_true = VectorXd::Zero(n);
    w_true[0] = 0.3;
    w_true[1] = 0.7;
    const VectorXd b = A * w_true;
    VectorXd w0 = VectorXd::Zero(n);  // prior: spread over joints 2..5
    w0.segment(2, 4).setConstant(0.25);

    const double s = (A.transpose() * A).trace() / n;
    MatrixXd H = A.transpose() * A;
    H.diagonal().array() += 1e-9 * s;
    const VectorXd g = A.transpose() * b + 1e-9 * s * w0;

    VectorXd w;
    CardinalityOutcome outcome;
    SolveSimplexQp(H, g, 4, 128, &w, &outcome);
    ExpectFeasible(w, 4);
    // Fits the data (all even joints alike, all odd joints alike) ...
    EXPECT_LT((A * w - b).squaredNorm(), 1e-12 * b.squaredNorm());
    // ... and, among the exact fits, is the closest to the prior: 0.3 on each
    // of even joints 2 and 4, 0.7 split between odd joints 3 and 5.
    EXPECT_NEAR(w[2], 0.15, 1e-5);
    EXPECT_NEAR(w[4], 0.15, 1e-5);
    EXPECT_NEAR(w[3], 0.35, 1e-5);
    EXPECT_NEAR(w[5], 0.35, 1e-5);
  }
}

// No prior at all and H of rank 1 (every joint moves the same): the free-set
// systems are singular and the ridge fallback must still give an answer.
TEST(SimplexQp, SingularWithoutPriorStaysFeasible) {
  std::mt19937 rng(4);
  std::normal_distribution<double> normal;
  for (int trial = 0; trial < 20; ++trial) {
    const int n = 5;
    const VectorXd column = VectorXd::NullaryExpr(6, [&] { return normal(rng); });
    const MatrixXd A = column.replicate(1, n);
    const VectorXd b = VectorXd::NullaryExpr(6, [&] { return normal(rng); });
    const MatrixXd H = A.transpose() * A;
    VectorXd g = A.transpose() * b;
    for (double& x : g) x += 1e-3 * normal(rng);  // slightly inconsistent
    VectorXd w;
    SolveSimplexQp(H, g, 3, 128, &w, nullptr);
    ExpectFeasible(w, 3);
    const BruteForceResult global = BruteForce(H, g, 3, AllJoints(n));
    EXPECT_NEAR(Objective(H, g, w), global.objective, 1e-6 * Scale(H, g, global.objective));
  }
}

TEST(SimplexQp, SingleJoint) {
  MatrixXd H(1, 1);
  H << 2;
  VectorXd g(1);
  g << -5;
  VectorXd w;
  CardinalityOutcome outcome;
  SolveSimplexQp(H, g, 4, 128, &w, &outcome);
  ASSERT_EQ(w.size(), 1);
  EXPECT_EQ(w[0], 1.0);
  EXPECT_EQ(outcome, CardinalityOutcome::kInactive);
}

// ---------------------------------------------------------------------------
// WeightSolver::Solve on synthetic skinning problems.

Affine3d RandomSkinMatrix(std::mt19937& rng, double angle_scale = 1.0) {
  std::normal_distribution<double> normal;
  Eigen::Vector3d axis(normal(rng), normal(rng), normal(rng));
  axis.normalize();
  const double angle = angle_scale * std::uniform_real_distribution<double>(-1.5, 1.5)(rng);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
  Affine3d m;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m[4 * r + c] = R(r, c);
    m[4 * r + 3] = normal(rng);
  }
  return m;
}

Affine3d Identity() { return {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}; }

// A problem over the given arrays with prior weights (K0 a vertex; none:
// K0 = 0 and empty arrays).
WeightProblem PaintedProblem(uint32_t V, uint32_t J, uint32_t E, std::span<const Affine3d> matrices,
                             std::span<const double> rest, std::span<const double> targets, uint32_t K0,
                             std::span<const uint32_t> prior_joints, std::span<const double> prior_weights) {
  WeightProblem problem;
  problem.vertex_count = V;
  problem.joint_count = J;
  problem.example_count = E;
  problem.skin_matrices = matrices;
  problem.rest_positions = rest;
  problem.targets = targets;
  problem.prior_influences = K0;
  problem.prior_joints = prior_joints;
  problem.prior_weights = prior_weights;
  return problem;
}

// A skinning problem with ground-truth weights; targets are exact LBS.
struct Rig {
  uint32_t V = 0, J = 0, E = 0, K = 0;
  std::vector<Affine3d> skin_matrices;
  std::vector<double> rest, offsets, targets;
  std::vector<uint32_t> true_joints, prior_joints;
  std::vector<double> true_weights, prior_weights;
  uint32_t prior_influences = 0;

  WeightProblem Problem() const {
    WeightProblem p =
        PaintedProblem(V, J, E, skin_matrices, rest, targets, prior_influences, prior_joints, prior_weights);
    p.rest_offsets = offsets;
    return p;
  }

  // x_ev = sum_k w_k M_ej_k (p_v + d_ev) for the ground truth.
  void ComputeTargets() {
    targets.assign(size_t{E} * 3 * V, 0.0);
    for (uint32_t e = 0; e < E; ++e) {
      for (uint32_t v = 0; v < V; ++v) {
        double y[3];
        for (int c = 0; c < 3; ++c) {
          y[c] = rest[3 * v + c] + (offsets.empty() ? 0 : offsets[size_t{e} * 3 * V + 3 * v + c]);
        }
        for (uint32_t s = 0; s < K; ++s) {
          const Affine3d& M = skin_matrices[e * J + true_joints[v * K + s]];
          for (int c = 0; c < 3; ++c) {
            targets[size_t{e} * 3 * V + 3 * v + c] +=
                true_weights[v * K + s] *
                (M[4 * c] * y[0] + M[4 * c + 1] * y[1] + M[4 * c + 2] * y[2] + M[4 * c + 3]);
          }
        }
      }
    }
  }
};

Rig RandomRig(std::mt19937& rng, uint32_t V, uint32_t J, uint32_t E, uint32_t K,
              bool with_offsets) {
  Rig rig;
  rig.V = V, rig.J = J, rig.E = E, rig.K = K;
  std::normal_distribution<double> normal;
  for (uint32_t i = 0; i < E * J; ++i) rig.skin_matrices.push_back(RandomSkinMatrix(rng));
  for (uint32_t i = 0; i < 3 * V; ++i) rig.rest.push_back(normal(rng));
  if (with_offsets) {
    for (uint32_t i = 0; i < 3 * V * E; ++i) rig.offsets.push_back(0.1 * normal(rng));
  }
  std::vector<uint32_t> joints(J);
  for (uint32_t j = 0; j < J; ++j) joints[j] = j;
  for (uint32_t v = 0; v < V; ++v) {
    std::shuffle(joints.begin(), joints.end(), rng);
    const uint32_t used = std::uniform_int_distribution<uint32_t>(1, K)(rng);
    std::vector<double> w(K, 0.0);
    double sum = 0;
    for (uint32_t s = 0; s < used; ++s) sum += w[s] = std::uniform_real_distribution<double>(0.1, 1)(rng);
    for (uint32_t s = 0; s < K; ++s) {
      rig.true_joints.push_back(joints[s]);
      rig.true_weights.push_back(w[s] / sum);
    }
  }
  rig.ComputeTargets();
  return rig;
}

// The dense weight vector of vertex v from K slots.
VectorXd Dense(const std::vector<uint32_t>& joints, const std::vector<double>& weights,
               uint32_t K, uint32_t J, uint32_t v) {
  VectorXd w = VectorXd::Zero(J);
  for (uint32_t s = 0; s < K; ++s) w[joints[v * K + s]] += weights[v * K + s];
  return w;
}

void ExpectWellFormed(const WeightSolution& solution, uint32_t V, uint32_t K) {
  ASSERT_EQ(solution.influences, K);
  ASSERT_EQ(solution.joints.size(), size_t{V} * K);
  ASSERT_EQ(solution.weights.size(), size_t{V} * K);
  ASSERT_EQ(solution.outcome.size(), V);
  uint32_t subset = 0, largest = 0;
  for (uint32_t v = 0; v < V; ++v) {
    double sum = 0;
    for (uint32_t s = 0; s < K; ++s) {
      const double w = solution.weights[v * K + s];
      ASSERT_TRUE(std::isfinite(w));
      EXPECT_GE(w, 0);
      if (s > 0) {
        EXPECT_GE(solution.weights[v * K + s - 1], w) << "slots sorted";
      }
      if (w == 0) {
        EXPECT_EQ(solution.joints[v * K + s], 0u) << "unused slot";
      }
      sum += w;
    }
    EXPECT_NEAR(sum, 1.0, 1e-12);
    subset += solution.outcome[v] == CardinalityOutcome::kSubsetSearch;
    largest += solution.outcome[v] == CardinalityOutcome::kKeepLargest;
  }
  EXPECT_EQ(solution.limited_by_subset_search, subset);
  EXPECT_EQ(solution.limited_by_keep_largest, largest);
  EXPECT_TRUE(std::isfinite(solution.objective));
}

void ExpectRecovers(const Rig& rig, const WeightSolution& solution) {
  for (uint32_t v = 0; v < rig.V; ++v) {
    const VectorXd expected = Dense(rig.true_joints, rig.true_weights, rig.K, rig.J, v);
    const VectorXd actual = Dense(solution.joints, solution.weights, rig.K, rig.J, v);
    EXPECT_LT((actual - expected).cwiseAbs().maxCoeff(), 1e-6) << "vertex " << v;
  }
  EXPECT_LT(solution.objective, 1e-12);
}

TEST(WeightSolver, RecoversKnownWeightsWithRigidPrior) {
  std::mt19937 rng(1);
  const Rig rig = RandomRig(rng, 300, 8, 10, 4, /*with_offsets=*/true);
  WeightSolution solution;
  ASSERT_TRUE(WeightSolver({.max_influences = 4}).Solve(rig.Problem(), &solution).ok());
  ExpectWellFormed(solution, rig.V, 4);
  ExpectRecovers(rig, solution);
}

TEST(WeightSolver, RecoversKnownWeightsWithPaintedPrior) {
  std::mt19937 rng(2);
  Rig rig = RandomRig(rng, 200, 12, 8, 3, /*with_offsets=*/false);
  // A wrong painted prior (joints 0 and 1 half and half) and a prior weight
  // still small enough that the exact fit wins.
  rig.prior_influences = 2;
  for (uint32_t v = 0; v < rig.V; ++v) {
    rig.prior_joints.insert(rig.prior_joints.end(), {0, 1});
    rig.prior_weights.insert(rig.prior_weights.end(), {0.5, 0.5});
  }
  WeightSolution solution;
  ASSERT_TRUE(WeightSolver({.max_influences = 3, .prior_weight = 1e-12})
                  .Solve(rig.Problem(), &solution)
                  .ok());
  ExpectWellFormed(solution, rig.V, 3);
  ExpectRecovers(rig, solution);
}

// Noisy targets make every weight non-zero, so the limit binds: both ways of
// meeting it give well-formed output with at most K influences, and the
// exhaustive search never does worse than keep-largest.
TEST(WeightSolver, CardinalityLimitOnNoisyTargets) {
  std::mt19937 rng(5);
  Rig rig = RandomRig(rng, 200, 7, 6, 4, false);
  std::normal_distribution<double> normal;
  for (double& x : rig.targets) x += 0.05 * normal(rng);
  WeightSolution searched, kept;
  ASSERT_TRUE(WeightSolver({.max_influences = 2}).Solve(rig.Problem(), &searched).ok());
  ASSERT_TRUE(WeightSolver({.max_influences = 2, .max_subsets = 0})
                  .Solve(rig.Problem(), &kept)
                  .ok());
  ExpectWellFormed(searched, rig.V, 2);
  ExpectWellFormed(kept, rig.V, 2);
  EXPECT_GT(searched.limited_by_subset_search, 20u);
  EXPECT_EQ(searched.limited_by_keep_largest, 0u);
  EXPECT_EQ(kept.limited_by_subset_search, 0u);
  EXPECT_EQ(kept.limited_by_keep_largest, searched.limited_by_subset_search);
  EXPECT_LE(searched.objective, kept.objective * (1 + 1e-9));
}

// Moving, turning or rescaling the whole scene (rest mesh, skeleton and
// examples by one similarity S x = a R x + t) changes nothing the examples
// say, so the weights must not change. The independent answer is the solve
// of the untransformed problem. A prior scaled by |x|^2, as the solver once
// had, moved weights by up to 1 at 1e4 units from the origin; normal
// equations of uncentred A lose the curvature to cancellation at 1e7.
TEST(WeightSolver, WeightsDoNotDependOnWhereTheCharacterStandsOrItsUnits) {
  std::mt19937 rng(23);
  Rig rig = RandomRig(rng, 300, 7, 6, 4, false);
  std::normal_distribution<double> normal;
  for (double& x : rig.targets) x += 0.05 * normal(rng);
  struct Similarity {
    double a;
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
  };
  const Similarity moves[] = {
      {1.0, Eigen::Matrix3d::Identity(), {1e4, -3e3, 5e3}},
      {1.0, Eigen::Matrix3d::Identity(), {-1e7, 2e7, 4e6}},
      {100.0, Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, -1).normalized()).toRotationMatrix(), {-20, 7, 300}},
  };
  for (double prior : {1e-9, 1e-3}) {
    WeightSolution reference;
    ASSERT_TRUE(WeightSolver({.max_influences = 3, .prior_weight = prior}).Solve(rig.Problem(), &reference).ok());
    for (const Similarity& S : moves) {
      SCOPED_TRACE(testing::Message() << "prior " << prior << ", scale " << S.a);
      Rig moved = rig;
      auto apply = [&](std::vector<double>& xyz) {
        for (size_t i = 0; i < xyz.size(); i += 3) {
          const Eigen::Vector3d x = S.a * S.R * Eigen::Vector3d(xyz[i], xyz[i + 1], xyz[i + 2]) + S.t;
          for (int c = 0; c < 3; ++c) xyz[i + c] = x[c];
        }
      };
      apply(moved.rest);
      apply(moved.targets);
      // M' = S M S^-1: linear part R L R^T, translation a R m + t - R L R^T t.
      for (Affine3d& M : moved.skin_matrices) {
        Eigen::Matrix3d L;
        Eigen::Vector3d m;
        for (int r = 0; r < 3; ++r) {
          for (int c = 0; c < 3; ++c) L(r, c) = M[4 * r + c];
          m[r] = M[4 * r + 3];
        }
        const Eigen::Matrix3d L2 = S.R * L * S.R.transpose();
        const Eigen::Vector3d m2 = S.a * S.R * m + S.t - L2 * S.t;
        for (int r = 0; r < 3; ++r) {
          for (int c = 0; c < 3; ++c) M[4 * r + c] = L2(r, c);
          M[4 * r + 3] = m2[r];
        }
      }
      WeightSolution solution;
      ASSERT_TRUE(WeightSolver({.max_influences = 3, .prior_weight = prior}).Solve(moved.Problem(), &solution).ok());
      double worst = 0;
      for (uint32_t v = 0; v < rig.V; ++v) {
        worst = std::max(worst, (Dense(solution.joints, solution.weights, 3, rig.J, v) -
                                 Dense(reference.joints, reference.weights, 3, rig.J, v))
                                    .cwiseAbs()
                                    .maxCoeff());
      }
      EXPECT_LT(worst, 1e-6);
    }
  }
}

// A small mesh (1e-3 across) whose joints move it very differently (100
// units apart): the mesh's spread is far below the vertex's curvature, yet
// the prior must still split the weight of two joints that move alike as
// painted, 0.2 : 0.3 (the independent answer: the closest point to the
// prior among the exact fits). A prior scaled by the mesh alone falls
// below the KKT tolerance there and the split is arbitrary.
TEST(WeightSolver, SmallMeshFarMovingJointsStillFollowThePrior) {
  const uint32_t V = 4, J = 3, E = 3;
  std::vector<Affine3d> matrices;
  for (uint32_t e = 0; e < E; ++e) {
    const double t = 100.0 * (e + 1);
    matrices.push_back({1, 0, 0, -t, 0, 1, 0, 0.5 * t, 0, 0, 1, 0});  // joint 0
    matrices.push_back({1, 0, 0, t, 0, 1, 0, 0, 0, 0, 1, -0.3 * t});  // joints 1 and 2 alike
    matrices.push_back(matrices.back());
  }
  std::vector<double> rest, targets;
  for (uint32_t v = 0; v < V; ++v) rest.insert(rest.end(), {1e-3 * v, 2e-4 * v, -1e-4 * v});
  for (uint32_t e = 0; e < E; ++e)
    for (uint32_t v = 0; v < V; ++v)
      for (int c = 0; c < 3; ++c) {
        const Affine3d& a = matrices[e * J], & b = matrices[e * J + 1];
        const double* p = &rest[3 * v];
        const double xa = a[4 * c] * p[0] + a[4 * c + 1] * p[1] + a[4 * c + 2] * p[2] + a[4 * c + 3];
        const double xb = b[4 * c] * p[0] + b[4 * c + 1] * p[1] + b[4 * c + 2] * p[2] + b[4 * c + 3];
        targets.push_back(0.5 * xa + 0.5 * xb);
      }
  std::vector<uint32_t> prior_joints;
  std::vector<double> prior_weights;
  for (uint32_t v = 0; v < V; ++v) {
    prior_joints.insert(prior_joints.end(), {0, 1, 2});
    prior_weights.insert(prior_weights.end(), {0.5, 0.2, 0.3});
  }
  WeightSolution solution;
  ASSERT_TRUE(WeightSolver({.max_influences = 3})
                  .Solve(PaintedProblem(V, J, E, matrices, rest, targets, 3, prior_joints, prior_weights), &solution)
                  .ok());
  for (uint32_t v = 0; v < V; ++v) {
    const VectorXd w = Dense(solution.joints, solution.weights, 3, J, v);
    EXPECT_NEAR(w[0], 0.5, 1e-6) << "vertex " << v;
    EXPECT_NEAR(w[1], 0.2, 1e-4) << "vertex " << v;
    EXPECT_NEAR(w[2], 0.3, 1e-4) << "vertex " << v;
  }
}

// One vertex that no example moves: the mesh has no spread and neither has
// the vertex (A = 0 once centred), so only the unit scale guard keeps the
// prior, and the answer is the painted weights.
TEST(WeightSolver, OnePointMeshKeepsItsPrior) {
  const std::vector<Affine3d> matrices(3 * 2, Identity());
  const std::vector<double> rest = {4.0, -2.0, 7.0}, targets = {4, -2, 7, 4, -2, 7};
  const std::vector<uint32_t> prior_joints = {2, 0};
  const std::vector<double> prior_weights = {0.6, 0.4};
  WeightSolution solution;
  ASSERT_TRUE(WeightSolver({.max_influences = 2})
                  .Solve(PaintedProblem(1, 3, 2, matrices, rest, targets, 2, prior_joints, prior_weights), &solution)
                  .ok());
  ASSERT_EQ(solution.joints.size(), 2u);
  EXPECT_EQ(solution.joints[0], 2u);
  EXPECT_EQ(solution.joints[1], 0u);
  EXPECT_NEAR(solution.weights[0], 0.6, 1e-9);
  EXPECT_NEAR(solution.weights[1], 0.4, 1e-9);
}

// Joints 1 and 2 move identically in every example: the data fix only their
// sum, and the painted prior decides the split.
TEST(WeightSolver, IdenticalJointsFollowPrior) {
  std::mt19937 rng(11);
  Rig rig = RandomRig(rng, 50, 5, 6, 3, false);
  for (uint32_t e = 0; e < rig.E; ++e) {
    rig.skin_matrices[e * rig.J + 2] = rig.skin_matrices[e * rig.J + 1];
  }
  // Ground truth 0.4 on joint 0 and 0.6 on joint 1 (= joint 2).
  rig.prior_influences = 3;
  rig.prior_joints.clear();
  rig.prior_weights.clear();
  for (uint32_t v = 0; v < rig.V; ++v) {
    for (uint32_t s = 0; s < 3; ++s) {
      rig.true_joints[v * 3 + s] = s;
      rig.true_weights[v * 3 + s] = s == 0 ? 0.4 : s == 1 ? 0.6 : 0;
    }
    rig.prior_joints.insert(rig.prior_joints.end(), {0, 1, 2});
    rig.prior_weights.insert(rig.prior_weights.end(), {0.4, 0.2, 0.4});
  }
  rig.ComputeTargets();
  WeightSolution solution;
  ASSERT_TRUE(WeightSolver({.max_influences = 3}).Solve(rig.Problem(), &solution).ok());
  ExpectWellFormed(solution, rig.V, 3);
  for (uint32_t v = 0; v < rig.V; ++v) {
    const VectorXd w = Dense(solution.joints, solution.weights, 3, rig.J, v);
    EXPECT_NEAR(w[0], 0.4, 1e-6);
    EXPECT_NEAR(w[1], 0.2, 1e-4);  // the prior's split of 0.6
    EXPECT_NEAR(w[2], 0.4, 1e-4);
  }
  EXPECT_LT(solution.objective, 1e-12);
}

// No example moves anything (every skin matrix the identity): the data say
// nothing about the weights, so the answer is the prior.
TEST(WeightSolver, UnmovedVertexFollowsPrior) {
  const uint32_t V = 4, J = 5, E = 3;
  std::vector<Affine3d> matrices(E * J, Identity());
  std::vector<double> rest = {0, 0, 0, 1, 2, 3, -1, 0.5, 2, 0, 0, 7};
  std::vector<double> targets;
  for (uint32_t e = 0; e < E; ++e) targets.insert(targets.end(), rest.begin(), rest.end());

  WeightProblem problem = PaintedProblem(V, J, E, matrices, rest, targets, 0, {}, {});

  // Rigid prior: every joint fits equally well, the first one is taken.
  WeightSolution rigid;
  ASSERT_TRUE(WeightSolver({.max_influences = 2}).Solve(problem, &rigid).ok());
  ExpectWellFormed(rigid, V, 2);
  for (uint32_t v = 0; v < V; ++v) {
    EXPECT_EQ(rigid.joints[2 * v], 0u);
    EXPECT_EQ(rigid.weights[2 * v], 1.0);
  }
  EXPECT_EQ(rigid.objective, 0.0);

  // Painted prior with two influences: kept as painted.
  std::vector<uint32_t> prior_joints;
  std::vector<double> prior_weights;
  for (uint32_t v = 0; v < V; ++v) {
    prior_joints.insert(prior_joints.end(), {3, 1});
    prior_weights.insert(prior_weights.end(), {0.75, 0.25});
  }
  problem.prior_influences = 2;
  problem.prior_joints = prior_joints;
  problem.prior_weights = prior_weights;
  WeightSolution painted;
  ASSERT_TRUE(WeightSolver({.max_influences = 2}).Solve(problem, &painted).ok());
  ExpectWellFormed(painted, V, 2);
  for (uint32_t v = 0; v < V; ++v) {
    EXPECT_EQ(painted.joints[2 * v], 3u);
    EXPECT_EQ(painted.joints[2 * v + 1], 1u);
    // Rounding of A^T b (~1e-16 of it) against the 1e-9 prior: ~1e-7.
    EXPECT_NEAR(painted.weights[2 * v], 0.75, 1e-6);
    EXPECT_NEAR(painted.weights[2 * v + 1], 0.25, 1e-6);
  }
  // The vertex at the origin with zero targets: A = 0 once centred, so the
  // mesh's scale alone sets the prior.
  EXPECT_EQ(painted.outcome[0], CardinalityOutcome::kInactive);
}

TEST(WeightSolver, DeterministicAcrossThreadCounts) {
  std::mt19937 rng(13);
  Rig rig = RandomRig(rng, 1000, 10, 6, 4, true);
  std::normal_distribution<double> normal;
  for (double& x : rig.targets) x += 0.02 * normal(rng);
  const int saved = omp_get_max_threads();
  WeightSolution one, two;
  omp_set_num_threads(1);
  ASSERT_TRUE(WeightSolver({.max_influences = 3}).Solve(rig.Problem(), &one).ok());
  omp_set_num_threads(2);
  ASSERT_TRUE(WeightSolver({.max_influences = 3}).Solve(rig.Problem(), &two).ok());
  omp_set_num_threads(saved);
  EXPECT_EQ(one.joints, two.joints);
  EXPECT_EQ(one.weights, two.weights);  // bit-identical
  EXPECT_EQ(one.outcome, two.outcome);
  EXPECT_EQ(one.objective, two.objective);
  EXPECT_GT(one.limited_by_subset_search, 0u);
}

// Candidates come from the examples; with too few of them the KKT check
// against every other joint still finds the exact weights.
TEST(WeightSolver, KktCheckGrowsTooFewCandidates) {
  std::mt19937 rng(21);
  const Rig rig = RandomRig(rng, 300, 12, 10, 4, false);
  WeightSolution solution;
  ASSERT_TRUE(WeightSolver({.max_influences = 4, .candidates = 1}).Solve(rig.Problem(), &solution).ok());
  ExpectWellFormed(solution, rig.V, 4);
  ExpectRecovers(rig, solution);
  EXPECT_GT(solution.candidates_added, 0u);
}

// A grid mesh cut by a UV seam (its middle column of vertices duplicated,
// each side's triangles using its own copy): noise-free LBS examples give the
// known weights back to 1e-4 on both sides of the seam, and the two copies of
// every seam vertex get the same weights (candidates come from the examples,
// not from connectivity, so the cut changes nothing).
TEST(WeightSolver, RecoversKnownWeightsOnAMeshWithUvSeams) {
  std::mt19937 rng(23);
  const uint32_t side = 12, J = 8, E = 10, K = 4;
  Rig rig = RandomRig(rng, side * side, J, E, K, false);
  // Positions on a grid; the seam column x = side/2 gets a duplicate per row.
  rig.rest.clear();
  for (uint32_t y = 0; y < side; ++y)
    for (uint32_t x = 0; x < side; ++x) rig.rest.insert(rig.rest.end(), {double(x) / side, double(y) / side, 0.1 * x * y / (side * side)});
  std::vector<uint32_t> seam_copy(side);
  for (uint32_t y = 0; y < side; ++y) {
    const uint32_t original = y * side + side / 2;
    seam_copy[y] = rig.V++;
    for (int c = 0; c < 3; ++c) rig.rest.push_back(rig.rest[3 * original + c]);
    for (uint32_t k = 0; k < K; ++k) {
      rig.true_joints.push_back(rig.true_joints[original * K + k]);
      rig.true_weights.push_back(rig.true_weights[original * K + k]);
    }
  }
  rig.ComputeTargets();
  WeightSolution solution;
  ASSERT_TRUE(WeightSolver({.max_influences = K}).Solve(rig.Problem(), &solution).ok());
  ExpectWellFormed(solution, rig.V, K);
  for (uint32_t v = 0; v < rig.V; ++v) {
    const VectorXd expected = Dense(rig.true_joints, rig.true_weights, K, J, v);
    const VectorXd actual = Dense(solution.joints, solution.weights, K, J, v);
    EXPECT_LT((actual - expected).cwiseAbs().maxCoeff(), 1e-4) << "vertex " << v;
  }
  for (uint32_t y = 0; y < side; ++y) {
    const uint32_t original = y * side + side / 2;
    EXPECT_EQ(Dense(solution.joints, solution.weights, K, J, original),
              Dense(solution.joints, solution.weights, K, J, seam_copy[y]));
  }
}

// A strip of quads whose middle column of vertices is split (a UV seam: two
// vertices at one position). Welding joins the two sides.
TEST(VertexNeighbours, WeldsSeams) {
  // 0 1 | 2 3 ; column 1 duplicated as vertices 1 and 4 (top), 5 and 6 bottom.
  const std::vector<double> positions = {0, 0, 0, 1, 0, 0, 2, 0, 0, 0, 1, 0, 1, 0, 0, 1, 1, 0, 2, 1, 0, 1, 1, 0};
  // Left quad (0, 1, 5, 3) uses the seam copy 1/5; right quad (4, 2, 6, 7) the copy 4/7.
  const std::vector<uint32_t> triangles = {0, 1, 5, 0, 5, 3, 4, 2, 6, 4, 6, 7};
  std::vector<uint32_t> offsets, neighbours;
  BuildVertexNeighbours(positions, triangles, &offsets, &neighbours);
  ASSERT_EQ(offsets.size(), 9u);
  auto of = [&](uint32_t v) {
    std::vector<uint32_t> n(neighbours.begin() + offsets[v], neighbours.begin() + offsets[v + 1]);
    return n;
  };
  EXPECT_EQ(of(1), of(4));  // seam copies share their neighbours
  EXPECT_EQ(of(5), of(7));
  // Vertex 0 sees the seam vertex through the weld; vertex 2 too.
  EXPECT_EQ(of(0), (std::vector<uint32_t>{1, 3, 5}));
  EXPECT_EQ(of(2), (std::vector<uint32_t>{1, 6}));
}

// Smoothing trades example error for smooth weights: on noisy examples it
// lowers the weights' variation across mesh edges, raises the example error,
// and stays bit-identical across thread counts.
TEST(WeightSolver, SmoothingSmoothsAndIsDeterministic) {
  std::mt19937 rng(17);
  const uint32_t side = 20, V = side * side;
  Rig rig = RandomRig(rng, V, 6, 8, 4, false);
  std::vector<uint32_t> triangles;
  for (uint32_t y = 0; y + 1 < side; ++y)
    for (uint32_t x = 0; x + 1 < side; ++x) {
      const uint32_t a = y * side + x, b = a + 1, c = a + side, d = c + 1;
      triangles.insert(triangles.end(), {a, b, d, a, d, c});
    }
  std::normal_distribution<double> normal;
  for (double& x : rig.targets) x += 0.05 * normal(rng);
  std::vector<uint32_t> offsets, neighbours;
  BuildVertexNeighbours(rig.rest, triangles, &offsets, &neighbours);
  WeightProblem problem = rig.Problem();
  problem.neighbour_offsets = offsets;
  problem.neighbours = neighbours;
  auto roughness = [&](const WeightSolution& s) {
    double sum = 0;
    for (size_t t = 0; t < triangles.size(); t += 3)
      sum += (Dense(s.joints, s.weights, 4, rig.J, triangles[t]) - Dense(s.joints, s.weights, 4, rig.J, triangles[t + 1]))
                 .squaredNorm();
    return sum;
  };
  WeightSolution plain, smooth_one, smooth_two;
  ASSERT_TRUE(WeightSolver({.max_influences = 4}).Solve(problem, &plain).ok());
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
  ASSERT_TRUE(WeightSolver({.max_influences = 4, .smooth_weight = 1.0}).Solve(problem, &smooth_one).ok());
  omp_set_num_threads(2);
  ASSERT_TRUE(WeightSolver({.max_influences = 4, .smooth_weight = 1.0}).Solve(problem, &smooth_two).ok());
  omp_set_num_threads(saved);
  ExpectWellFormed(smooth_one, V, 4);
  EXPECT_LT(roughness(smooth_one), 0.5 * roughness(plain));
  EXPECT_GT(smooth_one.objective, plain.objective);
  EXPECT_EQ(smooth_one.weights, smooth_two.weights);
  EXPECT_EQ(smooth_one.joints, smooth_two.joints);
  // Smoothing without neighbours is a usage error.
  WeightSolution bad;
  EXPECT_FALSE(WeightSolver({.max_influences = 4, .smooth_weight = 0.5}).Solve(rig.Problem(), &bad).ok());
}

TEST(WeightSolver, EmptyMeshIsFine) {
  const std::vector<Affine3d> matrices(2, Identity());
  WeightProblem problem;
  problem.joint_count = 2;
  problem.example_count = 1;
  problem.skin_matrices = matrices;
  WeightSolution solution;
  ASSERT_TRUE(WeightSolver({.max_influences = 2}).Solve(problem, &solution).ok());
  EXPECT_TRUE(solution.weights.empty());
  EXPECT_EQ(solution.objective, 0.0);
}

// ---------------------------------------------------------------------------
// Validation.

class WeightSolverValidation : public ::testing::Test {
 protected:
  void SetUp() override {
    std::mt19937 rng(17);
    rig_ = RandomRig(rng, 5, 4, 2, 2, true);
    rig_.prior_influences = 2;
    for (uint32_t v = 0; v < rig_.V; ++v) {
      rig_.prior_joints.insert(rig_.prior_joints.end(), {0, 3});
      rig_.prior_weights.insert(rig_.prior_weights.end(), {0.5, 0.5});
    }
  }

  // Solves and returns the error message ("" on success).
  std::string Error(const WeightProblem& problem, WeightSolverOptions options = {}) {
    WeightSolution solution;
    const Status status = WeightSolver(options).Solve(problem, &solution);
    return status.ok() ? "" : status.message();
  }

  Rig rig_;
};

TEST_F(WeightSolverValidation, AcceptsTheValidProblem) {
  EXPECT_EQ(Error(rig_.Problem()), "");
}

TEST_F(WeightSolverValidation, MismatchedSpanSizes) {
  WeightProblem p = rig_.Problem();
  p.targets = p.targets.first(p.targets.size() - 1);
  EXPECT_NE(Error(p).find("targets"), std::string::npos) << Error(p);

  p = rig_.Problem();
  p.skin_matrices = p.skin_matrices.first(3);
  EXPECT_NE(Error(p).find("skin_matrices"), std::string::npos) << Error(p);

  p = rig_.Problem();
  p.rest_positions = p.rest_positions.first(6);
  EXPECT_NE(Error(p).find("rest_positions"), std::string::npos) << Error(p);

  p = rig_.Problem();
  p.rest_offsets = p.rest_offsets.first(3);
  EXPECT_NE(Error(p).find("rest_offsets"), std::string::npos) << Error(p);

  p = rig_.Problem();
  p.prior_weights = p.prior_weights.first(4);
  EXPECT_NE(Error(p).find("prior_weights"), std::string::npos) << Error(p);

  p = rig_.Problem();
  p.prior_influences = 3;
  EXPECT_NE(Error(p).find("prior_joints"), std::string::npos) << Error(p);

  p = rig_.Problem();
  p.vertex_count = 6;
  EXPECT_NE(Error(p), "");
}

TEST_F(WeightSolverValidation, InfluenceCount) {
  EXPECT_NE(Error(rig_.Problem(), {.max_influences = 0}).find("max_influences"),
            std::string::npos);
  EXPECT_NE(Error(rig_.Problem(), {.max_influences = 9}).find("max_influences"),
            std::string::npos);
  EXPECT_NE(Error(rig_.Problem(), {.max_influences = 5}).find("joint_count"),
            std::string::npos);  // K > J = 4
  EXPECT_EQ(Error(rig_.Problem(), {.max_influences = 4}), "");
}

TEST_F(WeightSolverValidation, PriorJointOutOfRange) {
  rig_.prior_joints[7] = 4;  // J = 4
  const std::string error = Error(rig_.Problem());
  EXPECT_NE(error.find("prior_joints[7]"), std::string::npos) << error;
}

TEST_F(WeightSolverValidation, NonFiniteInput) {
  rig_.targets[5] = std::nan("");
  EXPECT_NE(Error(rig_.Problem()).find("targets[5]"), std::string::npos);
  rig_.targets[5] = 0;
  rig_.skin_matrices[1][3] = INFINITY;
  EXPECT_NE(Error(rig_.Problem()).find("skin_matrices[1]"), std::string::npos);
  rig_.skin_matrices[1][3] = 0;
  EXPECT_NE(Error(rig_.Problem(), {.prior_weight = -1}).find("prior_weight"),
            std::string::npos);
}

}  // namespace
}  // namespace skinffd::fitter
