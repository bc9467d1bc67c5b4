// SPDX-License-Identifier: MIT
// Wavefront OBJ, as far as skinffd needs it: vertex positions in, positions
// and triangles out. Example meshes only need their `v` lines; everything
// else (vt, vn, f, groups, materials, comments) is skipped on reading.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "runtime/status.h"

namespace skinffd::formats {

// Reads the `v x y z` lines of an OBJ file into `positions` (3 per vertex, in
// file order). Numbers after the third (a `w`, or vertex colours) are ignored.
// Fails with "<path>:<line>: ..." on a malformed or non-finite `v` line.
Status ReadObjPositions(const std::string& path, std::vector<double>* positions);

namespace internal {
// ReadObjPositions on text already read, with the vertex limit as a
// parameter (tests use a small one; ReadObjPositions passes kMaxVertices).
Status ParseObjPositions(std::string_view text, const std::string& path, size_t max_vertices,
                         std::vector<double>* positions);
}  // namespace internal

// OBJ text: the comment (each of its lines prefixed by "# "), one `v` line per
// vertex with 9 significant digits (float round-trips) and, if `triangles` is
// non-empty, one 1-based `f` line per triangle. Expects positions.size() and
// triangles.size() to be multiples of 3 and indices < vertex count. With
// `colors` (3 per vertex, in [0, 1]) each `v` line carries r g b after x y z,
// the vertex-colour extension MeshLab, Blender and most OBJ readers read.
// With `normals` (3 per vertex) one `vn` line follows per vertex (9
// significant digits) and faces name vertex and normal alike (`f a//a ...`).
std::string FormatObj(std::span<const double> positions, std::span<const uint32_t> triangles,
                      const std::string& comment, std::span<const float> colors = {},
                      std::span<const float> normals = {});

// Checks the expectations of FormatObj, then writes its text atomically.
Status WriteObj(const std::string& path, std::span<const double> positions,
                std::span<const uint32_t> triangles, const std::string& comment,
                std::span<const float> colors = {}, std::span<const float> normals = {});

}  // namespace skinffd::formats
