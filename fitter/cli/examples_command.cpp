// SPDX-License-Identifier: MIT
#include "fitter/cli/examples_command.h"

#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include "fitter/cli/cli_common.h"
#include "formats/example_set_writer.h"

namespace skinffd::cli {

namespace {

struct ExamplesArgs {
  formats::ExamplesFromGltfOptions options;
};

int RunExamples(const ExamplesArgs& args) {
  // Replacing an existing set is allowed (the writer swaps the folder whole),
  // and said: rigs fitted from the old set no longer match it.
  std::error_code ec;
  const bool replacing = std::filesystem::exists(std::filesystem::path(args.options.out_dir) / "examples.json", ec);
  formats::ExamplesFromGltfResult result;
  const Status status = formats::WriteExamplesFromGltf(args.options, &result);
  if (!status.ok()) return Fail(status);
  for (const std::string& w : result.warnings) Warn(w);
  std::printf("%s: animation %d over [%.6g, %.6g] s%s; %u vertices, %u joints\n",
              args.options.gltf_path.c_str(), args.options.animation, result.start_time, result.end_time,
              result.looping ? " (loop)" : "", result.vertex_count, result.joint_count);
  std::printf("examples at t =");
  for (double t : result.example_times) std::printf(" %.6g", t);
  std::printf("\n");
  if (!result.holdout_times.empty()) {
    std::printf("holdout at t =");
    for (double t : result.holdout_times) std::printf(" %.6g", t);
    std::printf("\n");
  }
  std::printf("wrote %s (rest: %s)%s\n", result.manifest_path.c_str(), result.rest.c_str(),
              replacing ? "; it replaced the example set that was there" : "");
  return 0;
}

}  // namespace

CLI::App* AddExamplesCommand(CLI::App& app, std::function<int()>* run) {
  auto args = std::make_shared<ExamplesArgs>();
  CLI::App* cmd = app.add_subcommand(
      "examples", "Write an example set sampled from a skinned, animated glTF (its own skinning as targets)");
  cmd->add_option("--from-gltf", args->options.gltf_path, "Skinned, animated .gltf or .glb")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--frames", args->options.frames, "Number of examples N, evenly over the animation")
      ->required()
      ->check(CLI::Range(1u, 100000u));
  cmd->add_option("--holdout", args->options.holdout, "Holdout poses M, placed between the examples")
      ->check(CLI::Range(0u, 100000u))
      ->capture_default_str();
  cmd->add_option("--animation", args->options.animation, "Index of the glTF animation to sample")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("-o,--output", args->options.out_dir, "Folder to write examples.json and meshes into")
      ->required();
  cmd->add_flag("--reference-rest", args->options.reference_rest,
                "Refer to the source glTF by absolute path instead of copying it");
  *run = [args] { return RunExamples(*args); };
  return cmd;
}

}  // namespace skinffd::cli
