// SPDX-License-Identifier: MIT
// The twist-arm experiment end to end: the library pipeline, the rig file,
// and the command-line program.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <numbers>
#include <sstream>

#include <Eigen/Dense>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <omp.h>

#include "fitter/cli/fit_report.h"
#include "fitter/ffd_selection.h"
#include "fitter/fit_pipeline.h"
#include "fitter/rig_error.h"
#include "formats/example_manifest.h"
#include "formats/gltf_skin.h"
#include "formats/rig_file.h"
#include "runtime/deformer.h"
#include "runtime/lattice_ffd.h"
#include "runtime/rig_math.h"
#include "test_files.h"

namespace skinffd::fitter {
namespace {

using cli::FormatStageTable;
using testing::CliRun;
using testing::RunCli;

namespace fs = std::filesystem;
constexpr double kDegree = std::numbers::pi / 180;

const std::string kTwistArm = std::string(SKINFFD_SHARED_DATA) + "/twist-arm/examples.json";

const StageReport* FindStage(const FitResult& r, const std::string& name) {
  for (const StageReport& s : r.stages)
    if (s.name == name) return &s;
  return nullptr;
}

// The paper's setting: the linear model on a fixed lattice, no smoothing or
// refinement, every solver compared.
// The paper's method on a finer lattice than the paper's (1x3x1, all axes),
// beside the exact solve.
FitOptions PaperOptions() {
  FitOptions options;
  options.selection.divisions = {1, 3, 1};
  options.selection.basis = runtime::LatticeBasis::kBernstein;
  options.selection.model = runtime::DriverModel::kLinear;
  options.selection.smoothness = 0;
  options.refinement.rounds = 0;
  options.ffd.compare = true;
  return options;
}

// Each test runs in its own process (gtest_discover_tests), so the fits are
// made lazily: a test pays only for the ones it reads. The default fit runs
// with 2 threads, so that the determinism test can compare it with 1.
class TwistArm : public ::testing::Test {
 protected:
  static const formats::ExampleSet& Set() {
    static const formats::ExampleSet set = [] {
      formats::ExampleSet s;
      EXPECT_TRUE(formats::ReadExampleSet(kTwistArm, &s).ok());
      return s;
    }();
    return set;
  }
  static FitResult Fit(const FitOptions& options, int threads) {
    omp_set_num_threads(threads);
    FitResult result;
    const Status s = FitExampleSet(Set(), options, &result);
    EXPECT_TRUE(s.ok()) << s.message();
    omp_set_num_threads(2);
    return result;
  }
  static const FitResult& Paper() {
    static const FitResult result = Fit(PaperOptions(), 2);
    return result;
  }
  static const FitResult& Defaults() {
    static const FitResult result = Fit(FitOptions{}, 2);
    return result;
  }
};

TEST_F(TwistArm, StagesImproveAsThePaperAndTheExactSolveSay) {
  const FitResult* paper = &Paper();
  const formats::ExampleSet* set = &Set();
  const StageReport* initial = FindStage(*paper, "initial weights");
  const StageReport* weights = FindStage(*paper, "weights only");
  const StageReport* alone = FindStage(*paper, "FFD golden each alone");
  const StageReport* sweep1 = FindStage(*paper, "FFD golden sweep 1");
  const StageReport* sweep2 = FindStage(*paper, "FFD golden sweep 2");
  const StageReport* exact = FindStage(*paper, "FFD exact");
  ASSERT_TRUE(initial && weights && alone && sweep1 && sweep2 && exact) << FormatStageTable(*paper);
  EXPECT_LT(weights->example_rmse, initial->example_rmse);
  for (const StageReport* ffd : {alone, sweep1, sweep2, exact}) EXPECT_LT(ffd->example_rmse, weights->example_rmse) << ffd->name;
  EXPECT_LE(sweep2->example_rmse, sweep1->example_rmse);
  for (const StageReport* golden : {alone, sweep1, sweep2}) EXPECT_LE(exact->example_rmse, golden->example_rmse) << golden->name;
  EXPECT_EQ(paper->chosen_stage, "FFD exact");
  ASSERT_EQ(paper->drivers.size(), 1u);
  EXPECT_EQ(set->rest.joints[paper->drivers[0].joint].name, "forearm");
  EXPECT_EQ(paper->drivers[0].axis, 1u);  // the twist is about the forearm's Y
}

// The paper's own setting as near as a lattice can express it (one Bernstein
// cell moving X and Z): the paper's ordering of its schedules, its Tables
// 1-3 (each alone 0.0708 beats sweep 1 0.0718, sweep 2 0.0699 beats both),
// with the exact solve below every one; and 16 coefficients (8 points, X and
// Z). The README's reproduction table is this fit.
TEST_F(TwistArm, ThePapersSettingShowsThePapersOrdering) {
  FitOptions options = PaperOptions();
  options.selection.divisions = {1, 1, 1};
  options.selection.axes_mask = 1 | 4;
  FitResult result;
  std::vector<std::string> progress;
  ASSERT_TRUE(FitExampleSet(Set(), options, &result, [&](const std::string& line) { progress.push_back(line); }).ok());
  const StageReport* weights = FindStage(result, "weights only");
  const StageReport* alone = FindStage(result, "FFD golden each alone");
  const StageReport* sweep1 = FindStage(result, "FFD golden sweep 1");
  const StageReport* sweep2 = FindStage(result, "FFD golden sweep 2");
  const StageReport* exact = FindStage(result, "FFD exact");
  ASSERT_TRUE(weights && alone && sweep1 && sweep2 && exact) << FormatStageTable(result);
  EXPECT_LT(alone->example_rmse, sweep1->example_rmse);
  EXPECT_LT(sweep2->example_rmse, alone->example_rmse);
  EXPECT_LT(exact->example_rmse, sweep2->example_rmse);
  EXPECT_LT(alone->example_rmse, weights->example_rmse);
  bool sixteen = false;
  for (const std::string& line : progress) sixteen = sixteen || line.find("search: 16 coefficients") != std::string::npos;
  EXPECT_TRUE(sixteen) << ::testing::PrintToString(progress);
}

// A point in no triangle far from the mesh (a locator left in it) must not
// stretch the lattice: the fit with it matches the fit without it (the
// independent answer), its sum of squared errors over V + 1 vertices equal
// to the original's over V; the lattice around every vertex had made the
// FFD 42 times worse. The point is said, by index.
TEST_F(TwistArm, AStrayPointDoesNotStretchTheLattice) {
  formats::ExampleSet stray = Set();
  const uint32_t V = stray.rest.vertex_count();
  const double point[3] = {5.0, 5.0, 5.0};  // the arm is about 2 units long
  stray.rest.positions.insert(stray.rest.positions.end(), point, point + 3);
  if (!stray.rest.normals.empty()) stray.rest.normals.insert(stray.rest.normals.end(), {0.0, 0.0, 1.0});
  if (!stray.rest.tangents.empty()) stray.rest.tangents.insert(stray.rest.tangents.end(), {1.0, 0.0, 0.0, 1.0});
  for (uint32_t k = 0; k < stray.rest.initial_influences; ++k) {
    stray.rest.initial_joints.push_back(0);
    stray.rest.initial_weights.push_back(k == 0 ? 1.0 : 0.0);
  }
  for (formats::Example& e : stray.examples) e.positions.insert(e.positions.end(), point, point + 3);  // the root stays
  FitOptions options = PaperOptions();
  options.ffd.compare = false;
  options.selection.basis = runtime::LatticeBasis::kCubicBSpline;
  options.selection.model = runtime::DriverModel::kTable;
  FitResult with, without;
  ASSERT_TRUE(FitExampleSet(Set(), options, &without).ok());
  ASSERT_TRUE(FitExampleSet(stray, options, &with).ok());
  const StageReport* a = FindStage(without, "FFD exact");
  const StageReport* b = FindStage(with, "FFD exact");
  ASSERT_TRUE(a && b);
  EXPECT_NEAR(b->example_rmse * b->example_rmse * (V + 1), a->example_rmse * a->example_rmse * V,
              0.01 * a->example_rmse * a->example_rmse * V);
  bool said = false;
  for (const std::string& w : ExampleSetWarnings(stray))
    said = said || w.find("1 rest vertex is in no triangle (the first is vertex " + std::to_string(V) + ")") !=
                       std::string::npos;
  EXPECT_TRUE(said);
  EXPECT_TRUE(ExampleSetWarnings(Set()).empty());
}

// The golden-section search fits one lattice: asked for a lattice per region
// it is an error (it had silently fitted one lattice), and left to choose
// (--ffd-layout auto) the progress says one lattice is fitted.
TEST_F(TwistArm, GoldenSectionSearchIsOneLatticeOrRefused) {
  FitOptions options = PaperOptions();
  options.selection.layout = FfdLayout::kRegions;
  FitResult result;
  const Status refused = FitExampleSet(Set(), options, &result);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.message().find("--ffd-layout regions"), std::string::npos) << refused.message();
  EXPECT_NE(refused.message().find("one lattice"), std::string::npos) << refused.message();
  options.selection.layout = FfdLayout::kAuto;
  options.ffd.compare = false;
  options.ffd.solver = FfdSolverKind::kGolden;
  std::vector<std::string> progress;
  const Status fitted = FitExampleSet(Set(), options, &result, [&](const std::string& line) { progress.push_back(line); });
  ASSERT_TRUE(fitted.ok()) << fitted.message();
  EXPECT_NE(std::find(progress.begin(), progress.end(),
                      "FFD layout: one lattice around the mesh (the golden-section search fits one)"),
            progress.end());
}

TEST_F(TwistArm, DefaultsChooseByHeldOutErrorAndRefinementNeverRaisesTheError) {
  const FitResult* defaults = &Defaults();
  const FfdSelection& sel = defaults->selection;
  // No holdout poses, one driver: poses interpolated between the examples.
  EXPECT_EQ(sel.validation.rfind("poses interpolated between the examples (4", 0), 0u) << sel.validation;
  EXPECT_GE(sel.curve.size(), 20u);
  const StageReport* exact = FindStage(*defaults, "FFD exact");
  ASSERT_NE(exact, nullptr);
  double previous = exact->example_rmse;
  int kept = 0;
  for (const StageReport& s : defaults->stages) {
    if (s.name.rfind("refine round", 0) != 0) continue;
    if (s.note.find("not kept") == std::string::npos) {
      EXPECT_LT(s.example_rmse, previous) << s.name;
      previous = s.example_rmse;
      ++kept;
    }
  }
  EXPECT_GE(kept, 1);  // else the loop above checked nothing
  // The rig written is the best stage's, never worse than the exact solve.
  const StageReport* chosen = FindStage(*defaults, defaults->chosen_stage);
  ASSERT_NE(chosen, nullptr);
  EXPECT_LE(chosen->example_rmse, exact->example_rmse);
  // Selection is reproducible.
  const FitResult again = Fit(FitOptions{}, 2);
  EXPECT_EQ(again.selection.chosen.divisions, sel.chosen.divisions);
  EXPECT_EQ(again.selection.chosen.model, sel.chosen.model);
  EXPECT_EQ(again.selection.chosen.smoothness, sel.chosen.smoothness);
}

// Driver detection's three drop rules on twist-arm's poses with other
// joints' angles set by hand (the meshes are not consulted): upperarm z
// moves 40 degrees and x 12 (under half of z's: dropped as minor), hand z
// 0.4 (under 2 degrees: dropped), hand x is 0.9 x forearm y (r = 1, and
// forearm y moves more: dropped as following it). Kept: forearm y, upperarm z.
TEST(DriverDetection, DropsBarelyMovingMinorAndFollowingCoordinates) {
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(kTwistArm, &set).ok());
  ASSERT_EQ(set.examples.size(), 5u);
  const double upper_x[5] = {0, 5, 12, 2, 8}, upper_z[5] = {0, 40, 10, 30, 20};
  for (size_t e = 0; e < 5; ++e) {
    std::vector<double>& euler = set.examples[e].pose.euler_rad;
    const double forearm_y = euler[3 * 1 + 1];
    euler[0] = upper_x[e] * kDegree;
    euler[2] = upper_z[e] * kDegree;
    euler[3 * 2 + 0] = 0.9 * forearm_y;
    euler[3 * 2 + 2] = 0.1 * double(e) * kDegree;
  }
  DriverDetectionOptions options;
  options.coordinates = DriverCoordinates::kEuler;
  const DetectedDrivers detected = DetectDrivers(set, options);
  std::vector<std::string> kept;
  for (const DriverSpec& d : detected.drivers) kept.push_back(DriverName(set.rest, d));
  std::sort(kept.begin(), kept.end());
  EXPECT_EQ(kept, (std::vector<std::string>{"forearm:y", "upperarm:z"}));
  auto dropped = [&](const std::string& start) {
    return std::count_if(detected.dropped.begin(), detected.dropped.end(),
                         [&](const std::string& line) { return line.rfind(start, 0) == 0; });
  };
  ASSERT_EQ(detected.dropped.size(), 3u) << ::testing::PrintToString(detected.dropped);
  EXPECT_EQ(dropped("upperarm:x: moves 12.00 degrees, under 0.5 of the joint's largest (40.00 degrees)"), 1);
  EXPECT_EQ(dropped("hand:z: moves 0.40 degrees over the examples, under 2.00 degrees"), 1);
  EXPECT_EQ(dropped("hand:x: follows forearm:y (r = 1.0000)"), 1);
}

// A driver whose joint (and the joint's parent) weights no vertex has no
// region: it is dropped and said so, not reported as a driver of the rig.
// Twist-arm with a prop joint, a second root far from the mesh, its x angle
// moving out of step with the twist.
TEST(DriverDetection, ADriverWithoutARegionIsDroppedNotReported) {
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(kTwistArm, &set).ok());
  formats::RestJoint prop;
  prop.name = "prop";
  prop.skin_index = 3;
  prop.parent = -1;
  prop.translation = {5, 0, 0};
  prop.inverse_bind = {1, 0, 0, -5, 0, 1, 0, -1, 0, 0, 1, 0};
  set.rest.joints.push_back(prop);
  const double prop_x[5] = {0, 60, 20, 90, 40};
  for (size_t e = 0; e < set.examples.size(); ++e) {
    formats::Pose& pose = set.examples[e].pose;
    pose.euler_rad.insert(pose.euler_rad.end(), {prop_x[e] * kDegree, 0, 0});
    pose.translations.insert(pose.translations.end(), prop.translation.begin(), prop.translation.end());
  }
  FitOptions options;
  options.refinement.rounds = 0;
  FitResult result;
  const Status s = FitExampleSet(set, options, &result);
  ASSERT_TRUE(s.ok()) << s.message();
  std::vector<std::string> drivers;
  for (const DriverSpec& d : result.drivers) drivers.push_back(DriverName(set.rest, d));
  EXPECT_EQ(drivers, std::vector<std::string>{"forearm:y"});
  EXPECT_EQ(result.dropped_drivers,
            std::vector<std::string>{
                "prop:x: no vertex is weighted 0.2 or more by its joint or the joint's parent, so no region"});
  ASSERT_FALSE(result.rig.drivers.empty());
  for (const runtime::Driver& d : result.rig.drivers) EXPECT_NE(d.joint, 3u);
}

// A driver whose examples cross the half turn (twist-arm's twists set to 0,
// 60, 120, 170 and 200 degrees: 200 reads -160) is said to: its examples
// sit at both ends of its range. Twist-arm as it is (0 to 100) is not, nor
// a set symmetric about rest (-100 to 100, its widest gap through 0, where
// no example is).
TEST(DriverDetection, ExamplesAcrossTheHalfTurnAreSaid) {
  const double across_twists[5] = {0, 60, 120, 170, 200}, symmetric[5] = {-100, -95, -85, 85, 100};
  for (const double* twists : {(const double*)nullptr, across_twists, symmetric}) {
    const bool across = twists == across_twists;
    formats::ExampleSet set;
    ASSERT_TRUE(formats::ReadExampleSet(kTwistArm, &set).ok());
    if (twists != nullptr)
      for (size_t e = 0; e < 5; ++e) set.examples[e].pose.euler_rad[3 * 1 + 1] = twists[e] * kDegree;
    FitOptions options;
    options.selection.model = runtime::DriverModel::kLinear;
    options.selection.divisions = {1, 1, 1};
    options.selection.smoothness = 0;
    options.refinement.rounds = 0;
    std::vector<std::string> progress;
    FitResult result;
    ASSERT_TRUE(FitExampleSet(set, options, &result, [&](const std::string& line) { progress.push_back(line); }).ok());
    const std::string said =
        "FFD driver forearm:y: the examples' angles cross +-180 degrees (from 170.0 to -160.0 the short way round)";
    EXPECT_EQ(std::count_if(progress.begin(), progress.end(),
                            [&](const std::string& line) { return line.find("cross +-180 degrees") != std::string::npos; }),
              across ? 1 : 0)
        << ::testing::PrintToString(progress);
    if (across) {
      EXPECT_EQ(std::count_if(progress.begin(), progress.end(),
                              [&](const std::string& line) { return line.rfind(said, 0) == 0; }),
                1);
    }
  }
}

TEST_F(TwistArm, RigFileReproducesTheFittersError) {
  for (const FitResult* result : {&Paper(), &Defaults()}) {
    std::string bytes;
    ASSERT_TRUE(formats::SerializeRig(result->rig.view(), result->rig.extras, &bytes).ok());
    formats::RigFile file;
    ASSERT_TRUE(formats::RigFile::LoadFromMemory(std::as_bytes(std::span<const char>(bytes)), &file).ok());
    std::unique_ptr<runtime::Deformer> deformer;
    ASSERT_TRUE(runtime::Deformer::Create(file.rig(), &deformer).ok());
    RigErrorReport report;
    ASSERT_TRUE(MeasureRigError(*deformer, Set().examples, &report).ok());
    EXPECT_DOUBLE_EQ(report.rmse, FindStage(*result, result->chosen_stage)->example_rmse);
  }
}


// The project's own bend set has holdout poses between the fitted ones: the
// model is chosen by them, and every stage reports its holdout error.
TEST(BendArm, HoldoutChoosesTheModelAndMeasuresGeneralisation) {
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(std::string(SKINFFD_TEST_DATA) + "/bend-arm/examples.json", &set).ok());
  FitResult result;
  ASSERT_TRUE(FitExampleSet(set, FitOptions{}, &result).ok());
  EXPECT_EQ(result.selection.validation.rfind("holdout poses", 0), 0u) << result.selection.validation;
  const StageReport* weights = FindStage(result, "weights only");
  const StageReport* chosen = FindStage(result, result.chosen_stage);
  ASSERT_TRUE(weights && chosen);
  for (const StageReport& s : result.stages) EXPECT_TRUE(std::isfinite(s.holdout_rmse)) << s.name;
  EXPECT_LT(chosen->holdout_rmse, 0.5 * weights->holdout_rmse) << FormatStageTable(result);
}

// A regional fit whose models are left to choose also fits every region
// linear and keeps, of the two rigs after refinement, the one with the lower
// holdout error; each path's rig, found here by hand, is its lowest-holdout
// row among the FFD solve and the refinement rounds it kept. With the model
// given there is one path.
TEST(TwistBendArm, RegionFitKeepsTheLowerHoldoutOfChosenAndLinearModels) {
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(std::string(SKINFFD_TEST_DATA) + "/twist-bend-arm/examples.json", &set).ok());
  ASSERT_FALSE(set.holdout.empty());
  FitOptions options;
  options.selection.layout = FfdLayout::kRegions;
  options.regions.work_limit_seconds = 0.5;  // the search's and the rounds' cost, not what is tested
  options.refinement.rounds = 2;
  FitResult result;
  ASSERT_TRUE(FitExampleSet(set, options, &result).ok());
  double best[2] = {INFINITY, INFINITY};  // models chosen per region, every region linear
  std::string best_name[2];
  for (const StageReport& s : result.stages) {
    const bool linear = s.name.rfind("linear: ", 0) == 0;
    const std::string stage = linear ? s.name.substr(8) : s.name;
    if (stage != "FFD exact" && stage.rfind("refine round", 0) != 0) continue;
    if (s.note.find("example RMSE did not fall") != std::string::npos) continue;
    if (s.holdout_rmse < best[linear]) {
      best[linear] = s.holdout_rmse;
      best_name[linear] = s.name;
    }
  }
  ASSERT_TRUE(std::isfinite(best[0]) && std::isfinite(best[1])) << FormatStageTable(result);
  ASSERT_NE(best[0], best[1]) << FormatStageTable(result);  // so the choice is seen
  EXPECT_EQ(result.chosen_stage, best_name[best[1] < best[0]]) << FormatStageTable(result);
  // The regions reported are the kept path's.
  EXPECT_EQ(result.linear_regions_kept, best[1] < best[0]);
  ASSERT_FALSE(result.regions.regions.empty());
  if (result.linear_regions_kept) {
    for (const FfdRegion& r : result.regions.regions)
      for (const runtime::Driver& d : r.drivers) EXPECT_EQ(d.model, runtime::DriverModel::kLinear);
  }

  options.selection.model = runtime::DriverModel::kTable;
  FitResult given;
  ASSERT_TRUE(FitExampleSet(set, options, &given).ok());
  for (const StageReport& s : given.stages) EXPECT_NE(s.name.rfind("linear: ", 0), 0u) << s.name;
}

// Issue 11's target: with the holdout poses withheld from the choice, the
// default validation on a set without them (poses interpolated between the
// examples) picks a configuration whose holdout error is within 5% of the
// best the search tried, measured on the holdout poses in hindsight. On
// twist-wide-arm leave-one-out picked 4x16x4 at 1.17x: the gap from 110 to
// 150 degrees, where that choice lost, has no fold that does not extrapolate.
TEST(TwistWideArm, InterpolatedPosesChooseWithinFivePercentOfHindsight) {
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(std::string(SKINFFD_TEST_DATA) + "/twist-wide-arm/examples.json", &set).ok());
  ASSERT_FALSE(set.holdout.empty());
  FitOptions options;
  options.refinement.rounds = 0;
  options.selection.validation = ValidationKind::kInterpolated;
  FitResult selected;
  ASSERT_TRUE(FitExampleSet(set, options, &selected).ok());
  const FfdSelection& sel = selected.selection;
  double hindsight = INFINITY;
  for (const FfdCandidate& c : sel.curve) hindsight = std::min(hindsight, c.holdout_rmse);
  ASSERT_TRUE(std::isfinite(hindsight) && std::isfinite(sel.chosen.holdout_rmse)) << sel.validation;
  EXPECT_LE(sel.chosen.holdout_rmse, 1.05 * hindsight) << sel.validation;
  // The whole default fit, refinement included, on the set without its
  // holdout poses (as a user's set without them), scored on them afterwards:
  // refinement is kept only while it lowers the interpolated poses' error
  // (chosen by the example error, its rounds raised the holdout error to
  // 1.33x here).
  const std::vector<formats::Example> holdout = std::move(set.holdout);
  set.holdout.clear();
  FitResult result;
  ASSERT_TRUE(FitExampleSet(set, FitOptions{}, &result).ok());
  std::unique_ptr<runtime::Deformer> deformer;
  ASSERT_TRUE(runtime::Deformer::Create(result.rig.view(), &deformer).ok());
  RigErrorReport scored;
  ASSERT_TRUE(MeasureRigError(*deformer, holdout, &scored).ok());
  EXPECT_LE(scored.rmse, 1.05 * hindsight) << "kept " << result.chosen_stage << FormatStageTable(result);
}

// The rig kept is the stage with the lowest error at the interpolated poses
// (each measured), the exact FFD included; on flex-bulge-arm without its
// holdout poses refinement lowers that error, and a round is kept.
TEST(FlexBulgeArm, RefinementIsKeptByTheInterpolatedPoses) {
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(std::string(SKINFFD_TEST_DATA) + "/flex-bulge-arm/examples.json", &set).ok());
  set.holdout.clear();
  FitResult result;
  ASSERT_TRUE(FitExampleSet(set, FitOptions{}, &result).ok());
  ASSERT_FALSE(result.selection.interpolated_poses.empty()) << result.selection.validation;
  const StageReport* best = nullptr;
  size_t measured = 0;
  for (const StageReport& s : result.stages) {
    if (s.name != "FFD exact" && s.name.rfind("refine round", 0) != 0) continue;
    ASSERT_TRUE(std::isfinite(s.interpolated_rmse)) << s.name;
    ++measured;
    if (s.note.find("not kept") == std::string::npos && (best == nullptr || s.interpolated_rmse < best->interpolated_rmse))
      best = &s;
  }
  EXPECT_GE(measured, 3u);
  ASSERT_NE(best, nullptr);
  EXPECT_EQ(result.chosen_stage, best->name) << FormatStageTable(result);
  EXPECT_EQ(result.chosen_stage.rfind("refine round", 0), 0u) << FormatStageTable(result);
}

// A driver's corrective stays in its joint's region: on the bend arm, a
// driver on the hand (its region: the vertices the hand or the forearm
// weights at the default support weight or more) may move only vertices
// that feel a control point whose B-spline basis meets that region,
// computed here from the lattice's definition; every other vertex is
// exactly where plain LBS puts it.
TEST(BendArm, ADriversCorrectiveLeavesEveryVertexOutsideItsRegionUnmoved) {
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(std::string(SKINFFD_TEST_DATA) + "/bend-arm/examples.json", &set).ok());
  const uint32_t hand = 2, forearm = 1;
  ASSERT_EQ(set.rest.joints[hand].parent, int32_t(forearm));
  // The hand's own angle follows the bend, so its driver sees the sculpt.
  for (auto* examples : {&set.examples, &set.holdout})
    for (formats::Example& ex : *examples) ex.pose.euler_rad[3 * hand + 2] = ex.pose.euler_rad[3 * forearm + 2];
  FitOptions options;
  options.drivers = {{hand, 2, runtime::DriverCoordinate::kEuler}};
  options.selection.divisions = {1, 16, 1};
  options.selection.basis = runtime::LatticeBasis::kCubicBSpline;
  options.selection.model = runtime::DriverModel::kLinear;
  options.selection.smoothness = 0;
  options.refinement.rounds = 0;
  FitResult result;
  ASSERT_TRUE(FitExampleSet(set, options, &result).ok());
  const runtime::Rig rig = result.rig.view();
  ASSERT_EQ(rig.drivers.size(), 1u);
  ASSERT_EQ(rig.lattices.size(), 1u);
  const runtime::Lattice& lattice = rig.lattices[0];
  const uint32_t V = rig.vertex_count, K = rig.weights.influences;
  const uint32_t nx = runtime::ControlPointsAlong(lattice, 0), ny = runtime::ControlPointsAlong(lattice, 1);

  // The control points with a non-zero basis value at each vertex.
  float to_lattice[12];
  ASSERT_TRUE(rigmath::AffineInverse(&lattice.frame.m[0][0], to_lattice));
  auto felt = [&](uint32_t v) {
    std::vector<uint32_t> cps;
    float stu[3];
    runtime::LatticeCoordinates(to_lattice, &rig.rest_positions[3 * size_t(v)], stu);
    if (!runtime::InsideLattice(stu)) return cps;
    float basis[3][runtime::kMaxLatticeDivisions + 3];
    for (int a = 0; a < 3; ++a) runtime::CubicBSplineBasis<float>(lattice.divisions[a], stu[a], basis[a], nullptr);
    for (uint32_t k = 0; k < runtime::ControlPointsAlong(lattice, 2); ++k)
      for (uint32_t j = 0; j < ny; ++j)
        for (uint32_t i = 0; i < nx; ++i)
          if (basis[0][i] * basis[1][j] * basis[2][k] != 0) cps.push_back(i + nx * (j + ny * k));
    return cps;
  };
  std::vector<uint8_t> region_cps(runtime::ControlPointCount(lattice), 0);
  uint32_t region_vertices = 0;
  for (uint32_t v = 0; v < V; ++v) {
    bool in_region = false;
    for (uint32_t k = 0; k < K; ++k) {
      const uint32_t j = runtime::JointIndex(rig.weights, size_t(v) * K + k);
      in_region = in_region || ((j == hand || j == forearm) &&
                                rig.weights.weights[size_t(v) * K + k] >= options.selection.support.min_weight * 65535);
    }
    if (!in_region) continue;
    ++region_vertices;
    for (uint32_t cp : felt(v)) region_cps[cp] = 1;
  }
  // The same pose on the rig and on its LBS alone (no lattice, no driver).
  runtime::Rig lbs = rig;
  lbs.lattices = {};
  lbs.drivers = {};
  lbs.driver_keys = {};
  lbs.coefficients = {};
  std::unique_ptr<runtime::Deformer> deformer, lbs_deformer;
  ASSERT_TRUE(runtime::Deformer::Create(rig, &deformer).ok());
  ASSERT_TRUE(runtime::Deformer::Create(lbs, &lbs_deformer).ok());
  std::vector<float> bent(3 * size_t(rig.skeleton.joint_count), 0.0f);
  bent[3 * hand + 2] = bent[3 * forearm + 2] = 1.2f;
  std::vector<float> with(3 * size_t(V)), without(3 * size_t(V));
  ASSERT_TRUE(runtime::Evaluator(*deformer).Run(runtime::EulerPose{bent, {}}, runtime::MeshOutput{with, 3, {}, 3}).ok());
  ASSERT_TRUE(runtime::Evaluator(*lbs_deformer).Run(runtime::EulerPose{bent, {}}, runtime::MeshOutput{without, 3, {}, 3}).ok());
  std::vector<float> deltas(3 * size_t(V));
  ASSERT_TRUE(deformer->ComputeBasisDeltas(0, deltas).ok());
  uint32_t outside = 0, moved_inside = 0;
  for (uint32_t v = 0; v < V; ++v) {
    bool touched = false;
    for (uint32_t cp : felt(v)) touched = touched || region_cps[cp];
    double moved = 0;
    for (int c = 0; c < 3; ++c) moved = std::max(moved, double(std::abs(with[3 * v + c] - without[3 * v + c])));
    if (touched) {
      moved_inside += moved > 1e-4;
      continue;
    }
    ++outside;
    for (int c = 0; c < 3; ++c) {
      EXPECT_EQ(deltas[3 * size_t(v) + c], 0.0f) << "vertex " << v;
      EXPECT_EQ(with[3 * v + c], without[3 * v + c]) << "vertex " << v;
    }
  }
  // The test means something: the region is part of the arm, many vertices
  // lie outside its reach, and the corrective moves vertices inside it.
  EXPECT_GT(region_vertices, V / 4) << region_vertices;
  EXPECT_LT(region_vertices, 3 * V / 4) << region_vertices;
  EXPECT_GT(outside, V / 10);
  EXPECT_GT(moved_inside, V / 10);
}

// The stages run one at a time give FitExampleSet's table and rig; the
// configuration is fixed so that the test pays for no selection.
FitOptions FixedBendOptions() {
  FitOptions options;
  options.selection.divisions = {1, 3, 1};
  options.selection.basis = runtime::LatticeBasis::kBernstein;
  options.selection.model = runtime::DriverModel::kLinear;
  options.selection.smoothness = 0;
  return options;
}

Status RunStages(const formats::ExampleSet& set, const FitOptions& options, std::vector<StageReport>* reports,
                 RefinementStage* refinement) {
  InitialWeightsStage initial;
  WeightStage weights;
  SelectionStage selection;
  FfdStage ffd;
  SKINFFD_RETURN_IF_ERROR(FitInitialWeights(set, options.initial, {}, &initial));
  SKINFFD_RETURN_IF_ERROR(FitWeights(set, initial, options.weights, {}, &weights));
  SKINFFD_RETURN_IF_ERROR(SelectFfd(set, weights, options.drivers, options.detection, options.selection, {}, &selection));
  SKINFFD_RETURN_IF_ERROR(FitFfd(set, weights, selection, options.ffd, {}, &ffd));
  SKINFFD_RETURN_IF_ERROR(RefineJointly(set, initial, weights, selection, ffd, options.refinement, {}, refinement));
  *reports = {initial.report, weights.report};
  reports->insert(reports->end(), ffd.reports.begin(), ffd.reports.end());
  reports->insert(reports->end(), refinement->rounds.begin(), refinement->rounds.end());
  return Status::Ok();
}

TEST(BendArm, StagesRunAloneGiveTheWholeFitsTable) {
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(std::string(SKINFFD_TEST_DATA) + "/bend-arm/examples.json", &set).ok());
  const FitOptions options = FixedBendOptions();
  FitResult whole;
  ASSERT_TRUE(FitExampleSet(set, options, &whole).ok());
  std::vector<StageReport> reports;
  RefinementStage refinement;
  ASSERT_TRUE(RunStages(set, options, &reports, &refinement).ok());
  ASSERT_EQ(reports.size(), whole.stages.size()) << FormatStageTable(whole);
  ASSERT_GE(refinement.rounds.size(), 1u);
  for (size_t i = 0; i < reports.size(); ++i) {
    EXPECT_EQ(reports[i].name, whole.stages[i].name);
    EXPECT_EQ(reports[i].example_rmse, whole.stages[i].example_rmse) << reports[i].name;
    EXPECT_EQ(reports[i].holdout_rmse, whole.stages[i].holdout_rmse) << reports[i].name;
  }
  EXPECT_TRUE(refinement.by_holdout);  // auto validation on a set with holdout poses
  EXPECT_EQ(refinement.chosen_stage.empty() ? "FFD exact" : refinement.chosen_stage, whole.chosen_stage);
}

// The selection solved its chosen configuration on all examples; the exact
// stage takes that solution instead of solving again, and it must be what a
// fresh assembly and factorisation of the stage's own problem gives.
TEST(BendArm, TheExactStageTakesTheSelectionsSolution) {
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(std::string(SKINFFD_TEST_DATA) + "/bend-arm/examples.json", &set).ok());
  FitOptions options = FixedBendOptions();
  options.selection.smoothness = -1;  // searched: the selection solves
  InitialWeightsStage initial;
  WeightStage weights;
  SelectionStage selection;
  FfdStage ffd;
  ASSERT_TRUE(FitInitialWeights(set, options.initial, {}, &initial).ok());
  ASSERT_TRUE(FitWeights(set, initial, options.weights, {}, &weights).ok());
  ASSERT_TRUE(SelectFfd(set, weights, options.drivers, options.detection, options.selection, {}, &selection).ok());
  ASSERT_EQ(selection.selection.curve.size(), 5u);
  ASSERT_FALSE(selection.selection.chosen_coefficients.empty());
  ASSERT_TRUE(FitFfd(set, weights, selection, options.ffd, {}, &ffd).ok());
  std::vector<double> fresh;
  ASSERT_TRUE(ffd.problem.SolveExact(selection.regularization, &fresh).ok());
  ASSERT_EQ(ffd.coefficients.size(), fresh.size());
  double largest = 0;
  for (size_t i = 0; i < fresh.size(); ++i) {
    EXPECT_NEAR(ffd.coefficients[i], fresh[i], 1e-9 * (1 + std::abs(fresh[i]))) << i;
    largest = std::max(largest, std::abs(fresh[i]));
  }
  EXPECT_GT(largest, 0.0);
}

// Unless the holdout poses are the validation set, they are a test set only:
// refinement then keeps the round by example RMSE, whatever the holdout says.
TEST(BendArm, RefinementChoosesByExampleErrorUnlessTheHoldoutValidates) {
  formats::ExampleSet set;
  ASSERT_TRUE(formats::ReadExampleSet(std::string(SKINFFD_TEST_DATA) + "/bend-arm/examples.json", &set).ok());
  FitOptions options = FixedBendOptions();
  options.selection.validation = ValidationKind::kLeaveOneOut;
  std::vector<StageReport> reports;
  RefinementStage refinement;
  ASSERT_TRUE(RunStages(set, options, &reports, &refinement).ok());
  EXPECT_FALSE(refinement.by_holdout);
  // Kept rounds lower the example RMSE, so by example RMSE the last kept round wins.
  std::string last_kept;
  for (const StageReport& r : refinement.rounds)
    if (r.note.find("not kept") == std::string::npos) last_kept = r.name;
  ASSERT_FALSE(last_kept.empty());  // a round kept, so the rule had a choice to make
  EXPECT_EQ(refinement.chosen_stage, last_kept);
}

// ---- the command-line program

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / (std::string("skinffd_cli_") + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(Cli, FitEvalInspectAgree) {
  const std::string rig = (dir_ / "arm.rig").string(), report = (dir_ / "report.json").string();
  const CliRun fit = RunCli("fit " + kTwistArm + " -o " + rig + " --report " + report);
  ASSERT_EQ(fit.exit_code, 0) << fit.output;
  EXPECT_NE(fit.output.find("FFD exact"), std::string::npos) << fit.output;

  const CliRun eval = RunCli("eval " + rig + " --examples " + kTwistArm + " --out-dir " + (dir_ / "out").string());
  ASSERT_EQ(eval.exit_code, 0) << eval.output;
  for (const char* name : {"twist_000", "twist_015", "twist_050", "twist_085", "twist_100"})
    EXPECT_TRUE(fs::exists(dir_ / "out" / (std::string(name) + ".obj"))) << name;
  // "all  example  <rmse>  <relative>" equals the fitter's figure.
  std::istringstream lines(eval.output);
  std::string line;
  double eval_rmse = NAN;
  while (std::getline(lines, line)) {
    std::istringstream fields(line);
    std::string pose, group;
    double rmse;
    if (fields >> pose >> group >> rmse && pose == "all" && group == "example") eval_rmse = rmse;
  }
  std::ifstream in(report);
  const nlohmann::json j = nlohmann::json::parse(in);
  double fitted = NAN;
  for (const auto& stage : j["stages"])
    if (stage["name"] == j["chosen_stage"]) fitted = stage["example_rmse"];
  EXPECT_NEAR(eval_rmse, fitted, 1e-6) << eval.output;

  const CliRun inspect = RunCli("inspect " + rig);
  ASSERT_EQ(inspect.exit_code, 0) << inspect.output;
  EXPECT_NE(inspect.output.find("forearm:y"), std::string::npos) << inspect.output;
  EXPECT_NE(inspect.output.find("SKEL"), std::string::npos) << inspect.output;
  EXPECT_NE(inspect.output.find("triangles: 4800"), std::string::npos) << inspect.output;

  // The rig carries the rest mesh's triangles: exported without its example
  // set it is a mesh, with the triangles of the source rest.gltf.
  const std::string glb = (dir_ / "arm.glb").string();
  const CliRun exported = RunCli("export " + rig + " -o " + glb);
  ASSERT_EQ(exported.exit_code, 0) << exported.output;
  EXPECT_NE(exported.output.find("(triangles)"), std::string::npos) << exported.output;
  formats::RestModel source, round_trip;
  ASSERT_TRUE(formats::ReadSkinnedGltf(std::string(SKINFFD_SHARED_DATA) + "/twist-arm/rest.gltf", &source).ok());
  ASSERT_TRUE(formats::ReadSkinnedGltf(glb, &round_trip).ok());
  ASSERT_EQ(source.triangles.size(), 3u * 4800);
  EXPECT_EQ(round_trip.triangles, source.triangles);
}

TEST_F(Cli, FitWritesTheSameFileWhateverTheThreadCount) {
  // The README's determinism claim, on the file the program writes (its
  // embedded report included): run to run, and on 1 and on 2 threads.
  const std::string one = (dir_ / "one.rig").string(), two = (dir_ / "two.rig").string();
  const std::string report = (dir_ / "report.json").string();
  ASSERT_EQ(RunCli("--threads 1 fit " + kTwistArm + " -o " + one + " --report " + report).exit_code, 0);
  ASSERT_EQ(RunCli("--threads 2 fit " + kTwistArm + " -o " + two).exit_code, 0);
  auto read = [](const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  const std::string bytes = read(one);
  EXPECT_TRUE(bytes == read(two)) << "rig files differ between 1 and 2 threads";
  // The embedded report is there, without the wall-clock seconds the
  // --report file has.
  formats::RigFile file;
  ASSERT_TRUE(formats::RigFile::Load(one, &file).ok());
  ASSERT_FALSE(file.extras().report_json.empty());
  EXPECT_EQ(file.extras().report_json.find("\"seconds\""), std::string::npos);
  EXPECT_NE(read(report).find("\"seconds\""), std::string::npos);
}

// The same on a lattice per region, whose searches run in parallel, each
// with its share of the search budget, with a budget that stops the search
// part way (its report says so). The budget is counted, not timed: a share
// of the clock gave each search twice the time on 2 threads, so more
// lattices and another rig.
TEST_F(Cli, RegionFitWritesTheSameFileWhateverTheThreadCount) {
  const std::string set = std::string(SKINFFD_TEST_DATA) + "/twist-bend-arm/examples.json";
  const std::string flags = " --ffd-layout regions --search-budget 0.3 --refine 0";
  const std::string one = (dir_ / "one.rig").string(), two = (dir_ / "two.rig").string();
  const std::string report = (dir_ / "report.json").string();
  const CliRun first = RunCli("--threads 1 fit " + set + " -o " + one + flags + " --report " + report);
  ASSERT_EQ(first.exit_code, 0) << first.output;
  const CliRun second = RunCli("--threads 2 fit " + set + " -o " + two + flags);
  ASSERT_EQ(second.exit_code, 0) << second.output;
  auto read = [](const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  EXPECT_TRUE(read(one) == read(two)) << "rig files differ between 1 and 2 threads";
  const nlohmann::json j = nlohmann::json::parse(read(report));
  ASSERT_EQ(j["regions"]["regions"].size(), 1u);
  const std::string stopped = j["regions"]["regions"][0]["search_stopped"];
  EXPECT_NE(stopped.find("work budget"), std::string::npos) << stopped;
}

// --ffd-support-weight reaches the regions: at each weight the report's
// region holds the vertices (of the triangles) that its joint or the
// joint's parent weights at that or more, counted here from the rig file's
// own weights (--refine 0, so they are the weights the region was cut
// from), and every one of them lies in the region's lattice box (the frame
// inverted here with Eigen, not by the runtime's helper). A higher weight
// gives a smaller region; the report records the weight; out-of-range
// weights and NaN (which every >= comparison fails: no region at all) are
// refused naming the option. (The count repeats MakeRegions' rule: what
// this checks is that the weight reaches it. What a region means, its
// corrective leaving every vertex outside exactly unmoved, is
// BendArm.ADriversCorrectiveLeavesEveryVertexOutsideItsRegionUnmoved, at the
// default weight.)
TEST_F(Cli, SupportWeightSetsTheRegions) {
  const std::string set = std::string(SKINFFD_TEST_DATA) + "/twist-bend-arm/examples.json";
  const std::string flags = " --ffd-layout regions --search-budget 0.3 --refine 0";
  std::vector<uint64_t> sizes;
  for (const double weight : {0.05, 0.9, 0.99}) {
    SCOPED_TRACE(weight);
    std::ostringstream text;
    text << weight;
    const std::string rig_path = (dir_ / ("w" + text.str() + ".rig")).string();
    const CliRun run = RunCli("fit " + set + " -o " + rig_path + flags + " --ffd-support-weight " + text.str());
    ASSERT_EQ(run.exit_code, 0) << run.output;
    formats::RigFile file;
    ASSERT_TRUE(formats::RigFile::Load(rig_path, &file).ok());
    const nlohmann::json report = nlohmann::json::parse(file.extras().report_json);
    EXPECT_DOUBLE_EQ(report["ffd"]["support_min_weight"].get<double>(), weight);
    ASSERT_EQ(report["regions"]["regions"].size(), 1u);
    const runtime::Rig& rig = file.rig();
    ASSERT_EQ(rig.lattices.size(), 1u);
    ASSERT_FALSE(rig.drivers.empty());
    const uint32_t joint = rig.drivers[0].joint, K = rig.weights.influences;
    const int32_t parent = rig.skeleton.parents[joint];
    std::vector<uint8_t> in_triangle(rig.vertex_count, file.extras().triangles.empty() ? 1 : 0);
    for (uint32_t v : file.extras().triangles) in_triangle[v] = 1;
    Eigen::Matrix3d axes;
    Eigen::Vector3d origin;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) axes(r, c) = rig.lattices[0].frame.m[r][c];
      origin[r] = rig.lattices[0].frame.m[r][3];
    }
    const Eigen::Matrix3d to_lattice = axes.inverse();
    uint64_t in_region = 0;
    for (uint32_t v = 0; v < rig.vertex_count; ++v) {
      bool region = false;
      for (uint32_t k = 0; k < K; ++k) {
        const uint32_t j = runtime::JointIndex(rig.weights, size_t(v) * K + k);
        region |= (j == joint || int32_t(j) == parent) && rig.weights.weights[size_t(v) * K + k] >= weight * 65535.0;
      }
      if (!region || !in_triangle[v]) continue;
      ++in_region;
      const Eigen::Vector3d p(rig.rest_positions[3 * v], rig.rest_positions[3 * v + 1], rig.rest_positions[3 * v + 2]);
      const Eigen::Vector3d stu = to_lattice * (p - origin);
      for (int c = 0; c < 3; ++c) {
        EXPECT_GE(stu[c], -1e-5) << "vertex " << v;
        EXPECT_LE(stu[c], 1 + 1e-5) << "vertex " << v;
      }
    }
    EXPECT_EQ(report["regions"]["regions"][0]["vertices"].get<uint64_t>(), in_region);
    sizes.push_back(in_region);
  }
  ASSERT_EQ(sizes.size(), 3u);
  EXPECT_GT(sizes[0], sizes[1]);
  EXPECT_GT(sizes[1], sizes[2]);
  EXPECT_GT(sizes[2], 0u);
  for (const char* weight : {"0", "1.5", "nan"}) {
    const CliRun bad = RunCli("fit " + set + " -o " + (dir_ / "bad.rig").string() + " --ffd-support-weight " + weight);
    EXPECT_NE(bad.exit_code, 0);
    EXPECT_NE(bad.output.find("--ffd-support-weight"), std::string::npos) << bad.output;
  }
}

TEST_F(Cli, ErrorsGiveOneLineAndNonZeroExit) {
  const CliRun missing = RunCli("fit " + (dir_ / "nope.json").string() + " -o " + (dir_ / "x.rig").string());
  EXPECT_NE(missing.exit_code, 0);

  // A corrupted rig is rejected by eval and inspect, naming the file.
  const std::string rig = (dir_ / "arm.rig").string();
  ASSERT_EQ(RunCli("fit " + kTwistArm + " -o " + rig + " --ffd-solver none").exit_code, 0);
  {
    std::fstream f(rig, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(300);
    f.put('\x7f');
  }
  const CliRun bad = RunCli("inspect " + rig);
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find(rig), std::string::npos) << bad.output;
  EXPECT_NE(bad.output.find("checksum"), std::string::npos) << bad.output;

  const CliRun lattice = RunCli("fit " + kTwistArm + " -o " + rig + " --lattice 1x0x1");
  EXPECT_NE(lattice.exit_code, 0);
  EXPECT_NE(lattice.output.find("--lattice"), std::string::npos) << lattice.output;
  const CliRun driver = RunCli("fit " + kTwistArm + " -o " + rig + " --driver elbow:y");
  EXPECT_NE(driver.exit_code, 0);
  EXPECT_NE(driver.output.find("elbow"), std::string::npos) << driver.output;
}

// The program's manners: --version, the program's options after the command
// name, outputs refused before any work, RMSEs that fixed notation would
// print as 0.000000.
TEST_F(Cli, VersionLateOptionsEarlyOutputChecksAndSmallNumbers) {
  const CliRun version = RunCli("--version");
  EXPECT_EQ(version.exit_code, 0);
  {  // "skinffd MAJOR.MINOR.PATCH\n" (no <regex>: GCC 12 warns inside it under the sanitizers)
    unsigned major = 0, minor = 0, patch = 0;
    char end = 0;
    EXPECT_EQ(std::sscanf(version.output.c_str(), "skinffd %u.%u.%u%c", &major, &minor, &patch, &end), 4)
        << version.output;
    EXPECT_EQ(end, '\n') << version.output;
    EXPECT_EQ(version.output, "skinffd " + std::to_string(major) + "." + std::to_string(minor) + "." +
                                  std::to_string(patch) + "\n");
  }

  const std::string quick = " --ffd-model table --lattice 1x3x1 --lattice-basis bspline --ffd-smoothness 0 --refine 0";
  const std::string before = (dir_ / "before.rig").string(), after = (dir_ / "after.rig").string();
  ASSERT_EQ(RunCli("--threads 1 fit " + kTwistArm + " -o " + before + quick).exit_code, 0);
  const CliRun late = RunCli("fit " + kTwistArm + " -o " + after + quick + " --threads 1");
  ASSERT_EQ(late.exit_code, 0) << late.output;
  std::ifstream a(before, std::ios::binary), b(after, std::ios::binary);
  EXPECT_EQ(std::string(std::istreambuf_iterator<char>(a), {}), std::string(std::istreambuf_iterator<char>(b), {}));

  // An output that is a folder, or a report that is the rig: refused before the fit starts.
  for (const std::string& outputs : {" -o " + dir_.string(), " -o " + after + " --report-html " + after}) {
    const CliRun refused = RunCli("fit " + kTwistArm + outputs);
    EXPECT_EQ(refused.exit_code, 1) << refused.output;
    EXPECT_EQ(refused.output.find("fitting weights"), std::string::npos) << refused.output;
    EXPECT_EQ(std::count(refused.output.begin(), refused.output.end(), '\n'), 1) << refused.output;
  }

  // A weights-only rig on a set whose targets it reproduces to float noise:
  // a rig fitted to its own evaluation. eval's RMSE must not read 0.000000.
  const CliRun eval = RunCli("eval " + before + " --examples " + kTwistArm + " --out-dir " + (dir_ / "eval").string());
  ASSERT_EQ(eval.exit_code, 0) << eval.output;
  EXPECT_EQ(eval.output.find("0.000000"), std::string::npos) << eval.output;
  std::istringstream lines(eval.output);
  int rest_lines = 0;
  for (std::string line; std::getline(lines, line);) {
    std::istringstream fields(line);
    std::string pose, group;
    double rmse = -1;
    if (fields >> pose >> group >> rmse && pose == "twist_000") {
      EXPECT_GT(rmse, 0);
      EXPECT_LT(rmse, 1e-5);  // the rest pose: float noise only, now legible
      ++rest_lines;
    }
  }
  EXPECT_EQ(rest_lines, 1) << eval.output;
}

}  // namespace
}  // namespace skinffd::fitter
