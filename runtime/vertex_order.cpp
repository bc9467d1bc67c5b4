// SPDX-License-Identifier: MIT
#include "runtime/vertex_order.h"

#include <algorithm>
#include <numeric>
#include <string>

#include "runtime/lattice_ffd.h"

namespace skinffd::runtime {
namespace {

Status CheckOrderSize(size_t entries, uint32_t vertices) {
  if (entries == vertices) return Status::Ok();
  return Status::Error("vertex order: " + std::to_string(entries) + " entries for " + std::to_string(vertices) +
                       " vertices");
}

// The inverse of a permutation of V (checked): remap[order[i]] = i.
Status InverseOrder(std::span<const uint32_t> order, std::vector<uint32_t>* remap) {
  const size_t V = order.size();
  remap->assign(V, UINT32_MAX);
  for (size_t i = 0; i < V; ++i) {
    const uint32_t v = order[i];
    if (v >= V || (*remap)[v] != UINT32_MAX)
      return Status::Error("vertex order: not a permutation of the " + std::to_string(V) + " vertices (vertex " +
                           std::to_string(v) + (v >= V ? " out of range)" : " twice)"));
    (*remap)[v] = uint32_t(i);
  }
  return Status::Ok();
}

template <typename T>
void Gather(std::span<const T> source, std::span<const uint32_t> order, size_t per_vertex, std::vector<T>* out) {
  out->resize(source.size());
  if (source.empty()) return;
  for (size_t i = 0; i < order.size(); ++i)
    std::copy_n(source.begin() + size_t(order[i]) * per_vertex, per_vertex, out->begin() + i * per_vertex);
}

template <typename T>
void Copy(std::span<const T> source, std::vector<T>* out) {
  out->assign(source.begin(), source.end());
}

}  // namespace

Status OrderVerticesByDrivers(const Rig& rig, std::span<uint32_t> order, size_t max_bytes) {
  const uint32_t V = rig.vertex_count;
  SKINFFD_RETURN_IF_ERROR(CheckOrderSize(order.size(), V));
  SKINFFD_RETURN_IF_ERROR(ValidateRig(rig));
  // Per driver the vertices it moves, one basis function's deltas at a time
  // (3V floats each, not kept); then per vertex its drivers, ascending (CSR).
  const bool normals = !rig.rest_normals.empty(), tangents = !rig.rest_tangents.empty();
  std::vector<float> dp(3 * size_t(V)), dn(normals ? 3 * size_t(V) : 0), dt(tangents ? 3 * size_t(V) : 0);
  std::vector<std::vector<uint32_t>> moved_by(rig.drivers.size());
  std::vector<uint8_t> moved(V);
  size_t pairs = 0;
  for (uint32_t driver = 0; driver < rig.drivers.size(); ++driver) {
    std::fill(moved.begin(), moved.end(), uint8_t(0));
    for (uint32_t basis = 0; basis < DriverBasisCount(rig.drivers[driver]); ++basis) {
      ComputeCorrectiveDeltas(rig, driver, basis, dp, dn, dt);
      for (const std::vector<float>* deltas : {&dp, &dn, &dt})
        for (size_t x = 0; x < deltas->size(); ++x) moved[x / 3] |= (*deltas)[x] != 0.0f;
    }
    const size_t count = size_t(std::count(moved.begin(), moved.end(), uint8_t(1)));
    // Each pair is held twice (per driver, then per vertex), 4 bytes each.
    if (pairs + count > max_bytes / 8)
      return Status::Error("vertex order: " + std::to_string(pairs + count) +
                           " or more (vertex, driver) pairs exceed the memory limit of " + std::to_string(max_bytes) +
                           " bytes");
    pairs += count;
    moved_by[driver].reserve(count);
    for (uint32_t v = 0; v < V; ++v)
      if (moved[v]) moved_by[driver].push_back(v);
  }
  std::vector<size_t> start(size_t(V) + 1, 0);
  for (const std::vector<uint32_t>& list : moved_by)
    for (uint32_t v : list) ++start[v + 1];
  std::partial_sum(start.begin(), start.end(), start.begin());
  std::vector<uint32_t> drivers(pairs);
  std::vector<size_t> cursor(start.begin(), start.end() - 1);
  for (uint32_t driver = 0; driver < moved_by.size(); ++driver) {
    for (uint32_t v : moved_by[driver]) drivers[cursor[v]++] = driver;
    std::vector<uint32_t>().swap(moved_by[driver]);
  }
  std::iota(order.begin(), order.end(), 0u);
  std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) {
    return std::lexicographical_compare(drivers.begin() + start[a], drivers.begin() + start[a + 1],
                                        drivers.begin() + start[b], drivers.begin() + start[b + 1]);
  });
  return Status::Ok();
}

Status ReorderVertices(const Rig& rig, std::span<const uint32_t> order, RigArrays* out) {
  SKINFFD_RETURN_IF_ERROR(CheckOrderSize(order.size(), rig.vertex_count));
  SKINFFD_RETURN_IF_ERROR(ValidateRig(rig));
  std::vector<uint32_t> remap;
  SKINFFD_RETURN_IF_ERROR(InverseOrder(order, &remap));
  const size_t K = rig.weights.influences;
  RigArrays r;
  r.vertex_count = rig.vertex_count;
  Copy(rig.skeleton.parents, &r.parents);
  Copy(rig.skeleton.rest_translations, &r.rest_translations);
  Copy(rig.skeleton.rest_rotations, &r.rest_rotations);
  Copy(rig.skeleton.rest_scales, &r.rest_scales);
  Copy(rig.skeleton.parent_offsets, &r.parent_offsets);
  Copy(rig.skeleton.inverse_bind, &r.inverse_bind);
  Gather(rig.rest_positions, order, 3, &r.rest_positions);
  Gather(rig.rest_normals, order, 3, &r.rest_normals);
  Gather(rig.rest_tangents, order, 4, &r.rest_tangents);
  r.influences = rig.weights.influences;
  Gather(rig.weights.joints, order, K, &r.joints);
  Gather(rig.weights.joints8, order, K, &r.joints8);
  Gather(rig.weights.weights, order, K, &r.weights);
  Copy(rig.lattices, &r.lattices);
  Copy(rig.drivers, &r.drivers);
  Copy(rig.driver_keys, &r.driver_keys);
  Copy(rig.coefficients, &r.coefficients);
  *out = std::move(r);
  return Status::Ok();
}

Status ReorderVerticesByDrivers(const Rig& rig, std::vector<uint32_t>* order, RigArrays* out, size_t max_bytes) {
  SKINFFD_RETURN_IF_ERROR(ValidateRig(rig));  // before V entries are allocated
  std::vector<uint32_t> o(rig.vertex_count);
  SKINFFD_RETURN_IF_ERROR(OrderVerticesByDrivers(rig, o, max_bytes));
  SKINFFD_RETURN_IF_ERROR(ReorderVertices(rig, o, out));
  *order = std::move(o);
  return Status::Ok();
}

Status RemapIndices(std::span<const uint32_t> order, std::span<uint32_t> indices) {
  std::vector<uint32_t> remap;
  SKINFFD_RETURN_IF_ERROR(InverseOrder(order, &remap));
  for (uint32_t v : indices)
    if (v >= remap.size())
      return Status::Error("index " + std::to_string(v) + " is not a vertex (" + std::to_string(remap.size()) + ")");
  for (uint32_t& v : indices) v = remap[v];
  return Status::Ok();
}

}  // namespace skinffd::runtime
