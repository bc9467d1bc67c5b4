// SPDX-License-Identifier: MIT
// FitPipeline: the whole offline job on an example set, as stages run in
// order, each measured by the runtime on its baked rig:
//   1. initial weights  (FitInitialWeights)  the table's first row and the weight prior
//   2. weights          (FitWeights)         the constrained least squares per vertex
//   3. selection        (SelectFfd)          drivers, then the FFD configuration by held-out error
//   4. FFD              (FitFfd)             the lattice's coefficients: golden schedules and/or exact
//   5. refinement       (RefineJointly)      rounds of weights given the FFD, FFD given the weights
// FitExampleSet runs them all. Each stage takes the earlier stages' results,
// its own options and a progress callback, so a stage can be run (or re-run
// with other options) alone.
#pragma once

#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include "fitter/bake.h"
#include "fitter/ffd_fit.h"
#include "fitter/ffd_selection.h"
#include "fitter/region_ffd.h"
#include "fitter/weight_solver.h"
#include "formats/example_set.h"

namespace skinffd::fitter {

enum class FfdSolverKind { kNone, kGolden, kExact };

enum class InitialWeights {
  kFile,         // the rest glTF's JOINTS_0/WEIGHTS_0 (nearest joint where it has none)
  kNearestJoint  // rigid: each vertex bound to the joint whose bind-space origin is nearest
};

struct InitialWeightsOptions {
  InitialWeights kind = InitialWeights::kFile;
};

struct FfdSolveOptions {
  FfdSolverKind solver = FfdSolverKind::kExact;
  uint32_t sweeps = 2;   // golden: sweeps after "each alone"
  bool compare = false;  // also run the solver not chosen, for the result table
};

// Joint refinement: rounds of (weights given the FFD, FFD given the weights),
// each exact given the other, while the example RMSE falls by more than
// `tolerance` (relative). 0 rounds: off.
struct RefinementOptions {
  uint32_t rounds = 8;
  double tolerance = 1e-3;
  // Validated by the holdout poses (or the selection's interpolated poses),
  // the rounds also stop at the first that lowers their error by less than
  // this (relative): later ones only fit the examples closer.
  double holdout_tolerance = 0.005;
};

// Which coordinates of a joint's rotation DetectDrivers offers.
enum class DriverCoordinates {
  kEuler,       // the Euler angles x, y, z
  kSwingTwist,  // twist about the bone axis and the swing's two components (joints with a child)
  // Per joint, swing-twist where it moves fewer coordinates than Euler (a
  // coordinate moves when its range reaches min_range_rad), else Euler: a
  // hinge or a twist is one coordinate either way, but a quaternion-animated
  // joint spreads over more Euler angles than swing-twist coordinates.
  kAuto,
};

struct DriverDetectionOptions {
  DriverCoordinates coordinates = DriverCoordinates::kAuto;
  // A coordinate whose range over the examples is below this is dropped: its
  // joint barely moves, and a driver the examples cannot see only overfits.
  double min_range_rad = 2.0 * 3.14159265358979323846 / 180.0;
  // A joint's coordinate whose range is below this fraction of the joint's
  // largest is dropped: the joint's motion is mostly about its main axis, and
  // every extra driver on a region multiplies the solve's size.
  double secondary_fraction = 0.5;
  // Of two drivers whose regions meet (same joint, or one the other's parent
  // or sibling) and whose values over the examples correlate above this
  // (|Pearson r|), the one with the smaller range is dropped: the examples
  // cannot tell them apart, so the correction goes to the one that moves most.
  double max_correlation = 0.99;
};

struct DetectedDrivers {
  std::vector<DriverSpec> drivers;
  std::vector<std::string> dropped;  // one line per coordinate dropped, with why
};

struct FitOptions {
  // The initial weights: the first stage of the table and the weight prior.
  InitialWeightsOptions initial;
  WeightSolverOptions weights;
  std::vector<DriverSpec> drivers;  // empty: DetectDrivers with `detection`
  DriverDetectionOptions detection;
  // The corrective's configuration: each field fixed, or searched by
  // held-out error (ffd_selection.h).
  FfdSelectionOptions selection;
  RegionFfdOptions regions;  // when the layout is regions
  FfdSolveOptions ffd;
  RefinementOptions refinement;
};

struct StageReport {
  std::string name;
  double example_rmse = 0;  // model units, measured by the runtime on the baked rig
  double holdout_rmse = 0;  // NaN when the set has no holdout poses
  double seconds = 0;       // time of the stage's solve
  std::string note;
  // At the poses interpolated between the examples (FfdSelection::
  // interpolated_poses) when refinement is chosen by them; NaN otherwise.
  double interpolated_rmse = std::numeric_limits<double>::quiet_NaN();
};

struct InitialWeightsStage {
  uint32_t influences = 0;       // slots per vertex
  std::vector<uint32_t> joints;  // V*influences
  std::vector<double> weights;   // V*influences
  StageReport report;
};

// The examples as the weight solver takes them; refinement re-solves on them.
struct WeightExamples {
  std::vector<Affine3d> skin;   // E*J skin matrices, from the runtime's FK on the baked skeleton
  std::vector<double> targets;  // E*3V
  std::vector<uint32_t> neighbour_offsets, neighbours;  // mesh neighbours (CSR), only when smoothing
};

struct WeightStage {
  WeightSolverOptions options;  // as solved: max_influences at most the joint count
  WeightExamples examples;
  WeightSolution solution;
  BakedRig rig;  // the rest model with the fitted weights, no FFD
  StageReport report;
  // The fitted weights against the rest glTF's own (normalised) weights, when
  // it has them: per-vertex L1 distance sum_j |w_fit - w_file|, mean and max
  // over vertices (NaN without file weights).
  double weights_l1_mean = 0, weights_l1_max = 0;
};

struct SelectionStage {
  std::vector<DriverSpec> drivers;  // empty: no angle varies, so no FFD
  std::vector<std::string> dropped_drivers;  // DetectedDrivers::dropped
  FfdSelection selection;
  // The chosen configuration, ready to solve and bake.
  runtime::Lattice lattice{};
  std::vector<runtime::Driver> runtime_drivers;
  std::vector<float> keys;
  FfdRegularization regularization;
  uint32_t axes_mask = 7;
  FfdSupport support;
  double seconds = 0;
  // Regions (FfdLayout::kRegions): each region's configuration, chosen and
  // solved here; `options` as the regions were fitted with, for refinement.
  bool regional = false;
  RegionFfd regions;
  FfdSelectionOptions options;
  RegionFfdOptions region_options;
};

struct FfdStage {
  // Golden schedules (when run), then the exact solve (when run), in the
  // table's order.
  std::vector<StageReport> reports;
  BakedRig rig;              // the chosen solver's rig
  std::string chosen_stage;  // its report's name
  // The exact solve, which refinement continues from: its problem (on the
  // weight stage's rig) and coefficients; reports.back() is its report.
  bool solved_exact = false;
  FfdProblem problem;
  std::vector<double> coefficients;
  RegionFfd regions;  // regions: the solved regions instead of problem and coefficients
};

struct RefinementStage {
  std::vector<StageReport> rounds;  // every round run, the last possibly "not kept"
  // Whether the round kept is the lowest holdout RMSE, or the lowest RMSE at
  // the selection's interpolated poses (else the lowest example RMSE).
  bool by_holdout = false;
  bool by_interpolated = false;
  double exact_interpolated_rmse = std::numeric_limits<double>::quiet_NaN();  // the exact FFD's, by_interpolated
  // The round kept, when one beat the exact FFD solve: its name (empty when
  // none did), rig and weights.
  std::string chosen_stage;
  BakedRig rig;
  WeightSolution weight_solution;
};

struct FitResult {
  BakedRig rig;  // the chosen stage's rig
  std::vector<StageReport> stages;
  std::string chosen_stage;
  std::vector<DriverSpec> drivers;
  std::vector<std::string> dropped_drivers;
  runtime::Lattice lattice{};
  FfdSelection selection;
  // When the correctives are regional (then `lattice` and `selection.curve`
  // are unset): each region's choice and coefficients as first solved.
  RegionFfd regions;
  // Whether `regions` is the second regional fit, every region linear, kept
  // over the models chosen per region for its lower holdout error after
  // refinement (FitExampleSet).
  bool linear_regions_kept = false;
  double bbox_diagonal = 0;
  WeightSolution weight_solution;  // the chosen stage's weights
  // WeightStage::weights_l1_* of the weight stage.
  double weights_l1_mean = 0, weights_l1_max = 0;
};

// The drivers of a set when none are given: per joint, the coordinates its
// examples move (see DriverDetectionOptions). Cost O(E*J + D^2*E).
DetectedDrivers DetectDrivers(const formats::ExampleSet& set, const DriverDetectionOptions& options = {});

// "joint:coordinate", as --driver takes it.
std::string DriverName(const formats::RestModel& rest, const DriverSpec& spec);

// Rigid weights: every vertex on the joint whose bind-space origin
// (IBM_j^-1 * 0) is nearest; ties to the lower joint. One slot per vertex.
void NearestJointWeights(const formats::RestModel& rest, std::vector<uint32_t>* joints,
                         std::vector<double>* weights);

// The set can be fitted: it has examples, and not all in one pose (which
// could not tell the joints apart). Cost O(E*J).
Status CheckExampleSet(const formats::ExampleSet& set);
// What in a set the fit can use but a user should hear of: two examples in
// one pose (one mesh: the second adds nothing and leaks into validation;
// two meshes: averaged), a holdout pose that is an example's, an example in
// the rest pose whose mesh is not the rest mesh (correctives are zero at
// rest), rest vertices in no triangle (no lattice is placed around them).
// Cost O(E^2 J + V + T).
std::vector<std::string> ExampleSetWarnings(const formats::ExampleSet& set);
// Every driver in `drivers` moves across the examples (its coordinate is not
// the same in all of them); an error naming the first that does not.
Status CheckDriversMove(const formats::ExampleSet& set, std::span<const DriverSpec> drivers);
// Regional correctives are asked for only with the exact solver alone (the
// golden-section search, also run by --compare, fits one lattice). Cost O(1).
Status CheckLayoutFitsSolver(const FitOptions& options);

// Stage 1: the rest file's weights, or nearest-joint ones, baked and measured.
// Cost O(V*J) plus one runtime evaluation per pose.
Status FitInitialWeights(const formats::ExampleSet& set, const InitialWeightsOptions& options,
                         const ProgressFn& progress, InitialWeightsStage* stage);

// Stage 2: the weights fitted to the examples with `initial` as the prior
// (WeightSolver). Cost O(V*(E*J + E*C^2 + C^3)) for C candidate joints; the
// slowest stage on large meshes.
Status FitWeights(const formats::ExampleSet& set, const InitialWeightsStage& initial,
                  const WeightSolverOptions& options, const ProgressFn& progress, WeightStage* stage);

// Stage 3: the drivers (`drivers`, or DetectDrivers when empty) and the FFD
// configuration by held-out error on the weight stage's rig (ChooseFfd). Cost:
// one exact FFD solve per configuration, smoothness value and fold, bounded by
// the options' limits; nothing when every dimension is fixed.
Status SelectFfd(const formats::ExampleSet& set, const WeightStage& weights, std::span<const DriverSpec> drivers,
                 const DriverDetectionOptions& detection, const FfdSelectionOptions& options,
                 const ProgressFn& progress, SelectionStage* stage, const RegionFfdOptions& region_options = {});

// Stage 4: the FFD coefficients of the selected configuration with the
// weights fixed: golden-section schedules and/or the exact solve. Cost
// O(E*V*(K + s^2)) to build the problem (s control points felt per vertex),
// then one exact solve (FfdProblem::SolveExact), or per golden sweep one
// search per coefficient.
Status FitFfd(const formats::ExampleSet& set, const WeightStage& weights, const SelectionStage& selection,
              const FfdSolveOptions& options, const ProgressFn& progress, FfdStage* stage);

// Stage 5: joint refinement from the exact FFD solve (an error without it).
// Keeps the round with the lowest RMSE at the poses the selection validated
// on (the holdout poses, or its interpolated poses; more rounds can
// overfit), else the lowest example RMSE. Cost per round: one weight stage,
// one exact FFD solve and a runtime evaluation of those poses.
Status RefineJointly(const formats::ExampleSet& set, const InitialWeightsStage& initial, const WeightStage& weights,
                     const SelectionStage& selection, const FfdStage& ffd, const RefinementOptions& options,
                     const ProgressFn& progress, RefinementStage* stage);

// Every stage in order; the FFD stages only when options.ffd.solver is not
// kNone and some angle drives it, refinement only after the exact solve.
Status FitExampleSet(const formats::ExampleSet& set, const FitOptions& options, FitResult* result,
                     const ProgressFn& progress = {});

}  // namespace skinffd::fitter
