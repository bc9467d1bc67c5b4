// SPDX-License-Identifier: MIT
// Vertex order for the kernel: a rig's vertices arranged so that each
// 16-vertex block's vertices share the drivers that move them. The kernel
// reads one delta entry per (block, driver) pair with a non-zero delta in
// the block (runtime/kernel.h), so a block whose vertices lie under
// different drivers' lattices reads every one of them for all its 16 lanes.
// In a mesh's own order a block holds 1.7x (the Character grid) to 2.1x
// (Cesium Man) the entries its vertices need on average; ordered, 1.04-1.11x.
//
// A load-time step, as meshoptimizer's vertex fetch remap: the engine
// evaluates the reordered rig and remaps its own index buffer and vertex
// attributes (UVs, colours) once (RemapIndices; remap[order[i]] = i). Every
// vertex's result is the same bits as in the source order.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "rig.h"
#include "rig_arrays.h"
#include "status.h"

namespace skinffd::runtime {

// order[i] = the source vertex to place at position i (order.size() ==
// V): vertices sorted by the set of drivers whose corrective moves them
// (ComputeCorrectiveDeltas non-zero in position, normal or tangent), sets
// compared as ascending driver lists, so vertices with one set are
// contiguous and similar sets neighbours; the source order kept within a
// set. A rig without drivers keeps its order. The rig must be valid
// (ValidateRig, checked). Refused, before it is held, when the (vertex,
// driver) pairs would take more than `max_bytes` (8 bytes a pair). Cost
// O(basis functions * V * control points per vertex), what
// Deformer::Create's deltas cost, plus O(V log V).
Status OrderVerticesByDrivers(const Rig& rig, std::span<uint32_t> order, size_t max_bytes = kDefaultLoadMemoryBytes);

// `rig` (valid, checked) with its per-vertex arrays (rest positions,
// normals, tangents, joints, weights) in `order` (a permutation of the V
// vertices, as above) copied into `out`; the skeleton, lattices, drivers and
// coefficients copied as they are. `out` is unchanged on error. Cost O(V K +
// rig size).
Status ReorderVertices(const Rig& rig, std::span<const uint32_t> order, RigArrays* out);

// Both: `rig` with its vertices ordered by driver set into `out`, and the
// order (V entries) into `order`.
Status ReorderVerticesByDrivers(const Rig& rig, std::vector<uint32_t>* order, RigArrays* out,
                                size_t max_bytes = kDefaultLoadMemoryBytes);

// An index buffer (triangles) of source vertex indices, each renamed to its
// vertex's position in `order` (a permutation), in place. An index that is
// not a vertex is an error, and then `indices` is unchanged. Cost O(V +
// indices).
Status RemapIndices(std::span<const uint32_t> order, std::span<uint32_t> indices);

}  // namespace skinffd::runtime
