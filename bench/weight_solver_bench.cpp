// SPDX-License-Identifier: MIT
// Weight-solve throughput: vertices per second of WeightSolver::Solve by K
// (influences) and candidate count, on noise-free LBS examples of a
// cesium_man-sized problem (3,273 vertices, 19 joints, 16 examples, true
// weights with up to 4 influences). Reference in the same run: the solve
// with every joint a candidate (the cardinality-free QP over all J). One
// thread: the solver's OpenMP loop over vertices is pinned to 1.
#include <cmath>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>
#if defined(_OPENMP)
#include <omp.h>
#endif

#include "fitter/weight_solver.h"
#include "runtime/rig_math.h"

namespace {

using namespace skinffd;

struct Problem {
  uint32_t V = 3273, J = 19, E = 16;
  std::vector<fitter::Affine3d> skin;
  std::vector<double> rest, targets;
  fitter::WeightProblem view() const {
    fitter::WeightProblem p;
    p.vertex_count = V;
    p.joint_count = J;
    p.example_count = E;
    p.skin_matrices = skin;
    p.rest_positions = rest;
    p.targets = targets;
    return p;
  }
};

const Problem& GetProblem() {
  static const Problem problem = [] {
    Problem p;
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> unit(-1, 1);
    for (uint32_t e = 0; e < p.E; ++e)
      for (uint32_t j = 0; j < p.J; ++j) {
        const double euler[3] = {0.6 * unit(rng), 0.6 * unit(rng), 0.6 * unit(rng)};
        const double t[3] = {0.2 * unit(rng), 0.2 * unit(rng), 0.2 * unit(rng)}, s[3] = {1, 1, 1};
        double q[4];
        rigmath::QuatFromEulerXyz(euler, q);
        fitter::Affine3d m;
        rigmath::AffineFromTrs(t, q, s, m.data());
        p.skin.push_back(m);
      }
    std::vector<uint32_t> joints(4 * size_t(p.V));
    std::vector<double> weights(4 * size_t(p.V));
    for (uint32_t v = 0; v < p.V; ++v) {
      for (int c = 0; c < 3; ++c) p.rest.push_back(unit(rng));
      double sum = 0;
      const uint32_t base = rng() % p.J;
      for (int k = 0; k < 4; ++k) {
        joints[4 * v + k] = (base + k) % p.J;  // neighbouring joints, as on a body
        weights[4 * v + k] = k < 1 + int(rng() % 4) ? 0.1 + std::abs(unit(rng)) : 0.0;
        sum += weights[4 * v + k];
      }
      for (int k = 0; k < 4; ++k) weights[4 * v + k] /= sum;
    }
    p.targets.assign(size_t(p.E) * 3 * p.V, 0.0);
    for (uint32_t e = 0; e < p.E; ++e)
      for (uint32_t v = 0; v < p.V; ++v)
        for (int k = 0; k < 4; ++k) {
          double x[3];
          rigmath::AffineTransformPoint(p.skin[e * p.J + joints[4 * v + k]].data(), &p.rest[3 * v], x);
          for (int c = 0; c < 3; ++c) p.targets[size_t(e) * 3 * p.V + 3 * v + c] += weights[4 * v + k] * x[c];
        }
    return p;
  }();
  return problem;
}

// Args: K, candidates (0: automatic, J: all joints).
void BM_WeightSolve(benchmark::State& state) {
  const Problem& p = GetProblem();
  fitter::WeightSolverOptions options;
  options.max_influences = uint32_t(state.range(0));
  options.candidates = uint32_t(state.range(1));
  fitter::WeightSolution solution;
#if defined(_OPENMP)
  omp_set_num_threads(1);
#endif
  for (auto _ : state) {
    if (!fitter::WeightSolver(options).Solve(p.view(), &solution).ok()) state.SkipWithError("solve failed");
    benchmark::DoNotOptimize(solution.weights.data());
  }
  state.counters["vertices/s"] = benchmark::Counter(double(p.V), benchmark::Counter::kIsIterationInvariantRate);
  state.counters["rmse"] = std::sqrt(solution.objective / (double(p.V) * p.E));
}
BENCHMARK(BM_WeightSolve)->ArgsProduct({{1, 2, 4, 8}, {0, 8, 19}})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
