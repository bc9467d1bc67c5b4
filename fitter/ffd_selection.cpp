// SPDX-License-Identifier: MIT
#include "fitter/ffd_selection.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <tuple>

#include <Eigen/QR>

#include <omp.h>

#include "fitter/ffd_fit.h"
#include "fitter/rig_error.h"

namespace skinffd::fitter {

std::string DivisionsText(const std::array<uint32_t, 3>& d) {
  return std::to_string(d[0]) + "x" + std::to_string(d[1]) + "x" + std::to_string(d[2]);
}

float DriverValue(const formats::Pose& pose, const runtime::Driver& driver) {
  const float euler[3] = {float(pose.euler_rad[3 * driver.joint]), float(pose.euler_rad[3 * driver.joint + 1]),
                          float(pose.euler_rad[3 * driver.joint + 2])};
  return runtime::DriverValueFromEuler(driver, euler);
}

float DriverValue(const formats::Pose& pose, const DriverSpec& spec) {
  runtime::Driver d;
  d.joint = spec.joint;
  d.axis = spec.axis;
  d.coordinate = spec.coordinate;
  return DriverValue(pose, d);
}

std::vector<float> TableKeys(std::vector<float> angles) {
  std::sort(angles.begin(), angles.end());
  angles.erase(std::unique(angles.begin(), angles.end()), angles.end());
  const size_t n = angles.size(), K = runtime::kMaxDriverKeys;
  if (n <= K) return angles;
  // Evenly by rank, the ends kept; the rest angle 0 kept too (it replaces
  // the chosen rank nearest its own), so the table still reads 0 at rest.
  std::vector<size_t> ranks(K);
  for (size_t i = 0; i < K; ++i) ranks[i] = (i * (n - 1) + (K - 1) / 2) / (K - 1);
  const size_t zero = size_t(std::lower_bound(angles.begin(), angles.end(), 0.0f) - angles.begin());
  if (zero < n && angles[zero] == 0.0f && !std::binary_search(ranks.begin(), ranks.end(), zero)) {
    size_t nearest = 1;  // never an end
    for (size_t i = 1; i + 1 < K; ++i)
      if (std::abs(double(ranks[i]) - double(zero)) < std::abs(double(ranks[nearest]) - double(zero))) nearest = i;
    ranks[nearest] = zero;
    std::sort(ranks.begin(), ranks.end());
  }
  std::vector<float> keys;
  for (size_t r : ranks) keys.push_back(angles[r]);
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  return keys;
}

void MakeDrivers(const std::vector<formats::Example>& examples, std::span<const DriverSpec> specs, runtime::DriverModel model,
                 uint32_t control_points, std::vector<runtime::Driver>* drivers, std::vector<float>* keys,
                 std::span<const uint8_t> use) {
  drivers->clear();
  keys->clear();
  uint32_t offset = 0;
  for (const DriverSpec& spec : specs) {
    runtime::Driver d;
    d.joint = spec.joint;
    d.axis = spec.axis;
    d.coordinate = spec.coordinate;
    d.coefficient_offset = offset;
    if (model == runtime::DriverModel::kTable) {
      std::vector<float> angles{0.0f};
      for (size_t e = 0; e < examples.size(); ++e)
        if (use.empty() || use[e]) angles.push_back(DriverValue(examples[e].pose, d));
      angles = TableKeys(std::move(angles));
      if (angles.size() >= 2) {
        d.model = runtime::DriverModel::kTable;
        d.key_offset = uint32_t(keys->size());
        d.key_count = uint32_t(angles.size());
        keys->insert(keys->end(), angles.begin(), angles.end());
      }
    }
    offset += 3 * control_points * runtime::DriverBasisCount(d);
    drivers->push_back(d);
  }
}

namespace {
// The axis-aligned bounds of 3-vectors.
void Bounds(const std::vector<double>& positions, double lo[3], double hi[3]) {
  for (int c = 0; c < 3; ++c) lo[c] = INFINITY, hi[c] = -INFINITY;
  for (size_t i = 0; i + 2 < positions.size(); i += 3)
    for (int c = 0; c < 3; ++c) {
      lo[c] = std::min(lo[c], positions[i + c]);
      hi[c] = std::max(hi[c], positions[i + c]);
    }
}
}  // namespace

std::vector<uint8_t> VerticesInTriangles(const formats::RestModel& rest) {
  const uint32_t V = rest.vertex_count();
  std::vector<uint8_t> in_triangle(V, rest.triangles.empty() ? 1 : 0);
  for (uint32_t v : rest.triangles)
    if (v < V) in_triangle[v] = 1;
  return in_triangle;
}

std::vector<double> LatticeFramePositions(const formats::RestModel& rest, const FfdSelectionOptions& options) {
  if (!options.lattice_around.empty()) return options.lattice_around;
  const std::vector<uint8_t> in_triangle = VerticesInTriangles(rest);
  std::vector<double> positions;
  positions.reserve(rest.positions.size());
  for (uint32_t v = 0; v < rest.vertex_count(); ++v)
    if (in_triangle[v]) positions.insert(positions.end(), &rest.positions[3 * size_t(v)], &rest.positions[3 * size_t(v)] + 3);
  return positions;
}

runtime::Lattice LatticeAroundMesh(const std::vector<double>& positions, std::array<uint32_t, 3> divisions,
                                   double padding, runtime::LatticeBasis basis) {
  double lo[3], hi[3];
  Bounds(positions, lo, hi);
  // Relative to the mesh (a 1e-6-unit model keeps its padding's share); the
  // absolute floor only for a mesh of one point.
  const double diagonal = BoundingBoxDiagonal(positions);
  const double pad = diagonal > 0 ? padding * diagonal : 1e-6;
  runtime::Lattice lattice{};
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) lattice.frame.m[r][c] = 0;
    lattice.frame.m[r][r] = float(hi[r] - lo[r] + 2 * pad);
    lattice.frame.m[r][3] = float(lo[r] - pad);
    lattice.divisions[r] = divisions[r];
  }
  lattice.basis = basis;
  return lattice;
}

std::array<uint32_t, 3> DivisionsForLevel(const std::vector<double>& positions, uint32_t level) {
  double lo[3], hi[3];
  Bounds(positions, lo, hi);
  const double longest = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-12});
  std::array<uint32_t, 3> d;
  for (int c = 0; c < 3; ++c)
    d[c] = std::clamp<uint32_t>(uint32_t(std::lround(level * (hi[c] - lo[c]) / longest)), 1,
                                runtime::kMaxLatticeDivisions);
  return d;
}

namespace {

using Clock = std::chrono::steady_clock;

// Bytes in MiB to 0.01 (a small limit is not "0 MiB").
std::string Mib(size_t bytes) {
  char text[32];
  std::snprintf(text, sizeof text, "%.2f MiB", double(bytes) / double(1 << 20));
  return text;
}

double SecondsSince(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

// One cross-validation fold: the examples fitted, and those it is measured on.
struct Fold {
  std::vector<uint8_t> train, eval;  // per example
  // Per example measured: the bind-space displacement it is scored against
  // (GapCorrectedTargets); empty: its own mesh.
  std::vector<std::vector<double>> targets;
};

// Gap-corrected folds. Leaving an example out doubles the gap between keys
// around it, and a table interpolates linearly across a gap, with an error
// that grows with the gap: scored against its own mesh, a fold measures the
// error at twice the shipped rig's key spacing, where smoother (coarser)
// lattices win (measured: on twist-wide-arm plain leave-one-out fell until
// 2x6x2 while the holdout poses kept falling to 3x12x3). So each left-out
// example is scored against the target it would have at the shipped
// spacing: the best any lattice could predict from the fold's examples,
// plus the example's deviation from that prediction times 1/4, the factor by
// which a smooth shape's deviation shrinks when the gap halves. Measured on
// twist-wide-arm's and flex-bulge-arm's examples (each left out alone, and
// with its two neighbours) the deviation shrank by 0.18 and 0.22 per halving,
// so 1/4 leans towards coarser lattices; a shape that changes faster than
// the examples sample it shrinks less, and the estimate then favours fine
// lattices too much. The target is the same for every model and lattice and
// uses no pose outside the fold.
//
// An example beyond the fold's key range (an end of leave-one-out) is not
// scored: the shipped rig is asked for poses inside its examples' range, and
// beyond the keys the fold holds its end key whatever the lattice, so that
// error measures the missing example and swamps the comparison (measured on
// twist-wide-arm: the chosen configuration's holdout RMSE 1.17x the hindsight
// best without them, 1.21x with them scored at their own mesh). A linear
// model's extrapolation is therefore not credited.

// What GapCorrectedTargets reads.
struct GapModel {
  const std::vector<formats::Example>* examples = nullptr;
  std::span<const DriverSpec> specs;
  std::vector<std::vector<double>> exact;  // per example, 3V: ExactDisplacements
};

// Linear interpolation's error at a gap's middle is h^2/8 times the shape's
// second derivative: halving the gap quarters it.
constexpr double kGapErrorScale = 0.25;

// Sets the fold's targets (Fold::targets): for each example it measures,
// the prediction from the fold's examples by a per-vertex table on their
// keys (no lattice: any displacement field), fitted to their exact
// displacements by least squares, which for examples on the keys is their
// linear interpolation across the gap, or the end key's value beyond it
// (what the runtime holds); plus kGapErrorScale times the example's
// deviation from it. Cost O(E F^2 + measured x neighbours x V).
void GapCorrectedTargets(const GapModel& g, Fold* fold) {
  const std::vector<formats::Example>& examples = *g.examples;
  const uint32_t E = uint32_t(examples.size());
  std::vector<runtime::Driver> drivers;
  std::vector<float> keys;
  MakeDrivers(examples, g.specs, runtime::DriverModel::kTable, 1, &drivers, &keys, fold->train);
  auto row = [&](uint32_t e, std::vector<double>* r) {
    r->clear();
    for (const runtime::Driver& d : drivers) {
      std::vector<double> a(runtime::DriverBasisCount(d));
      runtime::DriverBasisActivations<double>(d, keys.data(), double(DriverValue(examples[e].pose, d)), a.data());
      for (size_t i = 0; i < a.size(); ++i)  // a table's rest key stays zero
        if (d.model != runtime::DriverModel::kTable || keys[d.key_offset + i] != 0.0f) r->push_back(a[i]);
    }
  };
  std::vector<uint32_t> train;
  for (uint32_t e = 0; e < E; ++e)
    if (fold->train[e]) train.push_back(e);
  std::vector<double> r;
  row(0, &r);
  const Eigen::Index F = Eigen::Index(r.size());
  if (F == 0 || train.empty()) return;  // nothing predicts: each example is scored at its own mesh
  Eigen::MatrixXd H(Eigen::Index(train.size()), F);
  for (size_t t = 0; t < train.size(); ++t) {
    row(train[t], &r);
    H.row(Eigen::Index(t)) = Eigen::Map<const Eigen::RowVectorXd>(r.data(), F);
  }
  const Eigen::MatrixXd pinv = H.completeOrthogonalDecomposition().pseudoInverse();  // F x train
  fold->targets.assign(E, {});
  for (uint32_t m = 0; m < E; ++m) {
    if (!fold->eval[m]) continue;
    bool beyond = false;
    for (const runtime::Driver& d : drivers) {
      const float value = DriverValue(examples[m].pose, d);
      if (d.model == runtime::DriverModel::kTable &&
          (value < keys[d.key_offset] || value > keys[d.key_offset + d.key_count - 1]))
        beyond = true;
    }
    if (beyond) {  // not scored (see "Gap-corrected folds" above)
      fold->eval[m] = 0;
      continue;
    }
    row(m, &r);
    const Eigen::VectorXd w = pinv.transpose() * Eigen::Map<const Eigen::VectorXd>(r.data(), F);
    std::vector<double>& target = fold->targets[m];
    target.assign(g.exact[m].size(), 0.0);
    for (size_t t = 0; t < train.size(); ++t) {
      if (std::abs(w[Eigen::Index(t)]) < 1e-12) continue;  // a table's prediction uses its two neighbours
      for (size_t x = 0; x < target.size(); ++x) target[x] += w[Eigen::Index(t)] * g.exact[train[t]][x];
    }
    for (size_t x = 0; x < target.size(); ++x) target[x] += kGapErrorScale * (g.exact[m][x] - target[x]);
  }
}

}  // namespace

// On the generated arm sets (tests/data) the cubic predicted each holdout
// pose's residual with 0.05-0.3 of the error of the linear prediction from
// its two neighbours (measured per pose, README "Selection that
// generalises").
Status InterpolatedPoses(const formats::ExampleSet& set, const BakedRig& weighted, std::span<const DriverSpec> specs,
                         std::vector<formats::Example>* poses, std::string* reason) {
  poses->clear();
  if (specs.size() != 1) {
    *reason = std::to_string(specs.size()) + " drivers (interpolated poses need one)";
    return Status::Ok();
  }
  runtime::Driver d;
  d.joint = specs[0].joint, d.axis = specs[0].axis, d.coordinate = specs[0].coordinate;
  const uint32_t E = uint32_t(set.examples.size());
  if (E < 3) {
    *reason = "fewer than 3 examples";
    return Status::Ok();
  }
  // Along one driver: the driver joint's other two coordinates (of the
  // driver's kind: Euler angles, or twist and swing), every other joint's
  // angles and every translation the same in all examples (a tenth of a
  // degree; a millionth of the mesh's size), so the residuals vary with the
  // driver alone.
  const formats::Pose& first_pose = set.examples[0].pose;
  const double translation_tolerance = 1e-6 * BoundingBoxDiagonal(set.rest.positions);
  constexpr double kAngleTolerance = 1.75e-3;
  auto joint_name = [&](size_t j) {
    if (j < set.rest.joints.size()) return set.rest.joints[j].name;
    std::string name = "#";
    name += std::to_string(j);
    return name;
  };
  std::vector<runtime::Driver> siblings;  // the driver joint's other coordinates
  for (uint32_t c = 0; c < 3; ++c) {
    runtime::Driver other = d;
    if (d.coordinate == runtime::DriverCoordinate::kEuler) {
      if (c == d.axis) continue;
      other.axis = c;
    } else {
      const runtime::DriverCoordinate kinds[3] = {runtime::DriverCoordinate::kTwist, runtime::DriverCoordinate::kSwingA,
                                                  runtime::DriverCoordinate::kSwingB};
      if (kinds[c] == d.coordinate) continue;
      other.coordinate = kinds[c];
    }
    siblings.push_back(other);
  }
  for (const formats::Example& ex : set.examples) {
    for (const runtime::Driver& other : siblings)
      if (std::abs(DriverValue(ex.pose, other) - DriverValue(first_pose, other)) > kAngleTolerance) {
        *reason = "joint " + joint_name(d.joint) + " also turns about another axis";
        return Status::Ok();
      }
    for (size_t i = 0; i < ex.pose.euler_rad.size(); ++i)
      if (i / 3 != d.joint && std::abs(ex.pose.euler_rad[i] - first_pose.euler_rad[i]) > kAngleTolerance) {
        *reason = "joint " + joint_name(i / 3) + " also moves";
        return Status::Ok();
      }
    for (size_t i = 0; i < ex.pose.translations.size(); ++i)
      if (std::abs(ex.pose.translations[i] - first_pose.translations[i]) > translation_tolerance) {
        *reason = "joint " + joint_name(i / 3) + " also moves";
        return Status::Ok();
      }
  }
  std::vector<std::pair<double, uint32_t>> order;
  for (uint32_t e = 0; e < E; ++e) order.push_back({double(DriverValue(set.examples[e].pose, d)), e});
  std::sort(order.begin(), order.end());
  // Examples (nearly) at one value would make the polynomial's weights huge.
  const double span = order.back().first - order.front().first;
  for (size_t i = 1; i < order.size(); ++i)
    if (!(order[i].first - order[i - 1].first > 1e-3 * span)) {
      *reason = "two examples at (nearly) one driver value";
      return Status::Ok();
    }
  // The skinning alone (a correction the rig may hold is what is fitted).
  runtime::Rig skinning = weighted.view();
  skinning.lattices = {}, skinning.drivers = {}, skinning.driver_keys = {}, skinning.coefficients = {};
  std::unique_ptr<runtime::Deformer> deformer;
  SKINFFD_RETURN_IF_ERROR(runtime::Deformer::Create(skinning, &deformer));
  RigErrorReport unused;
  std::vector<std::vector<float>> skinned;  // at the examples' poses
  SKINFFD_RETURN_IF_ERROR(MeasureRigError(*deformer, set.examples, &unused, &skinned));
  for (size_t k = 0; k + 1 < order.size(); ++k) {
    const formats::Example& a = set.examples[order[k].second];
    const formats::Example& b = set.examples[order[k + 1].second];
    formats::Example mid;
    mid.name = "between " + a.name + " and " + b.name;
    mid.pose = a.pose;
    for (size_t i = 0; i < mid.pose.euler_rad.size(); ++i)
      mid.pose.euler_rad[i] = 0.5 * (a.pose.euler_rad[i] + b.pose.euler_rad[i]);
    for (size_t i = 0; i < mid.pose.translations.size(); ++i)
      mid.pose.translations[i] = 0.5 * (a.pose.translations[i] + b.pose.translations[i]);
    mid.positions.assign(a.positions.size(), 0.0);
    poses->push_back(std::move(mid));
  }
  // The mean of two poses that differ in one coordinate is the middle of
  // its gap (up to a wrap at half a turn, or a swing that moves two Euler
  // angles at once: then not used).
  for (size_t k = 0; k + 1 < order.size(); ++k) {
    const double t = double(DriverValue((*poses)[k].pose, d)), gap = order[k + 1].first - order[k].first;
    if (!(std::abs(t - 0.5 * (order[k].first + order[k + 1].first)) < 0.05 * gap)) {
      *reason = "the mean of two neighbouring examples' poses is not the middle of their gap";
      poses->clear();
      return Status::Ok();
    }
  }
  std::vector<std::vector<float>> skinned_mid;
  SKINFFD_RETURN_IF_ERROR(MeasureRigError(*deformer, *poses, &unused, &skinned_mid));
  const size_t window = std::min<size_t>(4, order.size());
  for (size_t k = 0; k + 1 < order.size(); ++k) {
    formats::Example& mid = (*poses)[k];
    const double t = double(DriverValue(mid.pose, d));
    // The window of nearest examples around the gap, inside the range.
    const size_t first = std::min(k > 0 ? k - 1 : 0, order.size() - window);
    for (size_t x = 0; x < mid.positions.size(); ++x) mid.positions[x] = skinned_mid[k][x];
    for (size_t i = first; i < first + window; ++i) {
      double lagrange = 1;
      for (size_t j = first; j < first + window; ++j)
        if (j != i) lagrange *= (t - order[j].first) / (order[i].first - order[j].first);
      const uint32_t e = order[i].second;
      const std::vector<double>& target = set.examples[e].positions;
      for (size_t x = 0; x < mid.positions.size(); ++x) mid.positions[x] += lagrange * (target[x] - skinned[e][x]);
    }
  }
  return Status::Ok();
}

namespace {

// The search's cost model, what its work budget counts: seconds of one core
// of the machine it was fitted on (AMD EPYC, 2 vCPU KVM guest, 2026-12),
// estimated from what a configuration's problems are, never from a clock.
// Fitted by least squares on relative error to 351 configurations of the
// Cesium Man walk's region searches (one thread, no budget): a
// configuration within 13% (median) and 1.8x (90th percentile), the 153 s
// they took in all within 7%. Three terms: each numeric factorisation
// (CHOLMOD's flop count; one per smoothness value, and per fold), each
// coefficient assembled (right-hand sides, solutions, the objective's
// passes), and each byte of the lattice's problems built
// (FfdBuildBytesBound: the support, the examples' basis values).
constexpr double kSecondsPerFlop = 3.5e-11;
constexpr double kSecondsPerCoefficient = 3.6e-6;
constexpr double kSecondsPerBuildByte = 3.8e-10;

double EstimatedSeconds(double factor_flops, size_t factorisations, uint64_t coefficients) {
  return kSecondsPerFlop * factor_flops * double(factorisations) + kSecondsPerCoefficient * double(coefficients);
}

// The memory limit's share one configuration's solve may hold, the same on
// every machine (Evaluate).
constexpr size_t kSolvesAtOnce = 2;

// Held-out squared error of one (lattice, model) per smoothness value,
// summed over the folds, and the hindsight column.
struct Evaluation {
  std::vector<double> validation_sq, holdout_sq;
  std::vector<std::vector<double>> solutions;  // per smoothness value: the fit on all examples
  double validation_count = 0, holdout_count = 0;  // vertex-poses measured
  uint64_t coefficients = 0, factor_nonzeros = 0;
  double work_seconds = 0;  // EstimatedSeconds of every fold and smoothness value
  std::string skipped;
};

// Fits every fold for every smoothness value. The fit on all examples comes
// first: it gives the holdout error (validation by holdout poses, or the
// hindsight column), the regularisation scales every fold uses, and the
// blocks' solutions that folds whose left-out examples do not touch them
// reuse. Folds then run in parallel, each on its own copy of the problem (the
// geometry is shared) with the drivers' keys rebuilt from the fold's own
// examples; sums are taken in fold order, so the result does not depend on
// the thread count.
Status Evaluate(const formats::ExampleSet& set, const FfdProblem& train, const FfdProblem* holdout,
                const FfdProblem* interpolated, std::span<const DriverSpec> specs, runtime::DriverModel model,
                const FfdSelectionOptions& options, const std::vector<Fold>& folds, bool by_holdout,
                const std::vector<double>& smoothness, Evaluation* out) {
  const uint32_t P = train.control_point_count(), V = set.rest.vertex_count();
  const size_t S = smoothness.size();
  const bool couple_keys = options.key_smoothness > 0;
  // Whether a configuration fits is decided against a fixed share of the
  // memory limit, not the thread count's, so that it is the same on every
  // machine; the folds then run as many at once as fit the whole limit.
  const size_t budget = options.memory_limit_bytes / kSolvesAtOnce;
  auto over_budget = [&](const FfdNormalEquations& normal) {
    return "normal equations and factors need " + Mib(normal.bytes()) + ", over " + Mib(budget) +
           " (half the memory limit)";
  };
  size_t largest_bytes = 1;  // the fit on all examples': no fold's is larger (a subset of its examples)

  FfdSolutionCache cache;
  FfdScales scales;
  out->holdout_sq.assign(S, std::numeric_limits<double>::quiet_NaN());
  {
    std::vector<runtime::Driver> drivers;
    std::vector<float> keys;
    MakeDrivers(set.examples, specs, model, P, &drivers, &keys);
    FfdProblem problem = train;
    SKINFFD_RETURN_IF_ERROR(problem.SetDrivers(drivers, keys, options.axes_mask, options.support));
    FfdProblem measure, between;
    if (holdout != nullptr) {
      measure = *holdout;
      SKINFFD_RETURN_IF_ERROR(measure.SetDrivers(drivers, keys, options.axes_mask, options.support));
    }
    if (interpolated != nullptr) {
      between = *interpolated;
      SKINFFD_RETURN_IF_ERROR(between.SetDrivers(drivers, keys, options.axes_mask, options.support));
      out->validation_sq.assign(S, INFINITY);
    }
    FfdNormalEquations normal;
    SKINFFD_RETURN_IF_ERROR(problem.Assemble({}, couple_keys, &normal, nullptr, nullptr, budget));
    out->coefficients = normal.unknowns();
    if (!normal.over_limit()) SKINFFD_RETURN_IF_ERROR(normal.Analyze());
    out->factor_nonzeros = normal.factor_nonzeros();
    out->work_seconds = EstimatedSeconds(0, 0, out->coefficients);
    if (normal.bytes() > budget) {
      out->skipped = over_budget(normal);
      return Status::Ok();
    }
    out->work_seconds = EstimatedSeconds(normal.factor_flops(), S, out->coefficients);
    largest_bytes = std::max<size_t>(normal.bytes(), 1);
    scales = {normal.data_scale(), normal.smooth_scale(), normal.key_scale()};
    out->solutions.assign(S, {});
    for (size_t i = 0; i < S; ++i) {
      std::vector<double>& c = out->solutions[i];
      if (!normal.Solve({options.ridge, smoothness[i], options.key_smoothness}, &c, &cache).ok()) {
        c.clear();
        continue;
      }
      if (holdout != nullptr) out->holdout_sq[i] = measure.Objective(c, {}, options.measure_inside_lattice);
      if (interpolated != nullptr) out->validation_sq[i] = between.Objective(c, {}, options.measure_inside_lattice);
    }
    const double measured = options.measure_inside_lattice ? double(train.inside_count()) : double(V);
    out->holdout_count = holdout != nullptr ? measured * set.holdout.size() : 0;
    if (interpolated != nullptr) {
      out->validation_count = measured * interpolated->example_count();
      return Status::Ok();
    }
  }
  if (by_holdout) {
    out->validation_sq = out->holdout_sq;
    for (double& x : out->validation_sq)
      if (!std::isfinite(x)) x = INFINITY;
    out->validation_count = out->holdout_count;
    return Status::Ok();
  }

  std::vector<std::vector<double>> error(folds.size(), std::vector<double>(S, INFINITY));
  std::vector<double> work(folds.size(), 0.0);
  std::vector<Status> status(folds.size(), Status::Ok());
  std::vector<std::string> skipped(folds.size());
  const size_t max_threads = size_t(std::max(omp_get_max_threads(), 1));
  const int fold_threads = int(std::clamp<size_t>(options.memory_limit_bytes / largest_bytes, 1, max_threads));
#pragma omp parallel for schedule(dynamic, 1) num_threads(fold_threads)
  for (int64_t r = 0; r < int64_t(folds.size()); ++r) {
    const Fold& fold = folds[r];
    std::vector<runtime::Driver> drivers;
    std::vector<float> keys;
    MakeDrivers(set.examples, specs, model, P, &drivers, &keys, fold.train);
    FfdProblem problem = train;
    Status s = problem.SetDrivers(drivers, keys, options.axes_mask, options.support);
    FfdNormalEquations normal;
    if (s.ok()) s = problem.Assemble(fold.train, couple_keys, &normal, &scales, &cache, budget);
    if (!s.ok()) {
      status[r] = std::move(s);
      continue;
    }
    if (normal.bytes() > budget) {  // before Analyze: the matrices alone
      skipped[r] = over_budget(normal);
      continue;
    }
    std::vector<double> c;
    work[r] = EstimatedSeconds(0, 0, normal.unknowns());
    for (size_t i = 0; i < S; ++i) {
      // Left INFINITY when it cannot be solved: the configuration loses.
      if (!normal.Solve({options.ridge, smoothness[i], options.key_smoothness}, &c).ok()) break;
      work[r] = EstimatedSeconds(normal.factor_flops(), i + 1, normal.unknowns());
      if (fold.targets.empty()) {
        error[r][i] = problem.Objective(c, fold.eval, options.measure_inside_lattice);
        continue;
      }
      error[r][i] = 0;
      for (uint32_t e = 0; e < uint32_t(fold.eval.size()); ++e)
        if (fold.eval[e]) error[r][i] += problem.ObjectiveAgainst(e, c, fold.targets[e], options.measure_inside_lattice);
    }
  }
  for (size_t r = 0; r < folds.size(); ++r) {
    SKINFFD_RETURN_IF_ERROR(status[r]);
    out->work_seconds += work[r];
  }
  for (size_t r = 0; r < folds.size(); ++r) {
    if (!skipped[r].empty()) {
      out->skipped = skipped[r];
      return Status::Ok();
    }
  }
  out->validation_sq.assign(S, 0.0);
  for (size_t r = 0; r < folds.size(); ++r) {
    for (size_t i = 0; i < S; ++i) out->validation_sq[i] += error[r][i];
    const double measured = options.measure_inside_lattice ? double(train.inside_count()) : double(V);
    out->validation_count += measured * std::count(folds[r].eval.begin(), folds[r].eval.end(), uint8_t(1));
  }
  return Status::Ok();
}

std::string Seconds(double s) {
  char text[32];
  std::snprintf(text, sizeof text, s < 10 ? "%.1f s" : "%.0f s", s);
  return text;
}

std::string LimitsText(const FfdSelectionOptions& options) {
  std::string text = std::to_string(options.memory_limit_bytes >> 20) + " MiB, " +
                     Seconds(options.work_limit_seconds) + " of estimated work";
  if (std::isfinite(options.time_limit_seconds)) text += ", " + Seconds(options.time_limit_seconds) + " by the clock";
  return text;
}

}  // namespace

namespace {

// The validation ChooseFfd scores by: options.validation, or for kAuto the
// holdout poses where the set has some; else poses interpolated between the
// examples where they lie along one driver; else leave-one-out up to
// max_leave_one_out examples, k-fold beyond. `between` gets the interpolated
// poses whenever they were made (refinement is validated by them too),
// `not_interpolated` why none could be.
Status ResolveValidation(const formats::ExampleSet& set, const BakedRig& weighted, std::span<const DriverSpec> specs,
                         const FfdSelectionOptions& options, ValidationKind* kind,
                         std::vector<formats::Example>* between, std::string* not_interpolated) {
  const bool has_holdout = !set.holdout.empty();
  *kind = options.validation;
  if (*kind == ValidationKind::kInterpolated || (*kind == ValidationKind::kAuto && !has_holdout)) {
    SKINFFD_RETURN_IF_ERROR(InterpolatedPoses(set, weighted, specs, between, not_interpolated));
    if (*kind == ValidationKind::kInterpolated && between->empty())
      return Status::Error(set.manifest_path + ": validation by interpolated poses was asked for, but " +
                           *not_interpolated);
    if (!between->empty()) *kind = ValidationKind::kInterpolated;
  }
  if (*kind == ValidationKind::kAuto)
    *kind = has_holdout ? ValidationKind::kHoldout
                        : (set.examples.size() <= options.max_leave_one_out ? ValidationKind::kLeaveOneOut
                                                                            : ValidationKind::kKFold);
  if (*kind == ValidationKind::kHoldout && !has_holdout)
    return Status::Error(set.manifest_path + ": validation by holdout poses was asked for, but the set has none");
  return Status::Ok();
}

// What building `lattice`'s problems would take, over the memory limit: an
// error naming the lattice, else Ok. Cost O(1).
Status CheckBuildBytes(const runtime::Lattice& lattice, size_t bound, size_t limit) {
  if (bound <= limit) return Status::Ok();
  const std::array<uint32_t, 3> divisions{lattice.divisions[0], lattice.divisions[1], lattice.divisions[2]};
  const bool bernstein = lattice.basis == runtime::LatticeBasis::kBernstein;
  return Status::Error("FFD " + std::string(runtime::LatticeBasisName(lattice.basis)) + " lattice " +
                       DivisionsText(divisions) + ": its problem needs up to " + Mib(bound) +
                       " to build, over the memory limit of " + Mib(limit) + " (--memory-limit" +
                       (bernstein ? "; a B-spline lattice's support grows far less)" : "; or fewer divisions)"));
}

// The cross-validation folds of leave-one-out (k = E) or k-fold: strided,
// so each spans the examples' range.
std::vector<Fold> StridedFolds(uint32_t E, uint32_t k) {
  std::vector<Fold> folds;
  for (uint32_t f = 0; f < k; ++f) {
    Fold fold{std::vector<uint8_t>(E, 1), std::vector<uint8_t>(E, 0), {}};
    for (uint32_t e = f; e < E; e += k) fold.train[e] = 0, fold.eval[e] = 1;
    folds.push_back(std::move(fold));
  }
  return folds;
}

// Scores each fold's left-out examples at the shipped key spacing
// (GapCorrectedTargets, on the exact displacements of `train`'s examples:
// they do not depend on the lattice, so this runs once) and drops the folds
// left with nothing to score; when no example can be so scored (many
// drivers: every example is an end of some driver's range), keeps the plain
// folds. Appends what it did to `validation`.
void GapCorrectFolds(const FfdProblem& train, const formats::ExampleSet& set, std::span<const DriverSpec> specs,
                     std::vector<Fold>* folds, std::string* validation) {
  const uint32_t E = uint32_t(set.examples.size());
  GapModel g{&set.examples, specs, std::vector<std::vector<double>>(E)};
  for (uint32_t e = 0; e < E; ++e) train.ExactDisplacements(e, &g.exact[e]);
  const std::vector<Fold> plain = *folds;
  size_t scored = 0, left_out = 0;
  for (Fold& fold : *folds) {
    left_out += size_t(std::count(fold.eval.begin(), fold.eval.end(), uint8_t(1)));
    GapCorrectedTargets(g, &fold);
    scored += size_t(std::count(fold.eval.begin(), fold.eval.end(), uint8_t(1)));
  }
  if (scored == 0) {
    *folds = plain;
    *validation += "; every left-out example lies beyond its fold's range: each scored at its own mesh";
    return;
  }
  *validation += "; each left-out example scored at the shipped key spacing (its deviation from its neighbours' "
                 "interpolation quartered)";
  if (scored < left_out)
    *validation += ", " + std::to_string(left_out - scored) + " of " + std::to_string(left_out) +
                   " beyond their fold's range not scored";
  folds->erase(std::remove_if(folds->begin(), folds->end(),
                              [](const Fold& f) { return std::find(f.eval.begin(), f.eval.end(), uint8_t(1)) == f.eval.end(); }),
               folds->end());
}

// The lattice levels: n divisions along the longest side (see
// DivisionsForLevel), rising until the curve flattens. Bernstein lattices
// are global polynomials of degree n: beyond 6 they only ring.
constexpr uint32_t kLevels[] = {1, 2, 3, 4, 6, 8, 12, 16, 24, 32};
constexpr uint32_t kMaxBernsteinLevel = 6;

// The divisions of the first level after level index `at` whose divisions
// differ from `d`, or `d` when there is none (the last, or Bernstein's).
std::array<uint32_t, 3> NextDivisions(const std::vector<double>& around, size_t at, const std::array<uint32_t, 3>& d,
                                      runtime::LatticeBasis basis) {
  for (size_t x = at + 1; x < std::size(kLevels); ++x) {
    if (basis == runtime::LatticeBasis::kBernstein && kLevels[x] > kMaxBernsteinLevel) break;
    const std::array<uint32_t, 3> next = DivisionsForLevel(around, std::min(kLevels[x], runtime::kMaxLatticeDivisions));
    if (next != d) return next;
  }
  return d;
}

// The search's choice: the cheapest configuration (basis functions per
// frame, basis functions, control points, then error) within the tolerance
// of the lowest held-out RMSE `best` (or `tie`).
const FfdCandidate* Cheapest(const std::vector<FfdCandidate>& curve, double best, double tolerance, double tie) {
  const FfdCandidate* chosen = nullptr;
  auto cheaper = [](const FfdCandidate& a, const FfdCandidate& b) {
    return std::tuple(a.active_per_frame, a.basis_functions, a.control_points, a.validation_rmse) <
           std::tuple(b.active_per_frame, b.basis_functions, b.control_points, b.validation_rmse);
  };
  for (const FfdCandidate& c : curve)
    if (c.validation_rmse <= best * (1 + tolerance) + tie && (chosen == nullptr || cheaper(c, *chosen))) chosen = &c;
  return chosen;
}

// The configuration when there is nothing to choose (every option given,
// `fixed`) or nothing to choose by (fewer than 3 examples, no holdout): the
// first model, basis and smoothness value, and the given divisions (else
// level 3's), once its problem is known to fit the memory limit.
Status ChooseFixed(bool fixed, const std::vector<double>& around, uint32_t V, uint32_t E, runtime::DriverModel model,
                   runtime::LatticeBasis basis, double smoothness, const FfdSelectionOptions& options,
                   FfdSelection* selection) {
  selection->validation = fixed ? "none (fixed by options)" : "none (fewer than 3 examples and no holdout)";
  if (!selection->interpolated_poses.empty())
    selection->validation += "; refinement validated by " + std::to_string(selection->interpolated_poses.size()) +
                             " poses interpolated between the examples";
  FfdCandidate& c = selection->chosen;
  c.model = model;
  c.divisions = options.divisions[0] != 0 ? options.divisions : DivisionsForLevel(around, 3);
  c.smoothness = smoothness < 0 ? 0.0 : smoothness;
  c.basis = basis;
  selection->rule = "as given";
  const runtime::Lattice lattice = LatticeAroundMesh(around, c.divisions, options.lattice_padding, c.basis);
  return CheckBuildBytes(lattice, FfdBuildBytesBound(lattice, V, E), options.memory_limit_bytes);
}

// The folds of leave-one-out (E of them) or k-fold (k within [2, E]); none
// for validation by poses (holdout or interpolated).
std::vector<Fold> ValidationFolds(ValidationKind kind, uint32_t E, uint32_t k) {
  if (kind == ValidationKind::kLeaveOneOut) return StridedFolds(E, E);
  if (kind == ValidationKind::kKFold) return StridedFolds(E, std::clamp(k, 2u, E));
  return {};
}

// The report's line on how the search scores its configurations.
std::string ValidationText(ValidationKind kind, size_t holdout, size_t between, uint32_t E, size_t folds,
                           const std::string& not_interpolated) {
  if (kind == ValidationKind::kHoldout) return "holdout poses (" + std::to_string(holdout) + ")";
  if (kind == ValidationKind::kInterpolated)
    return "poses interpolated between the examples (" + std::to_string(between) +
           ", one in each gap; targets: the examples' residuals after skinning, interpolated by cubics through the "
           "nearest four)";
  const std::string k = std::to_string(folds);
  std::string text = kind == ValidationKind::kLeaveOneOut ? "leave-one-example-out (" + std::to_string(E) + " folds)"
                                                          : k + "-fold (every " + k + "th example)";
  text += ", table keys rebuilt from each fold's examples";
  if (!not_interpolated.empty()) text += " (not by interpolated poses: " + not_interpolated + ")";
  return text;
}

// One lattice's problems for EvaluateModels: the examples', the holdout
// poses' and the interpolated poses' (nullptr when the set has none), and
// when and at what estimated work their build started.
struct LatticeProblems {
  runtime::LatticeBasis basis;
  std::array<uint32_t, 3> divisions;
  uint32_t control_points;
  const FfdProblem* train;
  const FfdProblem* holdout;
  const FfdProblem* interpolated;
  Clock::time_point start;
  double build_work;
};

// The search's curve as it grows: every configuration tried, the best
// held-out RMSE so far, and the solutions of those that may still be chosen
// (within the tolerance of the best; the others' are freed as the best
// falls).
struct Search {
  Search(const formats::ExampleSet& set, std::span<const DriverSpec> specs, const FfdSelectionOptions& options,
         const std::vector<double>& smoothness, bool by_holdout, bool hindsight, double tie,
         std::vector<FfdCandidate>* curve, ProgressFn say)
      : set(set), specs(specs), options(options), smoothness(smoothness), by_holdout(by_holdout),
        hindsight(hindsight), tie(tie), curve(curve), say(std::move(say)) {}

  const formats::ExampleSet& set;
  const std::span<const DriverSpec> specs;
  const FfdSelectionOptions& options;
  const std::vector<double>& smoothness;  // the values tried on every configuration
  const bool by_holdout;                  // scored by the holdout poses
  const bool hindsight;                   // the holdout column filled (holdout poses, scored otherwise)
  const double tie;                       // errors closer than this are ties (ChooseFfd)
  std::vector<FfdCandidate>* const curve;
  const ProgressFn say;
  // Every configuration evaluated takes a number, shown in its progress line
  // (a configuration Evaluate skipped shows none, leaving a gap; those the
  // memory limit skips before building are not evaluated).
  size_t tried = 0;
  double work_seconds = 0;  // the budget spent: every configuration's work_seconds
  double best_rmse = INFINITY;
  std::string best_text;
  std::vector<std::vector<double>> solutions;  // per curve entry

  void Evaluated() { ++tried; }
  // A configuration that was not solved, and why.
  void Skipped(FfdCandidate c, const std::string& why) {
    c.skipped = why;
    c.validation_rmse = c.holdout_rmse = INFINITY;
    curve->push_back(c);
    solutions.emplace_back();
    say("  " + std::string(runtime::DriverModelName(c.model)) + " " + runtime::LatticeBasisName(c.basis) + " " +
        DivisionsText(c.divisions) + ": skipped, " + why);
  }
  // Every model not dropped on a lattice none can be solved on, and why.
  void SkippedLattice(std::span<const runtime::DriverModel> models, const std::vector<uint8_t>& dropped,
                      runtime::LatticeBasis basis, const std::array<uint32_t, 3>& divisions, uint32_t control_points,
                      const std::string& why) {
    for (size_t m = 0; m < models.size(); ++m) {
      if (dropped[m]) continue;
      FfdCandidate c;
      c.model = models[m];
      c.basis = basis;
      c.divisions = divisions;
      c.control_points = control_points;
      Skipped(c, why);
    }
  }
  // Every model not dropped, evaluated on one lattice's problems (by
  // `folds`, or the poses), each a curve entry; the lattice's build counts
  // to the first model evaluated on it. (*model_best)[m] gets model m's
  // lowest held-out RMSE, *level_best the lattice's.
  Status EvaluateModels(std::span<const runtime::DriverModel> models, const std::vector<uint8_t>& dropped,
                        const LatticeProblems& p, const std::vector<Fold>& folds, std::vector<double>* model_best,
                        double* level_best) {
    bool first_model = true;
    for (size_t m = 0; m < models.size(); ++m) {
      // A model that trailed the best by more than `prune_factor` times the
      // tolerance at the last level stops rising: it cannot come within
      // the tolerance on a finer lattice unless its curve falls faster
      // than the leader's, which it has not done.
      if (dropped[m]) continue;
      const runtime::DriverModel model = models[m];
      const auto config_start = Clock::now();
      std::vector<runtime::Driver> drivers;
      std::vector<float> keys;
      MakeDrivers(set.examples, specs, model, p.control_points, &drivers, &keys);
      FfdCandidate c;
      c.model = model;
      c.basis = p.basis;
      c.divisions = p.divisions;
      c.control_points = p.control_points;
      for (const runtime::Driver& drv : drivers) {
        c.basis_functions += runtime::DriverBasisCount(drv);
        c.active_per_frame += std::min(2u, runtime::DriverBasisCount(drv));
      }
      Evaluation ev;
      SKINFFD_RETURN_IF_ERROR(Evaluate(set, *p.train, p.holdout, p.interpolated, specs, model, options, folds,
                                       by_holdout, smoothness, &ev));
      c.coefficients = ev.coefficients;
      c.factor_nonzeros = ev.factor_nonzeros;
      c.seconds = SecondsSince(first_model ? p.start : config_start);
      c.work_seconds = ev.work_seconds + (first_model ? p.build_work : 0.0);
      first_model = false;
      work_seconds += ev.work_seconds;
      Evaluated();
      if (!ev.skipped.empty()) {
        Skipped(c, ev.skipped);
        continue;
      }
      (*model_best)[m] = Solved(c, &ev);
      *level_best = std::min(*level_best, (*model_best)[m]);
    }
    return Status::Ok();
  }
  // A solved configuration, one entry per smoothness value (`hindsight`:
  // with the holdout column); returns the lowest of their held-out RMSEs.
  double Solved(FfdCandidate c, Evaluation* ev) {
    size_t best_i = 0;
    for (size_t i = 0; i < smoothness.size(); ++i) {
      solutions.push_back(std::move(ev->solutions[i]));
      c.smoothness = smoothness[i];
      c.validation_rmse = std::sqrt(ev->validation_sq[i] / ev->validation_count);
      c.holdout_rmse =
          hindsight ? std::sqrt(ev->holdout_sq[i] / ev->holdout_count) : std::numeric_limits<double>::quiet_NaN();
      if (!std::isfinite(c.validation_rmse)) c.validation_rmse = INFINITY;
      curve->push_back(c);
      if (c.validation_rmse < (*curve)[curve->size() - 1 - i + best_i].validation_rmse) best_i = i;
    }
    const FfdCandidate& best_here = (*curve)[curve->size() - smoothness.size() + best_i];
    char line[320];
    if (best_here.validation_rmse < best_rmse) {
      best_rmse = best_here.validation_rmse;
      // Only near-ties of the best can be chosen: the others' solutions go.
      for (size_t x = 0; x < curve->size(); ++x)
        if (!((*curve)[x].validation_rmse <= best_rmse * (1 + options.tolerance) + tie))
          std::vector<double>().swap(solutions[x]);
      std::snprintf(line, sizeof line, "%s %s %s, smoothness %g: %.6g", runtime::DriverModelName(c.model),
                    runtime::LatticeBasisName(c.basis), DivisionsText(c.divisions).c_str(), best_here.smoothness,
                    best_rmse);
      best_text = line;
    }
    std::snprintf(line, sizeof line,
                  "  [%zu] %s %s %s: %llu coefficients, held-out RMSE %.6g (smoothness %g), %s; best so far %s", tried,
                  runtime::DriverModelName(c.model), runtime::LatticeBasisName(c.basis),
                  DivisionsText(c.divisions).c_str(), static_cast<unsigned long long>(c.coefficients),
                  best_here.validation_rmse, best_here.smoothness, Seconds(c.seconds).c_str(), best_text.c_str());
    say(line);
    return best_here.validation_rmse;
  }
};

}  // namespace

Status CheckValidationCanRun(const formats::ExampleSet& set, const FfdSelectionOptions& options) {
  // Asked for by name, cross-validation that cannot run is an error (it had
  // silently become a fixed configuration, said only in the report).
  const bool fixed = options.model && options.basis && options.divisions[0] != 0 && options.smoothness >= 0;
  const size_t E = set.examples.size();
  if (!fixed && E < 3 &&
      (options.validation == ValidationKind::kLeaveOneOut || options.validation == ValidationKind::kKFold))
    return Status::Error(set.manifest_path + ": validation by " +
                         (options.validation == ValidationKind::kKFold ? "k-fold" : "leave-one-out") +
                         " was asked for, but the set has " + std::to_string(E) +
                         (E == 1 ? " example" : " examples") + " (it needs 3)");
  if (options.validation == ValidationKind::kHoldout && set.holdout.empty())
    return Status::Error(set.manifest_path + ": validation by holdout poses was asked for, but the set has none");
  return Status::Ok();
}

Status ChooseFfd(const formats::ExampleSet& set, const BakedRig& weighted, std::span<const DriverSpec> specs,
                 const FfdSelectionOptions& options, const ProgressFn& progress, FfdSelection* selection) {
  auto say = [&](const std::string& text) {
    if (progress) progress(text);
  };
  *selection = FfdSelection{};
  const auto start = Clock::now();
  const std::vector<double> around = LatticeFramePositions(set.rest, options);
  std::vector<runtime::DriverModel> models = {runtime::DriverModel::kLinear, runtime::DriverModel::kTable};
  if (options.model) models = {*options.model};
  std::vector<runtime::LatticeBasis> bases = {runtime::LatticeBasis::kCubicBSpline, runtime::LatticeBasis::kBernstein};
  if (options.basis) bases = {*options.basis};
  const bool divisions_fixed = options.divisions[0] != 0;
  std::vector<double> smoothness = {options.smoothness};
  if (options.smoothness < 0) smoothness = {0.0, 1e-4, 1e-3, 1e-2, 1e-1};

  const uint32_t E = uint32_t(set.examples.size()), V = set.rest.vertex_count();
  const bool has_holdout = !set.holdout.empty();
  ValidationKind kind = options.validation;
  std::vector<formats::Example> between;  // kInterpolated's poses
  std::string not_interpolated;
  SKINFFD_RETURN_IF_ERROR(ResolveValidation(set, weighted, specs, options, &kind, &between, &not_interpolated));
  selection->by_holdout = kind == ValidationKind::kHoldout;
  SKINFFD_RETURN_IF_ERROR(CheckValidationCanRun(set, options));

  // Nothing to choose (every option given), or nothing to choose by.
  const bool fixed = models.size() == 1 && bases.size() == 1 && divisions_fixed && smoothness.size() == 1;
  if (fixed || (kind != ValidationKind::kHoldout && E < 3)) {
    selection->interpolated_poses = std::move(between);
    return ChooseFixed(fixed, around, V, E, models[0], bases[0], smoothness[0], options, selection);
  }

  std::vector<Fold> folds = ValidationFolds(kind, E, options.folds);
  selection->validation = ValidationText(kind, set.holdout.size(), between.size(), E, folds.size(), not_interpolated);
  const bool hindsight = has_holdout && kind != ValidationKind::kHoldout;
  bool fold_targets_ready = folds.empty() || !options.gap_corrected_folds;

  say("choosing the FFD configuration by " + selection->validation + ": " + std::to_string(models.size()) +
      " models x " + std::to_string(bases.size()) + " lattice bases x lattice levels until the curve flattens x " +
      std::to_string(smoothness.size()) + " smoothness values; limits " + LimitsText(options));
  // Errors closer than a millionth of the mesh's size are ties: below what
  // the rig's float coefficients resolve (two models that both reproduce
  // the examples differ by rounding only).
  Search search{set, specs, options, smoothness, kind == ValidationKind::kHoldout, hindsight,
                1e-6 * BoundingBoxDiagonal(set.rest.positions), &selection->curve, say};
  char tolerance_text[32];
  std::snprintf(tolerance_text, sizeof tolerance_text, "%g%%", options.tolerance * 100);
  for (runtime::LatticeBasis basis : bases) {
    std::string stopped = "every lattice level tried";
    double basis_best = INFINITY;
    uint32_t flat = 0;
    std::vector<uint8_t> dropped(models.size(), 0);
    std::vector<double> model_best(models.size(), INFINITY);
    std::vector<std::array<uint32_t, 3>> seen;
    for (size_t at = 0; at < std::size(kLevels); ++at) {
      const uint32_t level = kLevels[at];
      std::array<uint32_t, 3> d = options.divisions;
      if (!divisions_fixed) {
        if (basis == runtime::LatticeBasis::kBernstein && level > kMaxBernsteinLevel) break;
        d = DivisionsForLevel(around, std::min(level, runtime::kMaxLatticeDivisions));
        if (std::find(seen.begin(), seen.end(), d) != seen.end()) continue;
        seen.push_back(d);
      }
      // Past a limit no lattice starts, but the first always runs: any
      // limit gives a rig (the coarsest lattice's, if nothing else).
      if (!selection->curve.empty() && search.work_seconds > options.work_limit_seconds) {
        stopped = "work budget (" + Seconds(options.work_limit_seconds) + " estimated) spent";
        break;
      }
      if (!selection->curve.empty() && SecondsSince(start) > options.time_limit_seconds) {
        stopped = "time limit (" + Seconds(options.time_limit_seconds) + ") reached";
        break;
      }
      const runtime::Lattice lattice = LatticeAroundMesh(around, d, options.lattice_padding, basis);
      const uint32_t P = runtime::ControlPointCount(lattice);
      // What building the lattice's problems takes, before anything is
      // built: over the limit, its configurations are skipped as those whose
      // normal equations would not fit are, and no finer lattice starts.
      // The three problems built below each hold their own support.
      const size_t build_bytes =
          FfdBuildBytesBound(lattice, V, E) +
          (has_holdout ? FfdBuildBytesBound(lattice, V, uint32_t(set.holdout.size()), {0}) : 0) +
          (between.empty() ? 0 : FfdBuildBytesBound(lattice, V, uint32_t(between.size()), {0}));
      if (build_bytes > options.memory_limit_bytes) {
        search.SkippedLattice(models, dropped, basis, d, P,
                              "its problem needs up to " + Mib(build_bytes) + " to build, over the memory limit of " +
                                  Mib(options.memory_limit_bytes));
        stopped = "memory limit reached (" + DivisionsText(d) + ")";
        break;
      }
      const auto lattice_start = Clock::now();
      const double build_work = kSecondsPerBuildByte * double(build_bytes);
      const double work_before = search.work_seconds;
      search.work_seconds += build_work;
      FfdProblem train, holdout, interpolated;
      SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, lattice, set.examples, &train));
      // The holdout poses are only measured (Objective): no Gram matrices.
      if (has_holdout) SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, lattice, set.holdout, &holdout, {0}));
      if (!between.empty()) SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, lattice, between, &interpolated, {0}));
      if (!fold_targets_ready) {
        fold_targets_ready = true;
        GapCorrectFolds(train, set, specs, &folds, &selection->validation);
      }
      const LatticeProblems problems{basis, d, P, &train, has_holdout ? &holdout : nullptr,
                                     between.empty() ? nullptr : &interpolated, lattice_start, build_work};
      double level_best = INFINITY;
      SKINFFD_RETURN_IF_ERROR(search.EvaluateModels(models, dropped, problems, folds, &model_best, &level_best));
      if (divisions_fixed) break;
      // The budget left: the next level's cost estimated from this one's,
      // grown with the control points to the power 1.5 (the solves' cost
      // grows faster than linearly: wider supernodes), and the limit.
      if (const std::array<uint32_t, 3> next = NextDivisions(around, at, d, basis); next != d) {
        const double next_p = double(runtime::ControlPointCount(
            LatticeAroundMesh(around, next, options.lattice_padding, basis)));
        const double lattice_work = search.work_seconds - work_before;
        char line[240];
        std::snprintf(line, sizeof line,
                      "  lattice %s done in %s (%s estimated); the next (%s) about %s; %s of the work budget left",
                      DivisionsText(d).c_str(), Seconds(SecondsSince(lattice_start)).c_str(),
                      Seconds(lattice_work).c_str(), DivisionsText(next).c_str(),
                      Seconds(lattice_work * std::pow(next_p / P, 1.5)).c_str(),
                      Seconds(std::max(0.0, options.work_limit_seconds - search.work_seconds)).c_str());
        say(line);
      }
      for (size_t m = 0; m < models.size(); ++m)
        if (model_best[m] > level_best * (1 + options.prune_factor * options.tolerance)) dropped[m] = 1;
      // The curve flattens: `flat_levels` levels in a row that lowered the
      // best by less than the tolerance.
      // A level where nothing could be solved (over the memory limit) says
      // nothing about the curve: a finer lattice with local supports can
      // need less memory than a coarse one.
      if (!std::isfinite(level_best)) continue;
      if (level_best < basis_best * (1 - options.tolerance)) {
        basis_best = level_best;
        flat = 0;
      } else if (++flat >= options.flat_levels) {
        stopped = "curve flat (" + std::to_string(flat) + " levels in a row without a " + tolerance_text + " gain)";
        break;
      }
    }
    if (!selection->stopped.empty()) selection->stopped += "; ";
    selection->stopped += std::string(runtime::LatticeBasisName(basis)) + ": " + stopped;
  }
  double best = INFINITY;
  for (const FfdCandidate& c : selection->curve) best = std::min(best, c.validation_rmse);
  if (!std::isfinite(best))
    return Status::Error("FFD model selection: no configuration could be solved within the limits (" +
                         LimitsText(options) + ")");
  const FfdCandidate* chosen = Cheapest(selection->curve, best, options.tolerance, search.tie);
  selection->chosen = *chosen;
  selection->chosen_coefficients = std::move(search.solutions[size_t(chosen - selection->curve.data())]);
  selection->interpolated_poses = std::move(between);
  selection->seconds = SecondsSince(start);
  selection->work_seconds = search.work_seconds;
  char rule[240];
  std::snprintf(rule, sizeof rule,
                "cheapest configuration (basis functions per frame, delta arrays, control points) within %s of the "
                "lowest held-out RMSE (or 1e-6 of the diagonal)",
                tolerance_text);
  selection->rule = rule;
  return Status::Ok();
}

}  // namespace skinffd::fitter
