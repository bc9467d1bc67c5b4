// SPDX-License-Identifier: MIT
#include "fitter/ffd_fit.h"

#include <algorithm>
#include <array>
#include <cassert>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>

#include <mutex>
#include <tuple>

#include <omp.h>
#include <sys/resource.h>
#include <unistd.h>

#include <Eigen/CholmodSupport>
#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/QR>
#include <Eigen/SparseCholesky>

#include "fitter/golden_section.h"
#include "fitter/rig_error.h"
#include "runtime/lattice_ffd.h"
#include "runtime/rig_math.h"
#include "runtime/skeleton_pose.h"

namespace skinffd::fitter {

namespace {
// The six distinct entries (a <= b) of a symmetric 3x3 matrix, and the index
// of (a, b) among them.
constexpr int kPairs[6][2] = {{0, 0}, {0, 1}, {0, 2}, {1, 1}, {1, 2}, {2, 2}};
constexpr int kPairIndex[3][3] = {{0, 1, 2}, {1, 3, 4}, {2, 4, 5}};
}  // namespace

// OpenBLAS's own threads are off: the fitter runs folds and blocks on its
// OpenMP threads, and one BLAS thread per call keeps every result the same
// whatever the thread count. A weak reference, so another BLAS links too.
extern "C" void openblas_set_num_threads(int) __attribute__((weak));

namespace {
void SingleThreadedBlas() {
  static std::once_flag once;
  std::call_once(once, [] {
    if (openblas_set_num_threads != nullptr) openblas_set_num_threads(1);
  });
}
}  // namespace

// Whether BLAS may run: the address space left under RLIMIT_AS (ulimit -v)
// holds OpenBLAS's buffers, 128 MiB per calling thread, with room to spare.
// Short of that OpenBLAS retries its buffer allocation forever instead of
// failing (measured: a default twist-arm fit under a 300 MB limit hung in
// blas_memory_alloc), so the factorisation goes simplicial: no BLAS at all,
// and an allocation failure ends in the error line like any other. Only then:
// simplicial is about 6x slower on these nearly dense blocks (a default
// twist-arm fit 32 s against 5.5 s, measured). Cost: one read of
// /proc/self/statm when a limit is set.
bool BlasHasRoom() {
  rlimit limit{};
  if (getrlimit(RLIMIT_AS, &limit) != 0 || limit.rlim_cur == RLIM_INFINITY) return true;
  size_t pages = 0;
  if (FILE* f = std::fopen("/proc/self/statm", "r")) {
    if (std::fscanf(f, "%zu", &pages) != 1) pages = 0;
    std::fclose(f);
  }
  const size_t used = pages * size_t(sysconf(_SC_PAGESIZE));
  const size_t needed = (size_t(omp_get_num_procs()) + 1) * (size_t(128) << 20) + (size_t(256) << 20);
  return used < limit.rlim_cur && limit.rlim_cur - used >= needed;
}

// The Fortran BLAS interface (the same library CHOLMOD calls).
extern "C" void dgemm_(const char* transa, const char* transb, const int* m, const int* n, const int* k,
                       const double* alpha, const double* a, const int* lda, const double* b, const int* ldb,
                       const double* beta, double* c, const int* ldc);

// The part of the geometry that depends on the rest mesh and the lattice
// only: what a refinement round, which changes the weights, keeps.
struct FfdLatticeSupport {
  uint32_t V = 0, P = 0;
  std::array<uint32_t, 3> grid{};  // control points per axis
  // Every vertex's basis support is a box of box[0] x box[1] x box[2]
  // control points (4x4x4 for cubic B-splines, the whole grid for
  // Bernstein) at origin[v]; its weights in box order (x fastest), which is
  // also ascending control-point order.
  std::array<uint32_t, 3> box{};
  uint32_t box_size = 0;
  std::vector<uint32_t> origin;  // V: control-point index of the box's first corner
  std::vector<uint32_t> cells;    // the distinct origins, ascending
  std::vector<uint32_t> cell_of;  // V: index into cells
  std::vector<uint32_t> cell_start, cell_vertices;  // each cell's inside vertices, ascending
  std::vector<uint8_t> inside;   // V: the vertex lies in the lattice (else no support)
  std::vector<double> weight;    // V * box_size
  std::vector<uint32_t> box_offset;  // box_size: control-point index offset of box entry x
  // The transpose: for each control point, the (vertex, weight) pairs.
  std::vector<uint32_t> cp_start, cp_vertex;
  std::vector<double> cp_weight;
  std::vector<bool> felt;  // per control point
  // The pattern of control-point pairs (k <= k') that share a vertex, as
  // slots; for each k its neighbours (both sides, ascending) with the slot.
  uint32_t slots = 0;
  std::vector<uint32_t> nb_start, nb_cp, nb_slot;
  double diagonal = 1;  // of the rest mesh's bounding box
  std::vector<float> rest;  // 3V: the rest positions it was built on

  uint32_t SlotOf(uint32_t k, uint32_t k2) const {
    const uint32_t* begin = &nb_cp[nb_start[k]];
    const uint32_t* end = &nb_cp[nb_start[k + 1]];
    const uint32_t* it = std::lower_bound(begin, end, k2);
    return nb_slot[nb_start[k] + uint32_t(it - begin)];
  }
};

// Everything about the fit that does not depend on the drivers.
struct FfdProblem::Geometry : FfdLatticeSupport {
  uint32_t E = 0, J = 0;
  bool blas_gram = true;  // ComputeGram by BLAS products per cell (FfdBuildOptions::gram_by_blas)
  std::vector<float> euler;       // E*3J: the examples' angles, as the runtime reads them
  // The baked weights (K per vertex: joints and the unorm16 values the
  // regions are cut by; the dequantised values are needed only while the
  // problem is built) and the joints' parents, for the drivers' supports.
  uint32_t K = 0;
  std::vector<uint32_t> weight_joints;
  std::vector<uint16_t> weight_unorm;
  std::vector<int32_t> parents;
  std::vector<double> linear;     // E*V*9: A_ev row-major
  std::vector<double> residual0;  // E*V*3: x0_ev - x*_ev
  std::vector<double> projected;  // E*P*3: U^T (A_ev^T r0_ev)
  // Per example: 6 values per slot (pair order kPairs) of U^T diag(S_e,ab) U,
  // S_e,ab[v] = (A_ev^T A_ev)[a, b]; empty when not cached.
  std::vector<std::vector<double>> gram;

  // Gram values of example e into `out` (6 * slots).
  void ComputeGram(uint32_t e, const std::vector<uint32_t>& pair_slots, std::vector<double>* out) const;
  // The same, vertex by vertex, straight from the definition (no BLAS).
  void ComputeGramPerVertex(uint32_t e, const std::vector<uint32_t>& pair_slots, std::vector<double>* out) const;
  // The slot of every box pair (x, y >= x) of every cell, row-major over the
  // upper triangle, so the Gram accumulation needs no search.
  void PairSlots(std::vector<uint32_t>* out) const;
  size_t Bytes() const {
    size_t b = weight.size() * 8 + origin.size() * 4 + cell_vertices.size() * 4 + cp_vertex.size() * 12 + nb_cp.size() * 8 + euler.size() * 4 + rest.size() * 4 +
               (linear.size() + residual0.size() + projected.size()) * 8;
    for (const auto& g : gram) b += g.size() * 8;
    return b;
  }
};

void FfdProblem::Geometry::PairSlots(std::vector<uint32_t>* out) const {
  const size_t pairs = size_t(box_size) * (box_size + 1) / 2;
  out->assign(cells.size() * pairs, 0);
#pragma omp parallel for schedule(static)
  for (int64_t c = 0; c < int64_t(cells.size()); ++c) {
    uint32_t* s = &(*out)[size_t(c) * pairs];
    for (uint32_t x = 0; x < box_size; ++x)
      for (uint32_t y = x; y < box_size; ++y) *s++ = SlotOf(cells[c] + box_offset[x], cells[c] + box_offset[y]);
  }
}

// Per cell (the vertices sharing one box of control points), the box's
// Gram matrices of all six pairs (a, b) at once, as one product:
//   C = W^T [S_0 W | ... | S_5 W],  W: the cell's vertices x box weights,
// S_p the diagonal of the pair's entry of A_ev^T A_ev per vertex; then the
// upper triangle of each box x box block added to its slots. BLAS does the
// products (about 2x the triangle's multiply-adds, at its speed), vertices
// in chunks so the operands stay small.
void FfdProblem::Geometry::ComputeGram(uint32_t e, const std::vector<uint32_t>& pair_slots,
                                       std::vector<double>* out) const {
  if (!blas_gram || !BlasHasRoom()) return ComputeGramPerVertex(e, pair_slots, out);
  SingleThreadedBlas();
  out->assign(size_t(6) * slots, 0.0);
  double* g = out->data();
  const uint32_t B = box_size;
  const size_t pairs = size_t(B) * (B + 1) / 2;
  constexpr uint32_t kChunk = 128;
  std::vector<double> w_chunk(size_t(kChunk) * B), u_chunk(size_t(kChunk) * 6 * B), c(size_t(6) * B * B);
  for (size_t cell = 0; cell + 1 < cell_start.size(); ++cell) {
    for (uint32_t begin = cell_start[cell]; begin < cell_start[cell + 1]; begin += kChunk) {
      const int n = int(std::min(kChunk, cell_start[cell + 1] - begin));
      for (int i = 0; i < n; ++i) {
        const uint32_t v = cell_vertices[begin + uint32_t(i)];
        const double* A = &linear[9 * (size_t(e) * V + v)];
        const double* w = &weight[size_t(v) * B];
        for (uint32_t x = 0; x < B; ++x) w_chunk[size_t(i) + size_t(n) * x] = w[x];
        for (int p = 0; p < 6; ++p) {
          const int a = kPairs[p][0], b = kPairs[p][1];
          const double S = A[a] * A[b] + A[3 + a] * A[3 + b] + A[6 + a] * A[6 + b];
          double* u = &u_chunk[size_t(n) * B * p];
          for (uint32_t y = 0; y < B; ++y) u[size_t(i) + size_t(n) * y] = S * w[y];
        }
      }
      const int m = int(B), cols = int(6 * B);
      const double one = 1.0, beta = begin == cell_start[cell] ? 0.0 : 1.0;
      dgemm_("T", "N", &m, &cols, &n, &one, w_chunk.data(), &n, u_chunk.data(), &n, &beta, c.data(), &m);
    }
    // c[x + B * (p * B + y)] = sum_v w_vx S_vp w_vy.
    const uint32_t* s = &pair_slots[cell * pairs];
    for (uint32_t x = 0; x < B; ++x)
      for (uint32_t y = x; y < B; ++y, ++s) {
        double* gs = g + size_t(6) * *s;
        for (int p = 0; p < 6; ++p) gs[p] += c[x + size_t(B) * (size_t(p) * B + y)];
      }
  }
}

void FfdProblem::Geometry::ComputeGramPerVertex(uint32_t e, const std::vector<uint32_t>& pair_slots,
                                                std::vector<double>* out) const {
  out->assign(size_t(6) * slots, 0.0);
  double* g = out->data();
  const size_t pairs = size_t(box_size) * (box_size + 1) / 2;
  for (uint32_t v = 0; v < V; ++v) {
    if (!inside[v]) continue;
    const double* A = &linear[9 * (size_t(e) * V + v)];
    double S[6];
    for (int p = 0; p < 6; ++p) {
      const int a = kPairs[p][0], b = kPairs[p][1];
      S[p] = A[a] * A[b] + A[3 + a] * A[3 + b] + A[6 + a] * A[6 + b];
    }
    const double* w = &weight[size_t(v) * box_size];
    const uint32_t* s = &pair_slots[size_t(cell_of[v]) * pairs];
    for (uint32_t x = 0; x < box_size; ++x) {
      const double wx = w[x];
      if (wx == 0) {
        s += box_size - x;
        continue;
      }
      for (uint32_t y = x; y < box_size; ++y, ++s) {
        const double wxy = wx * w[y];
        double* gs = g + size_t(6) * *s;
        for (int p = 0; p < 6; ++p) gs[p] += wxy * S[p];
      }
    }
  }
}

namespace {

// The basis at every rest vertex, its transpose, the cells and the pattern.
// Cost O(V * s + cells * s^2 log s).
Status BuildLatticeSupport(const runtime::Rig& view, const runtime::Lattice& lattice, FfdLatticeSupport* out) {
  FfdLatticeSupport& g = *out;
  const uint32_t V = view.vertex_count, P = runtime::ControlPointCount(lattice);
  g.V = V, g.P = P;
  g.rest.assign(view.rest_positions.begin(), view.rest_positions.end());
  g.grid = {runtime::ControlPointsAlong(lattice, 0), runtime::ControlPointsAlong(lattice, 1),
            runtime::ControlPointsAlong(lattice, 2)};
  const bool bspline = lattice.basis == runtime::LatticeBasis::kCubicBSpline;
  for (int a = 0; a < 3; ++a) g.box[a] = bspline ? 4u : g.grid[a];
  g.box_size = g.box[0] * g.box[1] * g.box[2];
  for (uint32_t z = 0; z < g.box[2]; ++z)
    for (uint32_t y = 0; y < g.box[1]; ++y)
      for (uint32_t x = 0; x < g.box[0]; ++x) g.box_offset.push_back(x + g.grid[0] * (y + g.grid[1] * z));

  // The basis at every rest vertex, per axis then as the tensor product of
  // the box: O(V * s), not O(V * P).
  double frame[12], to_lattice[12];
  for (int i = 0; i < 12; ++i) frame[i] = (&lattice.frame.m[0][0])[i];
  if (!rigmath::AffineInverse(frame, to_lattice)) return Status::Error("FFD lattice frame is singular");
  g.origin.assign(V, 0);
  g.inside.assign(V, 0);
  g.weight.assign(size_t(V) * g.box_size, 0.0);
  for (uint32_t v = 0; v < V; ++v) {
    const double rest[3] = {view.rest_positions[3 * v], view.rest_positions[3 * v + 1], view.rest_positions[3 * v + 2]};
    double stu[3];
    runtime::LatticeCoordinates(to_lattice, rest, stu);
    if (!runtime::InsideLattice(stu)) continue;
    g.inside[v] = 1;
    double basis[3][runtime::kMaxLatticeDivisions + 3];
    uint32_t first[3], count[3];
    runtime::LatticeAxisBases<double>(lattice, stu, basis, nullptr, first, count);
    g.origin[v] = first[0] + g.grid[0] * (first[1] + g.grid[1] * first[2]);
    double* w = &g.weight[size_t(v) * g.box_size];
    for (uint32_t z = 0, x = 0; z < g.box[2]; ++z)
      for (uint32_t y = 0; y < g.box[1]; ++y)
        for (uint32_t i = 0; i < g.box[0]; ++i, ++x)
          w[x] = basis[0][first[0] + i] * basis[1][first[1] + y] * basis[2][first[2] + z];
  }
  // The transpose, and which control points any vertex feels.
  g.felt.assign(P, false);
  g.cp_start.assign(P + 1, 0);
  for (uint32_t v = 0; v < V; ++v)
    if (g.inside[v])
      for (uint32_t x = 0; x < g.box_size; ++x)
        if (g.weight[size_t(v) * g.box_size + x] != 0) ++g.cp_start[g.origin[v] + g.box_offset[x] + 1];
  for (uint32_t k = 0; k < P; ++k) g.cp_start[k + 1] += g.cp_start[k];
  g.cp_vertex.resize(g.cp_start[P]);
  g.cp_weight.resize(g.cp_start[P]);
  {
    std::vector<uint32_t> fill(g.cp_start.begin(), g.cp_start.end() - 1);
    for (uint32_t v = 0; v < V; ++v)
      if (g.inside[v])
        for (uint32_t x = 0; x < g.box_size; ++x) {
          const double w = g.weight[size_t(v) * g.box_size + x];
          if (w == 0) continue;
          const uint32_t k = g.origin[v] + g.box_offset[x];
          g.cp_vertex[fill[k]] = v;
          g.cp_weight[fill[k]++] = w;
          if (w > 1e-12) g.felt[k] = true;
        }
  }

  // The pattern: control-point pairs that share a vertex's box. Boxes are
  // few (distinct origins), so collect pairs per distinct origin.
  {
    std::vector<uint32_t>& origins = g.cells;
    for (uint32_t v = 0; v < V; ++v)
      if (g.inside[v]) origins.push_back(g.origin[v]);
    std::sort(origins.begin(), origins.end());
    origins.erase(std::unique(origins.begin(), origins.end()), origins.end());
    g.cell_of.assign(V, 0);
    for (uint32_t v = 0; v < V; ++v)
      if (g.inside[v])
        g.cell_of[v] = uint32_t(std::lower_bound(origins.begin(), origins.end(), g.origin[v]) - origins.begin());
    g.cell_start.assign(origins.size() + 1, 0);
    for (uint32_t v = 0; v < V; ++v)
      if (g.inside[v]) ++g.cell_start[g.cell_of[v] + 1];
    for (size_t c = 0; c < origins.size(); ++c) g.cell_start[c + 1] += g.cell_start[c];
    g.cell_vertices.resize(g.cell_start.back());
    std::vector<uint32_t> fill(g.cell_start.begin(), g.cell_start.end() - 1);
    for (uint32_t v = 0; v < V; ++v)
      if (g.inside[v]) g.cell_vertices[fill[g.cell_of[v]]++] = v;
    // Per control point the cells whose box holds it, then the union of
    // their boxes, each neighbour taken once (a stamp per thread: a control
    // point lies in up to 64 boxes, which overlap).
    std::vector<uint32_t> holding_start(P + 1, 0), holding(origins.size() * g.box_size);
    for (uint32_t o : origins)
      for (uint32_t x = 0; x < g.box_size; ++x) ++holding_start[o + g.box_offset[x] + 1];
    for (uint32_t k = 0; k < P; ++k) holding_start[k + 1] += holding_start[k];
    {
      std::vector<uint32_t> fill_at(holding_start.begin(), holding_start.end() - 1);
      for (uint32_t o : origins)
        for (uint32_t x = 0; x < g.box_size; ++x) holding[fill_at[o + g.box_offset[x]]++] = o;
    }
    std::vector<std::vector<uint32_t>> neighbours(P);
#pragma omp parallel
    {
      std::vector<uint32_t> stamp(P, UINT32_MAX);
#pragma omp for schedule(static)
      for (int64_t k = 0; k < int64_t(P); ++k) {
        std::vector<uint32_t>& n = neighbours[size_t(k)];
        for (uint32_t h = holding_start[size_t(k)]; h < holding_start[size_t(k) + 1]; ++h)
          for (uint32_t y = 0; y < g.box_size; ++y) {
            const uint32_t k2 = holding[h] + g.box_offset[y];
            if (stamp[k2] == uint32_t(k)) continue;
            stamp[k2] = uint32_t(k);
            n.push_back(k2);
          }
        std::sort(n.begin(), n.end());
      }
    }
    g.nb_start.assign(P + 1, 0);
    for (uint32_t k = 0; k < P; ++k) g.nb_start[k + 1] = g.nb_start[k] + uint32_t(neighbours[k].size());
    g.nb_cp.reserve(g.nb_start[P]);
    for (uint32_t k = 0; k < P; ++k) g.nb_cp.insert(g.nb_cp.end(), neighbours[k].begin(), neighbours[k].end());
    // Slots for k <= k' in order; the lower side reuses its mirror's slot.
    g.nb_slot.assign(g.nb_cp.size(), 0);
    for (uint32_t k = 0; k < P; ++k)
      for (uint32_t x = g.nb_start[k]; x < g.nb_start[k + 1]; ++x)
        if (g.nb_cp[x] >= k) g.nb_slot[x] = g.slots++;
    for (uint32_t k = 0; k < P; ++k)
      for (uint32_t x = g.nb_start[k]; x < g.nb_start[k + 1]; ++x)
        if (g.nb_cp[x] < k) g.nb_slot[x] = g.SlotOf(g.nb_cp[x], k);
  }

  g.diagonal = BoundingBoxDiagonal(std::vector<double>(view.rest_positions.begin(), view.rest_positions.end()));
  return Status::Ok();
}

}  // namespace

size_t FfdBuildBytesBound(const runtime::Lattice& lattice, uint32_t V, uint32_t E, const FfdBuildOptions& options) {
  const bool bspline = lattice.basis == runtime::LatticeBasis::kCubicBSpline;
  double P = 1, box = 1, reach = 1, cells = 1;
  for (int a = 0; a < 3; ++a) {
    const double n = runtime::ControlPointsAlong(lattice, a), b = bspline ? std::min(4.0, n) : n;
    P *= n, box *= b, reach *= std::min(n, 2 * b - 1), cells *= n - b + 1;
  }
  cells = std::min(cells, double(V));
  const double slots = P * (reach + 1) / 2;
  // Every example's Gram matrices while they fit the cache (else none are
  // kept), and the one being computed.
  const double all_grams = double(E) * 6 * slots * 8;
  const double gram = (all_grams <= double(options.gram_cache_bytes) ? all_grams : 0) + 6 * slots * 8;
  // The pattern: neighbours and slots, and the per-control-point lists it
  // is gathered in (16 bytes an entry with their growth). Per vertex also
  // its origin, cell, rest position and up to 8 weights with their joints;
  // per example and control point the projected data.
  const double bytes = double(V) * box * 20 + P * reach * 16 + cells * box * (box + 1) / 2 * 4 + gram +
                       double(E) * double(V) * 12 * 8 + double(V) * 128 + double(E) * P * 24 + 65536;
  return bytes >= 1.8e19 ? SIZE_MAX : size_t(bytes);
}

Status FfdProblem::Build(const BakedRig& rig, const runtime::Lattice& lattice,
                         const std::vector<formats::Example>& examples, FfdProblem* out,
                         const FfdBuildOptions& options) {
  auto support = std::make_shared<FfdLatticeSupport>();
  SKINFFD_RETURN_IF_ERROR(BuildLatticeSupport(rig.view(), lattice, support.get()));
  return BuildOnSupport(rig, std::move(support), examples, out, options);
}

Status FfdProblem::Build(const BakedRig& rig, const FfdProblem& same_lattice,
                         const std::vector<formats::Example>& examples, FfdProblem* out,
                         const FfdBuildOptions& options) {
  if (!same_lattice.g_) return Status::Error("FFD fit: the problem whose lattice is reused was not built");
  const FfdLatticeSupport& support = *same_lattice.g_;
  const runtime::Rig view = rig.view();
  if (view.vertex_count != support.V ||
      !std::equal(view.rest_positions.begin(), view.rest_positions.end(), support.rest.begin(), support.rest.end()))
    return Status::Error("FFD fit: the lattice's basis was built on another rest mesh");
  return BuildOnSupport(rig, std::make_shared<FfdLatticeSupport>(support), examples, out, options);
}

Status FfdProblem::BuildOnSupport(const BakedRig& rig, std::shared_ptr<FfdLatticeSupport> support,
                                  const std::vector<formats::Example>& examples, FfdProblem* out,
                                  const FfdBuildOptions& options) {
  const runtime::Rig view = rig.view();
  const uint32_t V = rig.vertex_count, J = view.skeleton.joint_count, K = rig.influences;
  const uint32_t E = uint32_t(examples.size()), P = support->P;
  if (E == 0) return Status::Error("FFD fit needs at least one example");
  auto geometry = std::make_shared<Geometry>();
  Geometry& g = *geometry;
  static_cast<FfdLatticeSupport&>(g) = std::move(*support);
  support.reset();
  g.E = E, g.J = J;
  g.blas_gram = options.gram_by_blas;

  // Blended skin matrix of every vertex in every example, from the runtime's
  // own forward kinematics and the baked weights.
  std::vector<uint32_t>& joints = g.weight_joints;
  std::vector<double> weights;
  DequantisedWeights(rig, &joints, &weights);
  g.weight_unorm.assign(rig.weights.begin(), rig.weights.end());
  g.K = K;
  g.parents.assign(view.skeleton.parents.begin(), view.skeleton.parents.end());
  g.linear.assign(size_t(E) * V * 9, 0.0);
  g.residual0.assign(size_t(E) * V * 3, 0.0);
  std::vector<runtime::Affine3f> globals(J), skin(J);
  std::vector<float> euler, translations;
  for (uint32_t e = 0; e < E; ++e) {
    const formats::Example& ex = examples[e];
    if (ex.positions.size() != 3 * size_t(V))
      return Status::Error("example " + ex.name + " has the wrong vertex count");
    ToRuntimePose(ex.pose, &euler, &translations);
    const runtime::EulerPose pose{euler, translations};
    SKINFFD_RETURN_IF_ERROR(runtime::ValidatePose(view.skeleton, pose).WithContext("example " + ex.name));
    runtime::ComputeSkinMatrices(view.skeleton, pose, globals, skin);
    g.euler.insert(g.euler.end(), euler.begin(), euler.end());
#pragma omp parallel for schedule(static)
    for (int64_t v = 0; v < int64_t(V); ++v) {
      double m[12] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
      for (uint32_t k = 0; k < K; ++k) {
        const double w = weights[size_t(v) * K + k];
        const float* s = &skin[joints[size_t(v) * K + k]].m[0][0];
        for (int i = 0; i < 12; ++i) m[i] += w * s[i];
      }
      const size_t ev = size_t(e) * V + v;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) g.linear[9 * ev + 3 * r + c] = m[4 * r + c];
      const double rest[3] = {view.rest_positions[3 * v], view.rest_positions[3 * v + 1],
                              view.rest_positions[3 * v + 2]};
      double x[3];
      rigmath::AffineTransformPoint(m, rest, x);
      for (int r = 0; r < 3; ++r) g.residual0[3 * ev + r] = x[r] - ex.positions[3 * size_t(v) + r];
    }
  }
  // U^T (A_ev^T r0_ev) per example: the right-hand side's pieces.
  g.projected.assign(size_t(E) * P * 3, 0.0);
  for (uint32_t e = 0; e < E; ++e)
    for (uint32_t v = 0; v < V; ++v) {
      if (!g.inside[v]) continue;
      const size_t ev = size_t(e) * V + v;
      const double* A = &g.linear[9 * ev];
      const double* r = &g.residual0[3 * ev];
      double q[3];
      for (int a = 0; a < 3; ++a) q[a] = A[a] * r[0] + A[3 + a] * r[1] + A[6 + a] * r[2];
      for (uint32_t x = 0; x < g.box_size; ++x) {
        const double w = g.weight[size_t(v) * g.box_size + x];
        if (w == 0) continue;
        double* out_k = &g.projected[(size_t(e) * P + g.origin[v] + g.box_offset[x]) * 3];
        for (int a = 0; a < 3; ++a) out_k[a] += w * q[a];
      }
    }
  // Per-example Gram matrices, one example per thread, while they fit.
  if (size_t(E) * g.slots * 6 * sizeof(double) <= options.gram_cache_bytes) {
    std::vector<uint32_t> pair_slots;
    g.PairSlots(&pair_slots);
    g.gram.resize(E);
#pragma omp parallel for schedule(dynamic, 1)
    for (int64_t e = 0; e < int64_t(E); ++e) g.ComputeGram(uint32_t(e), pair_slots, &g.gram[e]);
  }
  *out = FfdProblem{};
  out->g_ = std::move(geometry);
  return Status::Ok();
}

Status FfdProblem::Build(const BakedRig& rig, const runtime::Lattice& lattice,
                         std::span<const runtime::Driver> drivers, std::span<const float> keys,
                         const std::vector<formats::Example>& examples, uint32_t axes_mask, FfdProblem* out,
                         const FfdSupport& support) {
  SKINFFD_RETURN_IF_ERROR(Build(rig, lattice, examples, out));
  return out->SetDrivers(drivers, keys, axes_mask, support);
}

uint32_t FfdProblem::example_count() const { return g_ ? g_->E : 0; }
uint32_t FfdProblem::control_point_count() const { return g_ ? g_->P : 0; }
size_t FfdProblem::geometry_bytes() const { return g_ ? g_->Bytes() : 0; }

Status FfdProblem::SetDrivers(std::span<const runtime::Driver> drivers, std::span<const float> keys,
                              uint32_t axes_mask, const FfdSupport& support) {
  if (!g_) return Status::Error("FFD fit: the problem was not built");
  const Geometry& g = *g_;
  if (drivers.empty()) return Status::Error("FFD fit needs at least one driver");
  if ((axes_mask & 7u) == 0) return Status::Error("FFD fit: no displacement axis is free");
  uint32_t F = 0;
  std::vector<bool> basis_free;
  for (const runtime::Driver& d : drivers) {
    if (d.joint >= g.J || d.axis > 2) return Status::Error("FFD fit: a driver names a joint or axis out of range");
    const bool table = d.model == runtime::DriverModel::kTable;
    if (table && (d.key_count < 2 || size_t(d.key_offset) + d.key_count > keys.size()))
      return Status::Error("FFD fit: a table driver's keys are out of range");
    for (uint32_t i = 0; i < runtime::DriverBasisCount(d); ++i)
      basis_free.push_back(!table || keys[d.key_offset + i] != 0.0f);
    F += runtime::DriverBasisCount(d);
  }
  F_ = F;
  drivers_.assign(drivers.begin(), drivers.end());
  keys_.assign(keys.begin(), keys.end());
  driver_of_.clear();
  for (uint32_t d = 0; d < drivers.size(); ++d) driver_of_.insert(driver_of_.end(), runtime::DriverBasisCount(drivers[d]), d);
  // Supports: per joint, the control points felt by a vertex its joint or
  // the joint's parent weights at min_weight or more.
  masks_.assign(drivers.size(), {});
  if (support.kind == DriverSupport::kJointRegion) {
    std::map<uint32_t, std::vector<uint8_t>> by_joint;
    for (uint32_t d = 0; d < drivers.size(); ++d) {
      const uint32_t joint = drivers[d].joint;
      auto [it, added] = by_joint.try_emplace(joint);
      if (added) {
        std::vector<uint8_t>& mask = it->second;
        mask.assign(g.P, 0);
        const int32_t parent = g.parents[joint];
        for (uint32_t v = 0; v < g.V; ++v) {
          if (!g.inside[v]) continue;
          const size_t slots = size_t(v) * g.K;
          if (!InJointRegion(
                  joint, parent, g.K, [&](uint32_t k) { return g.weight_joints[slots + k]; },
                  &g.weight_unorm[slots], support.min_weight))
            continue;
          const double* w = &g.weight[size_t(v) * g.box_size];
          for (uint32_t x = 0; x < g.box_size; ++x)
            if (w[x] != 0) mask[g.origin[v] + g.box_offset[x]] = 1;
        }
      }
      masks_[d] = it->second;
    }
  }
  // Activations from the float angles, as the runtime computes them.
  activations_.assign(size_t(g.E) * F, 0.0);
  double max_activation = 0;
  for (uint32_t e = 0; e < g.E; ++e) {
    double* activation = &activations_[size_t(e) * F];
    for (const runtime::Driver& d : drivers) {
      const float value = runtime::DriverValueFromEuler(d, &g.euler[size_t(e) * 3 * g.J + 3 * d.joint]);
      runtime::DriverBasisActivations<double>(d, keys.data(), double(value), activation);
      for (uint32_t i = 0; i < runtime::DriverBasisCount(d); ++i)
        max_activation = std::max(max_activation, std::abs(activation[i]));
      activation += runtime::DriverBasisCount(d);
    }
  }
  free_.assign(size_t(3) * g.P * F, false);
  free_index_.clear();
  for (uint32_t f = 0; f < F; ++f)
    for (uint32_t k = 0; k < g.P; ++k)
      for (uint32_t a = 0; a < 3; ++a) {
        const uint32_t i = (f * g.P + k) * 3 + a;
        if (basis_free[f] && g.felt[k] && ControlPointFree(driver_of_[f], k) && (axes_mask >> a & 1u)) {
          free_[i] = true;
          free_index_.push_back(i);
        }
      }
  bracket_ = max_activation > 0 ? g.diagonal / max_activation : g.diagonal;
  return Status::Ok();
}

template <typename F>
void FfdProblem::ForEachColumnEntry(uint32_t i, F&& f) const {
  const Geometry& g = *g_;
  const uint32_t a = i % 3, k = (i / 3) % g.P, basis = i / (3 * g.P);
  for (uint32_t e = 0; e < g.E; ++e) {
    const double activation = activations_[size_t(e) * F_ + basis];
    if (activation == 0) continue;
    for (uint32_t x = g.cp_start[k]; x < g.cp_start[k + 1]; ++x) {
      const size_t ev = size_t(e) * g.V + g.cp_vertex[x];
      const double s = activation * g.cp_weight[x];
      f(ev, s * g.linear[9 * ev + a], s * g.linear[9 * ev + 3 + a], s * g.linear[9 * ev + 6 + a]);
    }
  }
}

void FfdProblem::Displacements(uint32_t e, std::span<const double> c, double* out) const {
  const Geometry& g = *g_;
  std::fill(out, out + 3 * size_t(g.V), 0.0);
  const double* alpha = &activations_[size_t(e) * F_];
  for (uint32_t f = 0; f < F_; ++f) {
    if (alpha[f] == 0) continue;
    const double* cf = &c[size_t(f) * g.P * 3];
    for (uint32_t v = 0; v < g.V; ++v) {
      if (!g.inside[v]) continue;
      const double* w = &g.weight[size_t(v) * g.box_size];
      double d[3] = {0, 0, 0};
      for (uint32_t x = 0; x < g.box_size; ++x) {
        const double* ck = cf + size_t(g.origin[v] + g.box_offset[x]) * 3;
        d[0] += w[x] * ck[0];
        d[1] += w[x] * ck[1];
        d[2] += w[x] * ck[2];
      }
      for (int a = 0; a < 3; ++a) out[3 * size_t(v) + a] += alpha[f] * d[a];
    }
  }
}

uint32_t FfdProblem::inside_count() const {
  return g_ ? uint32_t(std::count(g_->inside.begin(), g_->inside.end(), uint8_t(1))) : 0;
}

double FfdProblem::Objective(std::span<const double> c, std::span<const uint8_t> use, bool inside_only) const {
  const Geometry& g = *g_;
  double sum = 0;
  std::vector<double> d(3 * size_t(g.V));
  for (uint32_t e = 0; e < g.E; ++e) {
    if (!use.empty() && !use[e]) continue;
    Displacements(e, c, d.data());
    for (uint32_t v = 0; v < g.V; ++v) {
      if (inside_only && !g.inside[v]) continue;
      const size_t ev = size_t(e) * g.V + v;
      const double* A = &g.linear[9 * ev];
      const double* r0 = &g.residual0[3 * ev];
      const double* dv = &d[3 * size_t(v)];
      for (int r = 0; r < 3; ++r) {
        const double x = r0[r] + A[3 * r] * dv[0] + A[3 * r + 1] * dv[1] + A[3 * r + 2] * dv[2];
        sum += x * x;
      }
    }
  }
  return sum;
}

void FfdProblem::ExactDisplacements(uint32_t e, std::vector<double>* out) const {
  const Geometry& g = *g_;
  out->assign(3 * size_t(g.V), 0.0);
  for (uint32_t v = 0; v < g.V; ++v) {
    const size_t ev = size_t(e) * g.V + v;
    const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> A(&g.linear[9 * ev]);
    const Eigen::Map<const Eigen::Vector3d> r0(&g.residual0[3 * ev]);
    // A blended skin matrix is singular only where opposite rotations blend
    // (the candy wrapper): least squares there.
    const Eigen::FullPivLU<Eigen::Matrix3d> lu(A);
    const Eigen::Vector3d d = lu.isInvertible() ? Eigen::Vector3d(lu.solve(-r0))
                                                : Eigen::Vector3d(A.completeOrthogonalDecomposition().solve(-r0));
    for (int a = 0; a < 3; ++a) (*out)[3 * size_t(v) + a] = d[a];
  }
}

double FfdProblem::ObjectiveAgainst(uint32_t e, std::span<const double> c, std::span<const double> target,
                                    bool inside_only) const {
  const Geometry& g = *g_;
  std::vector<double> d(3 * size_t(g.V));
  Displacements(e, c, d.data());
  double sum = 0;
  for (uint32_t v = 0; v < g.V; ++v) {
    if (inside_only && !g.inside[v]) continue;
    const double* A = &g.linear[9 * (size_t(e) * g.V + v)];
    const double x = d[3 * size_t(v)] - target[3 * size_t(v)], y = d[3 * size_t(v) + 1] - target[3 * size_t(v) + 1],
                 z = d[3 * size_t(v) + 2] - target[3 * size_t(v) + 2];
    for (int r = 0; r < 3; ++r) {
      const double q = A[3 * r] * x + A[3 * r + 1] * y + A[3 * r + 2] * z;
      sum += q * q;
    }
  }
  return sum;
}

void FfdProblem::SmoothnessTriplets(const std::vector<int64_t>& slot, std::vector<Eigen::Triplet<double>>* lattice,
                                    std::vector<Eigen::Triplet<double>>* keys) const {
  const Geometry& g = *g_;
  const uint32_t P = g.P;
  // Adds w * (sum_i u_i c_{x_i})^2 over the free coefficients (fixed ones
  // are zero), lower triangle only.
  auto add_term = [&](std::vector<Eigen::Triplet<double>>* triplets,
                      std::initializer_list<std::pair<size_t, double>> terms) {
    for (const auto& [x, wx] : terms)
      for (const auto& [y, wy] : terms) {
        const int64_t sx = slot[x], sy = slot[y];
        if (sx >= 0 && sy >= 0 && sx >= sy) triplets->emplace_back(int(sx), int(sy), wx * wy);
      }
  };
  const uint32_t l = g.grid[0] - 1, m = g.grid[1] - 1, n = g.grid[2] - 1;
  auto cp = [&](uint32_t i, uint32_t j, uint32_t k) { return i + g.grid[0] * (j + g.grid[1] * k); };
  // First differences along every lattice edge, per basis function and axis.
  for (uint32_t f = 0; f < F_; ++f)
    for (uint32_t k = 0; k <= n; ++k)
      for (uint32_t j = 0; j <= m; ++j)
        for (uint32_t i = 0; i <= l; ++i) {
          const uint32_t here = cp(i, j, k);
          const uint32_t next[3] = {i < l ? cp(i + 1, j, k) : here, j < m ? cp(i, j + 1, k) : here,
                                    k < n ? cp(i, j, k + 1) : here};
          for (uint32_t there : next) {
            if (there == here) continue;
            for (uint32_t a = 0; a < 3; ++a)
              add_term(lattice, {{(size_t(f) * P + here) * 3 + a, 1.0}, {(size_t(f) * P + there) * 3 + a, -1.0}});
          }
        }
  // Second divided differences across consecutive keys of every table
  // driver, times the mean key spacing squared (uniform keys: 1, -2, 1), so
  // a gap where a fold left a key out is smoothed as the gap it is.
  if (keys == nullptr) return;
  uint32_t first = 0;
  for (const runtime::Driver& d : drivers_) {
    const uint32_t count = runtime::DriverBasisCount(d);
    if (count >= 3) {
      const float* key = &keys_[d.key_offset];
      const double mean_h = (double(key[count - 1]) - key[0]) / (count - 1);
      for (uint32_t b = 1; b + 1 < count; ++b) {
        const double h1 = double(key[b]) - key[b - 1], h2 = double(key[b + 1]) - key[b];
        const double w[3] = {2 * mean_h * mean_h / (h1 * (h1 + h2)), -2 * mean_h * mean_h / (h1 * h2),
                             2 * mean_h * mean_h / (h2 * (h1 + h2))};
        for (uint32_t k = 0; k < P; ++k)
          for (uint32_t a = 0; a < 3; ++a)
            add_term(keys, {{(size_t(first + b - 1) * P + k) * 3 + a, w[0]},
                      {(size_t(first + b) * P + k) * 3 + a, w[1]},
                      {(size_t(first + b + 1) * P + k) * 3 + a, w[2]}});
      }
    }
    first += count;
  }
}

// The block's regularised matrix: the union of the data term's pattern, the
// diagonal (the ridge) and the smoothness terms' patterns (all lower
// triangles, rows ascending per column), by one merge walk per column. The
// data values stay dense on the pattern (the ridge and the smoothness terms
// only add to it: the data term fills nearly all of it); the diagonal and the
// smoothness terms are kept as positions on the pattern with their values,
// so a solve fills the matrix for any weights without a pass over
// zeros. Cost: O(non-zeros).
void FfdNormalEquations::MergeTerms(const Eigen::SparseMatrix<double>& d, const Eigen::SparseMatrix<double>& s,
                                    const Eigen::SparseMatrix<double>& k, Block* block) {
  const Eigen::Index n = d.cols();
  Eigen::SparseMatrix<double>& m = block->matrix;
  m = Eigen::SparseMatrix<double>(n, n);
  const Eigen::Index bound = d.nonZeros() + n + s.nonZeros() + k.nonZeros();  // trimmed below
  m.resizeNonZeros(bound);
  block->data.assign(size_t(bound), 0.0);
  block->diagonal.assign(size_t(n), 0);
  block->data_target.assign(size_t(d.nonZeros()), 0);
  block->smooth = {};
  block->key = {};
  int* outer = m.outerIndexPtr();
  int* inner = m.innerIndexPtr();
  int fill = 0;
  for (Eigen::Index c = 0; c < n; ++c) {
    outer[c] = fill;
    int xd = d.outerIndexPtr()[c], xs = s.outerIndexPtr()[c], xk = k.outerIndexPtr()[c];
    const int ed = d.outerIndexPtr()[c + 1], es = s.outerIndexPtr()[c + 1], ek = k.outerIndexPtr()[c + 1];
    bool diagonal_done = false;
    for (;;) {
      // The next row of any term (the diagonal is row c, the column's first).
      int row = diagonal_done ? INT32_MAX : int(c);
      if (xd < ed) row = std::min(row, d.innerIndexPtr()[xd]);
      if (xs < es) row = std::min(row, s.innerIndexPtr()[xs]);
      if (xk < ek) row = std::min(row, k.innerIndexPtr()[xk]);
      if (row == INT32_MAX) break;
      inner[fill] = row;
      if (row == int(c)) {
        block->diagonal[size_t(c)] = fill;
        diagonal_done = true;
      }
      if (xd < ed && d.innerIndexPtr()[xd] == row) {
        block->data_target[size_t(xd)] = fill;
        block->data[size_t(fill)] = d.valuePtr()[xd++];
      }
      if (xs < es && s.innerIndexPtr()[xs] == row) block->smooth.push_back({fill, s.valuePtr()[xs++]});
      if (xk < ek && k.innerIndexPtr()[xk] == row) block->key.push_back({fill, k.valuePtr()[xk++]});
      ++fill;
    }
  }
  outer[n] = fill;
  m.data().resize(fill);
  block->data.resize(size_t(fill));
  block->data.shrink_to_fit();
}

// The symmetric permutation of the block's lower triangle into
// Block::order: entry (r, c) moves to (max, min) of their new indices. Two
// counting passes, by new row and then stably by new column, leave each
// column's rows ascending; the data term's values and the diagonal's and
// smoothness terms' positions follow their entries. O(non-zeros), once per
// assembly.
void FfdNormalEquations::PermuteToOrder(Block* block) {
  Eigen::SparseMatrix<double>& m = block->matrix;
  const int n = int(m.cols());
  const size_t nnz = size_t(m.nonZeros());
  std::vector<int> rank(static_cast<size_t>(n));
  for (int x = 0; x < n; ++x) rank[block->order[size_t(x)]] = x;
  std::vector<int> row(nnz), col(nnz);
  for (int c = 0; c < n; ++c)
    for (int x = m.outerIndexPtr()[c]; x < m.outerIndexPtr()[c + 1]; ++x) {
      const int a = rank[size_t(m.innerIndexPtr()[x])], b = rank[size_t(c)];
      row[size_t(x)] = std::max(a, b);
      col[size_t(x)] = std::min(a, b);
    }
  std::vector<int> start(size_t(n) + 1, 0), by_row(nnz);
  for (size_t x = 0; x < nnz; ++x) ++start[size_t(row[x]) + 1];
  for (int r = 0; r < n; ++r) start[size_t(r) + 1] += start[size_t(r)];
  for (size_t x = 0; x < nnz; ++x) by_row[size_t(start[size_t(row[x])]++)] = int(x);
  std::fill(start.begin(), start.end(), 0);
  for (size_t x = 0; x < nnz; ++x) ++start[size_t(col[x]) + 1];
  for (int c = 0; c < n; ++c) start[size_t(c) + 1] += start[size_t(c)];
  std::copy(start.begin(), start.end(), m.outerIndexPtr());
  std::vector<int> moved(nnz);
  for (const int x : by_row) moved[size_t(x)] = start[size_t(col[size_t(x)])]++;
  std::vector<double> data(nnz);
  for (size_t x = 0; x < nnz; ++x) {
    m.innerIndexPtr()[moved[x]] = row[x];
    data[size_t(moved[x])] = block->data[x];
  }
  block->data = std::move(data);
  for (int& at : block->diagonal) at = moved[size_t(at)];
  for (int& at : block->data_target) at = moved[size_t(at)];
  for (auto& term : {&block->smooth, &block->key})
    for (auto& [at, value] : *term) at = moved[size_t(at)];
}

// FfdProblem::Assemble's steps (ffd_fit.h) and the working state they share:
// one object per assembly. In order:
//  1. FindPartners: the coupled pairs of basis functions (some used example
//     activates both and some vertex feels control points of both) and the
//     size of their shared pattern;
//  2. SplitIntoBlocks: the independent blocks they form (union-find);
//  3. SignBlocks and Structure: what each block's solution depends on (its
//     cache key) and what its pattern does (whether a refill can keep it);
//  4. EstimatedBytes: checked against the limit before anything large;
//  5. SumMoments: per coupled pair, sum_e alpha_ef alpha_ef' G_e on the
//     shared pattern, and the right-hand side;
//  6. BuildBlocks (new patterns and band orders; their symbolic factors come
//     at Analyze) or Refill (the values into the previous assembly's, whose
//     symbolic factors stay).
// Internal to this file; a friend of FfdProblem and FfdNormalEquations.
class FfdAssembly {
 public:
  using Block = FfdNormalEquations::Block;

  // `out` is empty but for the free coefficients and options Assemble set.
  FfdAssembly(const FfdProblem& problem, std::span<const uint8_t> use, bool couple_keys, const FfdScales* scales,
              FfdNormalEquations* out)
      : p_(problem),
        g_(*problem.g_),
        P_(g_.P),
        F_(problem.F_),
        n_(problem.free_index_.size()),
        use_(use),
        couple_keys_(couple_keys),
        scales_(scales),
        out_(*out),
        slot_(problem.free_.size(), -1) {
    for (size_t i = 0; i < n_; ++i) slot_[p_.free_index_[i]] = int64_t(i);
  }

  void FindPartners();
  void SplitIntoBlocks();
  // Each block's signature (and, with scales, whether `reuse` holds it).
  void SignBlocks(const FfdSolutionCache* reuse);
  // A fingerprint of what the patterns, orders and block splits follow from.
  uint64_t Structure(bool reusing) const;
  size_t EstimatedBytes() const;
  void SumMoments();
  // The values into `previous`'s blocks (same structure), then moved to out.
  void Refill(FfdNormalEquations* previous);
  void BuildBlocks();

 private:
  // Basis function f has a free coefficient at control point k.
  bool Has(uint32_t f, uint32_t k) const {
    const size_t i = (size_t(f) * P_ + k) * 3;
    return slot_[i] >= 0 || slot_[i + 1] >= 0 || slot_[i + 2] >= 0;
  }
  // The shared pattern of two basis functions: control-point pairs (k2 of
  // the first, k of the second) that some vertex feels together, visited in
  // the order the columns are assembled in (k2 ascending, then k); for one
  // function with itself only k >= k2. `visit(k2, x)` gets nb index x.
  template <typename Visit>
  void ForEachShared(uint32_t fa, uint32_t fb, Visit&& visit) const {
    for (uint32_t k2 = 0; k2 < P_; ++k2) {
      if (!Has(fa, k2)) continue;
      for (uint32_t x = g_.nb_start[k2]; x < g_.nb_start[k2 + 1]; ++x) {
        const uint32_t k = g_.nb_cp[x];
        if ((fa == fb && k < k2) || !Has(fb, k)) continue;
        visit(k2, x);
      }
    }
  }
  // The size of f and f2's shared pattern (0: they never meet), counted
  // once per pair of drivers: the free basis functions of one driver have
  // the same free control points.
  size_t SharedSize(uint32_t f, uint32_t f2);
  // Whether f's block is built: it has free unknowns (a table's rest key
  // alone has none) and the cache does not hold it.
  bool Built(uint32_t f) const {
    const int32_t b = block_of_function_[f];
    return b >= 0 && !out_.blocks_[size_t(b)].cached;
  }
  // The distinct basis functions of a block's unknowns.
  std::vector<uint32_t> FunctionsOf(const Block& block) const;
  // Visits the block's data-term entries column by column: emit(local row,
  // value), then end_column(column, entries so far). After SumMoments, once
  // per block: it advances each moment's read cursor (cursor_, next_).
  template <typename Emit, typename EndColumn>
  void ReadDataTerm(const Block& block, Emit&& emit, EndColumn&& end_column);
  // At most 9 entries per shared control-point pair of the block's basis
  // functions (its partners' shared patterns).
  size_t BlockBound(const Block& block) const;
  // A block's moments, once read (each pair's belongs to one block).
  void FreeMoments(const Block& block);
  // A regularisation term's columns of one block: its unknowns keep their
  // order and no entry couples two blocks, so the columns copy over.
  Eigen::SparseMatrix<double> Extract(const Eigen::SparseMatrix<double>& m, const Block& block) const;
  std::string ScaleText(double data, double smooth, double key) const {
    char text[96];
    std::snprintf(text, sizeof text, "|%a|%a|%a|%d", data, smooth, key, int(couple_keys_));
    return std::string(text);
  }
  // The assembly's own scales, when none were given: the mean diagonals of
  // the data term and of the smoothness terms (when built).
  void SetScales(const Eigen::SparseMatrix<double>* smooth, const Eigen::SparseMatrix<double>* key);

  const FfdProblem& p_;
  const FfdProblem::Geometry& g_;
  const uint32_t P_, F_;
  const size_t n_;  // free coefficients: the unknowns
  const std::span<const uint8_t> use_;
  const bool couple_keys_;
  const FfdScales* const scales_;
  FfdNormalEquations& out_;
  std::vector<int64_t> slot_;  // per coefficient: its unknown, or -1 when fixed

  // FindPartners.
  std::vector<std::vector<uint32_t>> active_;    // per used example, f with alpha_ef != 0
  std::vector<std::vector<uint32_t>> touching_;  // per f, the used examples activating it
  std::vector<std::vector<std::pair<uint32_t, size_t>>> partners_;  // per f: (f2 >= f, shared size)
  std::vector<uint8_t> any_free_;  // per f
  std::map<std::pair<uint32_t, uint32_t>, std::array<size_t, 2>> shared_by_drivers_;  // {f != f2, f == f2}
  // SplitIntoBlocks.
  std::vector<int32_t> block_of_function_;  // per f: its block, or -1 (no free unknown)
  std::vector<uint32_t> local_;             // per unknown: its index in its block
  // SumMoments, and the data term's reading of them.
  std::vector<std::vector<double>> moments_;
  std::vector<std::vector<uint32_t>> moment_of_;  // parallel to partners_
  Eigen::VectorXd rhs_;
  std::vector<double> column_diagonal_;  // summed in column order (SetScales): as one sum
  std::vector<size_t> cursor_, next_;
  std::vector<int64_t> cursor_cp_;
};

size_t FfdAssembly::SharedSize(uint32_t f, uint32_t f2) {
  if (!any_free_[f] || !any_free_[f2]) return 0;
  const std::pair<uint32_t, uint32_t> key{p_.driver_of_[f], p_.driver_of_[f2]};
  auto it = shared_by_drivers_.find(key);
  if (it == shared_by_drivers_.end()) {
    std::array<size_t, 2> count{0, 0};
    if (key.first == key.second) {
      ForEachShared(f, f, [&](uint32_t, uint32_t) { ++count[1]; });
      // Distinct functions of one driver: both orders of every pair.
      for (uint32_t k2 = 0; k2 < P_; ++k2)
        if (Has(f, k2))
          for (uint32_t x = g_.nb_start[k2]; x < g_.nb_start[k2 + 1]; ++x) count[0] += Has(f, g_.nb_cp[x]);
    } else {
      ForEachShared(f, f2, [&](uint32_t, uint32_t) { ++count[0]; });
      count[1] = count[0];
    }
    it = shared_by_drivers_.emplace(key, count).first;
  }
  return it->second[f == f2 ? 1 : 0];
}

void FfdAssembly::FindPartners() {
  // Co-active pairs (f <= f2): some used example activates both.
  active_.assign(g_.E, {});
  touching_.assign(F_, {});
  std::vector<std::vector<uint32_t>> coactive(F_);  // per f, the f2 >= f co-active with it
  for (uint32_t e = 0; e < g_.E; ++e) {
    if (!use_.empty() && !use_[e]) continue;
    for (uint32_t f = 0; f < F_; ++f)
      if (p_.activations_[size_t(e) * F_ + f] != 0) {
        active_[e].push_back(f);
        touching_[f].push_back(e);
      }
    for (size_t x = 0; x < active_[e].size(); ++x)
      for (size_t y = x; y < active_[e].size(); ++y) coactive[active_[e][x]].push_back(active_[e][y]);
  }
  // Of those, the pairs whose shared pattern is not empty.
  any_free_.assign(F_, 0);
  for (size_t i = 0; i < n_; ++i) any_free_[p_.free_index_[i] / (3 * P_)] = 1;
  partners_.assign(F_, {});
  for (uint32_t f = 0; f < F_; ++f) {
    std::vector<uint32_t>& c = coactive[f];
    std::sort(c.begin(), c.end());
    c.erase(std::unique(c.begin(), c.end()), c.end());
    for (uint32_t f2 : c)
      if (const size_t size = SharedSize(f, f2); size > 0) partners_[f].push_back({f2, size});
    std::vector<uint32_t>().swap(c);
  }
}

void FfdAssembly::SplitIntoBlocks() {
  // Basis functions that couple (partners, or keys coupled by key
  // smoothness) solve together: union-find over f.
  std::vector<uint32_t> parent(F_);
  for (uint32_t f = 0; f < F_; ++f) parent[f] = f;
  auto root = [&](uint32_t f) {
    while (parent[f] != f) f = parent[f] = parent[parent[f]];
    return f;
  };
  auto unite = [&](uint32_t a, uint32_t b) { parent[root(a)] = root(b); };
  for (uint32_t f = 0; f < F_; ++f)
    for (const auto& [f2, size] : partners_[f]) unite(f, f2);
  if (couple_keys_) {
    uint32_t first = 0;
    for (const runtime::Driver& d : p_.drivers_) {
      const uint32_t count = runtime::DriverBasisCount(d);
      if (count >= 3)
        for (uint32_t b = first + 1; b < first + count; ++b) unite(b, first);
      first += count;
    }
  }
  // A block per root with free unknowns, in the order of its first unknown.
  std::vector<int32_t> block_of_root(F_, -1);
  local_.assign(n_, 0);
  for (size_t i = 0; i < n_; ++i) {
    const uint32_t r = root(p_.free_index_[i] / (3 * P_));
    if (block_of_root[r] < 0) {
      block_of_root[r] = int32_t(out_.blocks_.size());
      out_.blocks_.emplace_back();
    }
    Block& block = out_.blocks_[size_t(block_of_root[r])];
    local_[i] = uint32_t(block.unknowns.size());
    block.unknowns.push_back(uint32_t(i));
  }
  block_of_function_.resize(F_);
  for (uint32_t f = 0; f < F_; ++f) block_of_function_[f] = block_of_root[root(f)];
}

std::vector<uint32_t> FfdAssembly::FunctionsOf(const Block& block) const {
  std::vector<uint32_t> functions;
  for (uint32_t i : block.unknowns) functions.push_back(p_.free_index_[i] / (3 * P_));
  functions.erase(std::unique(functions.begin(), functions.end()), functions.end());
  return functions;
}

void FfdAssembly::SignBlocks(const FfdSolutionCache* reuse) {
  // What a block's solution depends on, in terms that do not change between
  // folds (driver position and key value, not basis index; example indices;
  // the scales, appended once known).
  for (Block& block : out_.blocks_) {
    std::vector<uint32_t> examples;
    for (uint32_t f : FunctionsOf(block)) {
      uint32_t d = 0, first = 0;
      while (first + runtime::DriverBasisCount(p_.drivers_[d]) <= f) first += runtime::DriverBasisCount(p_.drivers_[d++]);
      block.signature += std::to_string(d) + ":";
      if (p_.drivers_[d].model == runtime::DriverModel::kTable) {
        uint32_t bits;
        std::memcpy(&bits, &p_.keys_[p_.drivers_[d].key_offset + (f - first)], 4);
        block.signature += std::to_string(bits) + ",";
      } else {
        block.signature += "linear,";
      }
      examples.insert(examples.end(), touching_[f].begin(), touching_[f].end());
    }
    std::sort(examples.begin(), examples.end());
    examples.erase(std::unique(examples.begin(), examples.end()), examples.end());
    block.signature += "|";
    for (uint32_t e : examples) block.signature += std::to_string(e) + ",";
  }
  if (scales_ == nullptr) return;  // SetScales appends the assembly's own
  const std::string text = ScaleText(scales_->data, scales_->smooth, scales_->key);
  for (Block& block : out_.blocks_) {
    block.signature += text;
    block.cached = reuse != nullptr && reuse->blocks.count(block.signature) > 0;
  }
}

uint64_t FfdAssembly::Structure(bool reusing) const {
  // The lattice's pattern, the free coefficients, the coupled pairs and
  // their shared patterns' sizes, and the regularisation's values (the
  // keys), by FNV-1a over the words.
  uint64_t h = 14695981039346656037ull;
  auto mix = [&](uint64_t word) { h = (h ^ word) * 1099511628211ull; };
  auto mix_all = [&](const auto& values) {
    mix(values.size());
    for (const auto v : values) mix(uint64_t(v));
  };
  mix(P_), mix(couple_keys_), mix(reusing);
  mix_all(p_.free_index_), mix_all(g_.nb_start), mix_all(g_.nb_cp);
  // The keys set the key smoothness's values (their spacing).
  for (const float key : p_.keys_) {
    uint32_t bits;
    std::memcpy(&bits, &key, 4);
    mix(bits);
  }
  for (uint32_t f = 0; f < F_; ++f) {
    mix(partners_[f].size());
    for (const auto& [f2, size] : partners_[f]) mix(f2), mix(size);
  }
  for (const Block& block : out_.blocks_) mix_all(block.unknowns);
  return h;
}

size_t FfdAssembly::EstimatedBytes() const {
  // Per shared pattern entry 6 moment values, and up to 9 matrix entries
  // (index and value, then the data term's values on the pattern and their
  // refill positions, and the largest block's copy while it factorises).
  size_t entries = 0;
  for (uint32_t f = 0; f < F_; ++f)
    if (Built(f))
      for (const auto& [f2, size] : partners_[f]) entries += size;
  const size_t nonzeros = 9 * entries;
  return entries * 6 * sizeof(double) + nonzeros * (2 * (sizeof(double) + sizeof(int)) + sizeof(double) + sizeof(int));
}

void FfdAssembly::SumMoments() {
  // For every coupled pair (f <= f2) of built blocks, 6 values per shared
  // pattern entry, in visiting order.
  moment_of_.assign(F_, {});
  for (uint32_t f = 0; f < F_; ++f) {
    moment_of_[f].assign(partners_[f].size(), UINT32_MAX);
    if (!Built(f)) continue;
    for (size_t p = 0; p < partners_[f].size(); ++p) {
      moment_of_[f][p] = uint32_t(moments_.size());
      moments_.emplace_back(6 * partners_[f][p].second, 0.0);
    }
  }
  std::vector<uint32_t> pair_slots;  // only when the Gram matrices are not cached
  std::vector<double> gram_scratch;
  rhs_ = Eigen::VectorXd::Zero(Eigen::Index(n_));
  for (uint32_t e = 0; e < g_.E; ++e) {
    if (active_[e].empty()) continue;
    bool any_built = false;
    for (uint32_t f : active_[e]) any_built = any_built || Built(f);
    if (!any_built) continue;
    const double* alpha = &p_.activations_[size_t(e) * F_];
    const double* gram = nullptr;
    if (!g_.gram.empty()) {
      gram = g_.gram[e].data();
    } else {
      if (pair_slots.empty()) g_.PairSlots(&pair_slots);
      g_.ComputeGram(e, pair_slots, &gram_scratch);
      gram = gram_scratch.data();
    }
    // Pairs in parallel: each writes only its own moment.
    std::vector<std::pair<uint32_t, size_t>> work;  // (f, partner index)
    for (uint32_t f : active_[e]) {
      if (!Built(f)) continue;
      for (size_t p = 0; p < partners_[f].size(); ++p)
        if (alpha[partners_[f][p].first] != 0) work.push_back({f, p});
    }
#pragma omp parallel for schedule(dynamic, 4)
    for (int64_t w = 0; w < int64_t(work.size()); ++w) {
      const uint32_t f = work[w].first, f2 = partners_[f][work[w].second].first;
      const double weight = alpha[f] * alpha[f2];
      double* dst = moments_[moment_of_[f][work[w].second]].data();
      ForEachShared(f, f2, [&](uint32_t, uint32_t x) {
        const double* src = gram + size_t(6) * g_.nb_slot[x];
        for (int q = 0; q < 6; ++q) dst[q] += weight * src[q];
        dst += 6;
      });
    }
    for (uint32_t f : active_[e])
      for (uint32_t k = 0; k < P_; ++k)
        for (uint32_t a = 0; a < 3; ++a) {
          const int64_t row = slot_[(size_t(f) * P_ + k) * 3 + a];
          if (row >= 0) rhs_[row] -= alpha[f] * g_.projected[(size_t(e) * P_ + k) * 3 + a];
        }
  }
  column_diagonal_.assign(n_, 0.0);
  cursor_.assign(moments_.size(), 0);
  next_.assign(moments_.size(), 0);
  cursor_cp_.assign(moments_.size(), -1);
}

// Each block's data term, the lower triangle in compressed columns over its
// own unknowns (rows ascending): for column (f', k', b), rows (f >= f', k
// neighbour of k', a), row >= column; no entry couples two blocks, and each
// pair's moment belongs to one block, so blocks read in parallel. Each
// pair's moment is read in its visiting order: `cursor_` is where the
// current k' starts in it.
template <typename Emit, typename EndColumn>
void FfdAssembly::ReadDataTerm(const Block& block, Emit&& emit, EndColumn&& end_column) {
  assert(cursor_.size() == moments_.size());
  size_t count = 0;
  for (size_t c = 0; c < block.unknowns.size(); ++c) {
    const size_t col = block.unknowns[c];
    const uint32_t ci = p_.free_index_[col];
    const uint32_t b = ci % 3, k2 = (ci / 3) % P_, f2 = ci / (3 * P_);
    for (size_t p = 0; p < partners_[f2].size(); ++p) {
      const uint32_t f = partners_[f2][p].first, m = moment_of_[f2][p];
      if (cursor_cp_[m] != int64_t(k2)) {
        cursor_[m] = next_[m];
        cursor_cp_[m] = k2;
      }
      size_t at = cursor_[m];
      const double* mv = moments_[m].data();
      for (uint32_t x = g_.nb_start[k2]; x < g_.nb_start[k2 + 1]; ++x) {
        const uint32_t k = g_.nb_cp[x];
        if ((f == f2 && k < k2) || !Has(f, k)) continue;
        const double* sv = mv + 6 * at++;
        for (uint32_t a = (f == f2 && k == k2) ? b : 0; a < 3; ++a) {
          const int64_t row = slot_[(size_t(f) * P_ + k) * 3 + a];
          if (row < 0) continue;
          if (size_t(row) == col) column_diagonal_[col] = sv[kPairIndex[a][b]];
          emit(local_[size_t(row)], sv[kPairIndex[a][b]]);
          ++count;
        }
      }
      next_[m] = at;
    }
    end_column(c, count);
  }
}

size_t FfdAssembly::BlockBound(const Block& block) const {
  size_t bound = 0;
  for (uint32_t f : FunctionsOf(block))
    for (const auto& [f2, size] : partners_[f]) bound += 9 * size;
  return bound;
}

void FfdAssembly::FreeMoments(const Block& block) {
  for (uint32_t i : block.unknowns)
    for (const uint32_t m : moment_of_[p_.free_index_[i] / (3 * P_)])
      if (m != UINT32_MAX) std::vector<double>().swap(moments_[m]);
}

Eigen::SparseMatrix<double> FfdAssembly::Extract(const Eigen::SparseMatrix<double>& m, const Block& block) const {
  const Eigen::Index size = Eigen::Index(block.unknowns.size());
  Eigen::SparseMatrix<double> sub(size, size);
  size_t count = 0;
  for (uint32_t i : block.unknowns) count += size_t(m.outerIndexPtr()[i + 1] - m.outerIndexPtr()[i]);
  sub.resizeNonZeros(Eigen::Index(count));
  int fill = 0;
  for (Eigen::Index c = 0; c < size; ++c) {
    sub.outerIndexPtr()[c] = fill;
    const uint32_t i = block.unknowns[size_t(c)];
    for (int x = m.outerIndexPtr()[i]; x < m.outerIndexPtr()[i + 1]; ++x) {
      sub.innerIndexPtr()[fill] = int(local_[size_t(m.innerIndexPtr()[x])]);
      sub.valuePtr()[fill++] = m.valuePtr()[x];
    }
  }
  sub.outerIndexPtr()[size] = fill;
  return sub;
}

void FfdAssembly::SetScales(const Eigen::SparseMatrix<double>* smooth, const Eigen::SparseMatrix<double>* key) {
  if (scales_ != nullptr || n_ == 0) return;
  double diagonal_sum = 0;
  for (const double d : column_diagonal_) diagonal_sum += d;
  out_.data_scale_ = diagonal_sum / double(n_);
  if (smooth != nullptr) out_.smooth_scale_ = smooth->diagonal().sum() / double(n_);
  if (key != nullptr) out_.key_scale_ = key->diagonal().sum() / double(n_);
  const std::string text = ScaleText(out_.data_scale_, out_.smooth_scale_, out_.key_scale_);
  for (Block& block : out_.blocks_) block.signature += text;
}

void FfdAssembly::Refill(FfdNormalEquations* previous) {
  // The values go where the last assembly put them (Block::data_target);
  // the regularisation's positions and the symbolic factor stay.
#pragma omp parallel for schedule(dynamic, 1)
  for (int64_t b = 0; b < int64_t(out_.blocks_.size()); ++b) {
    Block& block = previous->blocks_[size_t(b)];
    block.data.assign(size_t(block.matrix.nonZeros()), 0.0);
    size_t y = 0;
    ReadDataTerm(
        out_.blocks_[size_t(b)], [&](uint32_t, double value) { block.data[size_t(block.data_target[y++])] = value; },
        [](size_t, size_t) {});
    FreeMoments(block);
    for (size_t i = 0; i < block.unknowns.size(); ++i) block.rhs[Eigen::Index(i)] = rhs_[block.unknowns[block.order[i]]];
  }
  SetScales(nullptr, nullptr);
  for (size_t b = 0; b < out_.blocks_.size(); ++b) {
    previous->blocks_[b].signature = std::move(out_.blocks_[b].signature);
    out_.blocks_[b] = std::move(previous->blocks_[b]);
  }
  out_.refilled_ = true;
}

void FfdAssembly::BuildBlocks() {
  // Every block taken from the cache (a fold that leaves out no block's
  // example): nothing to build. Only with `scales` given, so none to set.
  if (std::all_of(out_.blocks_.begin(), out_.blocks_.end(), [](const Block& block) { return block.cached; })) return;
  std::vector<Eigen::Triplet<double>> lattice_terms, key_terms;
  p_.SmoothnessTriplets(slot_, &lattice_terms, couple_keys_ ? &key_terms : nullptr);
  Eigen::SparseMatrix<double> smooth{Eigen::Index(n_), Eigen::Index(n_)}, key{Eigen::Index(n_), Eigen::Index(n_)};
  smooth.setFromTriplets(lattice_terms.begin(), lattice_terms.end());
  key.setFromTriplets(key_terms.begin(), key_terms.end());
  std::vector<Eigen::Triplet<double>>().swap(lattice_terms);
  std::vector<Eigen::Triplet<double>>().swap(key_terms);

  // Each built block's matrix is stored in its band order (Block::order):
  // by control point along the lattice's longest axis first, then the next,
  // so that a control point couples only with the few slabs its basis
  // overlaps (a cubic B-spline: three either side), and factorised in that
  // order as it stands. On a 4x16x4 B-spline table AMD's factor held 13.8M
  // non-zeros (89% dense) against the band's 6.5M; and a matrix already in
  // its factorisation order is factorised with no permuted copy (CHOLMOD
  // transposes a lower triangle twice per factorisation to permute it).
  std::array<uint32_t, 3> axes = {0, 1, 2};  // slowest first
  std::stable_sort(axes.begin(), axes.end(), [&](uint32_t x, uint32_t y) { return g_.grid[x] > g_.grid[y]; });
  auto band_key = [&](uint32_t i) {
    const uint32_t c = p_.free_index_[i], a = c % 3, k = (c / 3) % P_, f = c / (3 * P_);
    const uint32_t xyz[3] = {k % g_.grid[0], (k / g_.grid[0]) % g_.grid[1], k / (g_.grid[0] * g_.grid[1])};
    return std::tuple(xyz[axes[0]], xyz[axes[1]], xyz[axes[2]], f, a);
  };
#pragma omp parallel for schedule(dynamic, 1)
  for (int64_t b = 0; b < int64_t(out_.blocks_.size()); ++b) {
    Block& block = out_.blocks_[size_t(b)];
    if (block.cached) continue;
    std::vector<uint32_t>& order = block.order;
    order.resize(block.unknowns.size());
    for (size_t x = 0; x < order.size(); ++x) order[x] = uint32_t(x);
    std::stable_sort(order.begin(), order.end(), [&](uint32_t x, uint32_t y) {
      return band_key(block.unknowns[x]) < band_key(block.unknowns[y]);
    });
    // Straight into the matrix's arrays, sized by the bound and trimmed.
    Eigen::SparseMatrix<double> d(Eigen::Index(block.unknowns.size()), Eigen::Index(block.unknowns.size()));
    d.resizeNonZeros(Eigen::Index(BlockBound(block)));
    int* d_outer = d.outerIndexPtr();
    int* d_inner = d.innerIndexPtr();
    double* d_values = d.valuePtr();
    size_t fill = 0;
    d_outer[0] = 0;
    ReadDataTerm(
        block,
        [&](uint32_t row, double value) {
          d_inner[fill] = int(row);
          d_values[fill++] = value;
        },
        [&](size_t c, size_t count) { d_outer[c + 1] = int(count); });
    d.data().resize(Eigen::Index(fill));
    FreeMoments(block);
    FfdNormalEquations::MergeTerms(d, Extract(smooth, block), Extract(key, block), &block);
    FfdNormalEquations::PermuteToOrder(&block);
    block.rhs.resize(Eigen::Index(block.unknowns.size()));
    for (size_t i = 0; i < block.unknowns.size(); ++i) block.rhs[Eigen::Index(i)] = rhs_[block.unknowns[order[i]]];
  }
  SetScales(&smooth, &key);
}

Status FfdProblem::Assemble(std::span<const uint8_t> use, bool couple_keys, FfdNormalEquations* out,
                            const FfdScales* scales, const FfdSolutionCache* reuse, size_t byte_limit) const {
  if (!g_) return Status::Error("FFD fit: the problem was not built");
  if (reuse != nullptr && scales == nullptr)
    return Status::Error("FFD fit: reusing solved blocks needs the scales they were solved with");
  FfdNormalEquations previous = std::move(*out);  // refilled below if its structure is this one's
  *out = FfdNormalEquations{};
  // Only its structure is needed: its values go before the new ones are summed.
  previous.ReleaseFactorValues();
  for (FfdNormalEquations::Block& block : previous.blocks_) std::vector<double>().swap(block.data);
  out->free_index_ = free_index_;
  out->coefficient_count_ = free_.size();
  out->couple_keys_ = couple_keys;
  out->reuse_ = reuse;
  if (scales != nullptr) {
    out->data_scale_ = scales->data;
    out->smooth_scale_ = scales->smooth;
    out->key_scale_ = scales->key;
  }

  FfdAssembly assembly(*this, use, couple_keys, scales, out);
  assembly.FindPartners();
  assembly.SplitIntoBlocks();
  assembly.SignBlocks(reuse);
  // Equal to `previous`'s structure, block for block: refilled.
  out->structure_ = assembly.Structure(reuse != nullptr);
  bool refill = reuse == nullptr && previous.structure_ == out->structure_ &&
                previous.blocks_.size() == out->blocks_.size();
  for (size_t b = 0; refill && b < out->blocks_.size(); ++b)
    refill = previous.blocks_[b].unknowns == out->blocks_[b].unknowns && !previous.blocks_[b].cached &&
             !previous.blocks_[b].order.empty();
  if (refill && scales == nullptr) {
    out->smooth_scale_ = previous.smooth_scale_;  // the regularisation's own: structural
    out->key_scale_ = previous.key_scale_;
  }
  // The memory estimate, before anything large is allocated.
  out->estimated_bytes_ = assembly.EstimatedBytes();
  if (out->estimated_bytes_ > byte_limit) {
    out->over_limit_ = true;
    return Status::Ok();
  }
  assembly.SumMoments();
  if (refill) assembly.Refill(&previous);
  else assembly.BuildBlocks();
  return Status::Ok();
}

// CHOLMOD's supernodal factorisation opens OpenMP regions of its own (4
// threads, compiled into Debian's library). Inside an active region of ours
// they run serially (one active level); with no active region around them
// (one thread, or a team of one) each call started threads of its own that
// spun against ours: a one-thread default fit took 24 s instead of 10.
// Then this makes them serial too. Only one thread runs when no region is
// active, so the process-wide setting cannot race.
template <typename Body>
void WithCholmodSerial(Body&& body) {
  if (omp_get_active_level() > 0) return body();
  const int levels = omp_get_max_active_levels();
  omp_set_max_active_levels(0);
  body();
  omp_set_max_active_levels(levels);
}

// CHOLMOD's supernodal Cholesky (dense BLAS-3 kernels on the supernodes: the
// blocks of small lattices are nearly dense), the better of AMD's order and
// the block's band order (Assemble), quiet; the
// symbolic factor's size is visible after analyzePattern. Simplicial under
// an address-space limit that leaves BLAS no room (BlasHasRoom).
struct FfdNormalEquations::Factor : Eigen::CholmodSupernodalLLT<Eigen::SparseMatrix<double>, Eigen::Lower> {
  Factor() {
    if (BlasHasRoom()) SingleThreadedBlas();
    else cholmod().supernodal = CHOLMOD_SIMPLICIAL;
    cholmod().print = 0;
    cholmod().nmethods = 1;
  }
  // The matrix is in its band order already (Assemble): that order as it
  // stands (natural, not postordered, which would permute it again: no
  // permuted copy per factorisation), or AMD's (postordered) where it fills
  // less, as on the whole character's regions (a band-only analysis held
  // 746 MB against 386 MB on the Cesium Man walk, measured). AMD is not
  // tried when the band's factor holds under kBandFill times the matrix's
  // non-zeros: a B-spline lattice's band (2.2 on twist-arm's 4x16x4 table
  // blocks, where AMD's was 4.7) or a dense block, which no order thins.
  static constexpr double kBandFill = 3;
  void AnalyzePattern(const Eigen::SparseMatrix<double>& matrix) {
    if (m_cholmodFactor != nullptr) {
      cholmod_free_factor(&m_cholmodFactor, &cholmod());
      m_cholmodFactor = nullptr;
    }
    cholmod_sparse A = Eigen::viewAsCholmod(matrix.selfadjointView<Eigen::Lower>());
    cholmod().method[0].ordering = CHOLMOD_NATURAL;
    cholmod().postorder = 0;
    cholmod_factor* band = cholmod_analyze(&A, &cholmod());
    const double band_fill = band != nullptr ? cholmod().lnz : INFINITY;
    flops = band != nullptr ? cholmod().fl : 0;
    if (band_fill < kBandFill * double(matrix.nonZeros())) {
      m_cholmodFactor = band;
    } else {
      AnalyzeAmd(A, band, band_fill);
    }
    m_isInitialized = true;
    m_info = m_cholmodFactor != nullptr ? Eigen::Success : Eigen::NumericalIssue;
    m_analysisIsOk = m_cholmodFactor != nullptr;
    m_factorizationIsOk = false;
  }
  void AnalyzeAmd(cholmod_sparse& A, cholmod_factor* band, double band_fill) {
    cholmod().method[0].ordering = CHOLMOD_AMD;
    cholmod().postorder = 1;
    cholmod_factor* amd = cholmod_analyze(&A, &cholmod());
    const double amd_fill = amd != nullptr ? cholmod().lnz : INFINITY;
    if (amd_fill < band_fill) {
      std::swap(band, amd);
      flops = cholmod().fl;
    }
    if (amd != nullptr) cholmod_free_factor(&amd, &cholmod());
    m_cholmodFactor = band;
  }
  // Frees the numeric factor, keeping the symbolic one (the next factorize
  // needs no analysis).
  void ReleaseValues() {
    if (m_cholmodFactor != nullptr && m_factorizationIsOk) {
      cholmod_change_factor(CHOLMOD_PATTERN, m_cholmodFactor->is_ll, m_cholmodFactor->is_super, true, true,
                            m_cholmodFactor, &cholmod());
      m_factorizationIsOk = false;
    }
  }
  // CHOLMOD's count of the floating-point operations one numeric
  // factorisation in the chosen order takes (from the analysis).
  double flops = 0;
  size_t symbolic_nonzeros() const {
    if (m_cholmodFactor == nullptr) return 0;
    return size_t(m_cholmodFactor->is_super ? m_cholmodFactor->xsize : m_cholmodFactor->nzmax);
  }
};

void FfdNormalEquations::ReleaseFactorValues() {
  for (Block& block : blocks_)
    if (block.factor) block.factor->ReleaseValues();
}

FfdNormalEquations::FfdNormalEquations() = default;
FfdNormalEquations::~FfdNormalEquations() = default;
FfdNormalEquations::FfdNormalEquations(FfdNormalEquations&&) noexcept = default;
FfdNormalEquations& FfdNormalEquations::operator=(FfdNormalEquations&&) noexcept = default;

size_t FfdNormalEquations::nonzeros() const {
  size_t count = 0;
  for (const Block& b : blocks_) count += size_t(b.matrix.nonZeros());
  return count;
}

size_t FfdNormalEquations::factor_nonzeros() const {
  size_t count = 0;
  for (const Block& b : blocks_)
    if (b.factor) count += b.factor->symbolic_nonzeros();
  return count;
}

double FfdNormalEquations::factor_flops() const {
  double count = 0;
  for (const Block& b : blocks_)
    if (b.factor) count += b.factor->flops;
  return count;
}

Status FfdNormalEquations::Analyze() {
  for (Block& b : blocks_) {
    if (b.cached || b.factor) continue;
    b.factor = std::make_unique<Factor>();
    WithCholmodSerial([&] { b.factor->AnalyzePattern(b.matrix); });
    if (b.factor->info() != Eigen::Success) return Status::Error("FFD normal equations: symbolic factorisation failed");
  }
  return Status::Ok();
}

size_t FfdNormalEquations::bytes() const {
  if (over_limit_) return estimated_bytes_;
  const size_t per_nonzero = sizeof(double) + sizeof(int);
  // Per block: the matrix, the data term's values and where a refill writes
  // them, the regularisation's positions and values, and the factor; while
  // a block factorises, the factoriser's permuted copy of the matrix.
  size_t total = 0, largest = 0;
  for (const Block& b : blocks_) {
    const size_t nnz = size_t(b.matrix.nonZeros());
    total += nnz * per_nonzero + b.data.size() * sizeof(double) +
             (b.diagonal.size() + b.data_target.size()) * sizeof(int) +
             (b.smooth.size() + b.key.size()) * sizeof(std::pair<int, double>) +
             (b.factor ? b.factor->symbolic_nonzeros() * sizeof(double) : 0);
    largest = std::max(largest, nnz * per_nonzero);
  }
  return total + largest;
}

FfdNormalEquations::Weights FfdNormalEquations::WeightsOf(const FfdRegularization& r) const {
  Weights w;
  w.ridge = r.ridge * data_scale_;
  if (r.smoothness > 0 && smooth_scale_ > 0) w.smooth = r.smoothness * data_scale_ / smooth_scale_;
  if (r.key_smoothness > 0 && key_scale_ > 0) w.key = r.key_smoothness * data_scale_ / key_scale_;
  return w;
}

namespace {
std::string RegularizationText(const FfdRegularization& r) {
  char text[96];
  std::snprintf(text, sizeof text, "%a|%a|%a", r.ridge, r.smoothness, r.key_smoothness);
  return text;
}
}  // namespace

Status FfdNormalEquations::Solve(const FfdRegularization& regularization, std::vector<double>* coefficients,
                                 FfdSolutionCache* store) {
  coefficients->assign(coefficient_count_, 0.0);
  if (over_limit_) return Status::Error("FFD normal equations were not assembled: over the memory limit");
  if (unknowns() == 0) return Status::Ok();
  // No example moves the drivers: zero is optimal.
  if (!(data_scale_ > 0)) return Status::Ok();
  if (regularization.key_smoothness > 0 && !couple_keys_)
    return Status::Error("FFD normal equations were assembled without key smoothness terms");
  const Weights w = WeightsOf(regularization);
  const std::string reg_text = RegularizationText(regularization);
  // Blocks are independent: one per thread (serial inside an outer parallel
  // region, such as the selection's folds).
  std::vector<Eigen::VectorXd> solutions(blocks_.size());
  std::vector<Status> status(blocks_.size(), Status::Ok());
#pragma omp parallel for schedule(dynamic, 1)
  for (int64_t i = 0; i < int64_t(blocks_.size()); ++i) {
    Block& b = blocks_[size_t(i)];
    Eigen::VectorXd& solution = solutions[size_t(i)];
    if (b.cached) {
      const auto& by_reg = reuse_->blocks.at(b.signature);
      const auto it = by_reg.find(reg_text);
      if (it == by_reg.end() || it->second.size() != b.unknowns.size()) {
        status[size_t(i)] = Status::Error("FFD normal equations: a reused block has no solution for this regularisation");
        continue;
      }
      solution = Eigen::Map<const Eigen::VectorXd>(it->second.data(), Eigen::Index(it->second.size()));
      continue;
    }
    if (!b.factor) {
      b.factor = std::make_unique<Factor>();
      WithCholmodSerial([&] { b.factor->AnalyzePattern(b.matrix); });
    }
    double* values = b.matrix.valuePtr();
    std::copy(b.data.begin(), b.data.end(), values);
    for (const int at : b.diagonal) values[at] += w.ridge;
    for (const auto& [at, value] : b.smooth) values[at] += w.smooth * value;
    for (const auto& [at, value] : b.key) values[at] += w.key * value;
    WithCholmodSerial([&] { b.factor->factorize(b.matrix); });
    if (b.factor->info() == Eigen::Success) {
      WithCholmodSerial([&] { solution = b.factor->solve(b.rhs); });
    } else {
      // Rounding made the matrix indefinite: LDLT pivots through it.
      Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Lower, Eigen::AMDOrdering<int>> ldlt(b.matrix);
      if (ldlt.info() != Eigen::Success) {
        status[size_t(i)] = Status::Error("FFD normal equations could not be factorised");
        continue;
      }
      solution = ldlt.solve(b.rhs);
    }
    if (!solution.allFinite()) status[size_t(i)] = Status::Error("FFD solve produced non-finite coefficients");
    // Back from the matrix's order to the unknowns' (the cache's).
    Eigen::VectorXd ascending(solution.size());
    for (Eigen::Index x = 0; x < solution.size(); ++x) ascending[Eigen::Index(b.order[size_t(x)])] = solution[x];
    solution = std::move(ascending);
  }
  for (size_t i = 0; i < blocks_.size(); ++i) {
    SKINFFD_RETURN_IF_ERROR(status[i]);
    const Block& b = blocks_[i];
    for (size_t x = 0; x < b.unknowns.size(); ++x)
      (*coefficients)[free_index_[b.unknowns[x]]] = solutions[i][Eigen::Index(x)];
    if (store != nullptr && !b.cached)
      store->blocks[b.signature][reg_text].assign(solutions[i].data(), solutions[i].data() + solutions[i].size());
  }
  return Status::Ok();
}

Status FfdNormalEquations::SolveDense(const FfdRegularization& regularization,
                                      std::vector<double>* coefficients) const {
  coefficients->assign(coefficient_count_, 0.0);
  const Eigen::Index n = Eigen::Index(unknowns());
  if (n == 0 || !(data_scale_ > 0)) return Status::Ok();
  const Weights w = WeightsOf(regularization);
  Eigen::MatrixXd N = Eigen::MatrixXd::Zero(n, n);
  Eigen::VectorXd rhs(n);
  for (const Block& b : blocks_) {
    if (b.cached) return Status::Error("FFD normal equations: the dense reference needs every block assembled");
    std::vector<double> values = b.data;
    for (const auto& [at, value] : b.smooth) values[size_t(at)] += w.smooth * value;
    for (const auto& [at, value] : b.key) values[size_t(at)] += w.key * value;
    // The matrix's index x is unknown b.unknowns[b.order[x]]; both triangles
    // (the order need not keep the lower one lower).
    auto unknown = [&](Eigen::Index x) { return b.unknowns[b.order[size_t(x)]]; };
    for (Eigen::Index col = 0; col < b.matrix.outerSize(); ++col)
      for (Eigen::Index x = b.matrix.outerIndexPtr()[col]; x < b.matrix.outerIndexPtr()[col + 1]; ++x) {
        const uint32_t r = unknown(b.matrix.innerIndexPtr()[x]), c = unknown(col);
        N(r, c) = N(c, r) = values[size_t(x)];
      }
    for (size_t i = 0; i < b.unknowns.size(); ++i) rhs[unknown(Eigen::Index(i))] = b.rhs[Eigen::Index(i)];
  }
  N.diagonal().array() += w.ridge;
  const Eigen::LLT<Eigen::MatrixXd, Eigen::Lower> llt(N);
  if (llt.info() != Eigen::Success) return Status::Error("FFD normal equations could not be factorised (dense)");
  const Eigen::VectorXd solution = llt.solve(rhs);
  for (Eigen::Index f = 0; f < n; ++f) (*coefficients)[free_index_[size_t(f)]] = solution[f];
  return Status::Ok();
}

Status FfdProblem::SolveExact(const FfdRegularization& regularization, std::vector<double>* coefficients,
                              std::span<const uint8_t> use, FfdNormalEquations* normal) const {
  FfdNormalEquations local;
  if (normal == nullptr) normal = &local;
  SKINFFD_RETURN_IF_ERROR(Assemble(use, regularization.key_smoothness > 0, normal));
  return normal->Solve(regularization, coefficients);
}

std::vector<GoldenStage> FfdProblem::SolveGolden(uint32_t sweeps, double relative_tolerance) const {
  std::vector<GoldenStage> stages;
  const double tolerance = relative_tolerance * bracket_;
  const std::vector<double>& residual0 = g_->residual0;

  // Searches coefficient i given the residual r of the current coefficients c.
  auto search = [&](uint32_t i, const std::vector<double>& r, double current, uint32_t* evaluations) {
    auto objective = [&](double t) {
      const double delta = t - current;
      // Only vertices the column touches change; the rest of the sum is constant
      // and does not move the minimum, so it is left out.
      double changed = 0;
      ForEachColumnEntry(i, [&](size_t ev, double x, double y, double z) {
        const double rx = r[3 * ev] + delta * x, ry = r[3 * ev + 1] + delta * y, rz = r[3 * ev + 2] + delta * z;
        const double ox = r[3 * ev], oy = r[3 * ev + 1], oz = r[3 * ev + 2];
        changed += rx * rx + ry * ry + rz * rz - ox * ox - oy * oy - oz * oz;
      });
      return changed;
    };
    const GoldenSectionResult gs = GoldenSectionMinimize(objective, -bracket_, bracket_, tolerance);
    *evaluations += gs.evaluations;
    return gs.x;
  };
  auto apply = [&](uint32_t i, double delta, std::vector<double>& r) {
    ForEachColumnEntry(i, [&](size_t ev, double x, double y, double z) {
      r[3 * ev] += delta * x;
      r[3 * ev + 1] += delta * y;
      r[3 * ev + 2] += delta * z;
    });
  };
  using Clock = std::chrono::steady_clock;
  auto seconds_since = [](Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); };

  {  // Each coefficient alone (others at zero), then all applied together.
    const auto start = Clock::now();
    GoldenStage stage{"each alone", std::vector<double>(free_.size(), 0.0), 0, 0};
    for (uint32_t i : free_index_) stage.coefficients[i] = search(i, residual0, 0.0, &stage.evaluations);
    stage.seconds = seconds_since(start);
    stages.push_back(std::move(stage));
  }
  std::vector<double> c(free_.size(), 0.0), r = residual0;
  for (uint32_t s = 1; s <= sweeps; ++s) {
    const auto start = Clock::now();
    GoldenStage stage{"sweep " + std::to_string(s), {}, 0, 0};
    for (uint32_t i : free_index_) {
      const double found = search(i, r, c[i], &stage.evaluations);
      apply(i, found - c[i], r);
      c[i] = found;
    }
    stage.coefficients = c;
    stage.seconds = seconds_since(start);
    stages.push_back(std::move(stage));
  }
  return stages;
}

void FfdProblem::RestOffsets(std::span<const double> c, std::vector<double>* offsets) const {
  const Geometry& g = *g_;
  offsets->assign(size_t(g.E) * 3 * g.V, 0.0);
  for (uint32_t e = 0; e < g.E; ++e) Displacements(e, c, &(*offsets)[size_t(e) * 3 * g.V]);
}

void FfdProblem::SkinnedOffsets(std::span<const double> c, std::vector<double>* out) const {
  const Geometry& g = *g_;
  RestOffsets(c, out);
  for (size_t ev = 0; ev < size_t(g.E) * g.V; ++ev) {
    const double* A = &g.linear[9 * ev];
    double* d = &(*out)[3 * ev];
    const double x = d[0], y = d[1], z = d[2];
    for (int r = 0; r < 3; ++r) d[r] = A[3 * r] * x + A[3 * r + 1] * y + A[3 * r + 2] * z;
  }
}

}  // namespace skinffd::fitter
