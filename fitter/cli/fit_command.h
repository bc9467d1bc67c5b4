// SPDX-License-Identifier: MIT
// `skinffd fit EXAMPLES.json -o RIG [options]`: fits weights and correctives
// to an example set and writes the rig file (fitter/fit_pipeline.h), with
// the report on stdout and optionally as JSON (--report).
#pragma once

#include <functional>
#include <string>

#include <CLI/CLI.hpp>

namespace skinffd::cli {

// Registers the subcommand on `app`; after parsing, if it was given, `*run`
// does the work and returns the exit code (errors on stderr, non-zero;
// LastFailure() holds the message). If `report` is not null, a successful
// run also stores the report's JSON there (with timings).
CLI::App* AddFitCommand(CLI::App& app, std::function<int()>* run, std::string* report = nullptr);

}  // namespace skinffd::cli
