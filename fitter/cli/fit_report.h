// SPDX-License-Identifier: MIT
// FitReport: what `skinffd fit` shows of a fit: the JSON report (written
// into the rig file and by --report) and the tables it prints. Kept out of
// the fitter library, which returns data and never formats it.
#pragma once

#include <string>

#include "fitter/fit_pipeline.h"
#include "fitter/rig_error.h"
#include "formats/example_set.h"

namespace skinffd::cli {

// Whether the report carries wall-clock seconds. The report embedded in the
// rig file does not: the file `skinffd fit` writes is then the same bytes
// run to run and whatever the thread count; the --report file does.
enum class ReportTimings { kInclude, kOmit };

// The report as JSON text (options, drivers, lattice, selection curve,
// stages, and each pose's error: `examples` and `holdout`, the chosen rig's
// errors at the set's poses, fitter::MeasureRigError on result.rig).
std::string FitReportJson(const formats::ExampleSet& set, const fitter::FitOptions& options,
                          const fitter::FitResult& result, const fitter::RigErrorReport& examples,
                          const fitter::RigErrorReport& holdout, ReportTimings timings);

// The stage table as aligned text, RMSE absolute and relative to the diagonal.
std::string FormatStageTable(const fitter::FitResult& result);

// The FFD selection curve as aligned text (empty when nothing was selected),
// or the regions' choices when the correctives are regional.
std::string FormatSelection(const formats::ExampleSet& set, const fitter::FitResult& result);

}  // namespace skinffd::cli
