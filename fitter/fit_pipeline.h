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
#include "fitter/weight_solver.h"
#include "formats/example_set.h"

namespace skinffd::fitter {

enum class FfdSolverKind { kNone, kGolden, kExact };
enum class FfdModelKind { kAuto, kLinear, kTable };
enum class LatticeBasisKind { kAuto, kBernstein, kBSpline };

enum class InitialWeights {
  kFile,         // the rest glTF's JOINTS_0/WEIGHTS_0 (nearest joint where it has none)
  kNearestJoint  // rigid: each vertex bound to the joint whose bind-space origin is nearest
};

struct DriverSpec {
  uint32_t joint = 0;
  uint32_t axis = 0;  // 0 = x, 1 = y, 2 = z
};

struct FitOptions {
  WeightSolverOptions weights;
  // The initial weights: the first stage of the table and the weight prior.
  InitialWeights initial_weights = InitialWeights::kFile;
  // Lattice divisions; {0, 0, 0}: chosen by held-out error (see ChooseFfd).
  std::array<uint32_t, 3> lattice_divisions{0, 0, 0};
  double lattice_padding = 0.01;  // of the bounding-box diagonal, each side
  LatticeBasisKind lattice_basis = LatticeBasisKind::kAuto;
  FfdSolverKind solver = FfdSolverKind::kExact;
  FfdModelKind ffd_model = FfdModelKind::kAuto;
  uint32_t sweeps = 2;              // golden: sweeps after "each alone"
  std::vector<DriverSpec> drivers;  // empty: the joint angles that vary across examples
  uint32_t axes_mask = 7;           // displacement axes fitted (bit 0 = x, 1 = y, 2 = z)
  double ffd_ridge = 1e-6;          // exact solve, see FfdRegularization
  double ffd_smoothness = -1;       // < 0: chosen by held-out error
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

// One configuration tried by the FFD model selection.
struct FfdCandidate {
  FfdModelKind model = FfdModelKind::kLinear;
  LatticeBasisKind basis = LatticeBasisKind::kBernstein;
  std::array<uint32_t, 3> divisions{1, 1, 1};
  double smoothness = 0;
  double validation_rmse = 0;  // holdout poses, or leave-one-example-out
  uint32_t control_points = 0;
  uint32_t basis_functions = 0;  // all drivers: runtime delta arrays (24 bytes/vertex each)
  uint32_t active_per_frame = 0;  // basis functions a frame evaluates (cost per vertex)
};

struct FfdSelection {
  std::string validation;  // "holdout poses" or "leave-one-example-out" or "none (fixed)"
  std::vector<FfdCandidate> curve;
  FfdCandidate chosen;
  std::string rule;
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

using ProgressFn = std::function<void(const std::string&)>;

// The joint angles that vary across the examples (range above 1e-4 rad).
std::vector<DriverSpec> DetectDrivers(const formats::ExampleSet& set);

// Rigid weights: every vertex on the joint whose bind-space origin
// (IBM_j^-1 * 0) is nearest; ties to the lower joint. One slot per vertex.
void NearestJointWeights(const formats::RestModel& rest, std::vector<uint32_t>* joints,
                         std::vector<double>* weights);

// An axis-aligned lattice around the rest mesh, padded on each side.
runtime::Lattice LatticeAroundMesh(const std::vector<double>& positions, std::array<uint32_t, 3> divisions,
                                   double padding, LatticeBasisKind basis = LatticeBasisKind::kBernstein);

// Divisions of "level" n for a box: n along its longest side, the others in
// proportion (at least 1).
std::array<uint32_t, 3> DivisionsForLevel(const std::vector<double>& positions, uint32_t level);

Status FitExampleSet(const formats::ExampleSet& set, const FitOptions& options, FitResult* result,
                     const ProgressFn& progress = {});

// The report as JSON text (options, drivers, lattice, selection curve, stages).
std::string FitReportJson(const formats::ExampleSet& set, const FitOptions& options, const FitResult& result);

// The stage table as aligned text, RMSE absolute and relative to the diagonal.
std::string FormatStageTable(const FitResult& result);

// The FFD selection curve as aligned text (empty when nothing was selected).
std::string FormatSelection(const FitResult& result);

}  // namespace skinffd::fitter
