// SPDX-License-Identifier: MIT
#include "fitter/region_ffd.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>

#include <omp.h>

namespace skinffd::fitter {

namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// One region's correction as the skinned mesh sees it, on the examples and
// on the holdout poses.
struct RegionEffect {
  std::vector<double> examples, holdout;  // E*3V, H*3V
};

// The set with every region's correction but `skip`'s taken off the targets:
// what region `skip` is fitted to.
void Residual(const formats::ExampleSet& set, const std::vector<RegionEffect>& effects, size_t skip,
              formats::ExampleSet* out) {
  out->examples = set.examples;
  out->holdout = set.holdout;
  for (size_t r = 0; r < effects.size(); ++r) {
    if (r == skip) continue;
    for (auto [examples, effect] : {std::pair{&out->examples, &effects[r].examples},
                                    std::pair{&out->holdout, &effects[r].holdout}}) {
      if (effect->empty()) continue;
      const size_t stride = examples->empty() ? 0 : (*examples)[0].positions.size();
      for (size_t e = 0; e < examples->size(); ++e)
        for (size_t i = 0; i < stride; ++i) (*examples)[e].positions[i] -= (*effect)[e * stride + i];
    }
  }
}

// Solves region `region` on `residual` with its configuration; its effect,
// and the examples' squared error afterwards (every region included).
Status SolveRegion(const formats::ExampleSet& residual, const BakedRig& weighted, const FfdSelectionOptions& selection,
                   FfdRegion* region, RegionEffect* effect, double* objective) {
  FfdProblem problem;
  SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, region->lattice, region->drivers, region->keys,
                                            residual.examples, selection.axes_mask, &problem, selection.support));
  SKINFFD_RETURN_IF_ERROR(problem.SolveExact(region->regularization, &region->coefficients));
  problem.SkinnedOffsets(region->coefficients, &effect->examples);
  *objective = problem.Objective(region->coefficients);
  effect->holdout.clear();
  if (!residual.holdout.empty()) {
    FfdProblem holdout;
    SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, region->lattice, residual.holdout, &holdout, {0}));
    SKINFFD_RETURN_IF_ERROR(holdout.SetDrivers(region->drivers, region->keys, selection.axes_mask, selection.support));
    holdout.SkinnedOffsets(region->coefficients, &effect->holdout);
  }
  return Status::Ok();
}

}  // namespace

std::vector<FfdRegion> MakeRegions(const BakedRig& weighted, std::span<const DriverSpec> specs, double min_weight,
                                   std::span<const uint8_t> in_triangle,
                                   std::vector<std::vector<double>>* region_positions) {
  std::map<uint32_t, std::vector<DriverSpec>> by_joint;
  for (const DriverSpec& s : specs) by_joint[s.joint].push_back(s);
  const uint32_t V = weighted.vertex_count, K = weighted.influences;
  std::vector<FfdRegion> regions;
  region_positions->clear();
  for (auto& [joint, joint_specs] : by_joint) {
    const int32_t parent = weighted.parents[joint];
    std::vector<double> positions;
    for (uint32_t v = 0; v < V; ++v) {
      if (!in_triangle.empty() && !in_triangle[v]) continue;
      const size_t slots = size_t(v) * K;
      if (InJointRegion(
              joint, parent, K, [&](uint32_t k) { return weighted.joint(slots + k); }, &weighted.weights[slots],
              min_weight))
        positions.insert(positions.end(), &weighted.rest_positions[3 * size_t(v)],
                         &weighted.rest_positions[3 * size_t(v)] + 3);
    }
    if (positions.empty()) continue;
    FfdRegion region;
    region.joint = joint;
    region.specs = joint_specs;
    region.vertex_count = uint32_t(positions.size() / 3);
    regions.push_back(std::move(region));
    region_positions->push_back(std::move(positions));
  }
  return regions;
}

Status FitRegionFfd(const formats::ExampleSet& set, const BakedRig& weighted, std::span<const DriverSpec> specs,
                    const FfdSelectionOptions& selection, const RegionFfdOptions& options, const ProgressFn& progress,
                    RegionFfd* fit) {
  auto say = [&](const std::string& text) {
    if (progress) progress(text);
  };
  const auto start = Clock::now();
  const bool choose = !specs.empty();
  std::vector<std::vector<double>> positions;
  if (choose)
    fit->regions =
        MakeRegions(weighted, specs, selection.support.min_weight, VerticesInTriangles(set.rest), &positions);
  std::vector<FfdRegion>& regions = fit->regions;
  if (regions.empty()) {
    if (choose) return Status::Ok();  // no driver's joint weights any vertex: the caller says so
    return Status::Error("FFD regions: no regions to continue from");
  }
  const size_t R = regions.size();
  if (R > runtime::kMaxLattices)  // a lattice each: refused before any solve, not at the bake
    return Status::Error("FFD regions: " + std::to_string(R) + " joint regions, more than a rig's " +
                         std::to_string(runtime::kMaxLattices) +
                         " lattices; name fewer drivers with --driver, or use --ffd-layout one");
  std::vector<RegionEffect> effects(R);
  formats::ExampleSet residual;
  residual.manifest_path = set.manifest_path;
  residual.rest = set.rest;
  double objective = INFINITY;
  if (!choose) {  // continue from the regions' coefficients
    for (size_t r = 0; r < R; ++r) {
      FfdProblem problem;
      SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, regions[r].lattice, set.examples, &problem, {0}));
      SKINFFD_RETURN_IF_ERROR(problem.SetDrivers(regions[r].drivers, regions[r].keys, selection.axes_mask,
                                                 selection.support));
      problem.SkinnedOffsets(regions[r].coefficients, &effects[r].examples);
      if (!set.holdout.empty()) {
        FfdProblem holdout;
        SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, regions[r].lattice, set.holdout, &holdout, {0}));
        SKINFFD_RETURN_IF_ERROR(holdout.SetDrivers(regions[r].drivers, regions[r].keys, selection.axes_mask,
                                                   selection.support));
        holdout.SkinnedOffsets(regions[r].coefficients, &effects[r].holdout);
      }
    }
  }
  fit->sweeps_run = 0;
  fit->stopped = "every round run";
  double last = INFINITY;  // the previous round's objective
  // Round 1 solves every region with a plain configuration (linear, cubic
  // B-splines at level 4, a little smoothness), so that round 2 chooses each
  // region's configuration on its residual with its neighbours' corrections
  // already in place; otherwise a region chosen first would also fit the
  // deformation of every region overlapping it.
  const uint32_t choose_round = choose ? 2 : 0;
  const uint32_t rounds = std::max(options.sweeps, choose ? 2u : 1u);
  for (uint32_t sweep = 1; sweep <= rounds; ++sweep) {
    if (sweep == choose_round) {
      // The regions' searches are independent given round 1's corrections
      // (each region's residual takes the others' off): they run in
      // parallel, kRegionsAtOnce at most, each with an equal share of the
      // work budget, of the memory limit (by kRegionsAtOnce, not by the
      // thread count, so that what fits is the same on every machine) and
      // of what is left of the clock's limit (off by default).
      constexpr int kRegionsAtOnce = 2;
      const int threads = std::clamp(omp_get_max_threads(), 1, kRegionsAtOnce);
      const double clock = selection.time_limit_seconds - SecondsSince(start);
      const double clock_share = std::max(0.0, clock) * threads / double(R);
      std::vector<Status> status(R, Status::Ok());
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
      for (int64_t r = 0; r < int64_t(R); ++r) {
        formats::ExampleSet own_residual;
        own_residual.manifest_path = set.manifest_path;
        own_residual.rest = set.rest;
        Residual(set, effects, size_t(r), &own_residual);
        FfdSelectionOptions own = selection;
        own.lattice_around = positions[r];
        own.measure_inside_lattice = true;
        own.work_limit_seconds = options.work_limit_seconds / double(R);
        own.time_limit_seconds = clock_share;
        own.memory_limit_bytes = selection.memory_limit_bytes / size_t(kRegionsAtOnce);
        status[r] = ChooseFfd(own_residual, weighted, regions[r].specs, own, {}, &regions[r].selection);
      }
      for (const Status& st : status) SKINFFD_RETURN_IF_ERROR(st);
    }
    for (size_t r = 0; r < R; ++r) {
      FfdRegion& region = regions[r];
      Residual(set, effects, r, &residual);
      if (choose && sweep == 1) {
        region.selection = FfdSelection{};
        region.selection.chosen.model = runtime::DriverModel::kLinear;
        region.selection.chosen.basis = runtime::LatticeBasis::kCubicBSpline;
        region.selection.chosen.divisions = DivisionsForLevel(positions[r], 4);
        region.selection.chosen.smoothness = 1e-3;
      }
      if (choose && sweep <= choose_round) {
        const FfdCandidate& chosen = region.selection.chosen;
        region.lattice = LatticeAroundMesh(positions[r], chosen.divisions, selection.lattice_padding, chosen.basis);
        MakeDrivers(residual.examples, region.specs, chosen.model, runtime::ControlPointCount(region.lattice),
                    &region.drivers, &region.keys);
        region.regularization = {selection.ridge, chosen.smoothness, selection.key_smoothness};
      }
      SKINFFD_RETURN_IF_ERROR(SolveRegion(residual, weighted, selection, &region, &effects[r], &objective));
      if (sweep == choose_round) {
        const FfdCandidate& c = region.selection.chosen;
        char line[320];
        std::snprintf(line, sizeof line,
                      "  region %zu/%zu, joint %s (%zu drivers, %u vertices): %s %s %s, smoothness %g, held-out "
                      "RMSE %.6g (%zu configurations, %.2f s of estimated work)",
                      r + 1, R, set.rest.joints[region.joint].name.c_str(), region.specs.size(), region.vertex_count,
                      runtime::DriverModelName(c.model), runtime::LatticeBasisName(c.basis),
                      DivisionsText(c.divisions).c_str(), c.smoothness, c.validation_rmse,
                      region.selection.curve.size(), region.selection.work_seconds);
        say(line);
      }
    }
    ++fit->sweeps_run;
    const double rmse = std::sqrt(objective / (double(set.examples.size()) * set.rest.vertex_count()));
    char line[160];
    std::snprintf(line, sizeof line, "  regions round %u: example RMSE %.6g, %.1f s", sweep, rmse, SecondsSince(start));
    say(line);
    // The objective is a squared error: the RMSE falls by `tolerance` when
    // it falls by about twice that.
    if (sweep > choose_round && !(objective < last * (1 - options.tolerance) * (1 - options.tolerance))) {
      fit->stopped = "converged (a round lowered the example error by less than " +
                     std::to_string(options.tolerance * 100).substr(0, 4) + "%)";
      break;
    }
    last = objective;
  }
  return Status::Ok();
}

Status RegionRestOffsets(const formats::ExampleSet& set, const BakedRig& weighted, const RegionFfd& fit,
                         std::vector<double>* offsets) {
  offsets->assign(set.examples.size() * 3 * size_t(set.rest.vertex_count()), 0.0);
  std::vector<double> one;
  for (const FfdRegion& region : fit.regions) {
    FfdProblem problem;
    SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, region.lattice, set.examples, &problem, {0}));
    // Coefficients outside a driver's support are zero: every control point may carry them here.
    SKINFFD_RETURN_IF_ERROR(problem.SetDrivers(region.drivers, region.keys, 7, {}));
    problem.RestOffsets(region.coefficients, &one);
    for (size_t i = 0; i < offsets->size(); ++i) (*offsets)[i] += one[i];
  }
  return Status::Ok();
}

void BakeRegionFfd(const RegionFfd& fit, BakedRig* rig) {
  rig->lattices.clear();
  rig->drivers.clear();
  rig->driver_keys.clear();
  rig->coefficients.clear();
  for (const FfdRegion& region : fit.regions) {
    const uint32_t lattice = uint32_t(rig->lattices.size());
    const uint32_t coefficient_base = uint32_t(rig->coefficients.size());
    const uint32_t key_base = uint32_t(rig->driver_keys.size());
    rig->lattices.push_back(region.lattice);
    for (runtime::Driver d : region.drivers) {
      d.lattice = lattice;
      d.coefficient_offset += coefficient_base;
      if (d.model == runtime::DriverModel::kTable) d.key_offset += key_base;
      rig->drivers.push_back(d);
    }
    rig->driver_keys.insert(rig->driver_keys.end(), region.keys.begin(), region.keys.end());
    for (double c : region.coefficients) rig->coefficients.push_back(float(c));
  }
}

}  // namespace skinffd::fitter
