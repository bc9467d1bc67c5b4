// SPDX-License-Identifier: MIT
// `skinffd examples --from-gltf FILE --frames N [--holdout M] [--animation I] -o DIR`:
// an example set sampled from a skinned, animated glTF (formats/example_set_writer.h).
#pragma once

#include <functional>

#include <CLI/CLI.hpp>

namespace skinffd::cli {

// Registers the subcommand on `app`; after parsing, if it was given, `*run`
// does the work and returns the exit code (errors on stderr, non-zero).
CLI::App* AddExamplesCommand(CLI::App& app, std::function<int()>* run);

}  // namespace skinffd::cli
