// SPDX-License-Identifier: MIT
#include "formats/obj_mesh.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <string_view>

#include "formats/atomic_file.h"
#include "formats/file_read.h"
#include "runtime/rig.h"

namespace skinffd::formats {

namespace {

bool IsBlank(char c) { return c == ' ' || c == '\t' || c == '\r'; }

std::string_view SkipBlanks(std::string_view s) {
  size_t i = 0;
  while (i < s.size() && IsBlank(s[i])) ++i;
  return s.substr(i);
}

enum class Parsed { kOk, kMalformed, kOutOfRange };

// Parses one number at the front of `*rest` (after blanks) and advances past it.
// std::from_chars rejects a leading '+', which some writers emit; accept it.
Parsed ParseNumber(std::string_view* rest, double* value) {
  std::string_view s = SkipBlanks(*rest);
  if (!s.empty() && s[0] == '+') s.remove_prefix(1);
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), *value);
  if (end != s.data() + s.size() && !IsBlank(*end)) return Parsed::kMalformed;
  if (ec == std::errc::result_out_of_range) return Parsed::kOutOfRange;  // e.g. 1e999
  if (ec != std::errc()) return Parsed::kMalformed;
  rest->remove_prefix(static_cast<size_t>(end - rest->data()));
  return Parsed::kOk;
}

// Parses the part of a `v` line after the "v"; appends x, y, z to `positions`.
Status ParseVertexLine(std::string_view rest, std::vector<double>* positions) {
  double xyz[3];
  for (double& value : xyz) {
    switch (ParseNumber(&rest, &value)) {
      case Parsed::kOk: break;
      case Parsed::kOutOfRange: return Status::Error("vertex coordinate is out of range");
      case Parsed::kMalformed: return Status::Error("malformed vertex line: expected 3 numbers");
    }
    if (!std::isfinite(value)) return Status::Error("vertex coordinate is not finite");
    // The rig file's limit (runtime::kMaxMagnitude): refused here, naming
    // the line, rather than by the rig at the end of a fit.
    if (!(std::abs(value) <= runtime::kMaxMagnitude)) {
      char text[32];
      std::snprintf(text, sizeof text, "%g", value);
      return Status::Error(std::string("vertex coordinate ") + text + " is beyond +-1e8 (the rig file's limit)");
    }
  }
  positions->insert(positions->end(), xyz, xyz + 3);
  return Status::Ok();
}

}  // namespace

namespace internal {

// ReadObjPositions after reading the file, with the vertex limit as a
// parameter (tests use a small one).
Status ParseObjPositions(std::string_view text, const std::string& path, size_t max_vertices,
                         std::vector<double>* positions) {
  std::vector<double> result;
  size_t line_number = 0;
  for (size_t start = 0; start < text.size();) {
    size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    const std::string_view line = SkipBlanks(text.substr(start, end - start));
    start = end + 1;
    ++line_number;
    if (line.size() < 2 || line[0] != 'v' || !IsBlank(line[1]))
      continue;  // not `v ` (vt, vn, f...)
    if (result.size() / 3 >= max_vertices)
      return Status::Error(path + ":" + std::to_string(line_number) + ": more than " +
                           std::to_string(max_vertices) + " vertices (the vertex limit)");
    SKINFFD_RETURN_IF_ERROR(ParseVertexLine(line.substr(1), &result)
                                .WithContext(path + ":" + std::to_string(line_number)));
  }
  if (result.empty()) return Status::Error(path + ": has no vertices (no `v` lines)");
  *positions = std::move(result);
  return Status::Ok();
}

}  // namespace internal

Status ReadObjPositions(const std::string& path, std::vector<double>* positions) {
  std::vector<char> bytes;
  SKINFFD_RETURN_IF_ERROR(ReadWholeFile(path, &bytes));
  return internal::ParseObjPositions(std::string_view(bytes.data(), bytes.size()), path,
                                     runtime::kMaxVertices, positions);
}

std::string FormatObj(std::span<const double> positions, std::span<const uint32_t> triangles,
                      const std::string& comment, std::span<const float> colors,
                      std::span<const float> normals) {
  std::string out;
  out.reserve(positions.size() * 14 + normals.size() * 14 + triangles.size() * (normals.empty() ? 8 : 16) +
              comment.size() + 16);
  for (size_t start = 0; start < comment.size();) {
    size_t end = comment.find('\n', start);
    if (end == std::string::npos) end = comment.size();
    out += "# ";
    out.append(comment, start, end - start);
    out += '\n';
    start = end + 1;
  }
  char line[128];
  for (size_t i = 0; i + 2 < positions.size(); i += 3) {
    const int n = colors.empty()
                      ? std::snprintf(line, sizeof line, "v %.9g %.9g %.9g\n", positions[i], positions[i + 1],
                                      positions[i + 2])
                      : std::snprintf(line, sizeof line, "v %.9g %.9g %.9g %.4f %.4f %.4f\n", positions[i],
                                      positions[i + 1], positions[i + 2], double(colors[i]), double(colors[i + 1]),
                                      double(colors[i + 2]));
    out.append(line, static_cast<size_t>(n));
  }
  for (size_t i = 0; i + 2 < normals.size(); i += 3) {
    const int n = std::snprintf(line, sizeof line, "vn %.9g %.9g %.9g\n", double(normals[i]), double(normals[i + 1]),
                                double(normals[i + 2]));
    out.append(line, static_cast<size_t>(n));
  }
  for (size_t i = 0; i + 2 < triangles.size(); i += 3) {
    const uint32_t a = triangles[i] + 1, b = triangles[i + 1] + 1, c = triangles[i + 2] + 1;
    const int n = normals.empty() ? std::snprintf(line, sizeof line, "f %u %u %u\n", a, b, c)
                                  : std::snprintf(line, sizeof line, "f %u//%u %u//%u %u//%u\n", a, a, b, b, c, c);
    out.append(line, static_cast<size_t>(n));
  }
  return out;
}

Status WriteObj(const std::string& path, std::span<const double> positions,
                std::span<const uint32_t> triangles, const std::string& comment,
                std::span<const float> colors, std::span<const float> normals) {
  if (positions.size() % 3 != 0)
    return Status::Error(path + ": position count " + std::to_string(positions.size()) +
                         " is not a multiple of 3");
  if (triangles.size() % 3 != 0)
    return Status::Error(path + ": triangle index count " + std::to_string(triangles.size()) +
                         " is not a multiple of 3");
  const size_t vertex_count = positions.size() / 3;
  for (const uint32_t index : triangles) {
    if (index >= vertex_count)
      return Status::Error(path + ": triangle index " + std::to_string(index) + " out of range (" +
                           std::to_string(vertex_count) + " vertices)");
  }
  if (!colors.empty() && colors.size() != positions.size())
    return Status::Error(path + ": " + std::to_string(colors.size() / 3) + " vertex colours for " +
                         std::to_string(positions.size() / 3) + " vertices");
  if (!normals.empty() && normals.size() != positions.size())
    return Status::Error(path + ": " + std::to_string(normals.size() / 3) + " normals for " +
                         std::to_string(positions.size() / 3) + " vertices");
  return WriteFileAtomically(path, FormatObj(positions, triangles, comment, colors, normals));
}

}  // namespace skinffd::formats
