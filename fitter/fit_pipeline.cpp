#include "fitter/fit_pipeline.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <tuple>

#include <nlohmann/json.hpp>

#include "fitter/ffd_fit.h"
#include "fitter/rig_error.h"
#include "runtime/deformer.h"
#include "runtime/rig_math.h"
#include "runtime/skeleton_pose.h"

namespace skinffd::fitter {

namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

const char* AxisName(uint32_t axis) { return axis == 0 ? "x" : axis == 1 ? "y" : "z"; }

// Skin matrices of every example, from the runtime's forward kinematics on
// the baked skeleton (so the weights are fitted to what the runtime computes).
Status ExampleSkinMatrices(const BakedRig& rig, const std::vector<formats::Example>& examples,
                           std::vector<Affine3d>* matrices) {
  const runtime::Rig view = rig.view();
  const uint32_t J = view.skeleton.joint_count;
  std::vector<runtime::Affine3f> globals(J), skin(J);
  std::vector<float> euler, translations;
  matrices->clear();
  for (const formats::Example& ex : examples) {
    ToRuntimePose(ex.pose, &euler, &translations);
    const runtime::EulerPose pose{euler, translations};
    SKINFFD_RETURN_IF_ERROR(runtime::ValidatePose(view.skeleton, pose).WithContext("example " + ex.name));
    runtime::ComputeSkinMatrices(view.skeleton, pose, globals, skin);
    for (const runtime::Affine3f& m : skin) {
      Affine3d d;
      for (int i = 0; i < 12; ++i) d[i] = (&m.m[0][0])[i];
      matrices->push_back(d);
    }
  }
  return Status::Ok();
}

// Runtime error of a baked rig on the examples and the holdout poses.
Status MeasureStage(const BakedRig& rig, const formats::ExampleSet& set, StageReport* stage) {
  std::unique_ptr<runtime::Deformer> deformer;
  SKINFFD_RETURN_IF_ERROR(runtime::Deformer::Create(rig.view(), &deformer));
  RigErrorReport report;
  SKINFFD_RETURN_IF_ERROR(MeasureRigError(*deformer, set.examples, &report));
  stage->example_rmse = report.rmse;
  stage->holdout_rmse = std::numeric_limits<double>::quiet_NaN();
  if (!set.holdout.empty()) {
    SKINFFD_RETURN_IF_ERROR(MeasureRigError(*deformer, set.holdout, &report));
    stage->holdout_rmse = report.rmse;
  }
  return Status::Ok();
}

// Examples as the weight solver takes them.
struct WeightInputs {
  std::vector<Affine3d> skin;
  std::vector<double> targets;
  std::vector<uint32_t> neighbour_offsets, neighbours;
};

Status SolveWeights(const formats::ExampleSet& set, const WeightInputs& in, const WeightSolverOptions& options,
                    uint32_t prior_influences, const std::vector<uint32_t>& prior_joints,
                    const std::vector<double>& prior_weights, const std::vector<double>& rest_offsets,
                    WeightSolution* solution) {
  WeightProblem problem;
  problem.vertex_count = set.rest.vertex_count();
  problem.joint_count = set.rest.joint_count();
  problem.example_count = uint32_t(set.examples.size());
  problem.skin_matrices = in.skin;
  problem.rest_positions = set.rest.positions;
  problem.rest_offsets = rest_offsets;
  problem.targets = in.targets;
  problem.prior_influences = prior_influences;
  problem.prior_joints = prior_joints;
  problem.prior_weights = prior_weights;
  problem.neighbour_offsets = in.neighbour_offsets;
  problem.neighbours = in.neighbours;
  return WeightSolver(options).Solve(problem, solution);
}

std::string WeightNote(const WeightSolution& ws) {
  const uint32_t limited = ws.limited_by_subset_search + ws.limited_by_support_search + ws.limited_by_keep_largest;
  return "K = " + std::to_string(ws.influences) + "; limit active on " + std::to_string(limited) + " vertices (" +
         std::to_string(ws.limited_by_subset_search) + " subset search, " +
         std::to_string(ws.limited_by_support_search) + " support search, " +
         std::to_string(ws.limited_by_keep_largest) + " keep-largest)";
}

// Per-vertex L1 distance between two K-slot weight sets (joint indices < J).
void WeightDistance(uint32_t V, uint32_t J, uint32_t Ka, const std::vector<uint32_t>& ja,
                    const std::vector<double>& wa, uint32_t Kb, const std::vector<uint32_t>& jb,
                    const std::vector<double>& wb, double* mean, double* max) {
  std::vector<double> dense(J, 0.0);
  double sum = 0;
  *max = 0;
  for (uint32_t v = 0; v < V; ++v) {
    std::fill(dense.begin(), dense.end(), 0.0);
    for (uint32_t k = 0; k < Ka; ++k) dense[ja[size_t(v) * Ka + k]] += wa[size_t(v) * Ka + k];
    for (uint32_t k = 0; k < Kb; ++k) dense[jb[size_t(v) * Kb + k]] -= wb[size_t(v) * Kb + k];
    double l1 = 0;
    for (double d : dense) l1 += std::abs(d);
    sum += l1;
    *max = std::max(*max, l1);
  }
  *mean = V > 0 ? sum / V : 0.0;
}

}  // namespace

std::vector<DriverSpec> DetectDrivers(const formats::ExampleSet& set) {
  std::vector<DriverSpec> drivers;
  const uint32_t J = set.rest.joint_count();
  for (uint32_t j = 0; j < J; ++j) {
    for (uint32_t a = 0; a < 3; ++a) {
      double lo = INFINITY, hi = -INFINITY;
      for (const formats::Example& ex : set.examples) {
        lo = std::min(lo, ex.pose.euler_rad[3 * j + a]);
        hi = std::max(hi, ex.pose.euler_rad[3 * j + a]);
      }
      if (hi - lo > 1e-4) drivers.push_back({j, a});
    }
  }
  return drivers;
}

void NearestJointWeights(const formats::RestModel& rest, std::vector<uint32_t>* joints,
                         std::vector<double>* weights) {
  const uint32_t V = rest.vertex_count(), J = rest.joint_count();
  std::vector<std::array<double, 3>> origins(J);
  for (uint32_t j = 0; j < J; ++j) {
    Affine3d bind;
    if (!rigmath::AffineInverse(rest.joints[j].inverse_bind.data(), bind.data())) bind = {};
    origins[j] = {bind[3], bind[7], bind[11]};
  }
  joints->assign(V, 0);
  weights->assign(V, 1.0);
  for (uint32_t v = 0; v < V; ++v) {
    double best = INFINITY;
    for (uint32_t j = 0; j < J; ++j) {
      double d2 = 0;
      for (int c = 0; c < 3; ++c) {
        const double d = rest.positions[3 * v + c] - origins[j][c];
        d2 += d * d;
      }
      if (d2 < best) {
        best = d2;
        (*joints)[v] = j;
      }
    }
  }
}

Status FitExampleSet(const formats::ExampleSet& set, const FitOptions& options, FitResult* result,
                     const ProgressFn& progress) {
  auto say = [&](const std::string& text) {
    if (progress) progress(text);
  };
  const formats::RestModel& rest = set.rest;
  const uint32_t V = rest.vertex_count(), J = rest.joint_count(), E = uint32_t(set.examples.size());
  if (E == 0) return Status::Error(set.manifest_path + ": no examples to fit");
  // Examples that all share one pose cannot tell the joints apart: every
  // weight would come from the prior alone. That is an input error.
  auto same_pose = [](const formats::Pose& a, const formats::Pose& b) {
    for (size_t i = 0; i < a.euler_rad.size(); ++i)
      if (std::abs(a.euler_rad[i] - b.euler_rad[i]) > 1e-9) return false;
    for (size_t i = 0; i < a.translations.size(); ++i)
      if (std::abs(a.translations[i] - b.translations[i]) > 1e-9) return false;
    return true;
  };
  if (E >= 2 && std::all_of(set.examples.begin(), set.examples.end(),
                            [&](const formats::Example& ex) { return same_pose(ex.pose, set.examples[0].pose); }))
    return Status::Error(set.manifest_path + ": all " + std::to_string(E) +
                         " examples have the same pose; the fit needs examples in different poses");
  const uint32_t K = std::min(options.weights.max_influences, J);
  *result = FitResult{};
  result->bbox_diagonal = BoundingBoxDiagonal(rest.positions);

  BakedRig base = BakeRestModel(rest);

  // Stage: the initial weights (the table's first row and the weight prior).
  uint32_t initial_influences = rest.initial_influences;
  std::vector<uint32_t> initial_joints = rest.initial_joints;
  std::vector<double> initial_weights = rest.initial_weights;
  std::string initial_note = "JOINTS_0/WEIGHTS_0 of " + rest.source;
  if (options.initial_weights == InitialWeights::kNearestJoint || initial_influences == 0) {
    NearestJointWeights(rest, &initial_joints, &initial_weights);
    initial_influences = 1;
    initial_note = "rigid, nearest joint";
  }
  {
    BakedRig initial = base;
    BakeWeights(initial_influences, initial_joints, initial_weights, &initial);
    StageReport stage{"initial weights", 0, 0, 0, initial_note};
    SKINFFD_RETURN_IF_ERROR(MeasureStage(initial, set, &stage));
    result->stages.push_back(stage);
  }

  // Stage: fitted weights.
  say("fitting weights: " + std::to_string(V) + " vertices, " + std::to_string(J) + " joints, " +
      std::to_string(E) + " examples, K = " + std::to_string(K));
  WeightInputs inputs;
  SKINFFD_RETURN_IF_ERROR(ExampleSkinMatrices(base, set.examples, &inputs.skin));
  inputs.targets.reserve(size_t(E) * 3 * V);
  for (const formats::Example& ex : set.examples)
    inputs.targets.insert(inputs.targets.end(), ex.positions.begin(), ex.positions.end());
  WeightSolverOptions weight_options = options.weights;
  weight_options.max_influences = K;
  auto start = Clock::now();
  if (weight_options.smooth_weight > 0)
    BuildVertexNeighbours(rest.positions, rest.triangles, &inputs.neighbour_offsets, &inputs.neighbours);
  SKINFFD_RETURN_IF_ERROR(SolveWeights(set, inputs, weight_options, initial_influences, initial_joints,
                                       initial_weights, {}, &result->weight_solution));
  BakedRig weighted = base;
  const WeightSolution& ws = result->weight_solution;
  BakeWeights(ws.influences, ws.joints, ws.weights, &weighted);
  StageReport weights_stage{"weights only", 0, 0, SecondsSince(start), WeightNote(ws)};
  result->weights_l1_mean = result->weights_l1_max = std::numeric_limits<double>::quiet_NaN();
  if (rest.initial_influences > 0)
    WeightDistance(V, J, ws.influences, ws.joints, ws.weights, rest.initial_influences, rest.initial_joints,
                   rest.initial_weights, &result->weights_l1_mean, &result->weights_l1_max);
  SKINFFD_RETURN_IF_ERROR(MeasureStage(weighted, set, &weights_stage));
  result->stages.push_back(weights_stage);
  result->rig = weighted;
  result->chosen_stage = weights_stage.name;
  if (options.solver == FfdSolverKind::kNone) return Status::Ok();

  // Stages: the FFD lattice, driven by the joint angles.
  result->drivers = options.drivers.empty() ? DetectDrivers(set) : options.drivers;
  if (result->drivers.empty()) {
    say("no joint angle varies across the examples: no FFD driver, weights only");
    return Status::Ok();
  }
  for (const DriverSpec& d : result->drivers) say("FFD driver: " + rest.joints[d.joint].name + ":" + AxisName(d.axis));
  start = Clock::now();
  SKINFFD_RETURN_IF_ERROR(ChooseFfd(set, weighted, result->drivers, options.selection, say, &result->selection));
  const double selection_seconds = SecondsSince(start);
  const FfdCandidate& chosen = result->selection.chosen;
  result->lattice = LatticeAroundMesh(rest.positions, chosen.divisions, options.selection.lattice_padding, chosen.basis);
  std::vector<runtime::Driver> drivers;
  std::vector<float> keys;
  MakeDrivers(set.examples, result->drivers, chosen.model, runtime::ControlPointCount(result->lattice), &drivers, &keys);
  const FfdRegularization regularization{options.selection.ridge, chosen.smoothness, options.selection.key_smoothness};
  char config[160];
  std::snprintf(config, sizeof config, "%s model, %s lattice %s, smoothness %g", ModelName(chosen.model),
                BasisName(chosen.basis), DivisionsText(chosen.divisions).c_str(), chosen.smoothness);
  if (!result->selection.curve.empty())
    say(std::string("chose ") + config + " (" + result->selection.validation + ", " +
        std::to_string(result->selection.curve.size()) + " configurations)");

  FfdProblem ffd;
  start = Clock::now();
  SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, result->lattice, drivers, keys, set.examples, options.selection.axes_mask, &ffd));
  const double build_seconds = SecondsSince(start);

  auto add_stage = [&](const std::string& name, const BakedRig& weights, const std::vector<double>& coefficients,
                       double seconds, const std::string& note, bool chosen_stage) -> Status {
    BakedRig rig = weights;
    BakeFfd(result->lattice, drivers, keys, coefficients, &rig);
    StageReport stage{name, 0, 0, seconds, note};
    SKINFFD_RETURN_IF_ERROR(MeasureStage(rig, set, &stage));
    result->stages.push_back(stage);
    if (chosen_stage) {
      result->rig = std::move(rig);
      result->chosen_stage = name;
    }
    return Status::Ok();
  };
  const std::string free_note = std::to_string(ffd.free_coefficients().size()) + " coefficients, " + config;
  if (options.solver == FfdSolverKind::kGolden || options.compare) {
    say("FFD golden-section search: " + free_note + ", each alone then " + std::to_string(options.sweeps) + " sweeps");
    const std::vector<GoldenStage> golden = ffd.SolveGolden(options.sweeps);
    // Sweeps continue from the previous one: a sweep's time is its own searches.
    for (size_t s = 0; s < golden.size(); ++s) {
      const bool last = options.solver == FfdSolverKind::kGolden && s + 1 == golden.size();
      SKINFFD_RETURN_IF_ERROR(add_stage("FFD golden " + golden[s].name, weighted, golden[s].coefficients,
                                        golden[s].seconds + (s <= 1 ? build_seconds : 0.0),
                                        std::to_string(golden[s].evaluations) + " evaluations", last));
    }
  }
  if (options.solver != FfdSolverKind::kExact && !options.compare) return Status::Ok();

  say("FFD exact least squares: " + free_note);
  start = Clock::now();
  std::vector<double> coefficients;
  SKINFFD_RETURN_IF_ERROR(ffd.SolveExact(regularization, &coefficients));
  const bool exact_chosen = options.solver == FfdSolverKind::kExact;
  SKINFFD_RETURN_IF_ERROR(add_stage("FFD exact", weighted, coefficients,
                                    SecondsSince(start) + build_seconds + selection_seconds,
                                    free_note + ", ridge " + std::to_string(options.selection.ridge), exact_chosen));
  if (!exact_chosen || options.refine_rounds == 0) return Status::Ok();

  // Joint refinement: weights under the fitted FFD, then the FFD under the
  // new weights, each exact given the other, while the example RMSE falls by
  // more than refine_tolerance (a round that does not lower it is dropped).
  // The rig written is the round with the lowest held-out RMSE when the set
  // has holdout poses (more rounds can overfit), else the lowest example RMSE.
  const bool by_holdout = !set.holdout.empty();
  auto score = [&](const StageReport& stage) { return by_holdout ? stage.holdout_rmse : stage.example_rmse; };
  double example_rmse = result->stages.back().example_rmse, best_score = score(result->stages.back());
  std::vector<double> offsets;
  WeightSolution refined;
  for (uint32_t round = 1; round <= options.refine_rounds; ++round) {
    start = Clock::now();
    ffd.RestOffsets(coefficients, &offsets);
    SKINFFD_RETURN_IF_ERROR(SolveWeights(set, inputs, weight_options, initial_influences, initial_joints,
                                         initial_weights, offsets, &refined));
    BakedRig reweighted = base;
    BakeWeights(refined.influences, refined.joints, refined.weights, &reweighted);
    FfdProblem next;
    SKINFFD_RETURN_IF_ERROR(
        FfdProblem::Build(reweighted, result->lattice, drivers, keys, set.examples, options.selection.axes_mask, &next));
    std::vector<double> next_coefficients;
    SKINFFD_RETURN_IF_ERROR(next.SolveExact(regularization, &next_coefficients));
    BakedRig candidate = reweighted;
    BakeFfd(result->lattice, drivers, keys, next_coefficients, &candidate);
    StageReport stage{"refine round " + std::to_string(round), 0, 0, SecondsSince(start), WeightNote(refined)};
    SKINFFD_RETURN_IF_ERROR(MeasureStage(candidate, set, &stage));
    const bool lower = stage.example_rmse < example_rmse;
    const bool converging = stage.example_rmse < example_rmse * (1 - options.refine_tolerance);
    if (!lower) stage.note += "; not kept (example RMSE did not fall)";
    result->stages.push_back(stage);
    if (!lower) break;
    example_rmse = stage.example_rmse;
    if (score(stage) < best_score) {
      best_score = score(stage);
      result->rig = std::move(candidate);
      result->chosen_stage = stage.name;
      result->weight_solution = refined;
    }
    ffd = std::move(next);
    coefficients = std::move(next_coefficients);
    if (!converging) break;
  }
  return Status::Ok();
}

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
  report["ffd_solver"] = solvers[int(options.solver)];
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
    drivers.push_back(set.rest.joints[d.joint].name + ":" + AxisName(d.axis));
  report["drivers"] = drivers;
  const WeightSolution& ws = result.weight_solution;
  report["weights"] = {{"prior_weight", options.weights.prior_weight},
                       {"smooth_weight", options.weights.smooth_weight},
                       {"initial_weights", options.initial_weights == InitialWeights::kNearestJoint ? "nearest-joint" : "file"},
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

}  // namespace skinffd::fitter
