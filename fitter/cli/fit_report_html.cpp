// SPDX-License-Identifier: MIT
#include "fitter/cli/fit_report_html.h"

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <limits>
#include <numbers>

#include "runtime/rig.h"

namespace skinffd::cli {
namespace {

using fitter::FfdCandidate;

std::string Escape(const std::string& text) {
  std::string out;
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

// printf into a std::string (the page is built from many small pieces), of
// any length: a long pose name or key list must not cut an element short.
[[gnu::format(printf, 2, 3)]] void Append(std::string* out, const char* format, ...) {
  va_list args, again;
  va_start(args, format);
  va_copy(again, args);
  const int n = std::vsnprintf(nullptr, 0, format, args);
  va_end(args);
  if (n > 0) {
    const size_t at = out->size();
    out->resize(at + size_t(n) + 1);
    std::vsnprintf(out->data() + at, size_t(n) + 1, format, again);
    out->resize(at + size_t(n));
  }
  va_end(again);
}

// At most `limit` bytes of a UTF-8 name, cut before a whole character and
// marked with an ellipsis; the full name goes in the element's title.
std::string Shortened(const std::string& name, size_t limit) {
  if (name.size() <= limit) return name;
  size_t cut = limit;
  while (cut > 0 && (static_cast<unsigned char>(name[cut]) & 0xC0) == 0x80) --cut;
  return name.substr(0, cut) + "\u2026";
}

std::string Number(double v) {
  if (!std::isfinite(v)) return "-";
  char text[32];
  std::snprintf(text, sizeof text, "%.4g", v);
  return text;
}

constexpr const char* kStyle = R"(
body { font: 14px/1.45 system-ui, sans-serif; margin: 24px auto; padding: 0 12px; max-width: 980px; color: #222; }
svg { max-width: 100%; height: auto; } .wide { overflow-x: auto; }
.summary { background: #f4f7fb; border: 1px solid #c9d6e8; padding: 8px 14px; } .summary li { margin: 3px 0; }
h1 { font-size: 22px; margin-bottom: 4px; } h2 { font-size: 17px; margin-top: 28px; }
table { border-collapse: collapse; } th, td { padding: 3px 10px; text-align: right; }
th { border-bottom: 1px solid #999; } td:first-child, th:first-child { text-align: left; }
tr.chosen td { font-weight: 600; background: #fff3d6; }
.note { color: #555; } svg text { font: 12px system-ui, sans-serif; fill: #222; }
)";

// The selection curve: one point per solved configuration, x the runtime
// cost (coefficients stored, log scale), y the held-out RMSE.
void AppendSelectionSvg(const fitter::FfdSelection& sel, double diagonal, std::string* out) {
  std::vector<const FfdCandidate*> points;
  for (const FfdCandidate& c : sel.curve)
    if (c.skipped.empty() && std::isfinite(c.validation_rmse) && c.coefficients > 0) points.push_back(&c);
  if (points.empty()) {
    *out += "<p class=\"note\">No configuration search ran (the lattice and model were given).</p>\n";
    return;
  }
  double x_lo = 1e300, x_hi = 0, y_lo = 1e300, y_hi = 0;
  for (const FfdCandidate* c : points) {
    x_lo = std::min(x_lo, double(c->coefficients)), x_hi = std::max(x_hi, double(c->coefficients));
    y_lo = std::min(y_lo, c->validation_rmse), y_hi = std::max(y_hi, c->validation_rmse);
    if (std::isfinite(c->holdout_rmse)) y_lo = std::min(y_lo, c->holdout_rmse), y_hi = std::max(y_hi, c->holdout_rmse);
  }
  const double lx_lo = std::floor(std::log10(x_lo)), lx_hi = std::max(lx_lo + 1, std::ceil(std::log10(x_hi)));
  const double pad = (y_hi - y_lo) * 0.08 + 1e-12;
  y_lo = std::max(0.0, y_lo - pad), y_hi += pad;
  const double W = 900, H = 380, left = 80, right = 20, top = 20, bottom = 50;
  auto sx = [&](double v) { return left + (std::log10(v) - lx_lo) / (lx_hi - lx_lo) * (W - left - right); };
  auto sy = [&](double v) { return H - bottom - (v - y_lo) / (y_hi - y_lo) * (H - top - bottom); };
  Append(out, "<svg id=\"selection-curve\" xmlns=\"http://www.w3.org/2000/svg\" width=\"%g\" height=\"%g\" "
              "viewBox=\"0 0 %g %g\" role=\"img\" aria-label=\"held-out RMSE against coefficients\">\n", W, H, W, H);
  Append(out, "<rect x=\"%g\" y=\"%g\" width=\"%g\" height=\"%g\" fill=\"#fafafa\" stroke=\"#bbb\"/>\n", left, top,
         W - left - right, H - top - bottom);
  for (double e = lx_lo; e <= lx_hi + 1e-9; ++e) {  // decades
    const double x = sx(std::pow(10.0, e));
    Append(out, "<line x1=\"%.1f\" y1=\"%g\" x2=\"%.1f\" y2=\"%g\" stroke=\"#ddd\"/>", x, top, x, H - bottom);
    Append(out, "<text x=\"%.1f\" y=\"%g\" text-anchor=\"middle\">1e%d</text>\n", x, H - bottom + 16, int(e));
  }
  // Ticks at round values: a step of 1, 2 or 5 times a power of ten, about
  // four to the axis.
  // Ticks by index (a step below the values' ulp could not advance v);
  // where rounding leaves no usable step, five evenly spaced ones.
  const double raw = (y_hi - y_lo) / 4, decade = std::pow(10.0, std::floor(std::log10(raw)));
  const double step = decade * (raw / decade < 1.5 ? 1 : raw / decade < 3.5 ? 2 : raw / decade < 7.5 ? 5 : 10);
  double first = std::ceil(y_lo / step), last = std::floor(y_hi / step + 1e-9);
  const bool round_ticks = std::isfinite(step) && step > 0 && last >= first && last - first <= 10 &&
                           (first + 1) * step != first * step;
  const int ticks = round_ticks ? int(last - first) : 4;
  for (int i = 0; i <= ticks; ++i) {
    const double v = round_ticks ? (first + i) * step : y_lo + (y_hi - y_lo) * i / 4;
    const double y = sy(v);
    Append(out, "<line x1=\"%g\" y1=\"%.1f\" x2=\"%g\" y2=\"%.1f\" stroke=\"#ddd\"/>", left, y, W - right, y);
    Append(out, "<text x=\"%g\" y=\"%.1f\" text-anchor=\"end\">%s</text>\n", left - 6, y + 4,
           Number(std::abs(v) < 1e-9 * step ? 0.0 : v).c_str());
  }
  Append(out, "<text x=\"%g\" y=\"%g\" text-anchor=\"middle\">coefficients stored (runtime memory and cost, log "
              "scale)</text>\n", (left + W - right) / 2, H - 12);
  Append(out, "<text transform=\"translate(16 %g) rotate(-90)\" text-anchor=\"middle\">held-out RMSE</text>\n",
         (top + H - bottom) / 2);
  for (const FfdCandidate* c : points) {
    const bool table = c->model == runtime::DriverModel::kTable;
    const char* color = c->basis == runtime::LatticeBasis::kCubicBSpline ? "#3567a8" : "#d9822b";
    const double x = sx(double(c->coefficients)), y = sy(c->validation_rmse);
    std::string title = std::string(runtime::DriverModelName(c->model)) + " " + runtime::LatticeBasisName(c->basis) +
                        " " + fitter::DivisionsText(c->divisions) + ", smoothness " + Number(c->smoothness) +
                        ": held-out RMSE " + Number(c->validation_rmse) + " (" + Number(c->validation_rmse / diagonal) +
                        " of the diagonal), " + std::to_string(c->coefficients) + " coefficients, " +
                        std::to_string(c->active_per_frame) + " basis functions per frame";
    if (table)
      Append(out, "<rect x=\"%.1f\" y=\"%.1f\" width=\"9\" height=\"9\" fill=\"%s\"><title>%s</title></rect>\n",
             x - 4.5, y - 4.5, color, Escape(title).c_str());
    else
      Append(out, "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"5\" fill=\"%s\"><title>%s</title></circle>\n", x, y, color,
             Escape(title).c_str());
    if (std::isfinite(c->holdout_rmse))
      Append(out, "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"4\" fill=\"none\" stroke=\"%s\" stroke-dasharray=\"2 2\"/>\n",
             x, sy(c->holdout_rmse), color);
  }
  const FfdCandidate& chosen = sel.chosen;
  if (chosen.coefficients > 0 && std::isfinite(chosen.validation_rmse)) {
    const double x = sx(double(chosen.coefficients)), y = sy(chosen.validation_rmse);
    Append(out, "<circle id=\"chosen\" cx=\"%.1f\" cy=\"%.1f\" r=\"11\" fill=\"none\" stroke=\"#c0392b\" "
                "stroke-width=\"2.5\"/>\n", x, y);
    // Right of the ring, or left of it near the right edge (the text would
    // run out of the plot).
    const bool left_of = x > 0.65 * W;
    Append(out, "<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"%s\" fill=\"#c0392b\" "
                "style=\"fill:#c0392b;font-weight:600\">chosen: %s %s %s</text>\n",
           left_of ? x - 14 : x + 14, y - 12, left_of ? "end" : "start", runtime::DriverModelName(chosen.model),
           runtime::LatticeBasisName(chosen.basis), fitter::DivisionsText(chosen.divisions).c_str());
  }
  // Legend (the holdout entry only where holdout poses were scored).
  bool any_holdout = false;
  for (const FfdCandidate* c : points) any_holdout = any_holdout || std::isfinite(c->holdout_rmse);
  const double lx = W - right - 250, ly = top + 14;
  Append(out, "<rect x=\"%g\" y=\"%g\" width=\"240\" height=\"%g\" fill=\"#fff\" stroke=\"#ccc\"/>\n", lx - 8,
         ly - 12, any_holdout ? 78.0 : 56.0);
  Append(out, "<circle cx=\"%g\" cy=\"%g\" r=\"5\" fill=\"#555\"/><text x=\"%g\" y=\"%g\">linear model</text>\n", lx,
         ly, lx + 12, ly + 4);
  Append(out, "<rect x=\"%g\" y=\"%g\" width=\"9\" height=\"9\" fill=\"#555\"/><text x=\"%g\" y=\"%g\">table "
              "model</text>\n", lx + 110, ly - 4.5, lx + 124, ly + 4);
  Append(out, "<circle cx=\"%g\" cy=\"%g\" r=\"5\" fill=\"#3567a8\"/><text x=\"%g\" y=\"%g\">B-spline</text>\n", lx,
         ly + 20, lx + 12, ly + 24);
  Append(out, "<circle cx=\"%g\" cy=\"%g\" r=\"5\" fill=\"#d9822b\"/><text x=\"%g\" y=\"%g\">Bernstein</text>\n",
         lx + 110, ly + 20, lx + 124, ly + 24);
  if (any_holdout)
    Append(out, "<circle cx=\"%g\" cy=\"%g\" r=\"4\" fill=\"none\" stroke=\"#555\" stroke-dasharray=\"2 2\"/>"
                "<text x=\"%g\" y=\"%g\">holdout poses, scoring only</text>\n", lx, ly + 42, lx + 12, ly + 46);
  *out += "</svg>\n";
}

// One horizontal bar per pose: examples, then holdout.
void AppendPoseBarsSvg(const fitter::RigErrorReport& examples, const fitter::RigErrorReport& holdout, double diagonal,
                       std::string* out) {
  struct Bar {
    const fitter::ExampleError* error;
    bool holdout;
  };
  std::vector<Bar> bars;
  for (const auto& e : examples.examples) bars.push_back({&e, false});
  for (const auto& e : holdout.examples) bars.push_back({&e, true});
  double high = 0;
  for (const Bar& b : bars) high = std::max(high, std::isfinite(b.error->rmse) ? b.error->rmse : 0.0);
  if (!(high > 0)) high = 1;
  // Labels of up to 40 bytes, about 7 px a character: the bars start after
  // the longest.
  constexpr size_t kLabelBytes = 40;
  size_t longest = 8;
  for (const Bar& b : bars) longest = std::max(longest, std::min(b.error->name.size(), kLabelBytes + 1));
  const double row = 20, left = 16 + 7.0 * double(longest), right = 240, W = 900, top = 26,
               H = top + row * double(bars.size()) + 10;
  Append(out, "<svg id=\"pose-errors\" xmlns=\"http://www.w3.org/2000/svg\" width=\"%g\" height=\"%g\" "
              "viewBox=\"0 0 %g %g\" role=\"img\" aria-label=\"RMSE per pose\">\n", W, H, W, H);
  Append(out, "<rect x=\"%g\" y=\"4\" width=\"12\" height=\"12\" fill=\"#3567a8\"/><text x=\"%g\" y=\"15\">example "
              "(fitted)</text>", left, left + 16);
  if (!holdout.examples.empty())
    Append(out, "<rect x=\"%g\" y=\"4\" width=\"12\" height=\"12\" fill=\"#2e9e6b\"/><text x=\"%g\" "
                "y=\"15\">holdout (never fitted)</text>", left + 140, left + 156);
  *out += "\n";
  for (size_t i = 0; i < bars.size(); ++i) {
    const double y = top + row * double(i), rmse = bars[i].error->rmse;
    const double w = std::isfinite(rmse) ? rmse / high * (W - left - right) : 0;
    Append(out, "<text x=\"%g\" y=\"%.1f\" text-anchor=\"end\"><title>%s</title>%s</text>", left - 8, y + 13,
           Escape(bars[i].error->name).c_str(), Escape(Shortened(bars[i].error->name, kLabelBytes)).c_str());
    Append(out, "<rect x=\"%g\" y=\"%.1f\" width=\"%.1f\" height=\"%g\" fill=\"%s\"><title>%s</title></rect>", left,
           y + 2, std::max(w, 0.5), row - 5, bars[i].holdout ? "#2e9e6b" : "#3567a8",
           Escape(bars[i].error->name + ": RMSE " + Number(rmse) + ", farthest vertex " +
                  std::to_string(bars[i].error->worst_vertex) + " at " + Number(bars[i].error->max_distance))
               .c_str());
    Append(out, "<text x=\"%.1f\" y=\"%.1f\">%s (%s of diag.)</text>\n", left + w + 6, y + 13, Number(rmse).c_str(),
           Number(rmse / diagonal).c_str());
  }
  *out += "</svg>\n";
}

// The first thing an artist reads: which pose is worst and where, whether
// there was anything held out to judge the fit by, and where to look next.
void AppendSummary(const formats::ExampleSet& set, const fitter::FitResult& result,
                   const fitter::RigErrorReport& examples, const fitter::RigErrorReport& holdout, double diagonal,
                   std::string* out) {
  *out += "<div class=\"summary\" id=\"summary\"><ul>\n";
  const fitter::ExampleError* worst = nullptr;
  bool worst_is_holdout = false;
  std::vector<double> all;
  for (const auto& [list, is_holdout] : {std::pair{&examples, false}, std::pair{&holdout, true}})
    for (const fitter::ExampleError& e : list->examples) {
      all.push_back(e.rmse);
      if (worst == nullptr || e.rmse > worst->rmse) worst = &e, worst_is_holdout = is_holdout;
    }
  if (worst != nullptr) {
    std::nth_element(all.begin(), all.begin() + all.size() / 2, all.end());
    const double median = all[all.size() / 2];
    Append(out, "<li>Worst pose: <b>%s</b> (%s), RMSE %s (%s of the diagonal)", Escape(worst->name).c_str(),
           worst_is_holdout ? "holdout, never fitted" : "a fitted example", Number(worst->rmse).c_str(),
           Number(worst->rmse / diagonal).c_str());
    if (median > 0 && worst->rmse > 2 * median)
      Append(out, ", %s times the median pose's", Number(worst->rmse / median).c_str());
    Append(out, "; its farthest vertex, %u, is %s from its target.</li>\n", worst->worst_vertex,
           Number(worst->max_distance).c_str());
  }
  const fitter::StageReport* chosen = nullptr;
  for (const fitter::StageReport& s : result.stages)
    if (s.name == result.chosen_stage) chosen = &s;
  if (set.holdout.empty()) {
    if (chosen != nullptr && std::isfinite(chosen->interpolated_rmse))
      Append(out, "<li>No holdout poses: between the examples the error is known only at the interpolated poses, "
                  "%s against %s at the examples themselves. Holdout poses (the manifest's <code>holdout</code>) "
                  "measure it.</li>\n", Number(chosen->interpolated_rmse).c_str(),
             Number(chosen->example_rmse).c_str());
    else
      *out += "<li>No holdout poses: the errors below are at the fitted examples only, which a fit always "
              "matches best. Holdout poses (the manifest's <code>holdout</code>) measure the error between them.</li>\n";
  }
  *out += "<li>Where on the mesh: <code>skinffd export RIG --examples EXAMPLES.json --error-map -o map.glb</code> "
          "colours each vertex by its error over these poses.</li>\n</ul></div>\n";
}

}  // namespace

std::string FitReportHtml(const formats::ExampleSet& set, const fitter::FitResult& result,
                          const fitter::RigErrorReport& examples, const fitter::RigErrorReport& holdout) {
  const double diagonal = result.bbox_diagonal > 0 ? result.bbox_diagonal : 1;
  std::string out;
  out += "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
         "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n<title>skinffd fit: ";
  out += Escape(set.manifest_path);
  out += "</title>\n<style>";
  out += kStyle;
  out += "</style>\n</head>\n<body>\n<h1>skinffd fit report</h1>\n<p class=\"note\">";
  Append(&out, "%s: %u vertices, %u joints, %zu examples, %zu holdout poses; bounding-box diagonal %s. The rig is "
               "the <b>%s</b> stage.", Escape(set.manifest_path).c_str(), set.rest.vertex_count(),
         set.rest.joint_count(), set.examples.size(), set.holdout.size(), Number(result.bbox_diagonal).c_str(),
         Escape(result.chosen_stage).c_str());
  out += "</p>\n";
  AppendSummary(set, result, examples, holdout, diagonal, &out);

  // Without holdout poses the only error between the examples is the one at
  // the interpolated poses (where refinement was chosen): shown when known.
  bool interpolated = false;
  for (const fitter::StageReport& s : result.stages) interpolated = interpolated || std::isfinite(s.interpolated_rmse);
  out += "<h2>Stages</h2>\n<div class=\"wide\"><table id=\"stages\">\n<tr><th>stage</th><th>example RMSE</th>"
         "<th>of diagonal</th><th>holdout RMSE</th><th>of diagonal</th>";
  if (interpolated) out += "<th>interpolated poses RMSE</th>";
  out += "<th>seconds</th></tr>\n";
  for (const fitter::StageReport& s : result.stages) {
    Append(&out, "<tr%s><td>%s</td><td>%s</td><td>%s</td><td>%s</td><td>%s</td>",
           s.name == result.chosen_stage ? " class=\"chosen\"" : "", Escape(s.name).c_str(),
           Number(s.example_rmse).c_str(), Number(s.example_rmse / diagonal).c_str(), Number(s.holdout_rmse).c_str(),
           Number(s.holdout_rmse / diagonal).c_str());
    if (interpolated) Append(&out, "<td>%s</td>", Number(s.interpolated_rmse).c_str());
    Append(&out, "<td>%.3f</td></tr>\n", s.seconds);
  }
  out += "</table></div>\n<p class=\"note\">RMSE: root mean squared vertex distance over the poses, in model "
         "units; \"of diagonal\" divides it by the rest mesh's bounding-box diagonal.</p>\n";

  out += "<h2>FFD selection</h2>\n";
  if (!result.regions.regions.empty()) {
    out += "<p class=\"note\">Regional correctives: each joint region chose its own configuration.</p>\n"
           "<div class=\"wide\"><table id=\"regions\">\n<tr><th>region</th><th>vertices</th><th>model</th><th>basis</th><th>lattice</th>"
           "<th>held-out RMSE</th><th>coefficients</th></tr>\n";
    for (const fitter::FfdRegion& r : result.regions.regions) {
      const FfdCandidate& c = r.selection.chosen;
      Append(&out, "<tr><td>%s</td><td>%u</td><td>%s</td><td>%s</td><td>%s</td><td>%s</td><td>%zu</td></tr>\n",
             Escape(set.rest.joints[r.joint].name).c_str(), r.vertex_count, runtime::DriverModelName(c.model),
             runtime::LatticeBasisName(c.basis), fitter::DivisionsText(c.divisions).c_str(),
             Number(c.validation_rmse).c_str(), r.coefficients.size());
    }
    out += "</table></div>\n";
  } else {
    Append(&out, "<p class=\"note\">Held-out error by %s. Rule: %s. %s</p>\n",
           Escape(result.selection.validation).c_str(), Escape(result.selection.rule).c_str(),
           Escape(result.selection.stopped).c_str());
    AppendSelectionSvg(result.selection, diagonal, &out);
  }

  out += "<h2>Error per pose (the rig as written)</h2>\n";
  AppendPoseBarsSvg(examples, holdout, diagonal, &out);

  out += "<h2>Drivers</h2>\n";
  const fitter::BakedRig& rig = result.rig;
  if (rig.drivers.empty()) {
    out += "<p class=\"note\">No FFD drivers: the rig is linear blend skinning alone.</p>\n";
  } else {
    out += "<div class=\"wide\"><table id=\"drivers\">\n<tr><th>driver</th><th>model</th><th>keys (degrees)</th>"
           "<th>coefficients (non-zero)</th><th>min</th><th>max</th><th>range</th></tr>\n";
    double largest = 0;
    for (double c : rig.coefficients) largest = std::max(largest, std::abs(c));
    if (!(largest > 0)) largest = 1;
    for (const runtime::Driver& d : rig.drivers) {
      const uint32_t count =
          3 * runtime::ControlPointCount(rig.lattices[d.lattice]) * runtime::DriverBasisCount(d);
      double lo = 0, hi = 0;
      uint32_t non_zero = 0;  // a table's rest key is zero by construction
      for (uint32_t i = 0; i < count; ++i) {
        const double c = rig.coefficients[d.coefficient_offset + i];
        lo = std::min(lo, c), hi = std::max(hi, c);
        non_zero += c != 0;
      }
      std::string keys = "-";
      if (d.model == runtime::DriverModel::kTable) {
        keys.clear();
        for (uint32_t k = 0; k < d.key_count; ++k) {
          if (k) keys += ", ";
          keys += Number(double(rig.driver_keys[d.key_offset + k]) * 180 / std::numbers::pi);
        }
      }
      // The coefficients' [min, max] on a scale of +-(largest |c| of the rig).
      const double x0 = 60 + lo / largest * 60, x1 = 60 + hi / largest * 60;
      Append(&out,
             "<tr><td>%s:%s</td><td>%s</td><td>%s</td><td>%u (%u)</td><td>%s</td><td>%s</td><td><svg width=\"120\" "
             "height=\"12\" xmlns=\"http://www.w3.org/2000/svg\"><rect x=\"0\" y=\"5\" width=\"120\" height=\"2\" "
             "fill=\"#ddd\"/><rect x=\"%.1f\" y=\"1\" width=\"%.1f\" height=\"10\" fill=\"#3567a8\"/><rect x=\"59.5\" "
             "y=\"0\" width=\"1\" height=\"12\" fill=\"#222\"/></svg></td></tr>\n",
             Escape(set.rest.joints[d.joint].name).c_str(),
             runtime::DriverCoordinateName(d.coordinate, d.axis).c_str(), runtime::DriverModelName(d.model),
             keys.c_str(), count, non_zero, Number(lo).c_str(), Number(hi).c_str(), x0, std::max(x1 - x0, 1.0));
    }
    out += "</table></div>\n<p class=\"note\">Coefficients are control-point displacements (model units";
    out += rig.drivers[0].model == runtime::DriverModel::kTable ? " at each key" : " per radian for a linear driver";
    out += "); the bar spans each driver's [min, max] on a scale of &plusmn; the rig's largest.</p>\n";
  }
  if (!result.dropped_drivers.empty()) {
    out += "<p class=\"note\">Dropped drivers:</p>\n<ul>\n";
    for (const std::string& d : result.dropped_drivers) out += "<li>" + Escape(d) + "</li>\n";
    out += "</ul>\n";
  }
  out += "<p class=\"note\">Written by skinffd fit --report-html. Self-contained: no script, nothing loaded from "
         "the network.</p>\n</body>\n</html>\n";
  return out;
}

}  // namespace skinffd::cli
