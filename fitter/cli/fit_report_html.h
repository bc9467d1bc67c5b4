// SPDX-License-Identifier: MIT
// FitReportHtml: the fit report as one self-contained HTML page (`skinffd fit
// --report-html`): inline CSS and SVG, no script, nothing fetched, so it
// opens the same from a mail attachment as from disk. It shows the stage
// table, the FFD selection curve (held-out RMSE against runtime cost, the
// chosen configuration marked), each pose's error as a bar (examples and
// holdout), and the drivers with their coefficient ranges.
#pragma once

#include <string>

#include "fitter/fit_pipeline.h"
#include "fitter/rig_error.h"
#include "formats/example_set.h"

namespace skinffd::cli {

// `examples` and `holdout` are the chosen rig's errors at the set's poses
// (fitter::MeasureRigError on result.rig); holdout may be empty.
std::string FitReportHtml(const formats::ExampleSet& set, const fitter::FitResult& result,
                          const fitter::RigErrorReport& examples, const fitter::RigErrorReport& holdout);

}  // namespace skinffd::cli
