// SPDX-License-Identifier: MIT
// `skinffd fit EXAMPLES.json -o RIG [options]`: the fit subcommand, its
// options and its run, shared by the program and the Python binding
// (bindings/python), so both take the same options with the same checks.
#include "fitter/cli/fit_command.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <set>
#include <utility>
#include <string>
#include <vector>

#include "fitter/cli/cli_common.h"
#include "fitter/cli/fit_report.h"
#include "fitter/cli/fit_report_html.h"
#include "fitter/rig_error.h"
#include "runtime/deformer.h"
#include "fitter/fit_pipeline.h"
#include "formats/atomic_file.h"
#include "formats/example_manifest.h"
#include "formats/rig_file.h"

namespace skinffd::cli {
namespace {

Status ParseAxis(const std::string& text, uint32_t* axis) {
  if (text == "x" || text == "X") *axis = 0;
  else if (text == "y" || text == "Y") *axis = 1;
  else if (text == "z" || text == "Z") *axis = 2;
  else return Status::Error("axis '" + text + "' is not x, y or z");
  return Status::Ok();
}

// The option parsers below give messages without the option's name: as
// CLI11 validators (ParsedBy) the parser prefixes it ("--lattice: ...").
Status ParseLattice(const std::string& text, std::array<uint32_t, 3>* divisions) {
  if (text == "auto") return Status::Ok();
  // Digits only, each read in full: sscanf's %u wraps 4294967297 to 1.
  const auto bad = [&] { return Status::Error("'" + text + "' is not 'auto' or of the form LxMxN (e.g. 1x3x1)"); };
  const char* p = text.c_str();
  for (int axis = 0; axis < 3; ++axis) {
    if (axis > 0 && *p++ != 'x') return bad();
    uint64_t value = 0;
    const char* digits = p;
    for (; *p >= '0' && *p <= '9'; ++p) value = std::min<uint64_t>(value * 10 + uint64_t(*p - '0'), UINT32_MAX + 1ull);
    if (p == digits) return bad();
    if (value < 1 || value > skinffd::runtime::kMaxLatticeDivisions)
      return Status::Error("'" + text + "': divisions must be 1.." +
                           std::to_string(skinffd::runtime::kMaxLatticeDivisions));
    (*divisions)[axis] = uint32_t(value);
  }
  if (*p != '\0') return bad();
  return Status::Ok();
}

Status ParseAxesMask(const std::string& text, uint32_t* mask) {
  *mask = 0;
  for (char c : text) {
    uint32_t axis = 0;
    SKINFFD_RETURN_IF_ERROR(ParseAxis(std::string(1, c), &axis));
    if (*mask & (1u << axis)) return Status::Error("'" + text + "' names axis " + std::string(1, c) + " twice");
    *mask |= 1u << axis;
  }
  if (*mask == 0) return Status::Error("is empty (give axes, e.g. xz)");
  return Status::Ok();
}

// "auto" (< 0) or a finite number >= 0.
Status ParseSmoothness(const std::string& text, double* smoothness) {
  if (text == "auto") return *smoothness = -1, Status::Ok();
  char* end = nullptr;
  *smoothness = std::strtod(text.c_str(), &end);
  if (end == text.c_str() || *end != '\0' || !(*smoothness >= 0) || !std::isfinite(*smoothness))
    return Status::Error("'" + text + "' is not 'auto' or a number >= 0");
  return Status::Ok();
}

// JOINT:COORDINATE, the coordinate read; the joint is resolved against the
// set in RunFit.
Status ParseDriverText(const std::string& text, std::string* joint, skinffd::fitter::DriverSpec* spec) {
  const size_t colon = text.rfind(':');
  if (colon == std::string::npos || colon == 0) return Status::Error("'" + text + "' is not JOINT:COORDINATE");
  if (joint != nullptr) *joint = text.substr(0, colon);
  if (!skinffd::runtime::ParseDriverCoordinate(text.substr(colon + 1), &spec->coordinate, &spec->axis))
    return Status::Error("'" + text + "': '" + text.substr(colon + 1) +
                         "' is not a coordinate: x, y, z (Euler), twist-A, swing-A.B (A the twist axis)");
  return Status::Ok();
}

// A CLI11 check from one of the parsers above: a bad value is refused while
// the command line is read, before any file is.
template <typename Parse>
CLI::Validator ParsedBy(Parse parse, const char* description) {
  return CLI::Validator(
      [parse](std::string& text) -> std::string {
        const Status s = parse(text);
        return s.ok() ? std::string() : s.message();
      },
      description);
}

struct FitArgs {
  std::string examples, output, report, report_html, lattice = "auto", solver = "exact", axes = "xyz", model = "auto",
                                         smoothness = "auto", basis = "auto";
  uint32_t refine = 8;
  std::vector<std::string> drivers;
  uint32_t influences = 4, sweeps = 2;
  double regularization = 1e-6;
  bool compare = false;
  double prior = 1e-9, smooth = 0;
  uint32_t candidates = 0;
  std::string initial = "file";
  std::string validation = "auto";
  std::string fold_targets = "gap-corrected";
  double key_smoothness = 0;
  uint32_t folds = skinffd::fitter::FfdSelectionOptions{}.folds;
  size_t memory_limit_mib = skinffd::fitter::FfdSelectionOptions{}.memory_limit_bytes >> 20;
  double search_budget = skinffd::fitter::FfdSelectionOptions{}.work_limit_seconds;
  double time_limit = skinffd::fitter::FfdSelectionOptions{}.time_limit_seconds;  // off
  std::string coordinates = "auto", support = "joint", layout = "auto";
  double support_weight = skinffd::fitter::FfdSupport{}.min_weight;
  std::set<std::string> given;  // the options named on the command line (their long names)
};

// Options given that change nothing in this fit, each with the reason (a
// user who asked for --folds 3 under holdout validation should hear it was
// not used), and a combination that works badly. Cost O(options).
std::vector<std::string> OptionWarnings(const FitArgs& args) {
  std::vector<std::string> out;
  auto given = [&](const char* name) { return args.given.count(name) > 0; };
  auto note = [&](const char* name, const std::string& why) {
    if (given(name)) out.push_back(std::string(name) + " has no effect: " + why);
  };
  if (args.solver == "none") {
    for (const char* name : {"--lattice", "--lattice-basis", "--ffd-model", "--ffd-smoothness", "--ffd-key-smoothness",
                             "--validation", "--folds", "--fold-targets", "--ffd-layout", "--ffd-support",
                             "--ffd-support-weight", "--refine",
                             "--driver", "--driver-coordinates", "--ffd-axes", "--ffd-ridge", "--sweeps", "--compare",
                             "--search-budget", "--time-limit", "--memory-limit"})
      note(name, "no FFD is fitted (--ffd-solver none)");
    return out;
  }
  const bool golden_only = args.solver == "golden" && !args.compare;
  if (args.validation != "auto" && args.validation != "k-fold")
    note("--folds", "validation is by " + args.validation + " (--validation k-fold uses it)");
  if (args.validation == "holdout" || args.validation == "interpolated")
    note("--fold-targets", "validation is by " + args.validation + " poses, not folds");
  if (args.solver == "exact" && !args.compare) note("--sweeps", "it counts golden-section sweeps (--ffd-solver golden)");
  if (args.model == "linear") note("--ffd-key-smoothness", "a linear model has no table keys");
  if (args.support == "global" && args.layout == "one")
    note("--ffd-support-weight", "one lattice with --ffd-support global has no regions");
  if (golden_only) {
    // Whatever is left on auto is chosen by exact solves of held-out error,
    // not by the paper's method: say which.
    std::string chosen;
    for (const auto& [name, value] : {std::pair{"--lattice", &args.lattice}, std::pair{"--ffd-model", &args.model},
                                      std::pair{"--lattice-basis", &args.basis}})
      if (*value == "auto") chosen += std::string(chosen.empty() ? "" : ", ") + name;
    if (!chosen.empty())
      out.push_back("--ffd-solver golden searches the configuration that exact solves choose for " + chosen +
                    " (auto), searched one coefficient at a time; the paper's experiment as this project reproduces "
                    "it is --lattice 1x1x1 --ffd-axes xz --ffd-model linear --lattice-basis bernstein");
    note("--ffd-smoothness", "the golden-section search has no smoothness term");
  }
  // With --compare the golden search's result is the rig's too: no refinement either.
  if (args.solver == "golden" && args.refine > 0) note("--refine", "refinement runs with the exact solver");
  return out;
}

int RunFit(const FitArgs& args, std::string* report_out) {
  skinffd::formats::ExampleSet set;
  if (Status s = skinffd::formats::ReadExampleSet(args.examples, &set); !s) return Fail(s);
  for (const std::string& w : set.rest.warnings) Warn(w);
  for (const std::string& w : set.warnings) Warn(w);

  skinffd::fitter::FitOptions options;
  options.weights.max_influences = args.influences;
  options.weights.prior_weight = args.prior;
  options.weights.smooth_weight = args.smooth;
  options.weights.candidates = args.candidates;
  options.initial.kind = args.initial == "nearest-joint" ? skinffd::fitter::InitialWeights::kNearestJoint
                                                         : skinffd::fitter::InitialWeights::kFile;
  options.ffd.sweeps = args.sweeps;
  options.ffd.compare = args.compare;
  options.selection.ridge = args.regularization;
  // The option values were checked as the command line was read (ParsedBy).
  if (Status s = ParseLattice(args.lattice, &options.selection.divisions); !s) return Fail(std::move(s).WithContext("--lattice"));
  if (skinffd::runtime::DriverModel model; skinffd::runtime::ParseDriverModel(args.model, &model))
    options.selection.model = model;
  if (Status s = ParseSmoothness(args.smoothness, &options.selection.smoothness); !s)
    return Fail(std::move(s).WithContext("--ffd-smoothness"));
  options.refinement.rounds = args.refine;
  if (skinffd::runtime::LatticeBasis basis; skinffd::runtime::ParseLatticeBasis(args.basis, &basis))
    options.selection.basis = basis;
  if (Status s = ParseAxesMask(args.axes, &options.selection.axes_mask); !s) return Fail(std::move(s).WithContext("--ffd-axes"));
  options.selection.validation = args.validation == "holdout"         ? skinffd::fitter::ValidationKind::kHoldout
                                 : args.validation == "leave-one-out" ? skinffd::fitter::ValidationKind::kLeaveOneOut
                                 : args.validation == "k-fold"        ? skinffd::fitter::ValidationKind::kKFold
                                 : args.validation == "interpolated"  ? skinffd::fitter::ValidationKind::kInterpolated
                                                                      : skinffd::fitter::ValidationKind::kAuto;
  options.selection.folds = args.folds;
  options.selection.gap_corrected_folds = args.fold_targets == "gap-corrected";
  options.selection.memory_limit_bytes = args.memory_limit_mib << 20;
  options.selection.time_limit_seconds = args.time_limit;
  // One budget for whichever layout the fit takes: the one lattice's
  // search, or the regions' searches together (each its share).
  if (args.given.count("--search-budget") > 0) {
    options.selection.work_limit_seconds = args.search_budget;
    options.regions.work_limit_seconds = args.search_budget;
  }
  options.detection.coordinates = args.coordinates == "euler"         ? skinffd::fitter::DriverCoordinates::kEuler
                                  : args.coordinates == "swing-twist" ? skinffd::fitter::DriverCoordinates::kSwingTwist
                                                                      : skinffd::fitter::DriverCoordinates::kAuto;
  options.selection.layout = args.layout == "one"       ? skinffd::fitter::FfdLayout::kOneLattice
                             : args.layout == "regions" ? skinffd::fitter::FfdLayout::kRegions
                                                        : skinffd::fitter::FfdLayout::kAuto;
  options.selection.support.kind = args.support == "global" ? skinffd::fitter::DriverSupport::kGlobal
                                                            : skinffd::fitter::DriverSupport::kJointRegion;
  options.selection.support.min_weight = args.support_weight;
  options.selection.key_smoothness = args.key_smoothness;
  if (args.solver == "exact") options.ffd.solver = skinffd::fitter::FfdSolverKind::kExact;
  else if (args.solver == "golden") options.ffd.solver = skinffd::fitter::FfdSolverKind::kGolden;
  else options.ffd.solver = skinffd::fitter::FfdSolverKind::kNone;
  for (const std::string& text : args.drivers) {
    skinffd::fitter::DriverSpec spec;
    std::string joint;
    if (Status s = ParseDriverText(text, &joint, &spec); !s) return Fail(std::move(s).WithContext("--driver"));
    if (Status s = skinffd::formats::ResolveJointName(set.rest, joint, &spec.joint); !s)
      return Fail(std::move(s).WithContext("--driver " + text));
    for (const skinffd::fitter::DriverSpec& other : options.drivers)
      if (other.joint == spec.joint && other.coordinate == spec.coordinate && other.axis == spec.axis)
        return Fail(Status::Error("--driver " + text + " is given twice"));
    options.drivers.push_back(spec);
  }

  // Every output is checked before the fit starts (it can take minutes).
  if (args.output.empty()) return Fail(Status::Error("-o: the rig file's name is empty"));
  const std::pair<const std::string*, const char*> outputs[] = {
      {&args.output, "rig"}, {&args.report, "json"}, {&args.report_html, "html"}};
  for (const auto& [out, kind] : outputs) {
    if (out->empty()) continue;
    if (Status s = CheckOutputIsNotAnInput(*out, InputsOf(set)); !s) return Fail(s);
    if (Status s = CheckOutputFolder(*out); !s) return Fail(s);
    if (Status s = CheckOverwrite(*out, kind, ForceOverwrite()); !s) return Fail(s);
    for (const auto& [other, other_kind] : outputs)
      if (other != out && !other->empty() && SameFile(*out, *other))
        return Fail(Status::Error(*out + ": given as both the " + kind + " output and the " + other_kind + " output"));
  }

  // Said once nothing on the command line can refuse the fit (an error is one line).
  if (options.ffd.solver != skinffd::fitter::FfdSolverKind::kNone)
    if (Status s = skinffd::fitter::CheckLayoutFitsSolver(options); !s) return Fail(s);
  for (const std::string& w : OptionWarnings(args)) Warn(w);
  for (const std::string& w : skinffd::fitter::ExampleSetWarnings(set)) Warn(args.examples + ": " + w);
  skinffd::fitter::FitResult result;
  if (Status s = skinffd::fitter::FitExampleSet(set, options, &result, Progress); !s) return Fail(s);
  EndProgress();
  // Each pose's error is the rig as written, evaluated by the runtime.
  std::unique_ptr<skinffd::runtime::Deformer> deformer;
  if (Status s = skinffd::runtime::Deformer::Create(result.rig.view(), &deformer); !s) return Fail(s);
  skinffd::fitter::RigErrorReport examples, holdout;
  if (Status s = skinffd::fitter::MeasureRigError(*deformer, set.examples, &examples); !s) return Fail(s);
  if (Status s = skinffd::fitter::MeasureRigError(*deformer, set.holdout, &holdout); !s) return Fail(s);
  const std::string report = FitReportJson(set, options, result, examples, holdout, ReportTimings::kInclude);
  result.rig.extras.report_json = FitReportJson(set, options, result, examples, holdout, ReportTimings::kOmit);
  // Everything the outputs hold is made before the first is written, so a
  // failure while making them leaves every existing output as it was (a
  // write that then fails, disk full, leaves those before it written).
  std::string html;
  if (!args.report_html.empty()) html = FitReportHtml(set, result, examples, holdout);
  if (Status s = skinffd::formats::WriteRigFile(args.output, result.rig.view(), result.rig.extras); !s)
    return Fail(s);
  if (!args.report.empty())
    if (Status s = skinffd::formats::WriteFileAtomically(args.report, report + "\n"); !s) return Fail(s);
  if (!args.report_html.empty())
    if (Status s = skinffd::formats::WriteFileAtomically(args.report_html, html); !s) return Fail(s);
  if (report_out != nullptr) *report_out = report;

  std::printf("%s: %u vertices, %u joints, %zu examples, %zu holdout; bounding-box diagonal %.6g\n",
              args.examples.c_str(), set.rest.vertex_count(), set.rest.joint_count(), set.examples.size(),
              set.holdout.size(), result.bbox_diagonal);
  std::printf("%s", FormatSelection(set, result).c_str());
  std::printf("%s", FormatStageTable(result).c_str());
  if (std::isfinite(result.weights_l1_mean))
    std::printf("fitted weights vs the rest file's: per-vertex L1 distance mean %.3e, max %.3e (0: the same "
                "weights, 2: no joint in common)\n",
                result.weights_l1_mean, result.weights_l1_max);
  std::printf("wrote %s (%s)\n", args.output.c_str(), result.chosen_stage.c_str());
  return 0;
}

}  // namespace

CLI::App* AddFitCommand(CLI::App& app, std::function<int()>* run, std::string* report) {
  auto fit = std::make_shared<FitArgs>();
  CLI::App* fit_cmd = app.add_subcommand("fit", "Fit weights and an FFD lattice to an example set; write a rig file");
  fit_cmd->add_option("examples", fit->examples, "Example-set manifest (examples.json)")->required()->check(CLI::ExistingFile);
  fit_cmd->add_option("-o,--output", fit->output, "Rig file to write")->required();
  fit_cmd->add_option("--influences", fit->influences, "At most K non-zero weights per vertex")
      ->check(CLI::Range(1u, skinffd::runtime::kMaxInfluences))->capture_default_str();
  fit_cmd->add_option("--lattice", fit->lattice, "Lattice divisions LxMxN, or auto (by held-out error)")
      ->check(ParsedBy([](const std::string& t) { std::array<uint32_t, 3> d{}; return ParseLattice(t, &d); }, "LxMxN"))
      ->capture_default_str();
  fit_cmd->add_option("--lattice-basis", fit->basis, "Lattice basis: bernstein (Sederberg-Parry, our reading of the paper's cage), "
                      "bspline, or auto")
      ->check(CLI::IsMember({"auto", "bernstein", "bspline"}))->capture_default_str();
  fit_cmd->add_option("--ffd-model", fit->model, "Coefficient model: linear (the paper's), table, or auto")
      ->check(CLI::IsMember({"auto", "linear", "table"}))->capture_default_str();
  fit_cmd->add_option("--ffd-smoothness", fit->smoothness,
                      "Smoothness across neighbouring control points (dimensionless), or auto")
      ->check(ParsedBy([](const std::string& t) { double v = 0; return ParseSmoothness(t, &v); }, "NUMBER|auto"))
      ->capture_default_str();
  fit_cmd->add_option("--ffd-key-smoothness", fit->key_smoothness,
                      "Smoothness across a table's keys (dimensionless; 0: each key solved alone)")
      ->check(FiniteNonNegative())->capture_default_str();
  fit_cmd->add_option("--validation", fit->validation,
                      "Held-out error choosing the FFD: holdout poses, leave-one-out, k-fold, interpolated (poses "
                      "between the examples, targets interpolated; one driver), or auto (holdout when the set has "
                      "them, else interpolated where the examples move one driver, else leave-one-out up to 12 "
                      "examples, else k-fold); refinement chooses its round by the poses that validate (holdout or "
                      "interpolated)")
      ->check(CLI::IsMember({"auto", "holdout", "leave-one-out", "k-fold", "interpolated"}))->capture_default_str();
  fit_cmd->add_option("--fold-targets", fit->fold_targets,
                      "What a leave-one-out or k-fold fold scores a left-out example against: gap-corrected (the "
                      "target at the shipped rig's key spacing) or own-mesh (plain cross-validation)")
      ->check(CLI::IsMember({"gap-corrected", "own-mesh"}))->capture_default_str();
  fit_cmd->add_option("--folds", fit->folds, "k of --validation k-fold")
      ->check(CLI::Range(2u, 1000u))->capture_default_str();
  fit_cmd->add_option("--memory-limit", fit->memory_limit_mib,
                      "MiB of normal equations and factors the FFD search may hold (a configuration may take half, "
                      "whatever the thread count)")
      ->check(CLI::Range(size_t(16), size_t(1) << 24))->capture_default_str();
  fit_cmd->add_option("--search-budget", fit->search_budget,
                      "Work after which the FFD search starts no new lattice (the first always runs), in seconds of "
                      "one core estimated from the problems' sizes, not timed: the same rig on any machine "
                      "(default: 120 for one lattice, 20 shared by the regions)")
      ->check(FinitePositive());
  fit_cmd->add_option("--time-limit", fit->time_limit,
                      "Seconds by the clock after which the FFD search starts no new lattice (the first always runs); "
                      "the rig then depends on the machine's speed and load (default: none)")
      ->check(FinitePositive());
  fit_cmd->add_option("--driver-coordinates", fit->coordinates,
                      "Coordinates of the detected drivers: euler, swing-twist (about the bone axis), or auto (per "
                      "joint, swing-twist where it moves fewer coordinates)")
      ->check(CLI::IsMember({"auto", "euler", "swing-twist"}))->capture_default_str();
  fit_cmd->add_option("--ffd-layout", fit->layout,
                      "Correctives on one lattice around the mesh (one), a lattice per joint region (regions), or "
                      "auto (regions when the drivers sit on two joints or more)")
      ->check(CLI::IsMember({"auto", "one", "regions"}))->capture_default_str();
  fit_cmd->add_option("--ffd-support", fit->support,
                      "Where a driver's corrective may move the mesh: joint (the flesh its joint and the joint's parent "
                      "weight) or global (the whole lattice)")
      ->check(CLI::IsMember({"joint", "global"}))->capture_default_str();
  fit_cmd->add_option("--ffd-support-weight", fit->support_weight,
                      "A driver's region (with --ffd-layout regions its lattice's box, with --ffd-support joint its "
                      "support) is the vertices its joint or the joint's parent weights at this or more: higher, "
                      "fewer drivers per vertex, so fewer bytes a frame, for some fit (README.md, Cesium Man, "
                      "measures 0.05 to 0.3)")
      ->check(FinitePositive())->check(CLI::Range(1e-6, 1.0))->capture_default_str();
  fit_cmd->add_option("--refine", fit->refine, "Rounds of joint weight/FFD refinement (0: off)")
      ->check(CLI::Range(0u, 100u))->capture_default_str();
  fit_cmd->add_option("--ffd-solver", fit->solver, "FFD coefficient solver")
      ->check(CLI::IsMember({"golden", "exact", "none"}))->capture_default_str();
  fit_cmd->add_option("--sweeps", fit->sweeps, "Golden-section sweeps after 'each alone'")
      ->check(CLI::Range(1u, 1000u))->capture_default_str();
  fit_cmd->add_option("--driver", fit->drivers, "FFD driver JOINT:COORDINATE, COORDINATE x, y, z (Euler) or twist-A, swing-A.B (A the "
                      "twist axis) (repeatable; default: the coordinates the examples move, see --driver-coordinates)")
      ->check(ParsedBy([](const std::string& t) { skinffd::fitter::DriverSpec d; return ParseDriverText(t, nullptr, &d); },
                       "JOINT:COORDINATE"))
      ->allow_extra_args(false);  // one value per --driver: what follows is the next argument
  fit_cmd->add_option("--ffd-axes", fit->axes, "Displacement axes to fit, e.g. xz (the paper's)")
      ->check(ParsedBy([](const std::string& t) { uint32_t m = 0; return ParseAxesMask(t, &m); }, "AXES"))
      ->capture_default_str();
  fit_cmd->add_option("--ffd-ridge", fit->regularization, "Exact solve's ridge, relative to the normal matrix")
      ->check(FiniteNonNegative())->capture_default_str();
  fit_cmd->add_flag("--compare", fit->compare, "Also run the other FFD solver, for the result table");
  fit_cmd->add_option("--initial-weights", fit->initial, "Initial weights (table's first row, weight prior)")
      ->check(CLI::IsMember({"file", "nearest-joint"}))->capture_default_str();
  fit_cmd->add_option("--prior", fit->prior, "Pull toward the initial weights (dimensionless)")
      ->check(FiniteNonNegative())->capture_default_str();
  fit_cmd->add_option("--smooth", fit->smooth, "Laplacian smoothness of the weights (dimensionless; 0: off)")
      ->check(FiniteNonNegative())->capture_default_str();
  fit_cmd->add_option("--candidates", fit->candidates, "Candidate joints per vertex (0: all up to 24 joints, else max(2K, K+4))")
      ->capture_default_str();
  fit_cmd->add_option("--report", fit->report, "Write the fit report (JSON) here too");
  fit_cmd->add_option("--report-html", fit->report_html,
                      "Write the fit report as one self-contained HTML page (stages, selection curve, per-pose errors, "
                      "drivers)");

  *run = [fit, report, fit_cmd] {
    for (const CLI::Option* option : fit_cmd->get_options())
      if (option->count() > 0 && !option->get_lnames().empty()) fit->given.insert("--" + option->get_lnames()[0]);
    return RunFit(*fit, report);
  };
  return fit_cmd;
}

}  // namespace skinffd::cli
