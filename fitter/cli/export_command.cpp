// SPDX-License-Identifier: MIT
#include "fitter/cli/export_command.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <numbers>
#include <string>

#include "fitter/cli/cli_common.h"
#include "fitter/cli/error_map.h"
#include "fitter/rig_error.h"
#include "runtime/deformer.h"
#include "fitter/ffd_selection.h"
#include "formats/example_manifest.h"
#include "formats/gltf_export.h"
#include "formats/rig_file.h"

namespace skinffd::cli {

namespace {

struct ExportArgs {
  std::string rig, output, examples;
  bool animation = false, error_map = false;
  double sweep_degrees = 45;
};


int RunExport(const ExportArgs& args) {
  formats::RigFile file;
  if (Status s = formats::RigFile::Load(args.rig, &file); !s) return Fail(s);
  const runtime::Rig& rig = file.rig();
  std::vector<std::string> inputs = {args.rig};
  std::string error_map_line;
  formats::GltfExportOptions options;
  options.joint_names = file.extras().joint_names;
  options.triangles = file.extras().triangles;  // the rig's own (TRIS), if it has them
  options.sweep = args.animation;
  options.sweep_default = args.sweep_degrees * std::numbers::pi / 180;
  if (args.error_map && args.examples.empty())
    return Fail(Status::Error("--error-map needs --examples: the error is measured against the set's meshes"));
  if (!args.examples.empty()) {
    formats::ExampleSet set;
    if (Status s = formats::ReadExampleSet(args.examples, &set); !s) return Fail(s);
    if (Status s = CheckRigMatchesSet(file, set); !s) return Fail(std::move(s).WithContext(args.examples));
    const std::vector<std::string> set_inputs = InputsOf(set);  // the manifest, rest (and buffers), every mesh
    inputs.insert(inputs.end(), set_inputs.begin(), set_inputs.end());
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
    if (args.error_map) {
      // Per vertex, the RMS over every pose of the set (examples and
      // holdout) of the distance between the rig's evaluation and the mesh.
      std::unique_ptr<runtime::Deformer> deformer;
      if (Status s = runtime::Deformer::Create(rig, &deformer); !s) return Fail(std::move(s).WithContext(args.rig));
      std::vector<std::vector<double>> distances;
      for (const auto* list : {&set.examples, &set.holdout}) {
        fitter::RigErrorReport report;
        std::vector<std::vector<float>> positions;
        if (Status s = fitter::MeasureRigError(*deformer, *list, &report, &positions); !s) return Fail(s);
        for (size_t i = 0; i < list->size(); ++i)
          distances.push_back(VertexDistances(positions[i], (*list)[i].positions));
      }
      const std::vector<double> rms = VertexRmsOverPoses(distances);
      const double high = *std::max_element(rms.begin(), rms.end());
      if (!std::isfinite(high))
        return Fail(Status::Error(args.rig + ": evaluates to non-finite positions at the poses of " + args.examples));
      options.error_values.assign(rms.begin(), rms.end());
      options.error_map_high = high > 0 ? high : 1;
      options.error_colors = ErrorColors(rms, options.error_map_high, /*linear=*/true);
      options.error_map_quantity = "per-vertex RMS over the example set's " +
                                   std::to_string(distances.size()) + " poses of |rig - example mesh|, model units";
      char line[160];
      std::snprintf(line, sizeof line, "error map: COLOR_0 (viridis) and _ERROR, 0 to %.6g (the largest per-vertex RMS error)\n",
                    options.error_map_high);
      error_map_line = line;
    }
  }
  if (Status s = CheckOutputIsNotAnInput(args.output, inputs); !s) return Fail(s);
  if (Status s = CheckOutputFolder(args.output); !s) return Fail(s);
  if (Status s = CheckOverwrite(args.output, "gltf", ForceOverwrite()); !s) return Fail(s);
  if (Status s = formats::WriteRigAsGltf(args.output, rig, options); !s) return Fail(s);
  // One target per table key, two per linear driver (formats/gltf_export.h).
  size_t targets = 0;
  bool linear = false;
  for (const runtime::Driver& d : rig.drivers) {
    const bool table = d.model == runtime::DriverModel::kTable;
    targets += table ? d.key_count : 2;
    linear = linear || !table;
  }
  std::printf("wrote %s: %u vertices (%s), %u joints, %zu morph targets%s%s\n", args.output.c_str(),
              rig.vertex_count, options.triangles.empty() ? "points, no triangles" : "triangles",
              rig.skeleton.joint_count, targets,
              options.poses.empty() ? "" : ", animation \"examples\"",
              args.animation && !rig.drivers.empty() ? ", animation \"sweep\"" : "");
  std::fputs(error_map_line.c_str(), stdout);
  if (linear)
    std::printf("linear drivers: two targets each, weight 1 at %s; every morph weight stays in [0, 1] %s\n",
                options.driver_ranges.empty() ? "+-180 degrees" : "the examples' largest angle",
                options.driver_ranges.empty() ? "(engines that clamp weights play it exactly)"
                                              : "over the examples' range, and exceeds 1 beyond it (Blender and "
                                                "three.js clamp it to 1 there)");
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
  cmd->add_flag("--error-map", args->error_map,
                "Colour the mesh by the fit's per-vertex error over the --examples poses (COLOR_0, viridis; values "
                "in _ERROR)");
  cmd->add_flag("--animation", args->animation, "Add a \"sweep\" animation of every driver over its range");
  cmd->add_option("--sweep-degrees", args->sweep_degrees,
                  "Sweep range +-D degrees for drivers without examples")
      ->check(CLI::Range(0.001, 180.0))
      ->capture_default_str();
  *run = [args] { return RunExport(*args); };
  return cmd;
}

}  // namespace skinffd::cli
