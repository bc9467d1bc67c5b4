// SPDX-License-Identifier: MIT
// skinffd: the command-line program over the fitter, the formats and the
// runtime. Libraries return Status; only this file turns it into text on
// stderr and a non-zero exit code.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <numbers>
#include <string>
#include <string_view>
#include <vector>

#include <CLI/CLI.hpp>
#include <omp.h>

#include "fitter/cli/examples_command.h"
#include "fitter/cli/fit_command.h"
#include "fitter/cli/export_command.h"
#include "fitter/cli/cli_common.h"
#include "fitter/cli/error_map.h"
#include "fitter/cli/fit_report.h"
#include "fitter/fit_pipeline.h"
#include "fitter/rig_error.h"
#include "formats/atomic_file.h"
#include "formats/example_manifest.h"
#include "formats/obj_mesh.h"
#include "formats/rig_file.h"
#include "runtime/deformer.h"
#include "runtime/vertex_order.h"

namespace {

using skinffd::Status;
namespace fs = std::filesystem;

using skinffd::cli::CheckRigMatchesSet;
using skinffd::cli::Fail;
using skinffd::cli::Progress;

// ------------------------------------------------------------------ eval

struct EvalArgs {
  std::string rig, examples, out_dir;
  bool error_map = false;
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

  std::vector<double> rest(file.rig().rest_positions.begin(), file.rig().rest_positions.end());
  const double diagonal = skinffd::fitter::BoundingBoxDiagonal(rest);
  struct Group {
    const char* label;
    const std::vector<skinffd::formats::Example>* poses;
  };
  // Every output path is checked before the first is written: none may be
  // an input (an --out-dir that is the set's own folder would replace its
  // target meshes) or two poses' same file.
  std::vector<std::string> inputs = skinffd::cli::InputsOf(set);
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
  // Every pose is evaluated first, so that an error map has one range over
  // all of them (the same colour is the same error in every OBJ).
  const Group groups[2] = {{"example", &set.examples}, {"holdout", &set.holdout}};
  skinffd::fitter::RigErrorReport reports[2];
  std::vector<std::vector<float>> positions_of[2], normals_of[2];  // normals: empty when the rig has none
  std::vector<std::vector<double>> distances_of[2];
  double high = 0;
  for (int g = 0; g < 2; ++g) {
    if (groups[g].poses->empty()) continue;
    if (Status s = skinffd::fitter::MeasureRigError(*deformer, *groups[g].poses, &reports[g], &positions_of[g], &normals_of[g]);
        !s)
      return Fail(s);
    if (!args.error_map) continue;
    for (size_t i = 0; i < groups[g].poses->size(); ++i) {
      distances_of[g].push_back(skinffd::cli::VertexDistances(positions_of[g][i], (*groups[g].poses)[i].positions));
      for (double d : distances_of[g].back()) high = std::max(high, d);
    }
  }
  // A rig whose every stored value is finite can still overflow when
  // evaluated (the reader bounds what it can, docs/rig-file.md); a
  // non-finite result is an error, never an RMSE of NaN and exit 0, and
  // found before any file is written.
  for (int g = 0; g < 2; ++g)
    if (!groups[g].poses->empty() && !std::isfinite(reports[g].rmse))
      return Fail(Status::Error(args.rig + ": evaluates to non-finite positions at the " + groups[g].label +
                                " poses of " + args.examples + " (values too large for float arithmetic)"));
  // The folder only now, once nothing can refuse the command.
  std::error_code ec;
  fs::create_directories(args.out_dir, ec);
  if (ec) return Fail(Status::Error(args.out_dir + ": cannot create directory: " + ec.message()));
  if (!(high > 0)) high = 1;  // no error anywhere
  std::printf("%-16s %-8s %12s %10s\n", "pose", "set", "RMSE", "rel.diag");
  for (int g = 0; g < 2; ++g) {
    const Group& group = groups[g];
    if (group.poses->empty()) continue;
    const skinffd::fitter::RigErrorReport& report = reports[g];
    const std::vector<std::vector<float>>& positions = positions_of[g];
    for (size_t i = 0; i < group.poses->size(); ++i) {
      const skinffd::formats::Example& ex = (*group.poses)[i];
      const std::vector<double> mesh(positions[i].begin(), positions[i].end());
      const std::string& path = outputs[next_output++];
      std::vector<float> colors;
      if (args.error_map) colors = skinffd::cli::ErrorColors(distances_of[g][i], high, /*linear=*/false);
      const std::span<const float> normals =
          normals_of[g].empty() ? std::span<const float>() : std::span<const float>(normals_of[g][i]);
      if (Status s = skinffd::formats::WriteObj(path, mesh, set.rest.triangles, "skinffd eval " + ex.name, colors,
                                                normals);
          !s)
        return Fail(s);
      std::printf("%-16s %-8s %12.6g %10.4g\n", ex.name.c_str(), group.label, report.examples[i].rmse,
                  report.examples[i].rmse / diagonal);
    }
    std::printf("%-16s %-8s %12.6g %10.4g\n", "all", group.label, report.rmse, report.rmse / diagonal);
  }
  std::printf("wrote %zu meshes (%s) to %s\n", set.examples.size() + set.holdout.size(),
              deformer->has_normals() ? "positions and normals" : "positions", args.out_dir.c_str());
  if (args.error_map)
    std::printf("error map: vertex colours (viridis) of |rig - example mesh|, 0 to %.6g (the largest distance)\n", high);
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
    // Printed as UTF-8, with every control character (C0, DEL, and C1,
    // which some terminals act on) and every byte that is not part of a
    // valid UTF-8 sequence escaped as \xNN.
    const std::string& name = names[j];
    std::string printable;
    auto escape = [&](size_t from, size_t to) {
      for (size_t i = from; i < to; ++i) {
        char escaped[8];
        std::snprintf(escaped, sizeof escaped, "\\x%02x", static_cast<unsigned char>(name[i]));
        printable += escaped;
      }
    };
    for (size_t i = 0; i < name.size();) {
      const unsigned char c = static_cast<unsigned char>(name[i]);
      const size_t length = c < 0x80 ? 1 : (c & 0xe0) == 0xc0 ? 2 : (c & 0xf0) == 0xe0 ? 3 : (c & 0xf8) == 0xf0 ? 4 : 0;
      uint32_t code = length == 1 ? c : length == 2 ? c & 0x1f : length == 3 ? c & 0x0f : c & 0x07;
      bool valid = length > 0 && i + length <= name.size();
      for (size_t k = 1; valid && k < length; ++k) {
        const unsigned char next = static_cast<unsigned char>(name[i + k]);
        valid = (next & 0xc0) == 0x80;
        code = code << 6 | (next & 0x3f);
      }
      static constexpr uint32_t kShortest[5] = {0, 0, 0x80, 0x800, 0x10000};
      valid = valid && code >= kShortest[length] && code <= 0x10ffff && !(code >= 0xd800 && code <= 0xdfff);
      if (!valid) {
        escape(i, i + 1);
        i += 1;
      } else {
        if (code < 0x20 || (code >= 0x7f && code <= 0x9f)) escape(i, i + length);
        else printable.append(name, i, length);
        i += length;
      }
    }
    return printable;
  };
  std::printf("%s: rig file v%u.%u, %llu bytes\n", path.c_str(), skinffd::formats::kRigFileVersionMajor,
              file.version_minor(), static_cast<unsigned long long>(file.file_size()));
  std::printf("vertices: %u (normals: %s, tangents: %s), triangles: %zu\n", rig.vertex_count,
              rig.rest_normals.empty() ? "no" : "yes", rig.rest_tangents.empty() ? "no" : "yes",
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
    // Positions, normals and tangents (xyz and the handedness), floats.
    const uint32_t geometry_bytes = 12 + (rig.rest_normals.empty() ? 0 : 12) + (rig.rest_tangents.empty() ? 0 : 16);
    std::printf("per vertex: %u bytes of geometry + %u of skinning = %u; whole file %.1f bytes per vertex\n",
                geometry_bytes, K * (index_bytes + 2), geometry_bytes + K * (index_bytes + 2),
                double(file.file_size()) / rig.vertex_count);
  }
  for (size_t l = 0; l < rig.lattices.size(); ++l) {
    const auto& lat = rig.lattices[l];
    // The frame's columns are the lattice's edge vectors (docs/rig-file.md):
    // their lengths, whatever the lattice's orientation.
    double edge[3];
    for (int c = 0; c < 3; ++c)
      edge[c] = std::hypot(double(lat.frame.m[0][c]), double(lat.frame.m[1][c]), double(lat.frame.m[2][c]));
    const bool aligned = lat.frame.m[0][1] == 0 && lat.frame.m[0][2] == 0 && lat.frame.m[1][0] == 0 &&
                         lat.frame.m[1][2] == 0 && lat.frame.m[2][0] == 0 && lat.frame.m[2][1] == 0;
    std::printf("lattice %zu: %s, %ux%ux%u divisions, %u control points, origin (%g, %g, %g), edges (%g, %g, %g)%s\n",
                l, lat.basis == skinffd::runtime::LatticeBasis::kCubicBSpline ? "cubic B-spline" : "Bernstein",
                lat.divisions[0], lat.divisions[1], lat.divisions[2], skinffd::runtime::ControlPointCount(lat),
                lat.frame.m[0][3], lat.frame.m[1][3], lat.frame.m[2][3], edge[0], edge[1], edge[2],
                aligned ? "" : ", rotated");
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
  if (!rig.drivers.empty()) {
    // What the runtime's kernel reads of the correctives a frame, in the
    // file's vertex order and ordered by driver set (runtime/vertex_order.h):
    // whether an engine gains by the order. Costs two Deformer builds.
    std::unique_ptr<skinffd::runtime::Deformer> given, ordered;
    std::vector<uint32_t> order;
    skinffd::runtime::RigArrays reordered;
    Status built = skinffd::runtime::Deformer::Create(rig, &given);
    if (built.ok()) built = skinffd::runtime::ReorderVerticesByDrivers(rig, &order, &reordered);
    if (built.ok()) built = skinffd::runtime::Deformer::Create(reordered.view(), &ordered);
    if (!built.ok()) {
      std::printf("runtime: correctives not built (%s)\n", built.message().c_str());
    } else {
      constexpr uint32_t kBlock = skinffd::runtime::kernel::kBlock;
      const double blocks = double((rig.vertex_count + kBlock - 1) / kBlock);
      std::printf("runtime: %.2f corrective groups a %u-vertex block, %.0f bytes read a vertex a frame (float "
                  "deltas); ordered by driver set (OrderVerticesByDrivers) %.2f, %.0f bytes\n",
                  double(given->ffd_group_count()) / blocks, kBlock, given->kernel_bytes_per_vertex(),
                  double(ordered->ffd_group_count()) / blocks, ordered->kernel_bytes_per_vertex());
    }
  }
  std::printf("sections:\n");
  for (const auto& s : file.sections())
    std::printf("  %s %10llu bytes at %8llu%s%s\n", s.tag.c_str(), static_cast<unsigned long long>(s.size),
                static_cast<unsigned long long>(s.offset), s.required ? " required" : " optional",
                s.known ? "" : " (unknown, skipped)");
  if (!file.extras().report_json.empty()) std::printf("fit report: %zu bytes of JSON\n", file.extras().report_json.size());
  return 0;
}

// Whether the command is `fit`: the first argument that is neither an
// option nor --threads' value.
bool IsFitCommand(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    const std::string_view a = argv[i];
    if (a == "--threads") {
      ++i;
      continue;
    }
    if (!a.empty() && a[0] == '-') continue;
    return a == "fit";
  }
  return false;
}

}  // namespace

int main(int argc, char** argv) {
  skinffd::cli::SetUpProcessForFitting(argv, IsFitCommand(argc, argv));
  skinffd::cli::ReportOutOfMemoryOnTerminate();
  CLI::App app{"skinffd: example-based skinning weights and FFD correctives, fitted offline, evaluated fast"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("skinffd ") + SKINFFD_VERSION);
  // The program's options (--threads, --force) are accepted after the
  // command name too: a subcommand passes what it does not know up.
  app.fallthrough();
  int threads = 0;
  app.add_option("--threads", threads, "OpenMP threads (0 or left out: all cores)")
      ->check(CLI::Range(0, skinffd::cli::kMaxThreads));
  app.add_flag("--force", skinffd::cli::ForceOverwrite(), "Replace an existing output file that is not of the kind written");

  std::function<int()> run_fit;
  CLI::App* fit_cmd = skinffd::cli::AddFitCommand(app, &run_fit);

  EvalArgs eval;
  CLI::App* eval_cmd = app.add_subcommand("eval", "Evaluate a rig at an example set's poses; write OBJs (with normals when the rig has them); print RMSE");
  eval_cmd->add_option("rig", eval.rig, "Rig file")->required()->check(CLI::ExistingFile);
  eval_cmd->add_option("--examples", eval.examples, "Example-set manifest")->required()->check(CLI::ExistingFile);
  eval_cmd->add_option("--out-dir", eval.out_dir, "Folder for <name>.obj per pose")->required();
  eval_cmd->add_flag("--error-map", eval.error_map,
                     "Colour each OBJ's vertices by their distance to the example mesh (viridis, one range for all)");

  std::string inspect_path;
  CLI::App* inspect_cmd = app.add_subcommand("inspect", "Print what a rig file holds");
  inspect_cmd->add_option("rig", inspect_path, "Rig file")->required()->check(CLI::ExistingFile);

  std::function<int()> run_examples, run_export;
  CLI::App* examples_cmd = skinffd::cli::AddExamplesCommand(app, &run_examples);
  CLI::App* export_cmd = skinffd::cli::AddExportCommand(app, &run_export);

  // A command name misspelt ("fitt") is named as one, with the nearest:
  // the parser would only say that a command is required.
  // So is a misspelt long option ("--lattise 2x2x2"): the parser would pass
  // it up to the program and read its value as the manifest's name.
  // The options of `owner`: each name ("--x", "-o") and whether it takes a value.
  auto options_of = [](const CLI::App* owner, std::map<std::string, bool>* out) {
    for (const CLI::Option* option : owner->get_options()) {
      const bool takes_value = option->get_items_expected_min() > 0;  // flags expect none
      for (const std::string& name : option->get_lnames()) (*out)["--" + name] = takes_value;
      for (const std::string& name : option->get_snames()) (*out)["-" + name] = takes_value;
    }
  };
  auto unknown_option = [](const std::string& name, const std::map<std::string, bool>& known, const CLI::App* command) {
    std::vector<std::string> names;
    for (const auto& [n, takes_value] : known)
      if (n.size() > 2) names.push_back(n);
    const std::string nearest = skinffd::formats::NearestName(name, names);
    return Fail(Status::Error("unknown option " + name + (command ? " for " + command->get_name() : std::string()) +
                              (nearest.empty() ? "" : " (did you mean " + nearest + "?)") + "; see --help"));
  };
  std::map<std::string, bool> known;
  options_of(&app, &known);
  std::vector<std::string> commands;
  for (const CLI::App* sub : app.get_subcommands({})) commands.push_back(sub->get_name());
  const CLI::App* command = nullptr;
  int after_command = argc;
  for (int i = 1; i < argc && command == nullptr; ++i) {
    const std::string arg = argv[i];
    if (arg.size() > 2 && arg.compare(0, 2, "--") == 0) {  // the program's own, before the command
      const std::string name = arg.substr(0, arg.find('='));
      const auto it = known.find(name);
      if (it == known.end()) return unknown_option(name, known, nullptr);
      if (it->second && arg.find('=') == std::string::npos) ++i;  // its value
      continue;
    }
    if (arg.empty() || arg[0] == '-') continue;
    if (std::find(commands.begin(), commands.end(), arg) != commands.end()) {
      command = app.get_subcommand(arg);
      after_command = i + 1;
      break;
    }
    const std::string nearest = skinffd::formats::NearestName(arg, commands);
    std::string all;
    for (const std::string& c : commands) all += (all.empty() ? "" : ", ") + c;
    return Fail(Status::Error("unknown command '" + arg + "'" +
                              (nearest.empty() ? "" : " (did you mean " + nearest + "?)") + "; the commands are " + all));
  }
  if (command != nullptr) options_of(command, &known);
  for (int i = after_command; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--") break;  // what follows is positional
    if (arg.size() < 2 || arg[0] != '-') continue;
    const std::string name = arg.substr(0, arg.find('='));
    const auto it = known.find(name);
    if (it != known.end()) {
      if (it->second && arg.find('=') == std::string::npos) ++i;  // its value, even one starting with "--"
      continue;
    }
    if (arg.size() > 2 && arg[1] == '-') return unknown_option(name, known, command);
  }
  // The program's options work after a command too: each command's help says so.
  for (CLI::App* sub : app.get_subcommands({}))
    sub->footer("Program options, also accepted after the command: --threads N (OpenMP threads; 0 or left out: all "
                "cores), --force (replace an existing output of another kind).");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return skinffd::cli::ParseFailure(app, e);
  }
  skinffd::cli::UseThreads(threads);
  // Allocation failure anywhere (a limit on the process's memory) ends in
  // the one error line too, not in std::terminate.
  try {
    if (fit_cmd->parsed()) return run_fit();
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
