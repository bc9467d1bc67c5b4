#include "fitter/cli/fit_report.h"

#include <cmath>
#include <cstdio>

#include <nlohmann/json.hpp>

namespace skinffd::cli {

using fitter::BasisName;
using fitter::DivisionsText;
using fitter::DriverSpec;
using fitter::FfdCandidate;
using fitter::FfdSelection;
using fitter::FitOptions;
using fitter::FitResult;
using fitter::InitialWeights;
using fitter::ModelName;
using fitter::StageReport;
using fitter::WeightSolution;

std::string FitReportJson(const formats::ExampleSet& set, const FitOptions& options, const FitResult& result) {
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
  auto candidate_json = [](const FfdCandidate& c) {
    return json{{"model", ModelName(c.model)},
                {"basis", BasisName(c.basis)},
                {"lattice", DivisionsText(c.divisions)},
                {"smoothness", c.smoothness},
                {"validation_rmse", c.validation_rmse},
                {"control_points", c.control_points},
                {"basis_functions", c.basis_functions},
                {"basis_functions_per_frame", c.active_per_frame}};
  };
  json curve = json::array();
  for (const FfdCandidate& c : sel.curve) curve.push_back(candidate_json(c));
  report["ffd"] = {{"ridge", options.selection.ridge},
                   {"chosen", candidate_json(sel.chosen)},
                   {"validation", sel.validation},
                   {"rule", sel.rule},
                   {"curve", curve}};
  json drivers = json::array();
  for (const DriverSpec& d : result.drivers)
    drivers.push_back(set.rest.joints[d.joint].name + ":" + "xyz"[d.axis]);
  report["drivers"] = drivers;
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
                      {"seconds", s.seconds},
                      {"note", s.note}});
  }
  report["stages"] = stages;
  report["chosen_stage"] = result.chosen_stage;
  return report.dump(2);
}

std::string FormatSelection(const FitResult& result) {
  const FfdSelection& sel = result.selection;
  if (sel.curve.empty()) return "";
  // The best configuration per lattice and model: the divisions curve.
  std::string out = "FFD selection by " + sel.validation + " (best smoothness per lattice and model):\n";
  char line[200];
  std::snprintf(line, sizeof line, "  %-7s %-9s %-8s %11s %12s %10s %8s %10s\n", "model", "basis", "lattice",
                "smoothness", "held-out", "rel.diag", "ctrl.pts", "per frame");
  out += line;
  for (size_t i = 0; i < sel.curve.size(); ++i) {
    const FfdCandidate& c = sel.curve[i];
    bool best = true;
    for (const FfdCandidate& o : sel.curve)
      if (o.model == c.model && o.basis == c.basis && o.divisions == c.divisions &&
          o.validation_rmse < c.validation_rmse)
        best = false;
    if (!best) continue;
    std::snprintf(line, sizeof line, "  %-7s %-9s %-8s %11g %12.6f %10.3e %8u %10u%s\n", ModelName(c.model),
                  BasisName(c.basis), DivisionsText(c.divisions).c_str(), c.smoothness, c.validation_rmse,
                  c.validation_rmse / result.bbox_diagonal, c.control_points, c.active_per_frame,
                  (c.model == sel.chosen.model && c.basis == sel.chosen.basis && c.divisions == sel.chosen.divisions &&
                   c.smoothness == sel.chosen.smoothness)
                      ? "  <- chosen"
                      : "");
    out += line;
  }
  out += "  rule: " + sel.rule + "\n";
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
      std::snprintf(holdout, sizeof holdout, "%.6f", s.holdout_rmse);
      std::snprintf(holdout_rel, sizeof holdout_rel, "%.3e", s.holdout_rmse / result.bbox_diagonal);
    }
    std::snprintf(line, sizeof line, "%-24s %12.6f %10.3e %12s %10s %9.3f%s\n", s.name.c_str(), s.example_rmse,
                  s.example_rmse / result.bbox_diagonal, holdout, holdout_rel, s.seconds,
                  s.name == result.chosen_stage ? "  <- rig" : "");
    out += line;
  }
  return out;
}

}  // namespace skinffd::cli
