// FitPipeline: the whole offline job on an example set: weights, then the
// FFD lattice (its model, divisions and regularisation chosen by held-out
// error unless given), optional joint refinement, then the bake, with every
// stage's error measured by the runtime on the baked rig.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "fitter/bake.h"
#include "fitter/ffd_fit.h"
#include "fitter/ffd_selection.h"
#include "fitter/weight_solver.h"
#include "formats/example_set.h"

namespace skinffd::fitter {

enum class FfdSolverKind { kNone, kGolden, kExact };

enum class InitialWeights {
  kFile,         // the rest glTF's JOINTS_0/WEIGHTS_0 (nearest joint where it has none)
  kNearestJoint  // rigid: each vertex bound to the joint whose bind-space origin is nearest
};

struct FitOptions {
  WeightSolverOptions weights;
  // The initial weights: the first stage of the table and the weight prior.
  InitialWeights initial_weights = InitialWeights::kFile;
  // The corrective's configuration: each field fixed, or searched by
  // held-out error (ffd_selection.h).
  FfdSelectionOptions selection;
  FfdSolverKind solver = FfdSolverKind::kExact;
  uint32_t sweeps = 2;              // golden: sweeps after "each alone"
  std::vector<DriverSpec> drivers;  // empty: the joint angles that vary across examples
  // Joint refinement: rounds of (weights given the FFD, FFD given the
  // weights), each exact given the other, while the example RMSE falls by
  // more than `refine_tolerance` (relative). 0 rounds: off.
  uint32_t refine_rounds = 8;
  double refine_tolerance = 1e-3;
  bool compare = false;  // also run the solvers not chosen, for the result table
};

struct StageReport {
  std::string name;
  double example_rmse = 0;  // model units, measured by the runtime on the baked rig
  double holdout_rmse = 0;  // NaN when the set has no holdout poses
  double seconds = 0;       // time of the stage's solve
  std::string note;
};

struct FitResult {
  BakedRig rig;  // the chosen stage's rig
  std::vector<StageReport> stages;
  std::string chosen_stage;
  std::vector<DriverSpec> drivers;
  runtime::Lattice lattice{};
  FfdSelection selection;
  double bbox_diagonal = 0;
  WeightSolution weight_solution;
  // The fitted weights against the rest glTF's own (normalised) weights, when
  // it has them: per-vertex L1 distance sum_j |w_fit - w_file|, mean and max
  // over vertices (NaN without file weights).
  double weights_l1_mean = 0, weights_l1_max = 0;
};

// The joint angles that vary across the examples (range above 1e-4 rad).
std::vector<DriverSpec> DetectDrivers(const formats::ExampleSet& set);

// Rigid weights: every vertex on the joint whose bind-space origin
// (IBM_j^-1 * 0) is nearest; ties to the lower joint. One slot per vertex.
void NearestJointWeights(const formats::RestModel& rest, std::vector<uint32_t>* joints,
                         std::vector<double>* weights);

Status FitExampleSet(const formats::ExampleSet& set, const FitOptions& options, FitResult* result,
                     const ProgressFn& progress = {});

// The report as JSON text (options, drivers, lattice, selection curve, stages).
std::string FitReportJson(const formats::ExampleSet& set, const FitOptions& options, const FitResult& result);

// The stage table as aligned text, RMSE absolute and relative to the diagonal.
std::string FormatStageTable(const FitResult& result);

// The FFD selection curve as aligned text (empty when nothing was selected).
std::string FormatSelection(const FitResult& result);

}  // namespace skinffd::fitter
