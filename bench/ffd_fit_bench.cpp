// SPDX-License-Identifier: MIT
// FFD fitting speed and memory, reference in the same run:
// - Solve/*: one exact solve of a configuration on twist-arm (assembly
//   included), the supernodal sparse block Cholesky (default) against the
//   dense Cholesky of the same normal equations (the previous path);
// - Selection: the default configuration search on twist-arm (validated by
//   4 poses interpolated between its 5 examples);
// - DefaultFit/*: `skinffd fit` with no flags, every stage, on twist-arm
//   (2,440 vertices) and tests/data/twist-arm-4k (4,000 vertices, holdout);
// - SelectionMemory/E: a 20-vertex mesh with E examples: the bytes the
//   selection holds (geometry, and normal equations plus factor).
#include <cmath>
#include <string>

#include <benchmark/benchmark.h>

#include "fitter/cli/cli_common.h"
#include "fitter/ffd_selection.h"
#include "fitter/fit_pipeline.h"
#include "formats/example_manifest.h"
#include "test_rigs.h"

namespace {

using namespace skinffd;

// twist-arm with fitted weights (no FFD), loaded once.
struct TwistArm {
  formats::ExampleSet set;
  fitter::BakedRig weighted;
  std::vector<fitter::DriverSpec> drivers;
};

const TwistArm& GetTwistArm() {
  static const TwistArm arm = [] {
    TwistArm a;
    if (!formats::ReadExampleSet(SKINFFD_SHARED_DATA "/twist-arm/examples.json", &a.set).ok()) std::abort();
    fitter::FitOptions options;
    options.ffd.solver = fitter::FfdSolverKind::kNone;
    fitter::FitResult result;
    if (!fitter::FitExampleSet(a.set, options, &result).ok()) std::abort();
    a.weighted = result.rig;
    a.drivers = fitter::DetectDrivers(a.set).drivers;
    return a;
  }();
  return arm;
}

// Args: model (0 linear, 1 table), level, dense (0/1).
void Solve(benchmark::State& state) {
  const TwistArm& arm = GetTwistArm();
  const auto model = state.range(0) ? runtime::DriverModel::kTable : runtime::DriverModel::kLinear;
  const auto d = fitter::DivisionsForLevel(arm.set.rest.positions, uint32_t(state.range(1)));
  const runtime::Lattice lattice =
      fitter::LatticeAroundMesh(arm.set.rest.positions, d, 0.01, runtime::LatticeBasis::kCubicBSpline);
  std::vector<runtime::Driver> drivers;
  std::vector<float> keys;
  fitter::MakeDrivers(arm.set.examples, arm.drivers, model, runtime::ControlPointCount(lattice), &drivers, &keys);
  fitter::FfdProblem problem;
  if (!fitter::FfdProblem::Build(arm.weighted, lattice, drivers, keys, arm.set.examples, 7, &problem).ok())
    state.SkipWithError("build failed");
  std::vector<double> c;
  size_t unknowns = 0;
  for (auto _ : state) {
    fitter::FfdNormalEquations normal;
    if (!problem.Assemble({}, false, &normal).ok()) state.SkipWithError("assembly failed");
    const fitter::FfdRegularization reg{1e-6, 1e-3, 0};
    const Status s = state.range(2) ? normal.SolveDense(reg, &c) : normal.Solve(reg, &c);
    if (!s.ok()) state.SkipWithError(s.message().c_str());
    unknowns = normal.unknowns();
    benchmark::DoNotOptimize(c.data());
  }
  state.counters["unknowns"] = double(unknowns);
  state.SetLabel(std::string(state.range(0) ? "table " : "linear ") + fitter::DivisionsText(d) +
                 (state.range(2) ? " dense" : " sparse"));
}
BENCHMARK(Solve)
    ->ArgsProduct({{0, 1}, {4, 8}, {0, 1}})
    ->ArgNames({"table", "level", "dense"})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(3);

void Selection(benchmark::State& state) {
  const TwistArm& arm = GetTwistArm();
  fitter::FfdSelection selection;
  for (auto _ : state) {
    if (!fitter::ChooseFfd(arm.set, arm.weighted, arm.drivers, {}, {}, &selection).ok())
      state.SkipWithError("selection failed");
  }
  state.counters["configurations"] = double(selection.curve.size());
  state.SetLabel("chose " + std::string(runtime::DriverModelName(selection.chosen.model)) + " " +
                 fitter::DivisionsText(selection.chosen.divisions));
}
BENCHMARK(Selection)->Unit(benchmark::kSecond)->Iterations(1);

// Arg 0: twist-arm (shared data), 1: tests/data/twist-arm-4k.
void DefaultFit(benchmark::State& state) {
  formats::ExampleSet set;
  const std::string path = state.range(0) == 0 ? SKINFFD_SHARED_DATA "/twist-arm/examples.json"
                                               : SKINFFD_TEST_DATA "/twist-arm-4k/examples.json";
  if (!formats::ReadExampleSet(path, &set).ok()) {
    state.SkipWithError("cannot read the example set");
    return;
  }
  fitter::FitResult result;
  for (auto _ : state)
    if (!fitter::FitExampleSet(set, fitter::FitOptions{}, &result).ok()) state.SkipWithError("fit failed");
  state.counters["vertices"] = set.rest.vertex_count();
  state.counters["selection_s"] = result.selection.seconds;
  state.SetLabel(std::string(state.range(0) == 0 ? "twist-arm" : "twist-arm-4k") + ", kept " + result.chosen_stage);
}
BENCHMARK(DefaultFit)->Arg(0)->Arg(1)->Unit(benchmark::kSecond)->Iterations(1);

// A 20-vertex mesh with E examples, its driver (a table) at 8 distinct
// angles, the other joints posed at random: the selection's memory.
// Counters: bytes of the problem's geometry per example, and of the
// largest normal equations plus factor.
void SelectionMemory(benchmark::State& state) {
  const uint32_t E = uint32_t(state.range(0));
  testing::SyntheticRigOptions o;
  o.vertices = 20;
  o.divisions = {1, 2, 1};
  o.bspline = true;
  const fitter::BakedRig truth = testing::MakeSyntheticBakedRig(o);
  const std::vector<formats::Example> examples = testing::ExamplesFromRig(
      truth, E, 0, [&](uint32_t e, std::vector<float>& euler) { euler[0] = -1.0f + 2.0f * float(e % 8) / 7.0f; });
  const fitter::DriverSpec spec{0, 0};
  size_t geometry = 0, normal_bytes = 0;
  for (auto _ : state) {
    for (uint32_t level : {1u, 2u, 4u, 8u}) {
      const auto d = fitter::DivisionsForLevel(std::vector<double>(truth.rest_positions.begin(), truth.rest_positions.end()), level);
      const runtime::Lattice lattice = fitter::LatticeAroundMesh(
          std::vector<double>(truth.rest_positions.begin(), truth.rest_positions.end()), d, 0.01,
          runtime::LatticeBasis::kCubicBSpline);
      std::vector<runtime::Driver> drivers;
      std::vector<float> keys;
      fitter::MakeDrivers(examples, std::span(&spec, 1), runtime::DriverModel::kTable,
                          runtime::ControlPointCount(lattice), &drivers, &keys);
      fitter::FfdProblem problem;
      if (!fitter::FfdProblem::Build(truth, lattice, drivers, keys, examples, 7, &problem).ok()) std::abort();
      fitter::FfdNormalEquations normal;
      if (!problem.Assemble({}, false, &normal).ok() || !normal.Analyze().ok()) std::abort();
      geometry = std::max(geometry, problem.geometry_bytes());
      normal_bytes = std::max(normal_bytes, normal.bytes());
    }
  }
  state.counters["geometry_B_per_example"] = double(geometry) / E;
  state.counters["normal_MiB"] = double(normal_bytes) / (1 << 20);
  state.counters["total_MiB"] = double(geometry + normal_bytes) / (1 << 20);
}
BENCHMARK(SelectionMemory)->Arg(10)->Arg(100)->Arg(1000)->Unit(benchmark::kMillisecond)->Iterations(1);

}  // namespace

int main(int argc, char** argv) {
  // As the skinffd program runs: the heap kept and backed by huge pages
  // (this may re-execute the benchmark with GLIBC_TUNABLES set).
  skinffd::cli::SetUpProcessForFitting(argv, true);
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
