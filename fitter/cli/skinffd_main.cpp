// skinffd: the command-line program over the fitter, the formats and the
// runtime. Libraries return Status; only this file turns it into text on
// stderr and a non-zero exit code.
#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <numbers>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <omp.h>

#include "fitter/cli/examples_command.h"
#include "fitter/cli/export_command.h"
#include "fitter/cli/cli_common.h"
#include "fitter/cli/fit_report.h"
#include "fitter/fit_pipeline.h"
#include "fitter/rig_error.h"
#include "formats/atomic_file.h"
#include "formats/example_manifest.h"
#include "formats/obj_mesh.h"
#include "formats/rig_file.h"
#include "runtime/deformer.h"

namespace {

using skinffd::Status;
namespace fs = std::filesystem;

using skinffd::cli::CheckRigMatchesSet;
using skinffd::cli::Fail;
using skinffd::cli::Progress;

Status ParseAxis(const std::string& text, uint32_t* axis) {
  if (text == "x" || text == "X") *axis = 0;
  else if (text == "y" || text == "Y") *axis = 1;
  else if (text == "z" || text == "Z") *axis = 2;
  else return Status::Error("axis '" + text + "' is not x, y or z");
  return Status::Ok();
}

Status ParseLattice(const std::string& text, std::array<uint32_t, 3>* divisions) {
  // Digits only, each read in full: sscanf's %u wraps 4294967297 to 1.
  const auto bad = [&] { return Status::Error("--lattice '" + text + "' is not of the form LxMxN (e.g. 1x3x1)"); };
  const char* p = text.c_str();
  for (int axis = 0; axis < 3; ++axis) {
    if (axis > 0 && *p++ != 'x') return bad();
    uint64_t value = 0;
    const char* digits = p;
    for (; *p >= '0' && *p <= '9'; ++p) value = std::min<uint64_t>(value * 10 + uint64_t(*p - '0'), UINT32_MAX + 1ull);
    if (p == digits) return bad();
    if (value < 1 || value > skinffd::runtime::kMaxLatticeDivisions)
      return Status::Error("--lattice '" + text + "': divisions must be 1.." +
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
    SKINFFD_RETURN_IF_ERROR(ParseAxis(std::string(1, c), &axis).WithContext("--ffd-axes"));
    *mask |= 1u << axis;
  }
  if (*mask == 0) return Status::Error("--ffd-axes is empty");
  return Status::Ok();
}

// Every file an example set was read from: what no output may replace.
std::vector<std::string> InputsOf(const skinffd::formats::ExampleSet& set) {
  std::vector<std::string> inputs = {set.manifest_path, set.rest.source};
  for (const auto* list : {&set.examples, &set.holdout})
    for (const skinffd::formats::Example& ex : *list) inputs.push_back(ex.mesh_path);
  return inputs;
}

// ------------------------------------------------------------------ fit

struct FitArgs {
  std::string examples, output, report, lattice = "auto", solver = "exact", axes = "xyz", model = "auto",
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
  double key_smoothness = 0;
  uint32_t folds = skinffd::fitter::FfdSelectionOptions{}.folds;
  size_t memory_limit_mib = skinffd::fitter::FfdSelectionOptions{}.memory_limit_bytes >> 20;
  double time_limit = skinffd::fitter::FfdSelectionOptions{}.time_limit_seconds;
  std::string coordinates = "auto", support = "joint", layout = "auto";
};

int RunFit(const FitArgs& args) {
  skinffd::formats::ExampleSet set;
  if (Status s = skinffd::formats::ReadExampleSet(args.examples, &set); !s) return Fail(s);
  for (const std::string& w : set.rest.warnings) skinffd::cli::Warn(w);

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
  if (args.lattice != "auto")
    if (Status s = ParseLattice(args.lattice, &options.selection.divisions); !s) return Fail(s);
  if (skinffd::runtime::DriverModel model; skinffd::runtime::ParseDriverModel(args.model, &model))
    options.selection.model = model;
  if (args.smoothness != "auto") {
    char* end = nullptr;
    options.selection.smoothness = std::strtod(args.smoothness.c_str(), &end);
    if (end == args.smoothness.c_str() || *end != '\0' || !(options.selection.smoothness >= 0) || !std::isfinite(options.selection.smoothness))
      return Fail(Status::Error("--ffd-smoothness '" + args.smoothness + "' is not 'auto' or a number >= 0"));
  }
  options.refinement.rounds = args.refine;
  if (skinffd::runtime::LatticeBasis basis; skinffd::runtime::ParseLatticeBasis(args.basis, &basis))
    options.selection.basis = basis;
  if (Status s = ParseAxesMask(args.axes, &options.selection.axes_mask); !s) return Fail(s);
  options.selection.validation = args.validation == "holdout"         ? skinffd::fitter::ValidationKind::kHoldout
                                 : args.validation == "leave-one-out" ? skinffd::fitter::ValidationKind::kLeaveOneOut
                                 : args.validation == "k-fold"        ? skinffd::fitter::ValidationKind::kKFold
                                                                      : skinffd::fitter::ValidationKind::kAuto;
  options.selection.folds = args.folds;
  options.selection.memory_limit_bytes = args.memory_limit_mib << 20;
  options.selection.time_limit_seconds = args.time_limit;
  options.detection.coordinates = args.coordinates == "euler"         ? skinffd::fitter::DriverCoordinates::kEuler
                                  : args.coordinates == "swing-twist" ? skinffd::fitter::DriverCoordinates::kSwingTwist
                                                                      : skinffd::fitter::DriverCoordinates::kAuto;
  options.selection.layout = args.layout == "one"       ? skinffd::fitter::FfdLayout::kOneLattice
                             : args.layout == "regions" ? skinffd::fitter::FfdLayout::kRegions
                                                        : skinffd::fitter::FfdLayout::kAuto;
  options.selection.support.kind = args.support == "global" ? skinffd::fitter::DriverSupport::kGlobal
                                                            : skinffd::fitter::DriverSupport::kJointRegion;
  options.selection.key_smoothness = args.key_smoothness;
  if (args.solver == "exact") options.ffd.solver = skinffd::fitter::FfdSolverKind::kExact;
  else if (args.solver == "golden") options.ffd.solver = skinffd::fitter::FfdSolverKind::kGolden;
  else options.ffd.solver = skinffd::fitter::FfdSolverKind::kNone;
  for (const std::string& text : args.drivers) {
    const size_t colon = text.rfind(':');
    if (colon == std::string::npos) return Fail(Status::Error("--driver '" + text + "' is not JOINT:AXIS"));
    skinffd::fitter::DriverSpec spec;
    if (Status s = skinffd::formats::ResolveJointName(set.rest, text.substr(0, colon), &spec.joint); !s)
      return Fail(std::move(s).WithContext("--driver " + text));
    if (!skinffd::runtime::ParseDriverCoordinate(text.substr(colon + 1), &spec.coordinate, &spec.axis))
      return Fail(Status::Error("--driver " + text + ": '" + text.substr(colon + 1) +
                                "' is not a coordinate: x, y, z (Euler), twist-A, swing-A.B (A the twist axis)"));
    options.drivers.push_back(spec);
  }

  for (const std::string* out : {&args.output, &args.report}) {
    if (out->empty()) continue;
    if (Status s = skinffd::cli::CheckOutputIsNotAnInput(*out, InputsOf(set)); !s) return Fail(s);
    if (Status s = skinffd::cli::CheckOverwrite(*out, out == &args.output ? "rig" : "json", skinffd::cli::ForceOverwrite()); !s)
      return Fail(s);
  }
  if (!args.report.empty() && skinffd::cli::SameFile(args.output, args.report))
    return Fail(Status::Error(args.output + ": given as both the rig and the report"));

  skinffd::fitter::FitResult result;
  if (Status s = skinffd::fitter::FitExampleSet(set, options, &result, Progress); !s) return Fail(s);
  const std::string report = skinffd::cli::FitReportJson(set, options, result, skinffd::cli::ReportTimings::kInclude);
  result.rig.extras.report_json =
      skinffd::cli::FitReportJson(set, options, result, skinffd::cli::ReportTimings::kOmit);
  if (Status s = skinffd::formats::WriteRigFile(args.output, result.rig.view(), result.rig.extras); !s)
    return Fail(s);
  if (!args.report.empty())
    if (Status s = skinffd::formats::WriteFileAtomically(args.report, report + "\n"); !s) return Fail(s);

  std::printf("%s: %u vertices, %u joints, %zu examples, %zu holdout; bounding-box diagonal %.6g\n",
              args.examples.c_str(), set.rest.vertex_count(), set.rest.joint_count(), set.examples.size(),
              set.holdout.size(), result.bbox_diagonal);
  std::printf("%s", skinffd::cli::FormatSelection(set, result).c_str());
  std::printf("%s", skinffd::cli::FormatStageTable(result).c_str());
  if (std::isfinite(result.weights_l1_mean))
    std::printf("fitted weights vs the rest file's: per-vertex L1 distance mean %.3e, max %.3e\n",
                result.weights_l1_mean, result.weights_l1_max);
  std::printf("wrote %s (%s)\n", args.output.c_str(), result.chosen_stage.c_str());
  return 0;
}

// ------------------------------------------------------------------ eval

struct EvalArgs {
  std::string rig, examples, out_dir;
};


Status CheckFileName(const std::string& name) {
  if (name.empty() || name.find_first_of("/\\") != std::string::npos || name == "." || name == "..")
    return Status::Error("example name '" + name + "' cannot be used as a file name");
  return Status::Ok();
}

int RunEval(const EvalArgs& args) {
  skinffd::formats::RigFile file;
  if (Status s = skinffd::formats::RigFile::Load(args.rig, &file); !s) return Fail(s);
  skinffd::formats::ExampleSet set;
  if (Status s = skinffd::formats::ReadExampleSet(args.examples, &set); !s) return Fail(s);
  if (Status s = CheckRigMatchesSet(file, set); !s) return Fail(std::move(s).WithContext(args.rig));
  std::unique_ptr<skinffd::runtime::Deformer> deformer;
  if (Status s = skinffd::runtime::Deformer::Create(file.rig(), &deformer); !s)
    return Fail(std::move(s).WithContext(args.rig));
  std::error_code ec;
  fs::create_directories(args.out_dir, ec);
  if (ec) return Fail(Status::Error(args.out_dir + ": cannot create directory: " + ec.message()));

  std::vector<double> rest(file.rig().rest_positions.begin(), file.rig().rest_positions.end());
  const double diagonal = skinffd::fitter::BoundingBoxDiagonal(rest);
  struct Group {
    const char* label;
    const std::vector<skinffd::formats::Example>* poses;
  };
  // Every output path is checked before the first is written: none may be
  // an input (an --out-dir that is the set's own folder would replace its
  // target meshes) or two poses' same file.
  std::vector<std::string> inputs = InputsOf(set);
  inputs.push_back(args.rig);
  std::vector<std::string> outputs;
  for (const auto* list : {&set.examples, &set.holdout})
    for (const skinffd::formats::Example& ex : *list) {
      if (Status s = CheckFileName(ex.name); !s) return Fail(std::move(s).WithContext(args.examples));
      outputs.push_back((fs::path(args.out_dir) / (ex.name + ".obj")).string());
      if (Status s = skinffd::cli::CheckOutputIsNotAnInput(outputs.back(), inputs); !s) return Fail(s);
      if (Status s = skinffd::cli::CheckOverwrite(outputs.back(), "obj", skinffd::cli::ForceOverwrite()); !s) return Fail(s);
    }
  size_t next_output = 0;
  std::printf("%-16s %-8s %12s %10s\n", "pose", "set", "RMSE", "rel.diag");
  for (const Group& group : {Group{"example", &set.examples}, Group{"holdout", &set.holdout}}) {
    if (group.poses->empty()) continue;
    skinffd::fitter::RigErrorReport report;
    std::vector<std::vector<float>> positions;
    if (Status s = skinffd::fitter::MeasureRigError(*deformer, *group.poses, &report, &positions); !s)
      return Fail(s);
    // A rig whose every stored value is finite can still overflow when
    // evaluated (the reader bounds what it can, docs/rig-file.md); a
    // non-finite result is an error, never an RMSE of NaN and exit 0.
    if (!std::isfinite(report.rmse))
      return Fail(Status::Error(args.rig + ": evaluates to non-finite positions at the " + group.label +
                                " poses of " + args.examples + " (values too large for float arithmetic)"));
    for (size_t i = 0; i < group.poses->size(); ++i) {
      const skinffd::formats::Example& ex = (*group.poses)[i];
      const std::vector<double> mesh(positions[i].begin(), positions[i].end());
      const std::string& path = outputs[next_output++];
      if (Status s = skinffd::formats::WriteObj(path, mesh, set.rest.triangles, "skinffd eval " + ex.name); !s)
        return Fail(s);
      std::printf("%-16s %-8s %12.6f %10.5f\n", ex.name.c_str(), group.label, report.examples[i].rmse,
                  report.examples[i].rmse / diagonal);
    }
    std::printf("%-16s %-8s %12.6f %10.5f\n", "all", group.label, report.rmse, report.rmse / diagonal);
  }
  std::printf("wrote %zu meshes to %s\n", set.examples.size() + set.holdout.size(), args.out_dir.c_str());
  return 0;
}

// ------------------------------------------------------------------ inspect

int RunInspect(const std::string& path) {
  skinffd::formats::RigFile file;
  if (Status s = skinffd::formats::RigFile::Load(path, &file); !s) return Fail(s);
  const skinffd::runtime::Rig& rig = file.rig();
  const auto& names = file.extras().joint_names;
  // Names come from the file: control characters (a terminal's escape
  // sequences) are printed as \xNN, never sent to the terminal.
  auto joint_name = [&](uint32_t j) {
    if (j >= names.size()) return "#" + std::to_string(j);
    std::string printable;
    for (unsigned char c : names[j]) {
      if (c < 0x20 || c == 0x7f) {
        char escaped[8];
        std::snprintf(escaped, sizeof escaped, "\\x%02x", c);
        printable += escaped;
      } else {
        printable += char(c);
      }
    }
    return printable;
  };
  std::printf("%s: rig file v%u.%u, %llu bytes\n", path.c_str(), skinffd::formats::kRigFileVersionMajor,
              file.version_minor(), static_cast<unsigned long long>(file.file_size()));
  std::printf("vertices: %u (normals: %s), triangles: %zu\n", rig.vertex_count, rig.rest_normals.empty() ? "no" : "yes",
              file.extras().triangles.size() / 3);
  std::printf("joints: %u\n", rig.skeleton.joint_count);
  for (uint32_t j = 0; j < rig.skeleton.joint_count; ++j) {
    const int32_t p = rig.skeleton.parents[j];
    std::printf("  %3u %-20s parent %s\n", j, joint_name(j).c_str(), p < 0 ? "-" : joint_name(uint32_t(p)).c_str());
  }
  {
    const uint32_t K = rig.weights.influences, index_bytes = skinffd::runtime::JointIndexBytes(rig.weights);
    std::printf("influences per vertex: %u (weights unorm16, joint indices u%u): %u bytes per vertex (%u index + %u "
                "weight)\n",
                K, 8 * index_bytes, K * (index_bytes + 2), K * index_bytes, 2 * K);
    const uint32_t geometry_bytes = rig.rest_normals.empty() ? 12 : 24;
    std::printf("per vertex: %u bytes of geometry + %u of skinning = %u; whole file %.1f bytes per vertex\n",
                geometry_bytes, K * (index_bytes + 2), geometry_bytes + K * (index_bytes + 2),
                double(file.file_size()) / rig.vertex_count);
  }
  for (size_t l = 0; l < rig.lattices.size(); ++l) {
    const auto& lat = rig.lattices[l];
    std::printf("lattice %zu: %s, %ux%ux%u divisions, %u control points, origin (%g, %g, %g), extent (%g, %g, %g)\n", l,
                lat.basis == skinffd::runtime::LatticeBasis::kCubicBSpline ? "cubic B-spline" : "Bernstein",
                lat.divisions[0], lat.divisions[1], lat.divisions[2],
                skinffd::runtime::ControlPointCount(lat),
                lat.frame.m[0][3], lat.frame.m[1][3], lat.frame.m[2][3], lat.frame.m[0][0], lat.frame.m[1][1],
                lat.frame.m[2][2]);
  }
  for (size_t d = 0; d < rig.drivers.size(); ++d) {
    const auto& drv = rig.drivers[d];
    const uint32_t per_basis = 3 * skinffd::runtime::ControlPointCount(rig.lattices[drv.lattice]);
    const uint32_t count = per_basis * skinffd::runtime::DriverBasisCount(drv);
    double largest = 0;
    uint32_t nonzero = 0;
    for (uint32_t i = 0; i < count; ++i) {
      const double c = std::abs(double(rig.coefficients[drv.coefficient_offset + i]));
      largest = std::max(largest, c);
      nonzero += c != 0;
    }
    std::string model = std::string(skinffd::runtime::DriverModelName(drv.model)) + " model";
    if (drv.model == skinffd::runtime::DriverModel::kTable) {
      const float* keys = &rig.driver_keys[drv.key_offset];
      char range[96];
      std::snprintf(range, sizeof range, " (%u keys over [%.4g, %.4g] degrees)", drv.key_count,
                    double(keys[0]) * 180 / M_PI, double(keys[drv.key_count - 1]) * 180 / M_PI);
      model += range;
    }
    std::printf("driver %zu: %s:%s, lattice %u, %s, %u coefficients (%u non-zero, largest |c| %.6g%s)\n", d,
                joint_name(drv.joint).c_str(), skinffd::runtime::DriverCoordinateName(drv.coordinate, drv.axis).c_str(),
                drv.lattice, model.c_str(), count, nonzero, largest,
                drv.model == skinffd::runtime::DriverModel::kTable ? "" : " per radian");
  }
  std::printf("sections:\n");
  for (const auto& s : file.sections())
    std::printf("  %s %10llu bytes at %8llu%s%s\n", s.tag.c_str(), static_cast<unsigned long long>(s.size),
                static_cast<unsigned long long>(s.offset), s.required ? " required" : " optional",
                s.known ? "" : " (unknown, skipped)");
  if (!file.extras().report_json.empty()) std::printf("fit report: %zu bytes of JSON\n", file.extras().report_json.size());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  skinffd::cli::KeepFreedMemoryForReuse();
  skinffd::cli::ReportOutOfMemoryOnTerminate();
  CLI::App app{"skinffd: example-based skinning weights and FFD correctives, fitted offline, evaluated fast"};
  app.require_subcommand(1);
  int threads = 0;
  app.add_option("--threads", threads, "OpenMP threads (default: all cores)")
      ->check(CLI::Range(0, skinffd::cli::kMaxThreads));
  app.add_flag("--force", skinffd::cli::ForceOverwrite(), "Replace an existing output file that is not of the kind written");

  FitArgs fit;
  CLI::App* fit_cmd = app.add_subcommand("fit", "Fit weights and an FFD lattice to an example set; write a rig file");
  fit_cmd->add_option("examples", fit.examples, "Example-set manifest (examples.json)")->required()->check(CLI::ExistingFile);
  fit_cmd->add_option("-o,--output", fit.output, "Rig file to write")->required();
  fit_cmd->add_option("--influences", fit.influences, "At most K non-zero weights per vertex")
      ->check(CLI::Range(1u, skinffd::runtime::kMaxInfluences))->capture_default_str();
  fit_cmd->add_option("--lattice", fit.lattice, "Lattice divisions LxMxN, or auto (by held-out error)")
      ->capture_default_str();
  fit_cmd->add_option("--lattice-basis", fit.basis, "Lattice basis: bernstein (the paper's), bspline, or auto")
      ->check(CLI::IsMember({"auto", "bernstein", "bspline"}))->capture_default_str();
  fit_cmd->add_option("--ffd-model", fit.model, "Coefficient model: linear (the paper's), table, or auto")
      ->check(CLI::IsMember({"auto", "linear", "table"}))->capture_default_str();
  fit_cmd->add_option("--ffd-smoothness", fit.smoothness,
                      "Smoothness across neighbouring control points (dimensionless), or auto")
      ->capture_default_str();
  fit_cmd->add_option("--ffd-key-smoothness", fit.key_smoothness,
                      "Smoothness across a table's keys (dimensionless; 0: each key solved alone)")
      ->check(skinffd::cli::FiniteNonNegative())->capture_default_str();
  fit_cmd->add_option("--validation", fit.validation,
                      "Held-out error choosing the FFD: holdout poses, leave-one-out, k-fold, or auto (holdout when "
                      "the set has them); refinement chooses its round by the holdout poses only when they validate")
      ->check(CLI::IsMember({"auto", "holdout", "leave-one-out", "k-fold"}))->capture_default_str();
  fit_cmd->add_option("--folds", fit.folds, "k of --validation k-fold")
      ->check(CLI::Range(2u, 1000u))->capture_default_str();
  fit_cmd->add_option("--memory-limit", fit.memory_limit_mib,
                      "MiB of normal equations and factors the FFD search may hold (shared by its threads)")
      ->check(CLI::Range(size_t(16), size_t(1) << 24))->capture_default_str();
  fit_cmd->add_option("--time-limit", fit.time_limit, "Seconds after which the FFD search starts no new configuration")
      ->check(skinffd::cli::FiniteNonNegative())->capture_default_str();
  fit_cmd->add_option("--driver-coordinates", fit.coordinates,
                      "Coordinates of the detected drivers: euler, swing-twist (about the bone axis), or auto (per "
                      "joint, swing-twist where it moves fewer coordinates)")
      ->check(CLI::IsMember({"auto", "euler", "swing-twist"}))->capture_default_str();
  fit_cmd->add_option("--ffd-layout", fit.layout,
                      "Correctives on one lattice around the mesh (one), a lattice per joint region (regions), or "
                      "auto (regions when the drivers sit on two joints or more)")
      ->check(CLI::IsMember({"auto", "one", "regions"}))->capture_default_str();
  fit_cmd->add_option("--ffd-support", fit.support,
                      "Where a driver's corrective may move the mesh: joint (the flesh its joint and the joint's parent "
                      "weight) or global (the whole lattice)")
      ->check(CLI::IsMember({"joint", "global"}))->capture_default_str();
  fit_cmd->add_option("--refine", fit.refine, "Rounds of joint weight/FFD refinement (0: off)")
      ->check(CLI::Range(0u, 100u))->capture_default_str();
  fit_cmd->add_option("--ffd-solver", fit.solver, "FFD coefficient solver")
      ->check(CLI::IsMember({"golden", "exact", "none"}))->capture_default_str();
  fit_cmd->add_option("--sweeps", fit.sweeps, "Golden-section sweeps after 'each alone'")
      ->check(CLI::Range(1u, 1000u))->capture_default_str();
  fit_cmd->add_option("--driver", fit.drivers, "FFD driver JOINT:COORDINATE, COORDINATE x, y, z (Euler) or twist-A, swing-A.B (A the "
                      "twist axis) (repeatable; default: the coordinates the examples move, see --driver-coordinates)");
  fit_cmd->add_option("--ffd-axes", fit.axes, "Displacement axes to fit, e.g. xz (the paper's)")->capture_default_str();
  fit_cmd->add_option("--ffd-ridge", fit.regularization, "Exact solve's ridge, relative to the normal matrix")
      ->check(skinffd::cli::FiniteNonNegative())->capture_default_str();
  fit_cmd->add_flag("--compare", fit.compare, "Also run the other FFD solver, for the result table");
  fit_cmd->add_option("--initial-weights", fit.initial, "Initial weights (table's first row, weight prior)")
      ->check(CLI::IsMember({"file", "nearest-joint"}))->capture_default_str();
  fit_cmd->add_option("--prior", fit.prior, "Pull toward the initial weights (dimensionless)")
      ->check(skinffd::cli::FiniteNonNegative())->capture_default_str();
  fit_cmd->add_option("--smooth", fit.smooth, "Laplacian smoothness of the weights (dimensionless; 0: off)")
      ->check(skinffd::cli::FiniteNonNegative())->capture_default_str();
  fit_cmd->add_option("--candidates", fit.candidates, "Candidate joints per vertex (0: all up to 24 joints, else max(2K, K+4))")
      ->capture_default_str();
  fit_cmd->add_option("--report", fit.report, "Write the fit report (JSON) here too");

  EvalArgs eval;
  CLI::App* eval_cmd = app.add_subcommand("eval", "Evaluate a rig at an example set's poses; write OBJs; print RMSE");
  eval_cmd->add_option("rig", eval.rig, "Rig file")->required()->check(CLI::ExistingFile);
  eval_cmd->add_option("--examples", eval.examples, "Example-set manifest")->required()->check(CLI::ExistingFile);
  eval_cmd->add_option("--out-dir", eval.out_dir, "Folder for <name>.obj per pose")->required();

  std::string inspect_path;
  CLI::App* inspect_cmd = app.add_subcommand("inspect", "Print what a rig file holds");
  inspect_cmd->add_option("rig", inspect_path, "Rig file")->required()->check(CLI::ExistingFile);

  std::function<int()> run_examples, run_export;
  CLI::App* examples_cmd = skinffd::cli::AddExamplesCommand(app, &run_examples);
  CLI::App* export_cmd = skinffd::cli::AddExportCommand(app, &run_export);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return skinffd::cli::ParseFailure(app, e);
  }
  const int wanted = threads > 0 ? threads : omp_get_max_threads();
  const int started = skinffd::cli::ThreadsThatStart(wanted);
  if (started < wanted)
    skinffd::cli::Warn("only " + std::to_string(started) + " of " + std::to_string(wanted) +
                       " threads could be started (memory limit?); running on " + std::to_string(started));
  omp_set_num_threads(started);
  // Allocation failure anywhere (a limit on the process's memory) ends in
  // the one error line too, not in std::terminate.
  try {
    if (fit_cmd->parsed()) return RunFit(fit);
    if (eval_cmd->parsed()) return RunEval(eval);
    if (inspect_cmd->parsed()) return RunInspect(inspect_path);
    if (examples_cmd->parsed()) return run_examples();
    if (export_cmd->parsed()) return run_export();
  } catch (const std::bad_alloc&) {
    return Fail(Status::Error("out of memory (the process's memory limit, or the machine's, was reached)"));
  } catch (const std::exception& e) {
    return Fail(Status::Error(std::string("internal error: ") + e.what()));
  }
  return 1;
}
