// SPDX-License-Identifier: MIT
// WeightSolver: per-vertex linear blend skinning weights from examples.
//
// For vertex v, example e and joint j let q_evj = M_ej * (p_v + d_ev), where
// M_ej is the skin matrix (G_j * IBM_j) of joint j in example e, p_v the rest
// position and d_ev an optional per-example bind-space offset (the FFD's
// correction, when weights are re-fitted under a fitted lattice). The skinned
// position is x_ev(w) = sum_j w_j q_evj, and the solver minimises
//
//   sum_e |x_ev(w) - x*_ev|^2 + prior_weight * s * |w - w0_v|^2
//
// subject to w >= 0, sum_j w_j = 1 and at most K non-zero w_j. w0_v are the
// initial (prior) weights and s the problem's own scale: the larger of E
// times the rest mesh's mean squared distance from its centroid and the
// vertex's spread trace(A^T A) / J, with A's columns centred on their mean.
// So prior_weight is dimensionless, and the weights do not change when the
// character is moved, turned or given in other units. A tiny prior_weight (the default) only picks
// a defined answer where the examples do not determine the weights (joints
// that move identically, vertices no example moves); larger values keep the
// user's painted weights where the examples say little.
//
// Method (documented in fitter/README.md):
// 0. Candidates, from the examples alone (not mesh connectivity, so UV seams
//    and disconnected pieces do not matter): the `candidates` joints whose
//    rigid motion fits the vertex best (smallest sum_e |q_evj - x*_ev|^2),
//    plus the prior's joints. Ranking costs O(E*J) per vertex; everything
//    after it works on the candidates only.
// 1. The non-negative, affine-constrained least squares on the candidates is
//    solved exactly by a primal active-set method on the normal equations,
//    started from the best single joint. Its KKT conditions are then checked
//    against every other joint (O(E*J*support)); a joint that would lower the
//    error joins the candidates and the solve repeats, so the result is the
//    optimum over all joints.
// 2. If more than K weights are non-zero: the best K-subset of the candidates,
//    searched exhaustively when there are at most `max_subsets` of them (each
//    subset solved exactly by step 1); else the best K-subset of the support;
//    else the K largest weights kept and the problem re-solved on them.
// 3. Optional smoothness (smooth_weight > 0, Le and Deng 2014): a term
//    smooth_weight * s * |w_v - mean of the neighbours' w|^2 per vertex (s
//    the prior's scale above, so per vertex too),
//    solved by Jacobi sweeps (neighbours' weights from the previous sweep),
//    so every sweep stays per-vertex, parallel and deterministic.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include <Eigen/Core>

#include "runtime/status.h"

namespace skinffd::fitter {

using Affine3d = std::array<double, 12>;  // row-major 3x4

struct WeightSolverOptions {
  uint32_t max_influences = 4;  // K
  double prior_weight = 1e-9;   // dimensionless, see above
  uint32_t max_subsets = 128;   // exhaustive K-subset search up to this many
  uint32_t candidates = 0;      // joints ranked per vertex; 0: all up to 24 joints, else max(2K, K + 4)
  double smooth_weight = 0;     // Laplacian smoothness, dimensionless like prior_weight
  uint32_t smooth_sweeps = 10;  // Jacobi sweeps when smoothing
};

struct WeightProblem {
  uint32_t vertex_count = 0;
  uint32_t joint_count = 0;
  uint32_t example_count = 0;
  std::span<const Affine3d> skin_matrices;  // E*J, [e * J + j]
  std::span<const double> rest_positions;   // 3V, bind space
  std::span<const double> rest_offsets;     // empty, or E*3V: [e * 3V + 3v + c]
  std::span<const double> targets;          // E*3V, model space
  // Prior weights: prior_influences slots per vertex (joint indices < J).
  // Empty: the prior is the rigid weight of the joint that alone fits best.
  uint32_t prior_influences = 0;
  std::span<const uint32_t> prior_joints;  // V*K0
  std::span<const double> prior_weights;   // V*K0
  // Mesh neighbours for the smoothness term (CSR: the neighbours of v are
  // neighbours[neighbour_offsets[v] .. neighbour_offsets[v+1]]), e.g. from
  // BuildVertexNeighbours. Needed only when smooth_weight > 0.
  std::span<const uint32_t> neighbour_offsets;  // V+1
  std::span<const uint32_t> neighbours;
};

// Vertex adjacency from triangles, with coincident vertices (UV seams: same
// position, split for texturing) welded first, so smoothing crosses seams.
// Cost O(V log V + T).
void BuildVertexNeighbours(std::span<const double> positions, std::span<const uint32_t> triangles,
                           std::vector<uint32_t>* offsets, std::vector<uint32_t>* neighbours);

// How the cardinality limit was met, per vertex.
enum class CardinalityOutcome : uint8_t {
  kInactive = 0,       // the constrained optimum already had <= K non-zero
  kSubsetSearch = 1,   // best K-subset of all candidates, found exhaustively
  kSupportSearch = 2,  // best K-subset of the optimum's support (too many candidate subsets)
  kKeepLargest = 3,    // too many subsets: K largest kept and re-solved
};

struct WeightSolution {
  uint32_t influences = 0;       // K slots per vertex
  std::vector<uint32_t> joints;  // V*K, slots sorted by decreasing weight
  std::vector<double> weights;   // V*K, >= 0, summing to 1; unused slots 0
  std::vector<CardinalityOutcome> outcome;  // V
  uint32_t limited_by_subset_search = 0;    // counts of the outcomes above
  uint32_t limited_by_support_search = 0;
  uint32_t limited_by_keep_largest = 0;
  uint32_t candidates_added = 0;  // joints added to candidates by the KKT check
  double objective = 0;  // sum over vertices of the example term
};

// The solve for one vertex from its normal equations: minimise
// w^T H w - 2 g^T w + c subject to the constraints above (H = A^T A + prior
// term, g = A^T b + prior term). Exposed for tests and the benchmark.
// `w` gets J entries. Cost O(J^3) per active-set iteration (J small).
void SolveSimplexQp(const Eigen::MatrixXd& H, const Eigen::VectorXd& g,
                    uint32_t max_influences, uint32_t max_subsets,
                    Eigen::VectorXd* w, CardinalityOutcome* outcome);

class WeightSolver {
 public:
  explicit WeightSolver(WeightSolverOptions options) : options_(options) {}

  // Solves every vertex, in parallel over vertices (OpenMP); the result does
  // not depend on the thread count. Cost O(V * (E*J + E*C^2 + C^3)) for C
  // candidates, times the smoothing sweeps.
  Status Solve(const WeightProblem& problem, WeightSolution* solution) const;

 private:
  WeightSolverOptions options_;
};

}  // namespace skinffd::fitter
