#include "fitter/fit_pipeline.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>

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
      for (int c = 0; c < 3; ++c) d2 += (rest.positions[3 * v + c] - origins[j][c]) * (rest.positions[3 * v + c] - origins[j][c]);
      if (d2 < best) {
        best = d2;
        (*joints)[v] = j;
      }
    }
  }
}

runtime::Lattice LatticeAroundMesh(const std::vector<double>& positions, std::array<uint32_t, 3> divisions,
                                   double padding) {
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
  return lattice;
}

Status FitExampleSet(const formats::ExampleSet& set, const FitOptions& options, FitResult* result,
                     const ProgressFn& progress) {
  auto say = [&](const std::string& text) {
    if (progress) progress(text);
  };
  const formats::RestModel& rest = set.rest;
  const uint32_t V = rest.vertex_count(), J = rest.joint_count(), E = uint32_t(set.examples.size());
  if (E == 0) return Status::Error(set.manifest_path + ": no examples to fit");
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
  std::vector<Affine3d> skin;
  SKINFFD_RETURN_IF_ERROR(ExampleSkinMatrices(base, set.examples, &skin));
  std::vector<double> targets;
  targets.reserve(size_t(E) * 3 * V);
  for (const formats::Example& ex : set.examples) targets.insert(targets.end(), ex.positions.begin(), ex.positions.end());
  WeightProblem problem;
  problem.vertex_count = V;
  problem.joint_count = J;
  problem.example_count = E;
  problem.skin_matrices = skin;
  problem.rest_positions = rest.positions;
  problem.targets = targets;
  problem.prior_influences = initial_influences;
  problem.prior_joints = initial_joints;
  problem.prior_weights = initial_weights;
  WeightSolverOptions weight_options = options.weights;
  weight_options.max_influences = K;
  auto start = Clock::now();
  std::vector<uint32_t> neighbour_offsets, neighbours;
  if (weight_options.smooth_weight > 0) {
    BuildVertexNeighbours(rest.positions, rest.triangles, &neighbour_offsets, &neighbours);
    problem.neighbour_offsets = neighbour_offsets;
    problem.neighbours = neighbours;
  }
  SKINFFD_RETURN_IF_ERROR(WeightSolver(weight_options).Solve(problem, &result->weight_solution));
  BakedRig weighted = base;
  const WeightSolution& ws = result->weight_solution;
  BakeWeights(ws.influences, ws.joints, ws.weights, &weighted);
  const uint32_t limited = ws.limited_by_subset_search + ws.limited_by_support_search + ws.limited_by_keep_largest;
  StageReport weights_stage{"weights only", 0, 0, SecondsSince(start),
                            "K = " + std::to_string(K) + "; limit active on " + std::to_string(limited) +
                                " vertices (" + std::to_string(ws.limited_by_subset_search) + " subset search, " +
                                std::to_string(ws.limited_by_support_search) + " support search, " +
                                std::to_string(ws.limited_by_keep_largest) + " keep-largest)"};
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
  result->lattice = LatticeAroundMesh(rest.positions, options.lattice_divisions, options.lattice_padding);
  std::vector<runtime::Driver> drivers;
  const uint32_t P = runtime::ControlPointCount(result->lattice);
  for (const DriverSpec& d : result->drivers) {
    runtime::Driver drv;
    drv.joint = d.joint;
    drv.axis = d.axis;
    drv.lattice = 0;
    drv.model = uint32_t(runtime::DriverModel::kLinear);
    drv.coefficient_offset = uint32_t(drivers.size() * 3 * P);
    drivers.push_back(drv);
    say("FFD driver: " + rest.joints[d.joint].name + ":" + AxisName(d.axis));
  }
  FfdProblem ffd;
  start = Clock::now();
  SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weighted, result->lattice, drivers, set.examples, options.axes_mask, &ffd));
  const double build_seconds = SecondsSince(start);

  auto add_stage = [&](const std::string& name, const std::vector<double>& coefficients, double seconds,
                       const std::string& note, bool chosen) -> Status {
    BakedRig rig = weighted;
    BakeFfd(result->lattice, drivers, coefficients, &rig);
    StageReport stage{name, 0, 0, seconds, note};
    SKINFFD_RETURN_IF_ERROR(MeasureStage(rig, set, &stage));
    result->stages.push_back(stage);
    if (chosen) {
      result->rig = std::move(rig);
      result->chosen_stage = name;
    }
    return Status::Ok();
  };
  const std::string free_note = std::to_string(ffd.free_coefficients().size()) + " coefficients";
  if (options.solver == FfdSolverKind::kGolden || options.compare) {
    say("FFD golden-section search: " + free_note + ", each alone then " + std::to_string(options.sweeps) + " sweeps");
    const std::vector<GoldenStage> golden = ffd.SolveGolden(options.sweeps);
    // Sweeps continue from the previous one: a sweep's time is its own searches.
    for (size_t s = 0; s < golden.size(); ++s) {
      const bool chosen = options.solver == FfdSolverKind::kGolden && s + 1 == golden.size();
      SKINFFD_RETURN_IF_ERROR(add_stage("FFD golden " + golden[s].name, golden[s].coefficients,
                                        golden[s].seconds + (s <= 1 ? build_seconds : 0.0),
                                        std::to_string(golden[s].evaluations) + " evaluations", chosen));
    }
  }
  if (options.solver == FfdSolverKind::kExact || options.compare) {
    say("FFD exact least squares: " + free_note);
    start = Clock::now();
    std::vector<double> coefficients;
    SKINFFD_RETURN_IF_ERROR(ffd.SolveExact(options.ffd_regularization, &coefficients));
    char note[96];
    std::snprintf(note, sizeof note, "%s, regularisation %g", free_note.c_str(), options.ffd_regularization);
    SKINFFD_RETURN_IF_ERROR(add_stage("FFD exact", coefficients, SecondsSince(start) + build_seconds, note,
                                      options.solver == FfdSolverKind::kExact));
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
  report["lattice"] = {options.lattice_divisions[0], options.lattice_divisions[1], options.lattice_divisions[2]};
  report["ffd_regularization"] = options.ffd_regularization;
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
                       {"candidates_added_by_kkt_check", ws.candidates_added}};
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
      std::snprintf(holdout_rel, sizeof holdout_rel, "%.5f", s.holdout_rmse / result.bbox_diagonal);
    }
    std::snprintf(line, sizeof line, "%-24s %12.6f %10.5f %12s %10s %9.3f%s\n", s.name.c_str(), s.example_rmse,
                  s.example_rmse / result.bbox_diagonal, holdout, holdout_rel, s.seconds,
                  s.name == result.chosen_stage ? "  <- rig" : "");
    out += line;
  }
  return out;
}

}  // namespace skinffd::fitter
