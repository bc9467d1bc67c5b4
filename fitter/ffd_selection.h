// SPDX-License-Identifier: MIT
// FfdSelection: the corrective's configuration (driver model, lattice basis
// and divisions, smoothness) chosen by held-out error, with the weights fixed.
//
// Held-out error is measured the way the shipped rig would meet a pose it was
// not fitted to: each fold rebuilds the table drivers' keys from the fold's
// own examples, so a left-out pose is predicted by interpolating across the
// gap (or, beyond the end keys, by the end key's value, as the runtime does).
// A fold doubles the gap around what it leaves out, so it scores each
// left-out example at the shipped rig's spacing (ffd_selection.cpp,
// GapCorrectedTargets), and not beyond the fold's range.
// The validation (kAuto) is the manifest's holdout poses where it has some;
// else, where the examples vary along one driver only, poses interpolated
// between them (InterpolatedPoses: one in each gap, its target the examples'
// residuals interpolated by a cubic), so every gap is scored at the shipped
// spacing, the two at the ends too; else leave one example out (up to
// `FfdSelectionOptions::max_leave_one_out` examples), else k strided folds.
// Every fold is a sparse exact solve (ffd_fit.h) on the same assembled
// problem less the fold's examples.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "fitter/bake.h"
#include "fitter/ffd_fit.h"
#include "formats/example_set.h"
#include "runtime/rig.h"

namespace skinffd::fitter {

using ProgressFn = std::function<void(const std::string&)>;

// How the held-out error is measured. kAuto: the holdout poses when the set
// has them, else interpolated poses when the examples lie along one driver,
// else leave-one-example-out, else k-fold.
enum class ValidationKind { kAuto, kHoldout, kLeaveOneOut, kKFold, kInterpolated };

std::string DivisionsText(const std::array<uint32_t, 3>& divisions);  // "LxMxN"

// One coordinate of one joint's rotation (runtime::DriverCoordinate).
struct DriverSpec {
  uint32_t joint = 0;
  uint32_t axis = 0;  // 0 = x, 1 = y, 2 = z: the Euler axis, or the twist axis
  runtime::DriverCoordinate coordinate = runtime::DriverCoordinate::kEuler;
};

// How the correctives are laid out (fit_pipeline.h, region_ffd.h).
enum class FfdLayout {
  kOneLattice,  // one lattice around the mesh, every driver on it
  kRegions,     // one lattice per joint region (region_ffd.h)
  kAuto,        // regions when the drivers sit on two joints or more, else one lattice
};

struct FfdSelectionOptions {
  FfdLayout layout = FfdLayout::kAuto;
  // Each of these fixes one dimension of the search; nullopt/0/negative searches it.
  std::optional<runtime::DriverModel> model;
  std::optional<runtime::LatticeBasis> basis;
  std::array<uint32_t, 3> divisions{0, 0, 0};
  double smoothness = -1;
  double ridge = 1e-6;            // FfdRegularization::ridge
  double key_smoothness = 0;      // FfdRegularization::key_smoothness (not searched)
  double lattice_padding = 0.01;  // of the bounding-box diagonal, each side
  // Bind-space points (3 per point) the lattice is placed around and sized
  // for; empty: the rest mesh's triangles' (LatticeFramePositions).
  std::vector<double> lattice_around;
  // Held-out error over the vertices inside the lattice only, so that the
  // cost rule's tolerance is relative to the error the lattice can reduce
  // (a region's search; the rest of the mesh would swamp it).
  bool measure_inside_lattice = false;
  uint32_t axes_mask = 7;         // displacement axes fitted (bit 0 = x, 1 = y, 2 = z)
  // Where each driver's corrective may move the mesh (ffd_fit.h): by
  // default the flesh its joint bends, so a whole character's correctives
  // stay local (on one limb every driver's region is the limb).
  FfdSupport support{DriverSupport::kJointRegion};
  ValidationKind validation = ValidationKind::kAuto;
  uint32_t max_leave_one_out = 12;  // kAuto: more examples than this use k-fold
  uint32_t folds = 8;               // k of k-fold
  // Folds score each left-out example against the target it would have at
  // the shipped rig's key spacing (ffd_selection.cpp, GapCorrectedTargets),
  // not its own mesh: a fold doubles the gap around the example it leaves
  // out, and plain leave-one-out then favours lattices too coarse.
  bool gap_corrected_folds = true;
  // The cost rule: the cheapest configuration within this fraction of the
  // lowest held-out RMSE.
  double tolerance = 0.01;
  // The search over lattice levels stops when `flat_levels` levels in a row
  // lowered the best held-out RMSE by less than `tolerance`.
  uint32_t flat_levels = 2;
  // A model more than prune_factor * tolerance behind the best at one level
  // is not tried on finer lattices.
  double prune_factor = 5;
  // Enforced limits: a configuration whose normal matrix and factor would
  // exceed half of `memory_limit_bytes` is not solved (said in the curve;
  // half whatever the thread count, two solves at once, so the decision is
  // the same on every machine; the folds run as many at once as fit the
  // whole limit), and no new lattice starts once the configurations tried
  // pass `work_limit_seconds` of estimated work (FfdCandidate::work_seconds)
  // or the search has run `time_limit_seconds` by the clock (the first
  // lattice always runs, so any limit gives a result; the lattice that
  // passes a limit runs to its end). The work is counted from the problems'
  // sizes, not measured, so it stops the search at the same place on every
  // machine, at every load and thread count. The clock's limit, off by
  // default, does not.
  size_t memory_limit_bytes = size_t(2) << 30;
  double work_limit_seconds = 120;
  double time_limit_seconds = INFINITY;
};

// One configuration tried.
struct FfdCandidate {
  runtime::DriverModel model = runtime::DriverModel::kLinear;
  runtime::LatticeBasis basis = runtime::LatticeBasis::kBernstein;
  std::array<uint32_t, 3> divisions{1, 1, 1};
  double smoothness = 0;
  double validation_rmse = 0;  // the held-out error the choice is made by
  // Scoring only, never used by the choice: the configuration fitted on all
  // examples and measured on the holdout poses, when the set has them and
  // validation does not use them (the "hindsight" column). NaN otherwise.
  double holdout_rmse = 0;
  uint32_t control_points = 0;
  uint32_t basis_functions = 0;   // all drivers: runtime delta arrays (24 bytes/vertex each)
  uint32_t active_per_frame = 0;  // basis functions a frame evaluates (cost per vertex)
  uint64_t coefficients = 0;      // free coefficients solved
  uint64_t factor_nonzeros = 0;   // of the sparse Cholesky factor
  // Every fold and smoothness value of this lattice and model (the same on
  // each smoothness value's entry), and the lattice's build on the first
  // model tried on it: by the clock, and as the search's budget counts it,
  // in seconds of one core of the machine its cost model was fitted on
  // (EstimatedSeconds in ffd_selection.cpp: the factorisations' flops, the
  // coefficients, the lattice's build bytes).
  double seconds = 0;
  double work_seconds = 0;
  std::string skipped;            // why it was not solved (limits), empty when solved
};

struct FfdSelection {
  std::string validation;  // the rule, in words
  // The held-out error is the holdout poses' (validation kHoldout, or kAuto
  // on a set that has them), also when the configuration was fixed.
  bool by_holdout = false;
  std::vector<FfdCandidate> curve;
  FfdCandidate chosen;
  std::string rule;
  std::string stopped;  // why the search stopped
  double seconds = 0;
  double work_seconds = 0;  // the budget spent (FfdCandidate::work_seconds, summed)
  // The chosen configuration solved on all examples (what the exact FFD
  // stage would solve again), in the runtime's layout; empty when the
  // configuration was fixed by the options (nothing was solved).
  std::vector<double> chosen_coefficients;
  // The validation's poses when they were interpolated (InterpolatedPoses),
  // targets included, for the stages after it to be measured on; else empty.
  std::vector<formats::Example> interpolated_poses;
};

// The value `driver` reads from an example's pose, as the runtime reads it
// (float angles, runtime::DriverValueFromEuler).
float DriverValue(const formats::Pose& pose, const runtime::Driver& driver);
// The same for the coordinate a spec names (its model and keys do not enter).
float DriverValue(const formats::Pose& pose, const DriverSpec& spec);

// A table's keys from the angles it is fitted at: the distinct ones, sorted;
// past runtime::kMaxDriverKeys, that many of them evenly by rank, both ends
// and 0 (the rest angle) among them. Cost O(n log n).
std::vector<float> TableKeys(std::vector<float> angles);

// The runtime drivers for `specs` under `model`, every coefficient on lattice
// 0 with `control_points` control points: a table's keys are TableKeys of
// the angles of the examples marked in `use` (empty: all) as floats, what
// the runtime reads, and the rest angle 0. A driver with fewer than two keys
// stays linear.
void MakeDrivers(const std::vector<formats::Example>& examples, std::span<const DriverSpec> specs, runtime::DriverModel model,
                 uint32_t control_points, std::vector<runtime::Driver>* drivers, std::vector<float>* keys,
                 std::span<const uint8_t> use = {});

// Per rest vertex, whether some triangle uses it (every vertex when the mesh
// has no triangles). The lattices are placed around these, so that a stray
// point (a locator left in the mesh, in no triangle) does not stretch a
// lattice; such a point outside every lattice gets no corrective. Cost
// O(V + T).
std::vector<uint8_t> VerticesInTriangles(const formats::RestModel& rest);

// The points a lattice is placed around: `options.lattice_around`, or else
// the rest vertices some triangle uses (VerticesInTriangles).
std::vector<double> LatticeFramePositions(const formats::RestModel& rest, const FfdSelectionOptions& options);

// An axis-aligned lattice around `positions` (LatticeFramePositions: the
// rest mesh's triangles), padded on each side.
runtime::Lattice LatticeAroundMesh(const std::vector<double>& positions, std::array<uint32_t, 3> divisions,
                                   double padding, runtime::LatticeBasis basis = runtime::LatticeBasis::kBernstein);

// Divisions of "level" n for a box: n along its longest side, the others in
// proportion (at least 1).
std::array<uint32_t, 3> DivisionsForLevel(const std::vector<double>& positions, uint32_t level);

// Poses between the examples for validation, where the examples vary along
// the one driver of `specs` only (every other angle within a tenth of a
// degree, translations within a millionth of the mesh): one at the middle of
// each gap between examples adjacent in the driver's value, its joint angles
// the mean of theirs. Its target is its linear blend skinning by `weighted`
// plus the examples' residuals (target minus their skinning) interpolated in
// the driver's value by the polynomial through the nearest four examples
// (a cubic; through three, a quadratic). A table interpolates linearly
// between its keys, so these score the chord it cuts where holdout poses
// would; leave-one-out cannot score the gaps next to the end examples (the
// fold extrapolates). Otherwise empty, with `reason`. Cost: two runtime
// evaluations per example, O(E V).
Status InterpolatedPoses(const formats::ExampleSet& set, const BakedRig& weighted, std::span<const DriverSpec> specs,
                         std::vector<formats::Example>* poses, std::string* reason);

// Whether the validation `options` ask for can run on `set`: leave-one-out
// or k-fold asked for by name needs 3 examples (unless the configuration is
// fixed, when nothing is chosen). Checked by ChooseFfd, and before a fit.
Status CheckValidationCanRun(const formats::ExampleSet& set, const FfdSelectionOptions& options);

// Chooses the configuration by held-out error (see the top of this file);
// the rule among near-ties: fewest basis functions evaluated per frame, then
// fewest delta arrays, then fewest control points, then the lowest error.
// `progress` gets a line per configuration tried.
Status ChooseFfd(const formats::ExampleSet& set, const BakedRig& weighted, std::span<const DriverSpec> specs,
                 const FfdSelectionOptions& options, const ProgressFn& progress, FfdSelection* selection);

}  // namespace skinffd::fitter
