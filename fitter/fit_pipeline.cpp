// SPDX-License-Identifier: MIT
#include "fitter/fit_pipeline.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>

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


// A configuration in words, for the progress lines and the FFD rows' notes.
std::string ConfigText(const FfdCandidate& c) {
  char config[160];
  std::snprintf(config, sizeof config, "%s model, %s lattice %s, smoothness %g", runtime::DriverModelName(c.model),
                runtime::LatticeBasisName(c.basis), DivisionsText(c.divisions).c_str(), c.smoothness);
  return config;
}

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

// Runtime error of a baked rig on the examples and the holdout poses, and
// on `interpolated` poses when given (one Deformer for all).
Status MeasureStage(const BakedRig& rig, const formats::ExampleSet& set, StageReport* stage,
                    const std::vector<formats::Example>& interpolated = {}) {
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
  if (!interpolated.empty()) {
    SKINFFD_RETURN_IF_ERROR(MeasureRigError(*deformer, interpolated, &report));
    stage->interpolated_rmse = report.rmse;
  }
  return Status::Ok();
}

Status SolveWeights(const formats::ExampleSet& set, const WeightExamples& in, const WeightSolverOptions& options,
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

std::string DriverName(const formats::RestModel& rest, const DriverSpec& spec) {
  return rest.joints[spec.joint].name + ":" + runtime::DriverCoordinateName(spec.coordinate, spec.axis);
}

DetectedDrivers DetectDrivers(const formats::ExampleSet& set, const DriverDetectionOptions& options) {
  DetectedDrivers out;
  const formats::RestModel& rest = set.rest;
  const uint32_t J = rest.joint_count(), E = uint32_t(set.examples.size());
  struct Candidate {
    DriverSpec spec;
    std::vector<double> values;  // per example
    double range = 0;
  };
  auto candidate = [&](uint32_t joint, uint32_t axis, runtime::DriverCoordinate coordinate) {
    Candidate c;
    c.spec = {joint, axis, coordinate};
    runtime::Driver d;
    d.joint = joint;
    d.axis = axis;
    d.coordinate = coordinate;
    double lo = INFINITY, hi = -INFINITY;
    for (const formats::Example& ex : set.examples) {
      c.values.push_back(DriverValue(ex.pose, d));
      lo = std::min(lo, c.values.back());
      hi = std::max(hi, c.values.back());
    }
    c.range = E > 0 ? hi - lo : 0;
    return c;
  };
  auto degrees = [](double rad) {
    char text[32];
    std::snprintf(text, sizeof text, "%.2f degrees", rad * 180 / M_PI);
    return std::string(text);
  };
  std::vector<Candidate> kept;
  for (uint32_t j = 0; j < J; ++j) {
    // The bone axis: the joint's own axis nearest its first child's offset.
    int32_t bone_axis = -1;
    for (uint32_t c = j + 1; c < J && bone_axis < 0; ++c)
      if (rest.joints[c].parent == int32_t(j)) {
        const auto& t = rest.joints[c].translation;
        const double len = std::hypot(t[0], t[1], t[2]);
        if (len > 0) {
          bone_axis = 0;
          for (int a = 1; a < 3; ++a)
            if (std::abs(t[a]) > std::abs(t[bone_axis])) bone_axis = a;
        }
      }
    std::vector<Candidate> euler, swing_twist;
    for (uint32_t a = 0; a < 3; ++a) euler.push_back(candidate(j, a, runtime::DriverCoordinate::kEuler));
    if (bone_axis >= 0)
      for (auto c : {runtime::DriverCoordinate::kTwist, runtime::DriverCoordinate::kSwingA,
                     runtime::DriverCoordinate::kSwingB})
        swing_twist.push_back(candidate(j, uint32_t(bone_axis), c));
    auto moving = [&](const std::vector<Candidate>& cs) {
      return std::count_if(cs.begin(), cs.end(), [&](const Candidate& c) { return c.range >= options.min_range_rad; });
    };
    bool use_swing_twist = false;
    switch (options.coordinates) {
      case DriverCoordinates::kEuler: break;
      case DriverCoordinates::kSwingTwist: use_swing_twist = !swing_twist.empty(); break;
      case DriverCoordinates::kAuto:
        use_swing_twist = !swing_twist.empty() && moving(swing_twist) < moving(euler);
        break;
    }
    std::vector<Candidate>& chosen = use_swing_twist ? swing_twist : euler;
    double largest = 0;
    for (const Candidate& c : chosen) largest = std::max(largest, c.range);
    for (Candidate& c : chosen) {
      if (c.range < 1e-4) continue;  // does not move at all: not worth a line
      if (c.range >= options.min_range_rad && c.range < options.secondary_fraction * largest) {
        char text[96];
        std::snprintf(text, sizeof text, ", under %g of the joint's largest (%s)", options.secondary_fraction,
                      degrees(largest).c_str());
        out.dropped.push_back(DriverName(rest, c.spec) + ": moves " + degrees(c.range) + text);
        continue;
      }
      if (c.range < options.min_range_rad) {
        out.dropped.push_back(DriverName(rest, c.spec) + ": moves " + degrees(c.range) + " over the examples, under " +
                              degrees(options.min_range_rad));
        continue;
      }
      kept.push_back(std::move(c));
    }
  }
  // Correlated drivers whose regions meet: keep the one that moves most.
  auto region_meets = [&](uint32_t a, uint32_t b) {
    const int32_t pa = rest.joints[a].parent, pb = rest.joints[b].parent;
    return a == b || pa == int32_t(b) || pb == int32_t(a) || (pa >= 0 && pa == pb);
  };
  auto correlation = [&](const Candidate& a, const Candidate& b) {
    double ma = 0, mb = 0;
    for (uint32_t e = 0; e < E; ++e) ma += a.values[e], mb += b.values[e];
    ma /= E, mb /= E;
    double sab = 0, saa = 0, sbb = 0;
    for (uint32_t e = 0; e < E; ++e) {
      sab += (a.values[e] - ma) * (b.values[e] - mb);
      saa += (a.values[e] - ma) * (a.values[e] - ma);
      sbb += (b.values[e] - mb) * (b.values[e] - mb);
    }
    return saa > 0 && sbb > 0 ? sab / std::sqrt(saa * sbb) : 0.0;
  };
  std::vector<uint32_t> order(kept.size());
  for (uint32_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return kept[a].range > kept[b].range; });
  std::vector<uint8_t> drop(kept.size(), 0);
  for (size_t x = 0; x < order.size(); ++x) {
    const Candidate& big = kept[order[x]];
    if (drop[order[x]]) continue;
    for (size_t y = x + 1; y < order.size(); ++y) {
      Candidate& small = kept[order[y]];
      if (drop[order[y]] || !region_meets(big.spec.joint, small.spec.joint)) continue;
      const double r = correlation(big, small);
      if (std::abs(r) > options.max_correlation) {
        drop[order[y]] = 1;
        char text[64];
        std::snprintf(text, sizeof text, " (r = %.4f), which moves more", r);
        out.dropped.push_back(DriverName(rest, small.spec) + ": follows " + DriverName(rest, big.spec) + text);
      }
    }
  }
  for (size_t i = 0; i < kept.size(); ++i)
    if (!drop[i]) out.drivers.push_back(kept[i].spec);
  return out;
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

namespace {
// One pose: every angle within 1e-9 rad, every translation within 1e-9 of
// its size (the manifest's angles are already in (-pi, pi]).
bool SamePose(const formats::Pose& a, const formats::Pose& b) {
  for (size_t i = 0; i < a.euler_rad.size(); ++i)
    if (std::abs(a.euler_rad[i] - b.euler_rad[i]) > 1e-9) return false;
  for (size_t i = 0; i < a.translations.size(); ++i)
    if (std::abs(a.translations[i] - b.translations[i]) > 1e-9 * (1 + std::abs(a.translations[i]))) return false;
  return true;
}

double RmsDistance(const std::vector<double>& a, const std::vector<double>& b) {
  double sum = 0;
  for (size_t i = 0; i < a.size() && i < b.size(); ++i) sum += (a[i] - b[i]) * (a[i] - b[i]);
  return a.empty() ? 0.0 : std::sqrt(sum / double(a.size() / 3));
}
}  // namespace

std::vector<std::string> ExampleSetWarnings(const formats::ExampleSet& set) {
  std::vector<std::string> out;
  const double diagonal = BoundingBoxDiagonal(set.rest.positions);
  const double same_mesh = 1e-6 * diagonal;  // float rounding of an OBJ's digits is far below
  char number[64];
  auto quoted = [](const formats::Example& e) { return "\"" + e.name + "\""; };
  const std::vector<formats::Example>& examples = set.examples;
  for (size_t a = 0; a < examples.size(); ++a)
    for (size_t b = a + 1; b < examples.size(); ++b) {
      if (!SamePose(examples[a].pose, examples[b].pose)) continue;
      const double d = RmsDistance(examples[a].positions, examples[b].positions);
      std::snprintf(number, sizeof number, "%.3g", d);
      out.push_back(d <= same_mesh
                        ? "examples " + quoted(examples[a]) + " and " + quoted(examples[b]) +
                              " are one pose and one mesh: the second adds nothing to the fit, and in validation "
                              "it holds out what the other trains on"
                        : "examples " + quoted(examples[a]) + " and " + quoted(examples[b]) +
                              " are one pose with different meshes (RMS " + number + " apart): the fit can only "
                              "average them");
    }
  for (const formats::Example& h : set.holdout)
    for (const formats::Example& e : examples)
      if (SamePose(h.pose, e.pose)) {
        out.push_back("holdout pose " + quoted(h) + " is example " + quoted(e) +
                      "'s pose: its error measures that example's fit, not how the rig generalises");
        break;
      }
  // At rest the correctives are zero and the skinning is the rest mesh's.
  formats::Pose rest;
  rest.euler_rad.assign(3 * set.rest.joints.size(), 0.0);
  for (const formats::RestJoint& j : set.rest.joints) rest.translations.insert(rest.translations.end(), j.translation.begin(), j.translation.end());
  for (const formats::Example& e : examples) {
    if (!SamePose(e.pose, rest)) continue;
    const double d = RmsDistance(e.positions, set.rest.positions);
    if (d <= 1e-4 * diagonal) continue;
    std::snprintf(number, sizeof number, "%.3g (%.2g of the diagonal)", d, d / diagonal);
    out.push_back("example " + quoted(e) + " is in the rest pose, but its mesh is RMS " + number +
                  " from the rest mesh: at rest the rig gives the rest mesh, so that difference stays");
  }
  // Points in no triangle (locators, leftovers) are not what the lattices
  // are placed around (LatticeFramePositions): said, since one outside
  // every lattice keeps its skinning alone.
  const std::vector<uint8_t> in_triangle = VerticesInTriangles(set.rest);
  const size_t stray = size_t(std::count(in_triangle.begin(), in_triangle.end(), uint8_t{0}));
  if (stray > 0) {
    const size_t first = size_t(std::find(in_triangle.begin(), in_triangle.end(), uint8_t{0}) - in_triangle.begin());
    out.push_back(std::to_string(stray) + (stray == 1 ? " rest vertex is" : " rest vertices are") +
                  " in no triangle (the first is vertex " +
                  std::to_string(first) + "): the FFD lattices are placed around the triangles' vertices, so such a "
                  "point outside them gets no corrective");
  }
  return out;
}

Status CheckExampleSet(const formats::ExampleSet& set) {
  const size_t E = set.examples.size();
  if (E == 0) return Status::Error(set.manifest_path + ": no examples to fit");
  // Examples that all share one pose cannot tell the joints apart: every
  // weight would come from the prior alone. That is an input error.
  if (E >= 2 && std::all_of(set.examples.begin(), set.examples.end(),
                            [&](const formats::Example& ex) { return SamePose(ex.pose, set.examples[0].pose); }))
    return Status::Error(set.manifest_path + ": all " + std::to_string(E) +
                         " examples have the same pose; the fit needs examples in different poses");
  return Status::Ok();
}

Status FitInitialWeights(const formats::ExampleSet& set, const InitialWeightsOptions& options,
                         const ProgressFn& /*progress: too quick to report*/, InitialWeightsStage* stage) {
  const formats::RestModel& rest = set.rest;
  *stage = InitialWeightsStage{};
  stage->influences = rest.initial_influences;
  stage->joints = rest.initial_joints;
  stage->weights = rest.initial_weights;
  std::string note = "JOINTS_0/WEIGHTS_0 of " + rest.source;
  if (options.kind == InitialWeights::kNearestJoint || stage->influences == 0) {
    NearestJointWeights(rest, &stage->joints, &stage->weights);
    stage->influences = 1;
    note = "rigid, nearest joint";
  }
  BakedRig rig = BakeRestModel(rest);
  BakeWeights(stage->influences, stage->joints, stage->weights, &rig);
  stage->report = {"initial weights", 0, 0, 0, note};
  return MeasureStage(rig, set, &stage->report);
}

Status FitWeights(const formats::ExampleSet& set, const InitialWeightsStage& initial,
                  const WeightSolverOptions& options, const ProgressFn& progress, WeightStage* stage) {
  auto say = [&](const std::string& text) {
    if (progress) progress(text);
  };
  SKINFFD_RETURN_IF_ERROR(CheckExampleSet(set));
  const formats::RestModel& rest = set.rest;
  const uint32_t V = rest.vertex_count(), J = rest.joint_count(), E = uint32_t(set.examples.size());
  *stage = WeightStage{};
  stage->options = options;
  stage->options.max_influences = std::min(options.max_influences, J);
  say("fitting weights: " + std::to_string(V) + " vertices, " + std::to_string(J) + " joints, " +
      std::to_string(E) + " examples, K = " + std::to_string(stage->options.max_influences));
  const BakedRig base = BakeRestModel(rest);
  WeightExamples& examples = stage->examples;
  SKINFFD_RETURN_IF_ERROR(ExampleSkinMatrices(base, set.examples, &examples.skin));
  examples.targets.reserve(size_t(E) * 3 * V);
  for (const formats::Example& ex : set.examples)
    examples.targets.insert(examples.targets.end(), ex.positions.begin(), ex.positions.end());
  const auto start = Clock::now();
  if (stage->options.smooth_weight > 0)
    BuildVertexNeighbours(rest.positions, rest.triangles, &examples.neighbour_offsets, &examples.neighbours);
  SKINFFD_RETURN_IF_ERROR(SolveWeights(set, examples, stage->options, initial.influences, initial.joints,
                                       initial.weights, {}, &stage->solution));
  const WeightSolution& ws = stage->solution;
  stage->rig = base;
  BakeWeights(ws.influences, ws.joints, ws.weights, &stage->rig);
  stage->report = {"weights only", 0, 0, SecondsSince(start), WeightNote(ws)};
  stage->weights_l1_mean = stage->weights_l1_max = std::numeric_limits<double>::quiet_NaN();
  if (rest.initial_influences > 0)
    WeightDistance(V, J, ws.influences, ws.joints, ws.weights, rest.initial_influences, rest.initial_joints,
                   rest.initial_weights, &stage->weights_l1_mean, &stage->weights_l1_max);
  SKINFFD_RETURN_IF_ERROR(MeasureStage(stage->rig, set, &stage->report));
  char line[80];
  std::snprintf(line, sizeof line, "fitted weights in %.3f s", stage->report.seconds);
  say(line);
  return Status::Ok();
}

Status CheckDriversMove(const formats::ExampleSet& set, std::span<const DriverSpec> drivers) {
  // A driver asked for by name whose coordinate is the same in every
  // example has nothing to fit: its corrective would be whatever the
  // regularisation leaves (zero), and its validation meaningless.
  for (const DriverSpec& spec : drivers) {
    float lo = INFINITY, hi = -INFINITY;
    for (const formats::Example& ex : set.examples) {
      const float value = DriverValue(ex.pose, spec);
      lo = std::min(lo, value);
      hi = std::max(hi, value);
    }
    if (!(hi - lo > 1e-5f)) {
      char value[48];
      std::snprintf(value, sizeof value, "%.4g degrees", double(lo) * 180 / M_PI);
      return Status::Error(set.manifest_path + ": driver " + DriverName(set.rest, spec) +
                           " does not move across the examples (every example gives it " + value +
                           "): there is nothing to fit it to");
    }
  }
  return Status::Ok();
}

Status SelectFfd(const formats::ExampleSet& set, const WeightStage& weights, std::span<const DriverSpec> drivers,
                 const DriverDetectionOptions& detection, const FfdSelectionOptions& options,
                 const ProgressFn& progress, SelectionStage* stage, const RegionFfdOptions& region_options) {
  auto say = [&](const std::string& text) {
    if (progress) progress(text);
  };
  const formats::RestModel& rest = set.rest;
  *stage = SelectionStage{};
  if (drivers.empty()) {
    DetectedDrivers detected = DetectDrivers(set, detection);
    stage->drivers = std::move(detected.drivers);
    stage->dropped_drivers = std::move(detected.dropped);
    for (const std::string& line : stage->dropped_drivers) say("FFD driver dropped: " + line);
  } else {
    SKINFFD_RETURN_IF_ERROR(CheckDriversMove(set, drivers));
    stage->drivers.assign(drivers.begin(), drivers.end());
  }
  if (stage->drivers.empty()) {
    say("no joint angle varies across the examples: no FFD driver, weights only");
    return Status::Ok();
  }
  // The rig file holds at most kMaxDrivers: said before any solve, not at the bake.
  if (stage->drivers.size() > runtime::kMaxDrivers)
    return Status::Error(std::to_string(stage->drivers.size()) + " FFD drivers, more than a rig holds (" +
                         std::to_string(runtime::kMaxDrivers) + "); name the drivers wanted with --driver");
  for (const DriverSpec& d : stage->drivers) say("FFD driver: " + DriverName(rest, d));
  // A driver's value is an angle in [-pi, pi]: when the examples' angles
  // cross the half turn (their largest gap on the circle is not the one
  // through +-180 degrees), the examples on either side sit at the two ends
  // of its table or line, and poses between them jump from one end to the
  // other. Said, not changed.
  for (const DriverSpec& spec : stage->drivers) {
    std::vector<double> values = {0.0};  // the rest angle: a table's keys hold it, so a range through 0 is no crossing
    for (const formats::Example& ex : set.examples) values.push_back(DriverValue(ex.pose, spec));
    std::sort(values.begin(), values.end());
    if (values.size() < 2) continue;
    double largest = 0;
    for (size_t i = 1; i < values.size(); ++i) largest = std::max(largest, values[i] - values[i - 1]);
    const double through_half_turn = values.front() + 2 * M_PI - values.back();
    if (through_half_turn < largest) {
      char text[200];
      std::snprintf(text, sizeof text,
                    ": the examples' angles cross +-180 degrees (from %.1f to %.1f the short way round); "
                    "poses between those ends jump across the driver's range",
                    values.back() * 180 / M_PI, values.front() * 180 / M_PI);
      say("FFD driver " + DriverName(rest, spec) + text);
    }
  }
  const auto start = Clock::now();
  std::vector<uint32_t> joints;
  for (const DriverSpec& d : stage->drivers) joints.push_back(d.joint);
  std::sort(joints.begin(), joints.end());
  const size_t distinct = size_t(std::unique(joints.begin(), joints.end()) - joints.begin());
  stage->regional = options.layout == FfdLayout::kRegions || (options.layout == FfdLayout::kAuto && distinct >= 2);
  stage->options = options;
  stage->region_options = region_options;
  stage->axes_mask = options.axes_mask;
  stage->support = options.support;
  if (stage->regional) {
    say("FFD regions: a lattice per joint with drivers (" + std::to_string(distinct) +
        " joints), each configuration chosen on its region's residual, then solved by block Gauss-Seidel");
    SKINFFD_RETURN_IF_ERROR(
        FitRegionFfd(set, weights.rig, stage->drivers, options, region_options, progress, &stage->regions));
    stage->seconds = SecondsSince(start);
    // A driver whose joint and parent weight no vertex has no region, so no
    // corrective: it is dropped (and said so), not listed as if baked.
    std::vector<DriverSpec> baked;
    for (const FfdRegion& region : stage->regions.regions) baked.insert(baked.end(), region.specs.begin(), region.specs.end());
    std::vector<DriverSpec> kept;  // in the order given
    for (const DriverSpec& d : stage->drivers) {
      if (std::any_of(baked.begin(), baked.end(), [&](const DriverSpec& b) {
            return b.joint == d.joint && b.axis == d.axis && b.coordinate == d.coordinate;
          })) {
        kept.push_back(d);
        continue;
      }
      char text[128];
      std::snprintf(text, sizeof text, ": no vertex is weighted %g or more by its joint or the joint's parent, so no region",
                    options.support.min_weight);
      stage->dropped_drivers.push_back(DriverName(rest, d) + text);
      say("FFD driver dropped: " + stage->dropped_drivers.back());
    }
    stage->drivers = std::move(kept);
    if (stage->regions.regions.empty()) {
      say("no FFD driver's joint weights any vertex: weights only");
      stage->regional = false;
      return Status::Ok();
    }
    // Every region's search validated alike.
    const FfdSelection& first = stage->regions.regions.front().selection;
    stage->selection.validation = first.validation;
    stage->selection.by_holdout = first.by_holdout;
    stage->selection.rule = first.rule;
    say("FFD regions: " + std::to_string(stage->regions.regions.size()) + " regions, " +
        std::to_string(stage->regions.sweeps_run) + " rounds (" + stage->regions.stopped + ")");
    return Status::Ok();
  }
  SKINFFD_RETURN_IF_ERROR(ChooseFfd(set, weights.rig, stage->drivers, options, progress, &stage->selection));
  stage->seconds = SecondsSince(start);
  const FfdCandidate& chosen = stage->selection.chosen;
  stage->lattice =
      LatticeAroundMesh(LatticeFramePositions(rest, options), chosen.divisions, options.lattice_padding, chosen.basis);
  MakeDrivers(set.examples, stage->drivers, chosen.model, runtime::ControlPointCount(stage->lattice),
              &stage->runtime_drivers, &stage->keys);
  stage->regularization = {options.ridge, chosen.smoothness, options.key_smoothness};
  if (!stage->selection.curve.empty()) {
    // The validation was described when the search began; here its result.
    char held_out[48];
    std::snprintf(held_out, sizeof held_out, "held-out RMSE %.6g", chosen.validation_rmse);
    say("chose " + ConfigText(chosen) + " (" + held_out + ", of " + std::to_string(stage->selection.curve.size()) +
        " configurations)");
  }
  return Status::Ok();
}

Status FitFfd(const formats::ExampleSet& set, const WeightStage& weights, const SelectionStage& selection,
              const FfdSolveOptions& options, const ProgressFn& progress, FfdStage* stage) {
  auto say = [&](const std::string& text) {
    if (progress) progress(text);
  };
  *stage = FfdStage{};
  if (options.solver == FfdSolverKind::kNone || selection.drivers.empty()) return Status::Ok();
  if (selection.regional) {
    if (options.solver != FfdSolverKind::kExact || options.compare)
      return Status::Error("the golden-section search fits one lattice: regional correctives need --ffd-solver exact "
                           "(or --ffd-layout one)");
    stage->regions = selection.regions;
    BakedRig rig = weights.rig;
    BakeRegionFfd(stage->regions, &rig);
    size_t coefficients = 0;
    for (const FfdRegion& r : stage->regions.regions) coefficients += r.coefficients.size();
    StageReport report{"FFD exact", 0, 0, selection.seconds,
                       std::to_string(stage->regions.regions.size()) + " regional lattices, " +
                           std::to_string(coefficients) + " coefficients, " +
                           std::to_string(stage->regions.sweeps_run) + " Gauss-Seidel rounds"};
    SKINFFD_RETURN_IF_ERROR(MeasureStage(rig, set, &report));
    say("FFD exact least squares: " + report.note);
    stage->reports.push_back(report);
    stage->rig = std::move(rig);
    stage->chosen_stage = report.name;
    stage->solved_exact = true;
    return Status::Ok();
  }
  auto start = Clock::now();
  SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(weights.rig, selection.lattice, selection.runtime_drivers, selection.keys,
                                            set.examples, selection.axes_mask, &stage->problem, selection.support));
  const double build_seconds = SecondsSince(start);

  auto add_stage = [&](const std::string& name, const std::vector<double>& coefficients, double seconds,
                       const std::string& note, bool chosen) -> Status {
    BakedRig rig = weights.rig;
    BakeFfd(selection.lattice, selection.runtime_drivers, selection.keys, coefficients, &rig);
    StageReport report{name, 0, 0, seconds, note};
    SKINFFD_RETURN_IF_ERROR(MeasureStage(rig, set, &report));
    stage->reports.push_back(report);
    if (chosen) {
      stage->rig = std::move(rig);
      stage->chosen_stage = name;
    }
    return Status::Ok();
  };
  const std::string free_note = std::to_string(stage->problem.free_coefficients().size()) + " coefficients, " +
                                ConfigText(selection.selection.chosen);
  if (options.solver == FfdSolverKind::kGolden || options.compare) {
    // The search has no smoothness term, whatever the exact solve beside it
    // (--compare) was chosen with.
    FfdCandidate searched = selection.selection.chosen;
    searched.smoothness = 0;
    say("FFD golden-section search: " + std::to_string(stage->problem.free_coefficients().size()) + " coefficients, " +
        ConfigText(searched) + ", each alone then " + std::to_string(options.sweeps) + " sweeps");
    const std::vector<GoldenStage> golden = stage->problem.SolveGolden(options.sweeps);
    // Sweeps continue from the previous one: a sweep's time is its own searches.
    for (size_t s = 0; s < golden.size(); ++s) {
      const bool last = options.solver == FfdSolverKind::kGolden && s + 1 == golden.size();
      SKINFFD_RETURN_IF_ERROR(add_stage("FFD golden " + golden[s].name, golden[s].coefficients,
                                        golden[s].seconds + (s <= 1 ? build_seconds : 0.0),
                                        std::to_string(golden[s].evaluations) + " evaluations", last));
    }
  }
  if (options.solver != FfdSolverKind::kExact && !options.compare) return Status::Ok();

  say("FFD exact least squares: " + free_note);
  start = Clock::now();
  // The selection solved this configuration on all examples already (the
  // same problem: its lattice around the rest mesh's triangles, drivers, weights and
  // regularisation), so its solution is taken as it is.
  const std::vector<double>& solved = selection.selection.chosen_coefficients;
  if (selection.options.lattice_around.empty() && solved.size() == stage->problem.coefficient_count())
    stage->coefficients = solved;
  else
    SKINFFD_RETURN_IF_ERROR(stage->problem.SolveExact(selection.regularization, &stage->coefficients));
  stage->solved_exact = true;
  // The exact row's time includes the selection, which solves the same problem per configuration and fold.
  return add_stage("FFD exact", stage->coefficients, SecondsSince(start) + build_seconds + selection.seconds,
                   free_note + ", ridge " + std::to_string(selection.regularization.ridge),
                   options.solver == FfdSolverKind::kExact);
}

Status RefineJointly(const formats::ExampleSet& set, const InitialWeightsStage& initial, const WeightStage& weights,
                     const SelectionStage& selection, const FfdStage& ffd, const RefinementOptions& options,
                     const ProgressFn& progress, RefinementStage* stage) {
  auto say = [&](const std::string& text) {
    if (progress) progress(text);
  };
  *stage = RefinementStage{};
  if (!ffd.solved_exact) return Status::Error("joint refinement continues from the exact FFD solve, which did not run");
  // Weights under the fitted FFD, then the FFD under the new weights, each
  // exact given the other, while the example RMSE falls by more than the
  // tolerance (a round that does not lower it is dropped). More rounds can
  // overfit, so the round kept is the lowest held-out RMSE when the holdout
  // poses are the validation set; when they are only a test set, choosing by
  // them would leak it into the fit, so the lowest example RMSE then.
  // Without holdout poses, the selection's interpolated poses (when it had
  // them) stand in for them: on twist-wide-arm, refinement chosen by the
  // example RMSE raised the holdout error by a third.
  stage->by_holdout = selection.selection.by_holdout && !set.holdout.empty();
  const std::vector<formats::Example>& between = selection.selection.interpolated_poses;
  stage->by_interpolated = !stage->by_holdout && !between.empty();
  const std::vector<formats::Example> none;
  const std::vector<formats::Example>& measured = stage->by_interpolated ? between : none;
  // A non-finite score never wins (nor stops the rounds as converged).
  auto score = [&](const StageReport& report) {
    const double x =
        stage->by_holdout ? report.holdout_rmse : stage->by_interpolated ? report.interpolated_rmse : report.example_rmse;
    return std::isfinite(x) ? x : INFINITY;
  };
  StageReport exact = ffd.reports.back();
  if (stage->by_interpolated) SKINFFD_RETURN_IF_ERROR(MeasureStage(ffd.rig, set, &exact, between));
  stage->exact_interpolated_rmse = exact.interpolated_rmse;
  double example_rmse = exact.example_rmse, best_score = score(exact);
  const BakedRig base = BakeRestModel(set.rest);
  const FfdProblem* current = &ffd.problem;
  FfdProblem latest;  // the last kept round's problem, once there is one
  std::vector<double> coefficients = ffd.coefficients, offsets;
  WeightSolution refined;
  RegionFfd regions = ffd.regions;
  FfdNormalEquations normal;
  for (uint32_t round = 1; round <= options.rounds; ++round) {
    const auto start = Clock::now();
    if (selection.regional) SKINFFD_RETURN_IF_ERROR(RegionRestOffsets(set, weights.rig, regions, &offsets));
    else current->RestOffsets(coefficients, &offsets);
    SKINFFD_RETURN_IF_ERROR(SolveWeights(set, weights.examples, weights.options, initial.influences, initial.joints,
                                         initial.weights, offsets, &refined));
    BakedRig reweighted = base;
    BakeWeights(refined.influences, refined.joints, refined.weights, &reweighted);
    FfdProblem next;
    std::vector<double> next_coefficients;
    RegionFfd next_regions = regions;
    BakedRig candidate = reweighted;
    if (selection.regional) {
      // One Gauss-Seidel round per refinement round: it starts from the
      // last round's coefficients, and the rounds alternate anyway.
      RegionFfdOptions one_round = selection.region_options;
      one_round.sweeps = 1;
      SKINFFD_RETURN_IF_ERROR(FitRegionFfd(set, reweighted, {}, selection.options, one_round, {}, &next_regions));
      BakeRegionFfd(next_regions, &candidate);
    } else {
      // Same lattice and rest mesh: only the skinning parts are rebuilt.
      SKINFFD_RETURN_IF_ERROR(FfdProblem::Build(reweighted, *current, set.examples, &next));
      SKINFFD_RETURN_IF_ERROR(
          next.SetDrivers(selection.runtime_drivers, selection.keys, selection.axes_mask, selection.support));
      // From the second round on, the last round's equations are refilled
      // (the same structure): no pattern, order or symbolic factor rebuilt.
      SKINFFD_RETURN_IF_ERROR(next.SolveExact(selection.regularization, &next_coefficients, {}, &normal));
      BakeFfd(selection.lattice, selection.runtime_drivers, selection.keys, next_coefficients, &candidate);
    }
    StageReport report{"refine round " + std::to_string(round), 0, 0, SecondsSince(start), WeightNote(refined)};
    SKINFFD_RETURN_IF_ERROR(MeasureStage(candidate, set, &report, measured));
    const bool lower = report.example_rmse < example_rmse;
    const bool converging = report.example_rmse < example_rmse * (1 - options.tolerance);
    if (!lower) report.note += "; not kept (example RMSE did not fall)";
    stage->rounds.push_back(report);
    char line[200];
    if (stage->by_interpolated)
      std::snprintf(line, sizeof line, "%s: example RMSE %.6g, at the interpolated poses %.6g (exact FFD: %.6g), %.3f s%s",
                    report.name.c_str(), report.example_rmse, report.interpolated_rmse, exact.interpolated_rmse,
                    report.seconds, lower ? "" : " (not kept)");
    else if (std::isfinite(report.holdout_rmse))
      std::snprintf(line, sizeof line, "%s: example RMSE %.6g, holdout RMSE %.6g, %.3f s%s", report.name.c_str(),
                    report.example_rmse, report.holdout_rmse, report.seconds, lower ? "" : " (not kept)");
    else
      std::snprintf(line, sizeof line, "%s: example RMSE %.6g, %.3f s%s", report.name.c_str(), report.example_rmse,
                    report.seconds, lower ? "" : " (not kept)");
    say(line);
    if (!lower) break;
    example_rmse = report.example_rmse;
    const bool holdout_converging = !(stage->by_holdout || stage->by_interpolated) ||
                                    score(report) < best_score * (1 - options.holdout_tolerance);
    if (stage->by_interpolated && !(score(report) < best_score))
      stage->rounds.back().note += "; the interpolated poses' error did not fall";
    else if (stage->by_holdout && !(score(report) < best_score))
      stage->rounds.back().note += "; the holdout error did not fall";
    if (score(report) < best_score) {
      best_score = score(report);
      stage->rig = std::move(candidate);
      stage->chosen_stage = report.name;
      stage->weight_solution = refined;
    }
    latest = std::move(next);
    current = &latest;
    coefficients = std::move(next_coefficients);
    regions = std::move(next_regions);
    if (!converging || !holdout_converging) break;
  }
  return Status::Ok();
}

Status CheckLayoutFitsSolver(const FitOptions& options) {
  if (options.selection.layout == FfdLayout::kRegions &&
      (options.ffd.solver == FfdSolverKind::kGolden || options.ffd.compare))
    return Status::Error("--ffd-layout regions: the golden-section search (--ffd-solver golden, or --compare) fits "
                         "one lattice; use --ffd-layout one, or the exact solver without --compare");
  return Status::Ok();
}

namespace {

// What FitCorrectives tells its caller about the rig it left in the result.
struct Correctives {
  bool regional = false;
  bool by_holdout = false;    // the refinement's rounds were chosen by the holdout poses
  double holdout_rmse = NAN;  // the rig's, at the holdout poses
};

// The corrective stages after the weights: selection, the FFD solve and
// refinement, with `selection_options`; their reports (names prefixed by
// `prefix`) appended to result->stages and the rig chosen among them, with
// its drivers, selection and regions, put in `result`.
Status FitCorrectives(const formats::ExampleSet& set, const FitOptions& options,
                      const FfdSelectionOptions& selection_options, const InitialWeightsStage& initial,
                      const WeightStage& weights, const ProgressFn& progress, const std::string& prefix,
                      FitResult* result, Correctives* out) {
  auto add = [&](std::vector<StageReport> reports) {
    for (StageReport& r : reports) r.name = prefix + r.name;
    result->stages.insert(result->stages.end(), reports.begin(), reports.end());
  };
  SelectionStage selection;
  SKINFFD_RETURN_IF_ERROR(SelectFfd(set, weights, options.drivers, options.detection, selection_options, progress,
                                    &selection, options.regions));
  result->drivers = selection.drivers;
  result->dropped_drivers = selection.dropped_drivers;
  if (selection.drivers.empty()) return Status::Ok();
  result->selection = selection.selection;
  result->lattice = selection.lattice;
  result->regions = selection.regions;
  out->regional = selection.regional;

  FfdStage ffd;
  SKINFFD_RETURN_IF_ERROR(FitFfd(set, weights, selection, options.ffd, progress, &ffd));
  add(ffd.reports);
  result->rig = ffd.rig;
  result->chosen_stage = prefix + ffd.chosen_stage;
  out->holdout_rmse = ffd.reports.back().holdout_rmse;
  // Refinement continues the chosen solve, so only the exact one.
  if (options.ffd.solver != FfdSolverKind::kExact || options.refinement.rounds == 0) return Status::Ok();

  RefinementStage refinement;
  SKINFFD_RETURN_IF_ERROR(
      RefineJointly(set, initial, weights, selection, ffd, options.refinement, progress, &refinement));
  out->by_holdout = refinement.by_holdout;
  const size_t exact_row = result->stages.size() - 1;
  add(refinement.rounds);
  // The exact solve's error at the interpolated poses, which the rounds were
  // measured against, in its own row.
  result->stages[exact_row].interpolated_rmse = refinement.exact_interpolated_rmse;
  if (!refinement.chosen_stage.empty()) {
    result->rig = std::move(refinement.rig);
    result->chosen_stage = prefix + refinement.chosen_stage;
    result->weight_solution = std::move(refinement.weight_solution);
    for (const StageReport& r : refinement.rounds)
      if (r.name == refinement.chosen_stage) out->holdout_rmse = r.holdout_rmse;
  }
  return Status::Ok();
}

}  // namespace

Status FitExampleSet(const formats::ExampleSet& set, const FitOptions& options, FitResult* result,
                     const ProgressFn& progress) {
  SKINFFD_RETURN_IF_ERROR(CheckExampleSet(set));
  if (options.ffd.solver != FfdSolverKind::kNone) {  // before the weights: these need the poses only
    SKINFFD_RETURN_IF_ERROR(CheckDriversMove(set, options.drivers));
    SKINFFD_RETURN_IF_ERROR(CheckValidationCanRun(set, options.selection));
    SKINFFD_RETURN_IF_ERROR(CheckLayoutFitsSolver(options));
  }
  *result = FitResult{};
  result->bbox_diagonal = BoundingBoxDiagonal(set.rest.positions);
  auto add = [&](const std::vector<StageReport>& reports) {
    result->stages.insert(result->stages.end(), reports.begin(), reports.end());
  };

  InitialWeightsStage initial;
  SKINFFD_RETURN_IF_ERROR(FitInitialWeights(set, options.initial, progress, &initial));
  add({initial.report});

  WeightStage weights;
  SKINFFD_RETURN_IF_ERROR(FitWeights(set, initial, options.weights, progress, &weights));
  add({weights.report});
  result->rig = weights.rig;
  result->chosen_stage = weights.report.name;
  result->weight_solution = weights.solution;
  result->weights_l1_mean = weights.weights_l1_mean;
  result->weights_l1_max = weights.weights_l1_max;
  if (options.ffd.solver == FfdSolverKind::kNone) return Status::Ok();

  // The golden-section search fits one lattice (and --compare runs it beside
  // the exact solve on the same lattice): asked for regions, that is an
  // error; left to choose, the layout is one lattice, and the progress says so.
  FfdSelectionOptions selection_options = options.selection;
  if (options.ffd.solver != FfdSolverKind::kExact || options.ffd.compare) {
    SKINFFD_RETURN_IF_ERROR(CheckLayoutFitsSolver(options));
    // The golden-section search has no smoothness term: alone, the lattice
    // is chosen without one (a smoothness searched for would be reported
    // for coefficients that never used it).
    if (!options.ffd.compare) selection_options.smoothness = 0;
    if (selection_options.layout == FfdLayout::kAuto && progress)
      progress("FFD layout: one lattice around the mesh (the golden-section search fits one)");
    selection_options.layout = FfdLayout::kOneLattice;
  }
  Correctives chosen;
  const size_t first_corrective_row = result->stages.size();
  SKINFFD_RETURN_IF_ERROR(
      FitCorrectives(set, options, selection_options, initial, weights, progress, "", result, &chosen));
  if (!chosen.regional || options.selection.model || !chosen.by_holdout) return Status::Ok();
  bool all_linear = true;  // then there is nothing to compare
  for (const FfdRegion& region : result->regions.regions)
    for (const runtime::Driver& d : region.drivers) all_linear = all_linear && d.model == runtime::DriverModel::kLinear;
  if (all_linear) return Status::Ok();

  // The regions chose each model by the holdout error of the FFD solve,
  // before refinement. A table reproduces the examples so closely that
  // refinement has little left to correct the weights by, and on the Cesium
  // walk every region linear refined to a lower holdout error than the
  // models chosen (0.32x weights only against 0.35x; README): so a regional
  // fit whose models were left to choose, and whose rounds are chosen by
  // holdout poses, also fits every region linear, and keeps the rig with
  // the lower holdout error at the end.
  FitResult linear;  // what FitCorrectives does not set, from the weight stage as *result had it
  linear.bbox_diagonal = result->bbox_diagonal;
  linear.weights_l1_mean = result->weights_l1_mean;
  linear.weights_l1_max = result->weights_l1_max;
  linear.rig = weights.rig;
  linear.chosen_stage = weights.report.name;
  linear.weight_solution = weights.solution;
  FfdSelectionOptions linear_options = selection_options;
  linear_options.model = runtime::DriverModel::kLinear;
  if (progress) progress("FFD regions again, every region linear, to compare after refinement:");
  Correctives alternative;
  SKINFFD_RETURN_IF_ERROR(FitCorrectives(set, options, linear_options, initial, weights, progress, "linear: ",
                                         &linear, &alternative));
  auto score = [](double rmse) { return std::isfinite(rmse) ? rmse : INFINITY; };
  const bool keep_linear = score(alternative.holdout_rmse) < score(chosen.holdout_rmse);
  char line[240];
  std::snprintf(line, sizeof line,
                "FFD regions: holdout RMSE %.6g with the models chosen per region, %.6g with every region linear: "
                "kept %s",
                chosen.holdout_rmse, alternative.holdout_rmse,
                keep_linear ? "every region linear" : "the chosen models");
  if (progress) progress(line);
  auto not_kept = [](std::span<StageReport> rows, const char* which) {
    for (StageReport& r : rows) r.note += std::string(r.note.empty() ? "" : "; ") + "not kept (" + which + ")";
  };
  if (keep_linear) {
    not_kept(std::span(result->stages).subspan(first_corrective_row), "models chosen per region");
    linear.linear_regions_kept = true;
    linear.stages.insert(linear.stages.begin(), result->stages.begin(), result->stages.end());
    *result = std::move(linear);
  } else {
    not_kept(linear.stages, "linear regions");
    result->stages.insert(result->stages.end(), linear.stages.begin(), linear.stages.end());
  }
  return Status::Ok();
}

}  // namespace skinffd::fitter
