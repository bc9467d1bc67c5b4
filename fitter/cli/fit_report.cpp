// SPDX-License-Identifier: MIT
#include "fitter/cli/fit_report.h"

#include <cmath>
#include <cstdio>

#include <nlohmann/json.hpp>

namespace skinffd::cli {

using fitter::DivisionsText;
using fitter::DriverSpec;
using fitter::FfdCandidate;
using fitter::FfdSelection;
using fitter::FitOptions;
using fitter::FitResult;
using fitter::InitialWeights;
using fitter::StageReport;
using fitter::WeightSolution;

std::string FitReportJson(const formats::ExampleSet& set, const FitOptions& options, const FitResult& result,
                          const fitter::RigErrorReport& examples, const fitter::RigErrorReport& holdout,
                          ReportTimings timings) {
  using nlohmann::json;
  auto number = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  json report;
  report["examples"] = set.manifest_path;
  report["vertices"] = set.rest.vertex_count();
  report["joints"] = set.rest.joint_count();
  report["example_count"] = set.examples.size();
  report["holdout_count"] = set.holdout.size();
  report["bbox_diagonal"] = result.bbox_diagonal;
  report["influences"] = result.rig.influences;
  const char* solvers[] = {"none", "golden", "exact"};
  report["ffd_solver"] = solvers[int(options.ffd.solver)];
  const FfdSelection& sel = result.selection;
  auto candidate_json = [&](const FfdCandidate& c) {
    json j{{"model", runtime::DriverModelName(c.model)},
                {"basis", runtime::LatticeBasisName(c.basis)},
                {"lattice", DivisionsText(c.divisions)},
                {"smoothness", c.smoothness},
                {"validation_rmse", number(c.validation_rmse)},
                {"holdout_rmse_scoring_only", number(c.holdout_rmse)},
                {"control_points", c.control_points},
                {"coefficients", c.coefficients},
                {"factor_nonzeros", c.factor_nonzeros},
                {"work_seconds", c.work_seconds},
                {"skipped", c.skipped},
                {"basis_functions", c.basis_functions},
                {"basis_functions_per_frame", c.active_per_frame}};
    if (timings == ReportTimings::kInclude) j["seconds"] = c.seconds;
    return j;
  };
  json curve = json::array();
  for (const FfdCandidate& c : sel.curve) curve.push_back(candidate_json(c));
  // A regional fit chose per region (report["regions"]), and a fit without
  // drivers chose nothing: then there is no one configuration (null).
  const bool regional = !result.regions.regions.empty(), lattice = !regional && !result.drivers.empty();
  report["ffd"] = {{"ridge", options.selection.ridge},
                   {"layout", regional ? "regions" : lattice ? "one" : "none"},
                   {"chosen", lattice ? candidate_json(sel.chosen) : json(nullptr)},
                   {"validation", sel.validation},
                   {"rule", sel.rule},
                   {"validation_is_holdout", sel.by_holdout},
                   {"stopped", sel.stopped},
                   {"work_seconds", sel.work_seconds},
                   {"key_smoothness", options.selection.key_smoothness},
                   {"support", options.selection.support.kind == fitter::DriverSupport::kGlobal ? "global" : "joint"},
                   {"support_min_weight", options.selection.support.min_weight},
                   {"curve", curve}};
  if (timings == ReportTimings::kInclude) report["ffd"]["seconds"] = sel.seconds;
  // The search's limits (the regions' budget is under "regions"); no clock
  // limit is null.
  if (lattice) report["ffd"]["work_limit_seconds"] = options.selection.work_limit_seconds;
  report["ffd"]["time_limit_seconds"] = number(options.selection.time_limit_seconds);
  json drivers = json::array();
  for (const DriverSpec& d : result.drivers)
    drivers.push_back(fitter::DriverName(set.rest, d));
  report["drivers"] = drivers;
  report["dropped_drivers"] = result.dropped_drivers;
  if (regional) {
    json regions = json::array();
    for (const fitter::FfdRegion& r : result.regions.regions) {
      json specs = json::array();
      for (const DriverSpec& d : r.specs) specs.push_back(fitter::DriverName(set.rest, d));
      regions.push_back({{"joint", set.rest.joints[r.joint].name},
                         {"drivers", specs},
                         {"vertices", r.vertex_count},
                         {"chosen", candidate_json(r.selection.chosen)},
                         {"configurations_tried", r.selection.curve.size()},
                         {"search_stopped", r.selection.stopped},
                         {"search_work_seconds", r.selection.work_seconds},
                         {"coefficients", r.coefficients.size()}});
    }
    report["regions"] = {{"validation", result.selection.validation},
                         {"models", result.linear_regions_kept ? "every region linear" : "chosen per region"},
                         {"work_limit_seconds", options.regions.work_limit_seconds},
                         {"rounds", result.regions.sweeps_run},
                         {"stopped", result.regions.stopped},
                         {"regions", regions}};
  }
  const WeightSolution& ws = result.weight_solution;
  const bool nearest_joint = options.initial.kind == InitialWeights::kNearestJoint;
  report["weights"] = {{"prior_weight", options.weights.prior_weight},
                       {"smooth_weight", options.weights.smooth_weight},
                       {"initial_weights", nearest_joint ? "nearest-joint" : "file"},
                       {"limited_by_subset_search", ws.limited_by_subset_search},
                       {"limited_by_support_search", ws.limited_by_support_search},
                       {"limited_by_keep_largest", ws.limited_by_keep_largest},
                       {"candidates_added_by_kkt_check", ws.candidates_added},
                       {"l1_to_file_weights_mean", number(result.weights_l1_mean)},
                       {"l1_to_file_weights_max", number(result.weights_l1_max)}};
  json stages = json::array();
  for (const StageReport& s : result.stages) {
    stages.push_back({{"name", s.name},
                      {"example_rmse", number(s.example_rmse)},
                      {"example_rmse_relative", number(s.example_rmse / result.bbox_diagonal)},
                      {"holdout_rmse", number(s.holdout_rmse)},
                      {"holdout_rmse_relative", number(s.holdout_rmse / result.bbox_diagonal)},
                      {"interpolated_poses_rmse", number(s.interpolated_rmse)},
                      {"note", s.note}});
    if (timings == ReportTimings::kInclude) stages.back()["seconds"] = s.seconds;
  }
  report["stages"] = stages;
  report["chosen_stage"] = result.chosen_stage;
  // The rig as written, pose by pose: where a pipeline looks for the pose to
  // fix, and the vertex to look at.
  json poses = json::array();
  for (const auto& [list, is_holdout] : {std::pair{&examples, false}, std::pair{&holdout, true}})
    for (const fitter::ExampleError& e : list->examples)
      poses.push_back({{"name", e.name},
                       {"holdout", is_holdout},
                       {"rmse", number(e.rmse)},
                       {"max_vertex_distance", number(e.max_distance)},
                       {"worst_vertex", e.worst_vertex}});
  report["poses"] = poses;
  return report.dump(2);
}

namespace {
// One line per region: its drivers and chosen configuration.
std::string FormatRegions(const formats::ExampleSet& set, const FitResult& result) {
  std::string out = std::string("FFD regions (a lattice per joint; configuration chosen per region by ") +
                    result.selection.validation + " over the region's lattice" +
                    (result.linear_regions_kept ? ", every model linear: kept over the models chosen, by the holdout "
                                                  "error after refinement; "
                                                : "; ") +
                    std::to_string(result.regions.sweeps_run) + " Gauss-Seidel rounds, " + result.regions.stopped +
                    "):\n";
  char line[320];
  std::snprintf(line, sizeof line, "  %-12s %8s  %-7s %-9s %-8s %10s %12s %8s  %s\n", "joint", "vertices", "model",
                "basis", "lattice", "smoothness", "held-out", "coeffs", "drivers");
  out += line;
  for (const fitter::FfdRegion& r : result.regions.regions) {
    std::string drivers;
    for (const DriverSpec& d : r.specs) {
      if (!drivers.empty()) drivers += ' ';
      drivers += fitter::DriverName(set.rest, d);
    }
    const FfdCandidate& c = r.selection.chosen;
    std::snprintf(line, sizeof line, "  %-12s %8u  %-7s %-9s %-8s %10g %12.6g %8zu  %s\n",
                  set.rest.joints[r.joint].name.c_str(), r.vertex_count, runtime::DriverModelName(c.model),
                  runtime::LatticeBasisName(c.basis), DivisionsText(c.divisions).c_str(), c.smoothness,
                  c.validation_rmse, r.coefficients.size(), drivers.c_str());
    out += line;
  }
  return out;
}
}  // namespace

std::string FormatSelection(const formats::ExampleSet& set, const FitResult& result) {
  if (!result.regions.regions.empty()) return FormatRegions(set, result);
  const FfdSelection& sel = result.selection;
  if (sel.curve.empty()) return "";
  auto same = [](const FfdCandidate& a, const FfdCandidate& b) {
    return a.model == b.model && a.basis == b.basis && a.divisions == b.divisions;
  };
  // The hindsight column: the holdout poses' error of each configuration,
  // fitted on all examples; the choice never saw it.
  bool hindsight = false;
  for (const FfdCandidate& c : sel.curve) hindsight = hindsight || std::isfinite(c.holdout_rmse);
  // The best configuration per lattice and model: the divisions curve.
  std::string out = "FFD selection by " + sel.validation + " (best smoothness per lattice and model):\n";
  char line[256];
  std::snprintf(line, sizeof line, "  %-7s %-9s %-8s %11s %12s %10s %12s %8s %7s %8s\n", "model", "basis", "lattice",
                "smoothness", "held-out", "rel.diag", hindsight ? "holdout*" : "", "coeffs", "per frm", "seconds");
  out += line;
  const FfdCandidate* hindsight_best = nullptr;
  for (size_t i = 0; i < sel.curve.size(); ++i) {
    const FfdCandidate& c = sel.curve[i];
    if (std::isfinite(c.holdout_rmse) && (hindsight_best == nullptr || c.holdout_rmse < hindsight_best->holdout_rmse))
      hindsight_best = &c;
    bool best = true;
    for (size_t j = 0; j < sel.curve.size(); ++j)
      if (same(sel.curve[j], c) && (sel.curve[j].validation_rmse < c.validation_rmse ||
                                    (sel.curve[j].validation_rmse == c.validation_rmse && j < i)))
        best = false;
    if (!best) continue;
    if (!c.skipped.empty()) {
      std::snprintf(line, sizeof line, "  %-7s %-9s %-8s skipped: %s\n", runtime::DriverModelName(c.model), runtime::LatticeBasisName(c.basis),
                    DivisionsText(c.divisions).c_str(), c.skipped.c_str());
      out += line;
      continue;
    }
    char holdout[32] = "";
    if (hindsight) std::snprintf(holdout, sizeof holdout, "%.6g", c.holdout_rmse);
    std::snprintf(line, sizeof line, "  %-7s %-9s %-8s %11g %12.6g %10.3e %12s %8llu %7u %8.2f%s\n",
                  runtime::DriverModelName(c.model), runtime::LatticeBasisName(c.basis), DivisionsText(c.divisions).c_str(), c.smoothness,
                  c.validation_rmse, c.validation_rmse / result.bbox_diagonal, holdout,
                  static_cast<unsigned long long>(c.coefficients), c.active_per_frame, c.seconds,
                  (same(c, sel.chosen) && c.smoothness == sel.chosen.smoothness) ? "  <- chosen" : "");
    out += line;
  }
  out += "  rule: " + sel.rule + "\n";
  out += "  search stopped: " + sel.stopped + "; " + std::to_string(sel.curve.size()) + " configurations in " +
         std::to_string(sel.seconds).substr(0, std::to_string(sel.seconds).find('.') + 2) + " s\n";
  if (hindsight && hindsight_best != nullptr) {
    std::snprintf(line, sizeof line,
                  "  * holdout poses, scoring only: chosen %.6g, best in hindsight %.6g (%s %s %s, smoothness %g): "
                  "%.3fx\n",
                  sel.chosen.holdout_rmse, hindsight_best->holdout_rmse, runtime::DriverModelName(hindsight_best->model),
                  runtime::LatticeBasisName(hindsight_best->basis), DivisionsText(hindsight_best->divisions).c_str(),
                  hindsight_best->smoothness, sel.chosen.holdout_rmse / hindsight_best->holdout_rmse);
    out += line;
  }
  return out;
}

std::string FormatStageTable(const FitResult& result) {
  std::string out;
  char line[256];
  std::snprintf(line, sizeof line, "%-24s %12s %10s %12s %10s %9s\n", "stage", "RMSE", "rel.diag", "holdout",
                "rel.diag", "seconds");
  out += line;
  for (const StageReport& s : result.stages) {
    const bool has_holdout = std::isfinite(s.holdout_rmse);
    char holdout[32] = "-", holdout_rel[32] = "-";
    if (has_holdout) {
      std::snprintf(holdout, sizeof holdout, "%.6g", s.holdout_rmse);
      std::snprintf(holdout_rel, sizeof holdout_rel, "%.3e", s.holdout_rmse / result.bbox_diagonal);
    }
    std::snprintf(line, sizeof line, "%-24s %12.6g %10.3e %12s %10s %9.3f%s\n", s.name.c_str(), s.example_rmse,
                  s.example_rmse / result.bbox_diagonal, holdout, holdout_rel, s.seconds,
                  s.name == result.chosen_stage ? "  <- rig" : "");
    out += line;
  }
  return out;
}

}  // namespace skinffd::cli
