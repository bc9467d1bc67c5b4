// SPDX-License-Identifier: MIT
#include "fitter/cli/export_command.h"

#include <algorithm>
#include <cstdio>
#include <memory>
#include <numbers>
#include <string>

#include "fitter/cli/cli_common.h"
#include "fitter/ffd_selection.h"
#include "formats/example_manifest.h"
#include "formats/gltf_export.h"
#include "formats/rig_file.h"

namespace skinffd::cli {

namespace {

struct ExportArgs {
  std::string rig, output, examples;
  bool animation = false;
  double sweep_degrees = 45;
};


int RunExport(const ExportArgs& args) {
  formats::RigFile file;
  if (Status s = formats::RigFile::Load(args.rig, &file); !s) return Fail(s);
  const runtime::Rig& rig = file.rig();
  std::vector<std::string> inputs = {args.rig};
  formats::GltfExportOptions options;
  options.joint_names = file.extras().joint_names;
  options.triangles = file.extras().triangles;  // the rig's own (TRIS), if it has them
  options.sweep = args.animation;
  options.sweep_default = args.sweep_degrees * std::numbers::pi / 180;
  if (!args.examples.empty()) {
    formats::ExampleSet set;
    if (Status s = formats::ReadExampleSet(args.examples, &set); !s) return Fail(s);
    if (Status s = CheckRigMatchesSet(file, set); !s) return Fail(std::move(s).WithContext(args.examples));
    inputs.insert(inputs.end(), {set.manifest_path, set.rest.source});
    options.triangles = set.rest.triangles;
    for (const auto* list : {&set.examples, &set.holdout})
      for (const formats::Example& ex : *list)
        options.poses.push_back({ex.name, ex.pose.euler_rad, ex.pose.translations});
    // Sweep each driver over the values the examples span (0 included).
    for (const runtime::Driver& d : rig.drivers) {
      double low = 0, high = 0;
      for (const auto* list : {&set.examples, &set.holdout})
        for (const formats::Example& ex : *list) {
          const double value = fitter::DriverValue(ex.pose, d);
          low = std::min(low, value);
          high = std::max(high, value);
        }
      if (high - low <= 0) low = -options.sweep_default, high = options.sweep_default;
      options.driver_ranges.push_back({low, high});
    }
  }
  if (Status s = CheckOutputIsNotAnInput(args.output, inputs); !s) return Fail(s);
  if (Status s = CheckOverwrite(args.output, "gltf", ForceOverwrite()); !s) return Fail(s);
  if (Status s = formats::WriteRigAsGltf(args.output, rig, options); !s) return Fail(s);
  size_t targets = 0;  // one per basis function: a table driver has one per key
  for (const runtime::Driver& d : rig.drivers) targets += runtime::DriverBasisCount(d);
  std::printf("wrote %s: %u vertices (%s), %u joints, %zu morph targets%s%s\n", args.output.c_str(),
              rig.vertex_count, options.triangles.empty() ? "points, no triangles" : "triangles",
              rig.skeleton.joint_count, targets,
              options.poses.empty() ? "" : ", animation \"examples\"",
              args.animation && !rig.drivers.empty() ? ", animation \"sweep\"" : "");
  return 0;
}

}  // namespace

CLI::App* AddExportCommand(CLI::App& app, std::function<int()>* run) {
  auto args = std::make_shared<ExportArgs>();
  CLI::App* cmd = app.add_subcommand("export", "Write a rig as glTF 2.0 (skin + FFD correctives as morph targets)");
  cmd->add_option("rig", args->rig, "Rig file")->required()->check(CLI::ExistingFile);
  cmd->add_option("-o,--output", args->output, "glTF to write (.gltf: embedded buffer; .glb: binary)")->required();
  cmd->add_option("--examples", args->examples,
                  "Example set: triangles from its rest mesh, and an animation with one key per pose")
      ->check(CLI::ExistingFile);
  cmd->add_flag("--animation", args->animation, "Add a \"sweep\" animation of every driver over its range");
  cmd->add_option("--sweep-degrees", args->sweep_degrees,
                  "Sweep range +-D degrees for drivers without examples")
      ->check(CLI::Range(0.001, 180.0))
      ->capture_default_str();
  *run = [args] { return RunExport(*args); };
  return cmd;
}

}  // namespace skinffd::cli
