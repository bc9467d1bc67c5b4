// SPDX-License-Identifier: MIT
// `skinffd export RIG -o OUT.gltf|.glb [--examples EXAMPLES.json] [--animation]`:
// the rig as standard glTF 2.0 (formats/gltf_export.h).
#pragma once

#include <functional>

#include <CLI/CLI.hpp>

namespace skinffd::cli {

// Registers the subcommand on `app`; after parsing, if it was given, `*run`
// does the work and returns the exit code (errors on stderr, non-zero).
CLI::App* AddExportCommand(CLI::App& app, std::function<int()>* run);

}  // namespace skinffd::cli
