#include "fitter/ffd_selection.h"

#include <algorithm>
#include <cmath>
#include <tuple>

#include "fitter/ffd_fit.h"
#include "fitter/rig_error.h"

namespace skinffd::fitter {

const char* BasisName(LatticeBasisKind basis) {
  return basis == LatticeBasisKind::kBSpline ? "bspline" : basis == LatticeBasisKind::kBernstein ? "bernstein" : "auto";
}

const char* ModelName(FfdModelKind model) {
  return model == FfdModelKind::kTable ? "table" : model == FfdModelKind::kLinear ? "linear" : "auto";
}

std::string DivisionsText(const std::array<uint32_t, 3>& d) {
  return std::to_string(d[0]) + "x" + std::to_string(d[1]) + "x" + std::to_string(d[2]);
}

const char* ValidationName(ValidationKind validation) {
  switch (validation) {
    case ValidationKind::kHoldout: return "holdout";
    case ValidationKind::kLeaveOneOut: return "leave-one-out";
    case ValidationKind::kKFold: return "k-fold";
    default: return "auto";
  }
}

void MakeDrivers(const std::vector<formats::Example>& examples, std::span<const DriverSpec> specs, FfdModelKind model,
                 uint32_t control_points, std::vector<runtime::Driver>* drivers, std::vector<float>* keys,
                 std::span<const uint8_t> use) {
  drivers->clear();
  keys->clear();
  uint32_t offset = 0;
  for (const DriverSpec& spec : specs) {
    runtime::Driver d;
    d.joint = spec.joint;
    d.axis = spec.axis;
    d.coefficient_offset = offset;
    if (model == FfdModelKind::kTable) {
      std::vector<float> angles{0.0f};
      for (size_t e = 0; e < examples.size(); ++e)
        if (use.empty() || use[e]) angles.push_back(float(examples[e].pose.euler_rad[3 * spec.joint + spec.axis]));
      std::sort(angles.begin(), angles.end());
      angles.erase(std::unique(angles.begin(), angles.end()), angles.end());
      if (angles.size() >= 2 && angles.size() <= runtime::kMaxDriverKeys) {
        d.model = uint32_t(runtime::DriverModel::kTable);
        d.key_offset = uint32_t(keys->size());
        d.key_count = uint32_t(angles.size());
        keys->insert(keys->end(), angles.begin(), angles.end());
      }
    }
    offset += 3 * control_points * runtime::DriverBasisCount(d);
    drivers->push_back(d);
  }
}


runtime::Lattice LatticeAroundMesh(const std::vector<double>& positions, std::array<uint32_t, 3> divisions,
                                   double padding, LatticeBasisKind basis) {
  double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (size_t i = 0; i + 2 < positions.size(); i += 3)
    for (int c = 0; c < 3; ++c) {
      lo[c] = std::min(lo[c], positions[i + c]);
      hi[c] = std::max(hi[c], positions[i + c]);
    }
  const double pad = std::max(padding * BoundingBoxDiagonal(positions), 1e-6);
  runtime::Lattice lattice{};
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) lattice.frame.m[r][c] = 0;
    lattice.frame.m[r][r] = float(hi[r] - lo[r] + 2 * pad);
    lattice.frame.m[r][3] = float(lo[r] - pad);
    lattice.divisions[r] = divisions[r];
  }
  lattice.basis = uint32_t(basis == LatticeBasisKind::kBSpline ? runtime::LatticeBasis::kCubicBSpline
                                                               : runtime::LatticeBasis::kBernstein);
  return lattice;
}

std::array<uint32_t, 3> DivisionsForLevel(const std::vector<double>& positions, uint32_t level) {
  double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (size_t i = 0; i + 2 < positions.size(); i += 3)
    for (int c = 0; c < 3; ++c) {
      lo[c] = std::min(lo[c], positions[i + c]);
      hi[c] = std::max(hi[c], positions[i + c]);
    }
  const double longest = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-12});
  std::array<uint32_t, 3> d;
  for (int c = 0; c < 3; ++c)
    d[c] = std::clamp<uint32_t>(uint32_t(std::lround(level * (hi[c] - lo[c]) / longest)), 1,
                                runtime::kMaxLatticeDivisions);
  return d;
}


namespace {

// Held-out error of one FFD configuration: fitted on the examples and
// measured on the holdout poses, or leave-one-example-out when the set has
// none. RMSE in model units, from the linear model (exact for given weights).
double ValidationRmse(const FfdProblem& train, const FfdProblem* holdout, const FfdRegularization& reg,
                      uint32_t vertex_count) {
  std::vector<double> c;
  if (holdout != nullptr) {
    if (!train.SolveExact(reg, &c).ok()) return INFINITY;
    return std::sqrt(holdout->Objective(c) / (double(vertex_count) * holdout->example_count()));
  }
  const uint32_t E = train.example_count();
  double sum = 0;
  std::vector<uint8_t> use(E, 1), only(E, 0);
  for (uint32_t e = 0; e < E; ++e) {
    use[e] = 0;
    only[e] = 1;
    if (!train.SolveExact(reg, &c, use).ok()) return INFINITY;
    sum += train.Objective(c, only);
    use[e] = 1;
    only[e] = 0;
  }
  return std::sqrt(sum / (double(vertex_count) * E));
}

constexpr size_t kMaxSelectionCoefficients = 1000;

// Chooses model, divisions and smoothness by held-out error. Rule: among the
// configurations within 1% of the lowest held-out RMSE, the cheapest for the
// runtime (fewest basis functions evaluated per frame, then fewest delta
// arrays, then fewest control points), then the lowest RMSE.
}  // namespace

Status ChooseFfd(const formats::ExampleSet& set, const BakedRig& weighted, std::span<const DriverSpec> specs,
                 const FfdSelectionOptions& options, const ProgressFn& progress, FfdSelection* selection) {
  auto say = [&](const std::string& text) {
    if (progress) progress(text);
  };
  std::vector<FfdModelKind> models = {options.model};
  if (options.model == FfdModelKind::kAuto) models = {FfdModelKind::kLinear, FfdModelKind::kTable};
  std::vector<std::array<uint32_t, 3>> divisions = {options.divisions};
  if (options.divisions[0] == 0) {
    divisions.clear();
    for (uint32_t level : {1u, 2u, 3u, 4u, 6u, 8u}) {
      const auto d = DivisionsForLevel(set.rest.positions, level);
      if (std::find(divisions.begin(), divisions.end(), d) == divisions.end()) divisions.push_back(d);
    }
  }
  std::vector<double> smoothness = {options.smoothness};
  if (options.smoothness < 0) smoothness = {0.0, 1e-3, 1e-2, 1e-1};
  std::vector<LatticeBasisKind> bases = {options.basis};
  if (options.basis == LatticeBasisKind::kAuto) bases = {LatticeBasisKind::kBernstein, LatticeBasisKind::kBSpline};

  const bool fixed = models.size() == 1 && divisions.size() == 1 && smoothness.size() == 1 && bases.size() == 1;
  const bool has_holdout = !set.holdout.empty();
  if (fixed || (!has_holdout && set.examples.size() < 3)) {
    selection->validation = fixed ? "none (fixed by options)" : "none (fewer than 3 examples and no holdout)";
    selection->chosen.model = models[0] == FfdModelKind::kAuto ? FfdModelKind::kLinear : models[0];
    selection->chosen.divisions = divisions[0][0] == 0 ? DivisionsForLevel(set.rest.positions, 3) : divisions[0];
    selection->chosen.smoothness = smoothness[0] < 0 ? 0.0 : smoothness[0];
    selection->chosen.basis = bases[0] == LatticeBasisKind::kAuto ? LatticeBasisKind::kBernstein : bases[0];
    selection->rule = "as given";
    return Status::Ok();
  }
  selection->validation = has_holdout ? "holdout poses" : "leave-one-example-out";
  say("choosing the FFD model by " + selection->validation + ": " + std::to_string(models.size()) + " models x " +
      std::to_string(bases.size()) + " lattice bases x " + std::to_string(divisions.size()) + " divisions x " +
      std::to_string(smoothness.size()) + " smoothness values");
  const uint32_t V = set.rest.vertex_count();
  for (LatticeBasisKind basis_kind : bases)
  for (const auto& d : divisions) {
    const runtime::Lattice lattice = LatticeAroundMesh(set.rest.positions, d, options.lattice_padding, basis_kind);
    const uint32_t P = runtime::ControlPointCount(lattice);
    if (3 * size_t(P) * specs.size() > kMaxSelectionCoefficients) continue;  // too large even for linear drivers
    FfdProblem train, holdout;
    SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, lattice, set.examples, &train));
    if (has_holdout) SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, lattice, set.holdout, &holdout));
    for (FfdModelKind model : models) {
      std::vector<runtime::Driver> drivers;
      std::vector<float> keys;
      MakeDrivers(set.examples, specs, model, P, &drivers, &keys);
      SKINFFD_RETURN_IF_ERROR(train.SetDrivers(drivers, keys, options.axes_mask));
      if (has_holdout) SKINFFD_RETURN_IF_ERROR(holdout.SetDrivers(drivers, keys, options.axes_mask));
      uint32_t basis = 0, active = 0;
      for (const runtime::Driver& drv : drivers) {
        basis += runtime::DriverBasisCount(drv);
        active += std::min(2u, runtime::DriverBasisCount(drv));
      }
      // The dense normal equations cost O(n^3) per solve, and selection
      // solves each configuration once per fold: skip the large ones.
      if (train.free_coefficients().size() > kMaxSelectionCoefficients) continue;
      // The smoothness values are independent solves: one per thread, the
      // results kept in order (deterministic).
      std::vector<double> rmse(smoothness.size());
#pragma omp parallel for schedule(dynamic, 1)
      for (int64_t i = 0; i < int64_t(smoothness.size()); ++i)
        rmse[i] = ValidationRmse(train, has_holdout ? &holdout : nullptr, {options.ridge, smoothness[i]}, V);
      for (size_t i = 0; i < smoothness.size(); ++i) {
        FfdCandidate c;
        c.model = model;
        c.basis = basis_kind;
        c.divisions = d;
        c.smoothness = smoothness[i];
        c.control_points = P;
        c.basis_functions = basis;
        c.active_per_frame = active;
        c.validation_rmse = rmse[i];
        selection->curve.push_back(c);
      }
    }
  }
  double best = INFINITY;
  for (const FfdCandidate& c : selection->curve) best = std::min(best, c.validation_rmse);
  if (!std::isfinite(best)) return Status::Error("FFD model selection: no configuration could be solved");
  const FfdCandidate* chosen = nullptr;
  auto cheaper = [](const FfdCandidate& a, const FfdCandidate& b) {
    return std::tuple(a.active_per_frame, a.basis_functions, a.control_points, a.validation_rmse) <
           std::tuple(b.active_per_frame, b.basis_functions, b.control_points, b.validation_rmse);
  };
  for (const FfdCandidate& c : selection->curve)
    if (c.validation_rmse <= best * 1.01 && (chosen == nullptr || cheaper(c, *chosen))) chosen = &c;
  selection->chosen = *chosen;
  selection->rule = "cheapest configuration (basis functions per frame, delta arrays, control points) within 1% of "
                    "the lowest " + selection->validation + " RMSE";
  return Status::Ok();
}


}  // namespace skinffd::fitter
