// SPDX-License-Identifier: MIT
// Runtime evaluation throughput: the Evaluator at each SIMD level against a
// plain scalar reference loop (LBS with float weights, no FFD) in the same
// binary, so each figure comes with a ratio.
//
// Names: Evaluator/V:<vertices>/K:<influences>/ffd:<0|1>/threads:<n>/<level>
//        Reference/V:<vertices>/K:<influences>
//        Joints128/...    J = 128, above the register-permute paths (J > 64)
//        Stream/...       streaming stores forced on or off
//        Character/V:20580/K:4/drivers:<0|60>/threads:<n>/<level>
//                         a character-sized rig, 60 joints, 60 local linear
//                         drivers (or none: LBS alone, the ratio's base);
//                         .../tables:17/...: each driver a table of 17 keys
//        AosReference/V:<vertices>/K:<influences>
//                         the field's standard layout, written as ozz's
//                         SkinningJob is: AoS float3 in and out, u16 joints,
//                         K - 1 float weights (the last implied), 4x4 matrices
//                         blended per vertex in 4-wide SIMD (AVX2 + FMA),
//                         unrolled per influence count up to 4 as ozz's is
//        Crowd/instances:500/V:5000/K:4/tangents:<0|1>[/snorm16]/threads:<n>/<level>[/stream|/cached]
//                         CrowdEvaluator over 500 instances of one 5,000-vertex
//                         rig, beside Single/V:2500000/..., one Evaluator over
//                         as many vertices; snorm16: normals and tangents
//                         packed for the GPU
//        Deltas/V:20000/drivers:4/bspline:<l>^3/<box|whole-lattice-reference>
//                         a rig's corrective deltas at load (Deformer::Create),
//                         against the previous whole-lattice sum
//        Memory/read, Memory/copy   this machine's bandwidth, 1 thread
//        Memory/copy/cached         the copy with cached stores (their
//                                   write-allocate reads counted)
//        Memory/copy/threads:2      the copy split over 2 threads
// Counters: vertices/s; B/vertex, the bytes a vertex moves to or from memory
// (kernel reads, output writes, and the write-allocate read of the output
// unless streaming stores are used); DRAM, the achieved fraction of
// kDramBytesPerSecond, the machine's bandwidth (meaningful where the
// data does not fit in cache). bench_table.py adds the fraction of this
// machine's own limit, Memory/copy's bytes per second.
// bench/run_bench.sh runs this with repetitions and prints a table.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <random>
#include <span>
#include <string>
#include <tuple>
#include <vector>

#include <benchmark/benchmark.h>
#if defined(_OPENMP)
#include <omp.h>
#endif
#if defined(__SSE2__)
#include <immintrin.h>
#endif

#include "formats/rig_file.h"
#include "runtime/crowd.h"
#include "runtime/deformer.h"
#include "runtime/kernel.h"
#include "runtime/lattice_ffd.h"
#include "runtime/rig_math.h"
#include "runtime/skeleton_pose.h"
#include "runtime/vertex_order.h"
#include "runtime_rigs.h"

namespace {

using namespace skinffd;

// Measured single-thread DRAM bandwidth of the target machine class (issue 3).
constexpr double kDramBytesPerSecond = 36e9;

using AlignedFloats = std::vector<float, runtime::kernel::AlignedAllocator<float>>;
using AlignedBytes = std::vector<std::byte, runtime::kernel::AlignedAllocator<std::byte>>;

struct Fixture {
  testing::TestRig rig;
  std::unique_ptr<runtime::Deformer> deformer;
  std::vector<float> euler, translations;
  AlignedFloats positions, normals, tangents;  // 64-byte aligned, as a vertex buffer would be
};

// One fixture per (vertices, K, drivers, joints); benchmarks are registered
// grouped by vertex count, so fixtures of other sizes are dropped (1M rigs).
Fixture& GetFixture(uint32_t vertices, uint32_t influences, uint32_t drivers, uint32_t joints = 32) {
  static std::map<std::tuple<uint32_t, uint32_t, uint32_t, uint32_t>, std::unique_ptr<Fixture>> cache;
  const auto key = std::make_tuple(vertices, influences, drivers, joints);
  for (auto it = cache.begin(); it != cache.end();)
    it = std::get<0>(it->first) != vertices ? cache.erase(it) : std::next(it);
  auto& slot = cache[key];
  if (!slot) {
    slot = std::make_unique<Fixture>();
    testing::SyntheticRigOptions o;
    o.vertices = vertices;
    o.influences = influences;
    o.drivers = drivers;
    o.joints = joints;
    o.sparse_weights = false;
    slot->rig = testing::MakeSyntheticRig(o);
    if (!runtime::Deformer::Create(slot->rig.view(), &slot->deformer).ok()) std::abort();
    testing::MakeRandomPose(slot->rig, 1, &slot->euler, &slot->translations);
    slot->positions.assign(3 * size_t(vertices), 0.0f);
    slot->normals.assign(3 * size_t(vertices), 0.0f);
  }
  return *slot;
}

// `write_allocate_bytes`: the part of bytes_per_vertex that is the outputs'
// write-allocate reads; "data B/vertex" leaves it out, as Memory/copy (whose
// stores stream) counts none.
void SetCounters(benchmark::State& state, double vertices, double bytes_per_vertex, double write_allocate_bytes) {
  state.counters["vertices/s"] = benchmark::Counter(vertices, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["B/vertex"] = bytes_per_vertex;
  state.counters["data B/vertex"] = bytes_per_vertex - write_allocate_bytes;
  state.counters["DRAM"] =
      benchmark::Counter(vertices * bytes_per_vertex / kDramBytesPerSecond, benchmark::Counter::kIsIterationInvariantRate);
}

// Times Evaluator::Run at `options.simd_level` (skipped where the CPU lacks
// it) and sets the throughput counters: the kernel's bytes read per vertex,
// the outputs written and, where not streamed, their write-allocate reads.
// Each iteration evaluates the next of `poses` (an animation's frames; one
// pose for a still frame).
template <typename Pose>
void TimeEvaluator(benchmark::State& state, const runtime::Deformer& deformer, const runtime::EvaluatorOptions& options,
                   std::span<const Pose> poses, const runtime::MeshOutput& out) {
  runtime::Evaluator evaluator(deformer, options);
  if (evaluator.simd_level() != options.simd_level) {
    state.SkipWithError("SIMD level not supported on this CPU");
    return;
  }
  for (const Pose& pose : poses)
    if (!evaluator.Validate(pose, out).ok()) std::abort();
  size_t frame = 0;
  for (auto _ : state) {
    if (!evaluator.Run(poses[frame], out).ok()) std::abort();  // Run validates first, as an engine pays
    frame = frame + 1 == poses.size() ? 0 : frame + 1;
    benchmark::DoNotOptimize(out.positions.data());
    benchmark::ClobberMemory();
  }
  // kernel_bytes_per_vertex counts a rig's tangents as read whether or not
  // they are requested.
  const double tangents = out.tangents.empty() ? 0 : 16;
  const double written = 24 + tangents, write_allocate = (evaluator.streamed_positions() ? 0 : 12) +
                                                         (evaluator.streamed_normals() ? 0 : 12) +
                                                         (evaluator.streamed_tangents() ? 0 : tangents);
  SetCounters(state, deformer.vertex_count(), deformer.kernel_bytes_per_vertex() + written + write_allocate,
              write_allocate);
}

void TimeEvaluator(benchmark::State& state, const runtime::Deformer& deformer, const runtime::EvaluatorOptions& options,
                   const runtime::EulerPose& pose, const runtime::MeshOutput& out) {
  TimeEvaluator(state, deformer, options, std::span<const runtime::EulerPose>(&pose, 1), out);
}

// Evaluator::Run: FK + FFD + LBS, positions and normals.
void RunEvaluator(benchmark::State& state, uint32_t vertices, uint32_t influences, uint32_t drivers, int threads,
                  runtime::SimdLevel level, uint32_t joints, runtime::StreamingStores stream) {
  Fixture& f = GetFixture(vertices, influences, drivers, joints);
  runtime::EvaluatorOptions options;
  options.max_threads = threads;
  options.simd_level = level;
  options.streaming_stores = stream;
  TimeEvaluator(state, *f.deformer, options, runtime::EulerPose{f.euler, f.translations},
                runtime::MeshOutput{f.positions, 3, f.normals, 3});
}

// A whole-character rig (tests/test_rigs.h MakeRegionRig): 3x4x5 cells of
// 7^3 vertices (20,580), one joint per cell (60), K = 4, and 60 linear
// drivers, one per joint, each with a lattice over its cell grown by half a
// cell on each side, so it moves 1/11.4 of the vertices on average (the
// moved/basis counter; 1/18 at the box's corners, 1/7.5 inside). Every
// driver is active (the pose's angles are all non-zero). drivers:0 is the
// same rig without drivers (LBS alone), so the two rows give the ratio
// LBS + correctives / LBS.
struct CharacterFixture {
  testing::TestRig rig;
  runtime::RigArrays ordered;  // `ordered` rows: rig's vertices by driver set (runtime/vertex_order.h)
  std::unique_ptr<runtime::Deformer> deformer;
  std::vector<float> euler, translations;
  AlignedFloats positions, normals;
};

// The rig's correctives taken out (lattices, drivers and their data).
void StripCorrectives(runtime::RigArrays* rig) {
  rig->lattices.clear();
  rig->drivers.clear();
  rig->driver_keys.clear();
  rig->coefficients.clear();
}

// `ordered`: the vertices in OrderVerticesByDrivers' order, found on the
// rig with its 60 drivers, also for drivers:0 (the same vertex order's LBS
// alone, the ordered rows' base; the tables' lattices and non-zero control
// points are the linear drivers', so they move the same vertices and give
// the same order).
CharacterFixture& GetCharacterFixture(uint32_t drivers, uint32_t table_keys, runtime::DeltaPrecision precision,
                                      bool ordered) {
  static std::map<std::tuple<uint32_t, uint32_t, runtime::DeltaPrecision, bool>, std::unique_ptr<CharacterFixture>>
      cache;
  auto& slot = cache[{drivers, table_keys, precision, ordered}];
  if (!slot) {
    slot = std::make_unique<CharacterFixture>();
    testing::RegionRigOptions o;
    o.drivers = ordered ? 60 : drivers;
    // Keys evenly over [-0.8, 0.8] rad, the random pose's range: two active
    // per driver, the rest skipped.
    for (uint32_t k = 0; k < table_keys; ++k) o.table_keys.push_back(-0.8f + 1.6f * float(k) / float(table_keys - 1));
    slot->rig = testing::MakeRegionRig(o);
    runtime::Rig view = slot->rig.view();
    if (ordered) {
      std::vector<uint32_t> order;
      if (!runtime::ReorderVerticesByDrivers(view, &order, &slot->ordered).ok()) std::abort();
      if (drivers == 0) StripCorrectives(&slot->ordered);
      view = slot->ordered.view();
    }
    if (!runtime::Deformer::Create(view, &slot->deformer, {precision}).ok()) std::abort();
    testing::MakeRandomPose(slot->rig, 1, &slot->euler, &slot->translations);
    for (const runtime::Driver& d : slot->rig.drivers)
      if (slot->euler[3 * d.joint + d.axis] == 0.0f) std::abort();  // all active
    slot->positions.assign(3 * size_t(slot->rig.vertex_count), 0.0f);
    slot->normals.assign(3 * size_t(slot->rig.vertex_count), 0.0f);
  }
  return *slot;
}

void RunCharacter(benchmark::State& state, uint32_t drivers, uint32_t table_keys, runtime::DeltaPrecision precision,
                  bool ordered, int threads, runtime::SimdLevel level) {
  CharacterFixture& f = GetCharacterFixture(drivers, table_keys, precision, ordered);
  runtime::EvaluatorOptions options;
  options.max_threads = threads;
  options.simd_level = level;
  TimeEvaluator(state, *f.deformer, options, runtime::EulerPose{f.euler, f.translations},
                runtime::MeshOutput{f.positions, 3, f.normals, 3});
  const uint32_t V = f.rig.vertex_count, blocks = (V + runtime::kernel::kBlock - 1) / runtime::kernel::kBlock;
  // Drivers per block (of 60), and the vertices a basis function moves on
  // average, as a fraction of the mesh.
  state.counters["groups/block"] = double(f.deformer->ffd_group_count()) / blocks;
  if (drivers > 0) {
    std::vector<float> dp(3 * size_t(V));
    size_t moved = 0;
    for (uint32_t basis = 0; basis < f.deformer->basis_count(); ++basis) {
      if (!f.deformer->ComputeBasisDeltas(basis, dp).ok()) std::abort();
      for (size_t i = 0; i < dp.size(); i += 3) moved += dp[i] != 0.0f || dp[i + 1] != 0.0f || dp[i + 2] != 0.0f;
    }
    state.counters["moved/basis"] = double(moved) / f.deformer->basis_count() / V;
  }
}

// A fitted rig read from the file SKINFFD_BENCH_RIG names (bench/run_bench.sh
// fits Cesium Man's sculpted walk, tests/data/make_cesium_walk.sh, with the
// default `skinffd fit`): what the synthetic Character rows stand in for,
// with the regions, lattices and tables the fitter chose. drivers:0 is the
// same rig with its correctives taken out (LBS alone, the ratio's base).
// Each iteration evaluates the next of 120 frames of an animation at 60
// frames a second: every joint's three angles relative to rest are
// sinusoids of random amplitude up to 0.6 rad, 0.5 to 1.5 Hz, so table
// drivers move between their keys, and the deltas a frame reads with them.
struct FittedRigFixture {
  formats::RigFile file;
  std::string stem;
  runtime::Rig lbs;                                     // the file's rig without correctives
  // Its vertices ordered by driver set (runtime/vertex_order.h), and that
  // without correctives.
  runtime::RigArrays ordered, ordered_lbs;
  // LBS alone, float deltas, half deltas; then the same, ordered.
  static constexpr int kVariants = 6;
  std::unique_ptr<runtime::Deformer> deformers[kVariants];
  std::vector<std::vector<float>> angles;               // 3J per frame
  std::vector<runtime::EulerPose> frames;
  // The same frames as local rotations (rest times the Euler rotation), as
  // a glTF animation gives them.
  std::vector<std::vector<float>> rotations;            // 4J per frame
  std::vector<runtime::QuaternionPose> quaternion_frames;
  AlignedFloats positions, normals;
};

// Loads the rig once; nullptr when SKINFFD_BENCH_RIG is unset. A rig that
// cannot be read or built stops the benchmark (the caller asked for it).
FittedRigFixture* GetFittedRigFixture() {
  static const std::unique_ptr<FittedRigFixture> fixture = []() -> std::unique_ptr<FittedRigFixture> {
    const char* path = std::getenv("SKINFFD_BENCH_RIG");
    if (path == nullptr || *path == '\0') return nullptr;
    auto f = std::make_unique<FittedRigFixture>();
    Status status = formats::RigFile::Load(path, &f->file);
    const runtime::Rig& rig = f->file.rig();
    if (status.ok()) {
      f->lbs = rig;
      f->lbs.lattices = {};
      f->lbs.drivers = {};
      f->lbs.driver_keys = {};
      f->lbs.coefficients = {};
      status = runtime::Deformer::Create(f->lbs, &f->deformers[0]);
    }
    if (status.ok()) status = runtime::Deformer::Create(rig, &f->deformers[1], {runtime::DeltaPrecision::kFloat});
    if (status.ok()) status = runtime::Deformer::Create(rig, &f->deformers[2], {runtime::DeltaPrecision::kHalf});
    std::vector<uint32_t> order;
    if (status.ok()) status = runtime::ReorderVerticesByDrivers(rig, &order, &f->ordered);
    if (status.ok()) {
      f->ordered_lbs = f->ordered;
      StripCorrectives(&f->ordered_lbs);
      status = runtime::Deformer::Create(f->ordered_lbs.view(), &f->deformers[3]);
    }
    for (int v : {4, 5})
      if (status.ok())
        status = runtime::Deformer::Create(f->ordered.view(), &f->deformers[v],
                                           {v == 4 ? runtime::DeltaPrecision::kFloat : runtime::DeltaPrecision::kHalf});
    if (!status.ok()) {
      std::fprintf(stderr, "SKINFFD_BENCH_RIG: %s\n", status.message().c_str());
      std::exit(1);
    }
    f->stem = std::filesystem::path(path).stem().string();
    const size_t J = rig.skeleton.joint_count;
    std::mt19937 rng(1);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    std::vector<double> amplitude(3 * J), hertz(3 * J), phase(3 * J);
    for (size_t i = 0; i < 3 * J; ++i) {
      amplitude[i] = 0.6 * unit(rng);
      hertz[i] = 0.5 + unit(rng);
      phase[i] = 2 * M_PI * unit(rng);
    }
    constexpr int kFrames = 120;
    f->angles.resize(kFrames);
    for (int t = 0; t < kFrames; ++t)
      for (size_t i = 0; i < 3 * J; ++i)
        f->angles[t].push_back(float(amplitude[i] * std::sin(2 * M_PI * hertz[i] * t / 60.0 + phase[i])));
    for (const std::vector<float>& a : f->angles) f->frames.push_back(runtime::EulerPose{a, {}});
    f->rotations.reserve(f->angles.size());  // the poses' spans point into them
    for (const std::vector<float>& a : f->angles) {
      std::vector<float>& r = f->rotations.emplace_back(4 * J);
      for (size_t j = 0; j < J; ++j) {
        float relative[4];
        rigmath::QuatFromEulerXyz(&a[3 * j], relative);
        rigmath::QuatMultiply(&rig.skeleton.rest_rotations[4 * j], relative, &r[4 * j]);
      }
      f->quaternion_frames.push_back(runtime::QuaternionPose{r, {}});
    }
    f->positions.assign(3 * size_t(rig.vertex_count), 0.0f);
    f->normals.assign(3 * size_t(rig.vertex_count), 0.0f);
    return f;
  }();
  return fixture.get();
}

// variant 0: LBS alone, 1: float deltas, 2: half deltas; 3-5 the same with
// the vertices ordered by driver set; one thread; Euler or quaternion poses
// (the drivers' values read from the rotations).
void RunFittedRig(benchmark::State& state, FittedRigFixture& f, int variant, bool quaternion,
                  runtime::SimdLevel level) {
  runtime::EvaluatorOptions options;
  options.max_threads = 1;
  options.simd_level = level;
  const runtime::Deformer& d = *f.deformers[variant];
  const runtime::MeshOutput out{f.positions, 3, d.has_normals() ? std::span<float>(f.normals) : std::span<float>(), 3};
  if (quaternion)
    TimeEvaluator<runtime::QuaternionPose>(state, d, options, f.quaternion_frames, out);
  else
    TimeEvaluator<runtime::EulerPose>(state, d, options, f.frames, out);
  state.counters["groups/block"] =
      double(d.ffd_group_count()) / double((d.vertex_count() + runtime::kernel::kBlock - 1) / runtime::kernel::kBlock);
}

// Rigs with tangents (J = 32, K = 4), one per (vertices, drivers), kept
// apart from GetFixture's so the Tangents rows compare one rig with and
// without tangent output.
Fixture& GetTangentFixture(uint32_t vertices, uint32_t drivers) {
  static std::map<std::pair<uint32_t, uint32_t>, std::unique_ptr<Fixture>> cache;
  for (auto it = cache.begin(); it != cache.end();)
    it = it->first.first != vertices ? cache.erase(it) : std::next(it);
  auto& slot = cache[{vertices, drivers}];
  if (!slot) {
    slot = std::make_unique<Fixture>();
    testing::SyntheticRigOptions o;
    o.vertices = vertices;
    o.influences = 4;
    o.drivers = drivers;
    o.joints = 32;
    o.sparse_weights = false;
    o.tangents = true;
    slot->rig = testing::MakeSyntheticRig(o);
    if (!runtime::Deformer::Create(slot->rig.view(), &slot->deformer).ok()) std::abort();
    testing::MakeRandomPose(slot->rig, 1, &slot->euler, &slot->translations);
    slot->positions.assign(3 * size_t(vertices), 0.0f);
    slot->normals.assign(3 * size_t(vertices), 0.0f);
    slot->tangents.assign(4 * size_t(vertices), 0.0f);
  }
  return *slot;
}

// Positions + normals (+ tangents) of one rig that has tangents: the
// tangents' cost is the ratio of the two rows.
void RunTangents(benchmark::State& state, uint32_t vertices, uint32_t drivers, bool tangents, int threads,
                 runtime::SimdLevel level) {
  Fixture& f = GetTangentFixture(vertices, drivers);
  runtime::EvaluatorOptions options;
  options.max_threads = threads;
  options.simd_level = level;
  runtime::MeshOutput out{f.positions, 3, f.normals, 3};
  if (tangents) out.tangents = f.tangents;
  TimeEvaluator(state, *f.deformer, options, runtime::EulerPose{f.euler, f.translations}, out);
}

// Normals and tangents packed by the kernel (snorm16 x 4 or 10:10:10:2, the
// GPU's vertex formats) against floats, positions float, one rig with
// tangents: what the packed stores cost or save.
void RunPacked(benchmark::State& state, runtime::DirectionEncoding encoding, runtime::SimdLevel level) {
  Fixture& f = GetTangentFixture(100000, 0);
  runtime::EvaluatorOptions options;
  options.max_threads = 1;
  options.simd_level = level;
  const size_t V = f.rig.vertex_count, size = encoding == runtime::DirectionEncoding::kSnorm16 ? 8 : 4;
  // 64-byte aligned, as the float outputs (and a GPU upload buffer) are: at
  // malloc's 16-byte alignment every other 32-byte store split a cache line.
  static AlignedBytes packed_n, packed_t;
  packed_n.assign(size * V, std::byte{0});
  packed_t.assign(size * V, std::byte{0});
  runtime::MeshOutput out{f.positions, 3};
  if (encoding == runtime::DirectionEncoding::kFloat) {
    out.normals = f.normals;
    out.tangents = f.tangents;
  } else {
    out.packed_normals = {packed_n, size, encoding};
    out.packed_tangents = {packed_t, size, encoding};
  }
  TimeEvaluator(state, *f.deformer, options, runtime::EulerPose{f.euler, f.translations}, out);
}

// The reference: the plain C++ loop a game would write first (single thread,
// float weights precomputed, LBS of positions and normals, no FFD, normals
// not renormalised).
void RunReference(benchmark::State& state, uint32_t vertices, uint32_t influences) {
  Fixture& f = GetFixture(vertices, influences, 0);
  const uint32_t V = f.rig.vertex_count, K = f.rig.influences;
  std::vector<float> weights(f.rig.weights.size());
  for (size_t i = 0; i < weights.size(); ++i) weights[i] = f.rig.weights[i] / 65535.0f;
  std::vector<uint16_t> joints(f.rig.weights.size());
  for (size_t i = 0; i < joints.size(); ++i) joints[i] = uint16_t(f.rig.joint(i));
  runtime::Evaluator evaluator(*f.deformer);
  if (!evaluator.Run(runtime::EulerPose{f.euler, f.translations}, runtime::MeshOutput{f.positions, 3, {}, 3}).ok())
    std::abort();
  const auto skin = evaluator.skin_matrices();
  for (auto _ : state) {
    for (uint32_t v = 0; v < V; ++v) {
      float m[12] = {};
      for (uint32_t k = 0; k < K; ++k) {
        const float w = weights[v * K + k];
        const float* s = &skin[joints[v * K + k]].m[0][0];
        for (int i = 0; i < 12; ++i) m[i] += w * s[i];
      }
      const float* p = &f.rig.rest_positions[3 * v];
      const float* n = &f.rig.rest_normals[3 * v];
      for (int r = 0; r < 3; ++r) {
        f.positions[3 * v + r] = m[4 * r] * p[0] + m[4 * r + 1] * p[1] + m[4 * r + 2] * p[2] + m[4 * r + 3];
        f.normals[3 * v + r] = m[4 * r] * n[0] + m[4 * r + 1] * n[1] + m[4 * r + 2] * n[2];
      }
    }
    benchmark::DoNotOptimize(f.positions.data());
    benchmark::ClobberMemory();
  }
  // Reads: positions, normals, u16 joints, float weights; writes + write-allocate.
  SetCounters(state, V, 24.0 + 6.0 * K + 48.0, 24.0);
}

#if defined(__x86_64__)
// Stores a register's first three floats, as ozz's Store3PtrU does (no
// round trip through the stack).
__attribute__((target("avx2,fma"))) inline void Store3(__m128 v, float* out) {
  _mm_storel_pi(reinterpret_cast<__m64*>(out), v);
  _mm_store_ss(out + 2, _mm_movehl_ps(v, v));
}

// The AoS reference's vertex loop, compiled for AVX2 + FMA as the issue's
// ozz build was (-mavx2 -mfma), still 4-wide: ozz's math is SSE-shaped.
// Per vertex: the K joints' 4x4 column-major matrices blended column by
// column (the last weight is 1 minus the others, as ozz stores K - 1), then
// the point (c0 x + c1 y + c2 z + c3) and the normal (c0 x + c1 y + c2 z).
// kK > 0: one loop per influence count with the influences unrolled, as
// ozz writes its jobs for 1 to 4; kK = 0: the general loop over `K`, as
// ozz's job for more.
template <uint32_t kK>
__attribute__((target("avx2,fma"))) void AosSkinLoop(uint32_t V, uint32_t K, const float* positions,
                                                     const float* normals, const uint16_t* joints,
                                                     const float* weights, const float* matrices, float* out_positions,
                                                     float* out_normals) {
  if constexpr (kK > 0) K = kK;
  for (uint32_t v = 0; v < V; ++v) {
    const uint16_t* j = joints + size_t(v) * K;
    const float* w = weights + size_t(v) * (K - 1);
    const float* m = matrices + 16 * size_t(j[0]);
    __m128 wk = _mm_set1_ps(w[0]);
    __m128 rest = _mm_sub_ps(_mm_set1_ps(1.0f), wk);
    __m128 c0 = _mm_mul_ps(wk, _mm_load_ps(m)), c1 = _mm_mul_ps(wk, _mm_load_ps(m + 4));
    __m128 c2 = _mm_mul_ps(wk, _mm_load_ps(m + 8)), c3 = _mm_mul_ps(wk, _mm_load_ps(m + 12));
#pragma GCC unroll 4
    for (uint32_t k = 1; k + 1 < K; ++k) {
      wk = _mm_set1_ps(w[k]);
      rest = _mm_sub_ps(rest, wk);
      m = matrices + 16 * size_t(j[k]);
      c0 = _mm_fmadd_ps(wk, _mm_load_ps(m), c0);
      c1 = _mm_fmadd_ps(wk, _mm_load_ps(m + 4), c1);
      c2 = _mm_fmadd_ps(wk, _mm_load_ps(m + 8), c2);
      c3 = _mm_fmadd_ps(wk, _mm_load_ps(m + 12), c3);
    }
    m = matrices + 16 * size_t(j[K - 1]);
    c0 = _mm_fmadd_ps(rest, _mm_load_ps(m), c0);
    c1 = _mm_fmadd_ps(rest, _mm_load_ps(m + 4), c1);
    c2 = _mm_fmadd_ps(rest, _mm_load_ps(m + 8), c2);
    c3 = _mm_fmadd_ps(rest, _mm_load_ps(m + 12), c3);
    const float* p = positions + 3 * size_t(v);
    const float* n = normals + 3 * size_t(v);
    const __m128 op = _mm_fmadd_ps(c0, _mm_set1_ps(p[0]),
                                   _mm_fmadd_ps(c1, _mm_set1_ps(p[1]), _mm_fmadd_ps(c2, _mm_set1_ps(p[2]), c3)));
    const __m128 on = _mm_fmadd_ps(c0, _mm_set1_ps(n[0]),
                                   _mm_fmadd_ps(c1, _mm_set1_ps(n[1]), _mm_mul_ps(c2, _mm_set1_ps(n[2]))));
    Store3(op, out_positions + 3 * size_t(v));
    Store3(on, out_normals + 3 * size_t(v));
  }
}

// K >= 2 (K = 1 needs no blend, and the bench has no K = 1 AoS row).
void AosSkin(uint32_t V, uint32_t K, const float* positions, const float* normals, const uint16_t* joints,
             const float* weights, const float* matrices, float* out_positions, float* out_normals) {
  switch (K) {
    case 2: return AosSkinLoop<2>(V, K, positions, normals, joints, weights, matrices, out_positions, out_normals);
    case 3: return AosSkinLoop<3>(V, K, positions, normals, joints, weights, matrices, out_positions, out_normals);
    case 4: return AosSkinLoop<4>(V, K, positions, normals, joints, weights, matrices, out_positions, out_normals);
    default: return AosSkinLoop<0>(V, K, positions, normals, joints, weights, matrices, out_positions, out_normals);
  }
}

// The ozz-style reference (see AosSkin) on the same rig and pose as the
// Evaluator rows: the field's standard layout, so "x AoS" ratios do not
// depend on another machine's ozz figures.
void RunAosReference(benchmark::State& state, uint32_t vertices, uint32_t influences) {
  if (!__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("fma")) {
    state.SkipWithError("AVX2 + FMA not supported on this CPU");
    return;
  }
  Fixture& f = GetFixture(vertices, influences, 0);
  const uint32_t V = f.rig.vertex_count, K = f.rig.influences;
  std::vector<float> weights(size_t(V) * (K - 1));
  std::vector<uint16_t> joints(size_t(V) * K);
  for (uint32_t v = 0; v < V; ++v)
    for (uint32_t k = 0; k < K; ++k) {
      joints[size_t(v) * K + k] = uint16_t(f.rig.joint(size_t(v) * K + k));
      if (k + 1 < K) weights[size_t(v) * (K - 1) + k] = f.rig.weights[size_t(v) * K + k] / 65535.0f;
    }
  runtime::Evaluator evaluator(*f.deformer);
  if (!evaluator.Run(runtime::EulerPose{f.euler, f.translations}, runtime::MeshOutput{f.positions, 3, {}, 3}).ok())
    std::abort();
  AlignedFloats matrices(16 * size_t(f.rig.parents.size()), 0.0f);  // column-major 4x4, as ozz's Float4x4
  for (size_t j = 0; j < f.rig.parents.size(); ++j) {
    const auto& m = evaluator.skin_matrices()[j].m;
    for (int col = 0; col < 4; ++col)
      for (int row = 0; row < 3; ++row) matrices[16 * j + 4 * col + row] = m[row][col];
    matrices[16 * j + 15] = 1.0f;
  }
  // Once, untimed: the reference must agree with the Evaluator it is
  // compared with (float tolerance; it uses float weights, not unorm16).
  AosSkin(V, K, f.rig.rest_positions.data(), f.rig.rest_normals.data(), joints.data(), weights.data(), matrices.data(),
          f.positions.data(), f.normals.data());
  // Normals by direction: the Evaluator normalises them, ozz's job does not.
  std::vector<float> want(f.positions.size()), want_normals(f.normals.size());
  if (!evaluator.Run(runtime::EulerPose{f.euler, f.translations}, runtime::MeshOutput{want, 3, want_normals, 3}).ok())
    std::abort();
  for (size_t i = 0; i < want.size(); ++i)
    if (std::abs(want[i] - f.positions[i]) > 1e-3f * (1 + std::abs(want[i]))) {
      state.SkipWithError("the AoS reference's positions disagree with the Evaluator");
      return;
    }
  for (size_t i = 0; i < want.size(); i += 3) {
    const float* n = &f.normals[i];
    const float length = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (int c = 0; c < 3; ++c)
      if (!(std::abs(n[c] / length - want_normals[i + c]) <= 1e-3f)) {
        state.SkipWithError("the AoS reference's normals disagree with the Evaluator");
        return;
      }
  }
  for (auto _ : state) {
    AosSkin(V, K, f.rig.rest_positions.data(), f.rig.rest_normals.data(), joints.data(), weights.data(),
            matrices.data(), f.positions.data(), f.normals.data());
    benchmark::DoNotOptimize(f.positions.data());
    benchmark::ClobberMemory();
  }
  // Reads: float3 position and normal, u16 joints, K - 1 float weights;
  // writes + write-allocate of both outputs.
  SetCounters(state, V, 24.0 + 2.0 * K + 4.0 * (K - 1) + 48.0, 24.0);
}
#endif

// A crowd: 500 instances of one 5,000-vertex rig (J = 32, K = 4, normals, no
// FFD), 16 distinct poses cycled, one output per instance; and, for the
// ratio, one Evaluator over a 2.5M-vertex rig (the same total). The outputs
// are floats, or (kTangentsSnorm16) what a game uploads to the GPU: float
// positions with normals and tangents as snorm16 x 4, each in a stream of
// its own, 28 bytes a vertex instead of 40.
enum class CrowdOutputs { kNormals, kTangents, kTangentsSnorm16 };

struct CrowdFixture {
  testing::TestRig rig;
  std::unique_ptr<runtime::Deformer> deformer;
  std::vector<std::vector<float>> euler, translations;
  std::vector<AlignedFloats> positions, normals, tangents;
  std::vector<AlignedBytes> packed_normals, packed_tangents;
  std::vector<runtime::EulerPose> poses;
  std::vector<runtime::MeshOutput> outputs;
};

constexpr uint32_t kCrowdInstances = 500, kCrowdVertices = 5000;

CrowdFixture& GetCrowdFixture(CrowdOutputs kind) {
  static std::unique_ptr<CrowdFixture> cache[3];
  for (int k = 0; k < 3; ++k)  // one crowd's outputs at a time (60-100 MB)
    if (k != int(kind)) cache[k].reset();
  std::unique_ptr<CrowdFixture>& f = cache[int(kind)];
  if (!f) {
    const bool tangents = kind != CrowdOutputs::kNormals, packed = kind == CrowdOutputs::kTangentsSnorm16;
    f = std::make_unique<CrowdFixture>();
    testing::SyntheticRigOptions o;
    o.vertices = kCrowdVertices;
    o.influences = 4;
    o.drivers = 0;
    o.joints = 32;
    o.sparse_weights = false;
    o.tangents = tangents;
    f->rig = testing::MakeSyntheticRig(o);
    if (!runtime::Deformer::Create(f->rig.view(), &f->deformer).ok()) std::abort();
    f->euler.resize(16);
    f->translations.resize(16);
    for (uint32_t p = 0; p < 16; ++p) testing::MakeRandomPose(f->rig, 1 + p, &f->euler[p], &f->translations[p]);
    f->positions.resize(kCrowdInstances);
    f->normals.resize(kCrowdInstances);
    f->tangents.resize(kCrowdInstances);
    f->packed_normals.resize(kCrowdInstances);
    f->packed_tangents.resize(kCrowdInstances);
    const size_t V = kCrowdVertices, snorm16 = 8;
    for (uint32_t i = 0; i < kCrowdInstances; ++i) {
      f->positions[i].assign(3 * V, 0.0f);
      f->poses.push_back({f->euler[i % 16], f->translations[i % 16]});
      runtime::MeshOutput out{f->positions[i], 3};
      if (packed) {
        f->packed_normals[i].assign(snorm16 * V, std::byte{0});
        f->packed_tangents[i].assign(snorm16 * V, std::byte{0});
        out.packed_normals = {f->packed_normals[i], snorm16, runtime::DirectionEncoding::kSnorm16};
        out.packed_tangents = {f->packed_tangents[i], snorm16, runtime::DirectionEncoding::kSnorm16};
      } else {
        f->normals[i].assign(3 * V, 0.0f);
        f->tangents[i].assign(tangents ? 4 * V : 0, 0.0f);
        out.normals = f->normals[i];
        out.tangents = f->tangents[i];
      }
      f->outputs.push_back(out);
    }
  }
  return *f;
}

void RunCrowd(benchmark::State& state, CrowdOutputs kind, int threads, runtime::SimdLevel level,
              runtime::StreamingStores stream = runtime::CrowdOptions{}.streaming_stores) {
  CrowdFixture& f = GetCrowdFixture(kind);
  const std::vector<const runtime::Deformer*> instances(kCrowdInstances, f.deformer.get());
  runtime::CrowdOptions options;
  options.max_threads = threads;
  options.simd_level = level;
  options.streaming_stores = stream;
  runtime::CrowdEvaluator crowd(instances, options);
  if (crowd.simd_level() != level) {
    state.SkipWithError("SIMD level not supported on this CPU");
    return;
  }
  if (!crowd.Validate(f.poses, f.outputs).ok()) std::abort();
  for (auto _ : state) {
    if (!crowd.Run(f.poses, f.outputs).ok()) std::abort();
    benchmark::DoNotOptimize(f.outputs.data());
    benchmark::ClobberMemory();
  }
  // All instances share one rig, so its rest data is read from cache after
  // the first; the counters still count it per vertex, as for one mesh.
  const double written = kind == CrowdOutputs::kNormals ? 24 : kind == CrowdOutputs::kTangents ? 40 : 28;
  const double write_allocate = crowd.streamed_positions() ? 0 : written;
  SetCounters(state, double(crowd.vertex_count()), f.deformer->kernel_bytes_per_vertex() + written + write_allocate,
              write_allocate);
}

// Forward kinematics of an Euler pose, J joints: the runtime's
// ComputeSkinMatrices (half-angle sines and cosines of all joints in one
// vectorised pass) against the per-joint libm path it replaced
// (rigmath::QuatFromEulerXyz, 6 libm calls per joint, then the same
// composition), kept here as the reference.
void RunForwardKinematics(benchmark::State& state, uint32_t joints, bool reference) {
  testing::SyntheticRigOptions o;
  o.vertices = 16;
  o.joints = joints;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  const runtime::Skeleton& s = rig.view().skeleton;
  std::vector<float> euler, translations;
  testing::MakeRandomPose(rig, 1, &euler, &translations);
  std::vector<runtime::Affine3f> globals(joints), skin(joints);
  for (auto _ : state) {
    if (!reference) {
      runtime::ComputeSkinMatrices(s, runtime::EulerPose{euler, translations}, globals, skin);
    } else {
      for (uint32_t j = 0; j < joints; ++j) {
        float relative[4], rotation[4];
        rigmath::QuatFromEulerXyz(&euler[3 * j], relative);
        rigmath::QuatMultiply(&s.rest_rotations[4 * j], relative, rotation);
        runtime::Affine3f local, parent_frame;
        rigmath::AffineFromTrs(&translations[3 * j], rotation, &s.rest_scales[3 * j], &local.m[0][0]);
        if (s.parents[j] < 0) parent_frame = s.parent_offsets[j];
        else rigmath::AffineMultiply(&globals[s.parents[j]].m[0][0], &s.parent_offsets[j].m[0][0], &parent_frame.m[0][0]);
        rigmath::AffineMultiply(&parent_frame.m[0][0], &local.m[0][0], &globals[j].m[0][0]);
        rigmath::AffineMultiply(&globals[j].m[0][0], &s.inverse_bind[j].m[0][0], &skin[j].m[0][0]);
      }
    }
    benchmark::DoNotOptimize(skin.data());
    benchmark::ClobberMemory();
  }
  state.counters["joints/s"] = benchmark::Counter(joints, benchmark::Counter::kIsIterationInvariantRate);
}

// Eight independent 4-wide sums per 128 bytes, so the loop is bound by
// memory, not by add latency (one accumulator reached 2/3 of the rate).
float Sum(const float* p, size_t n) {
#if defined(__SSE2__)
  __m128 s[8];
  for (__m128& v : s) v = _mm_setzero_ps();
  for (size_t i = 0; i + 32 <= n; i += 32)
    for (int k = 0; k < 8; ++k) s[k] = _mm_add_ps(s[k], _mm_load_ps(p + i + 4 * k));
  for (int k = 1; k < 8; ++k) s[0] = _mm_add_ps(s[0], s[k]);
  float lanes[4];
  _mm_storeu_ps(lanes, s[0]);
  return lanes[0] + lanes[1] + lanes[2] + lanes[3];
#else
  float s = 0;
  for (size_t i = 0; i < n; ++i) s += p[i];
  return s;
#endif
}

// A streaming copy: loads, and non-temporal stores where the target has
// them, as the kernel's own output.
void StreamCopy(const float* src, float* dst, size_t n) {
#if defined(__SSE2__)
  for (size_t i = 0; i + 16 <= n; i += 16)
    for (int k = 0; k < 4; ++k) _mm_stream_ps(dst + i + 4 * k, _mm_load_ps(src + i + 4 * k));
  _mm_sfence();
#else
  std::copy(src, src + n, dst);
#endif
}

// The same copy with ordinary (cached) stores: each line written is first
// read for ownership, so it moves 1.5x the streaming copy's bytes; its
// bytes/s counts them, as the kernel's B/vertex counts its outputs'
// write-allocate reads when it does not stream.
void CachedCopy(const float* src, float* dst, size_t n) {
#if defined(__SSE2__)
  for (size_t i = 0; i + 16 <= n; i += 16)
    for (int k = 0; k < 4; ++k) _mm_store_ps(dst + i + 4 * k, _mm_load_ps(src + i + 4 * k));
#else
  std::copy(src, src + n, dst);
#endif
}

// Loading a rig: the corrective deltas of every driver basis function
// (pose-independent, computed once by Deformer::Create). The runtime sums
// over each vertex's box of control points (ComputeCorrectiveDeltas: 64 for
// a cubic B-spline); the reference is the previous path, every control point
// of the lattice per vertex through LatticeBasisWeights (weights and
// gradients of all of them). Rows per lattice size: the cost of the
// reference grows with it, the box's does not.
void RunDeltas(benchmark::State& state, uint32_t divisions, bool reference) {
  testing::SyntheticRigOptions o;
  o.vertices = 20000;
  o.drivers = 4;
  o.divisions = {divisions, divisions, divisions};
  o.bspline = true;
  const testing::TestRig rig = testing::MakeSyntheticRig(o);
  const runtime::Rig view = rig.view();
  const size_t V = rig.vertex_count;
  std::vector<float> dp(3 * V), dn(3 * V);
  const runtime::Lattice& lattice = rig.lattices[0];
  const uint32_t P = runtime::ControlPointCount(lattice);
  double frame[12], to_lattice[12];
  for (int x = 0; x < 12; ++x) frame[x] = (&lattice.frame.m[0][0])[x];
  if (!rigmath::AffineInverse(frame, to_lattice)) std::abort();
  std::vector<double> w(P), grad(3 * size_t(P));
  for (auto _ : state) {
    for (uint32_t d = 0; d < o.drivers; ++d) {
      if (!reference) {
        runtime::ComputeCorrectiveDeltas(view, d, 0, dp, dn);
        continue;
      }
      const float* coefficients = &rig.coefficients[rig.drivers[d].coefficient_offset];
      for (size_t v = 0; v < V; ++v) {
        const double p[3] = {rig.rest_positions[3 * v], rig.rest_positions[3 * v + 1], rig.rest_positions[3 * v + 2]};
        double delta[3] = {0, 0, 0}, g[3][3] = {};
        if (runtime::LatticeBasisWeights<double>(lattice, to_lattice, p, w, grad))
          for (uint32_t k = 0; k < P; ++k)
            for (int r = 0; r < 3; ++r) {
              const double c = coefficients[3 * k + r];
              delta[r] += w[k] * c;
              for (int col = 0; col < 3; ++col) g[r][col] += c * grad[3 * k + col];
            }
        const float* n = &rig.rest_normals[3 * v];
        for (int r = 0; r < 3; ++r) {
          dp[3 * v + r] = float(delta[r]);
          dn[3 * v + r] = float(-(g[0][r] * n[0] + g[1][r] * n[1] + g[2][r] * n[2]));
        }
      }
    }
    benchmark::DoNotOptimize(dp.data());
    benchmark::DoNotOptimize(dn.data());
    benchmark::ClobberMemory();
  }
  state.counters["vertices/s"] =
      benchmark::Counter(double(V) * o.drivers, benchmark::Counter::kIsIterationInvariantRate);
}

// This machine's memory bandwidth over buffers far larger than any cache:
// the reference for the DRAM-bound case. Memory/copy writes as many bytes as
// it reads, near the kernel's mix (30 B read, 24 written per vertex at
// K = 4); bench_table.py divides each large case's bytes per second by its
// one-thread rate. Memory/copy/threads:2 splits the same copy over two
// threads: its ratio to the one-thread row is as far as any DRAM-bound job
// (a crowd whose outputs leave the cache) can scale on this machine.
void RunMemory(benchmark::State& state, bool copy, int threads = 1, bool cached = false) {
  const size_t bytes = size_t(1) << 30;  // moved per iteration
  AlignedFloats src((copy ? bytes / 2 : bytes) / sizeof(float), 1.0f), dst(copy ? src.size() : 0, 0.0f);
  const size_t n = src.size(), share = (n / size_t(threads) + 15) / 16 * 16;
  for (auto _ : state) {
    if (copy && threads > 1) {
#pragma omp parallel for num_threads(threads) schedule(static, 1)
      for (int t = 0; t < threads; ++t) {
        const size_t first = std::min(n, share * size_t(t)), last = std::min(n, first + share);
        StreamCopy(src.data() + first, dst.data() + first, last - first);
      }
    } else if (copy && cached) {
      CachedCopy(src.data(), dst.data(), n);
    } else if (copy) {
      StreamCopy(src.data(), dst.data(), n);
    } else {
      benchmark::DoNotOptimize(Sum(src.data(), n));
    }
    benchmark::ClobberMemory();
  }
  const double moved = cached ? 1.5 * double(bytes) : double(bytes);
  state.counters["bytes/s"] = benchmark::Counter(moved, benchmark::Counter::kIsIterationInvariantRate);
}

void RegisterAll() {
  using runtime::SimdLevel;
  using runtime::StreamingStores;
  const SimdLevel levels[] = {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512};
  benchmark::RegisterBenchmark("Memory/read", [](benchmark::State& s) { RunMemory(s, false); })->UseRealTime();
  benchmark::RegisterBenchmark("Memory/copy", [](benchmark::State& s) { RunMemory(s, true); })->UseRealTime();
  benchmark::RegisterBenchmark("Memory/copy/cached", [](benchmark::State& s) { RunMemory(s, true, 1, true); })
      ->UseRealTime();
  benchmark::RegisterBenchmark("Memory/copy/threads:2", [](benchmark::State& s) { RunMemory(s, true, 2); })
      ->UseRealTime();
  // One thread for both (the reference has no OpenMP loop).
  for (uint32_t divisions : {2u, 8u, 16u})
    for (bool reference : {true, false})
      benchmark::RegisterBenchmark(("Deltas/V:20000/drivers:4/bspline:" + std::to_string(divisions) + "^3/" +
                                    (reference ? "whole-lattice-reference" : "box"))
                                       .c_str(),
                                   [=](benchmark::State& s) {
#if defined(_OPENMP)
                                     const int threads = omp_get_max_threads();
                                     omp_set_num_threads(1);
#endif
                                     RunDeltas(s, divisions, reference);
#if defined(_OPENMP)
                                     omp_set_num_threads(threads);
#endif
                                   })
          ->UseRealTime();
  for (uint32_t J : {32u, 60u})
    for (bool reference : {true, false})
      benchmark::RegisterBenchmark(("FK/J:" + std::to_string(J) + (reference ? "/libm-reference" : "/runtime")).c_str(),
                                   [=](benchmark::State& s) { RunForwardKinematics(s, J, reference); })
          ->UseRealTime();
  // The crowd and the single job of the same vertex count, each level with
  // SIMD (the scalar level's ratios are the AVX2 ones' story again); the
  // crowd with GPU-ready outputs too (snorm16 normals and tangents).
  for (CrowdOutputs kind : {CrowdOutputs::kNormals, CrowdOutputs::kTangents, CrowdOutputs::kTangentsSnorm16})
    for (int T : {1, 2})
      for (SimdLevel L : {SimdLevel::kAvx2, SimdLevel::kAvx512}) {
        const bool tangents = kind != CrowdOutputs::kNormals;
        const std::string suffix = "/K:4/tangents:" + std::to_string(int(tangents)) +
                                   (kind == CrowdOutputs::kTangentsSnorm16 ? "/snorm16" : "") +
                                   "/threads:" + std::to_string(T) + "/" + runtime::SimdLevelName(L);
        benchmark::RegisterBenchmark(("Crowd/instances:500/V:5000" + suffix).c_str(),
                                     [=](benchmark::State& s) { RunCrowd(s, kind, T, L); })
            ->UseRealTime();
        if (kind == CrowdOutputs::kTangentsSnorm16) continue;  // the float rows' store policies and single job only
        // Both store policies forced, whichever the default picks.
        for (const StreamingStores policy : {StreamingStores::kAlways, StreamingStores::kNever})
          benchmark::RegisterBenchmark(("Crowd/instances:500/V:5000" + suffix +
                                        (policy == StreamingStores::kAlways ? "/stream" : "/cached"))
                                           .c_str(),
                                       [=](benchmark::State& s) { RunCrowd(s, kind, T, L, policy); })
              ->UseRealTime();
        benchmark::RegisterBenchmark(("Single/V:2500000" + suffix).c_str(),
                                     [=](benchmark::State& s) {
                                       if (tangents) RunTangents(s, 2500000, 0, true, T, L);
                                       else RunEvaluator(s, 2500000, 4, 0, T, L, 32, StreamingStores::kAuto);
                                     })
            ->UseRealTime();
      }
  for (SimdLevel L : levels)
    for (runtime::DirectionEncoding E : {runtime::DirectionEncoding::kFloat, runtime::DirectionEncoding::kSnorm16,
                                         runtime::DirectionEncoding::kSnorm10}) {
      const char* name = E == runtime::DirectionEncoding::kFloat     ? "float"
                         : E == runtime::DirectionEncoding::kSnorm16 ? "snorm16"
                                                                     : "snorm10";
      benchmark::RegisterBenchmark(("Packed/V:100000/K:4/ffd:0/" + std::string(name) + "/threads:1/" +
                                    runtime::SimdLevelName(L))
                                       .c_str(),
                                   [=](benchmark::State& s) { RunPacked(s, E, L); })
          ->UseRealTime();
    }
  // Tangents' cost: one rig with tangents, positions + normals with and
  // without tangent output, at each level, LBS alone and with one driver.
  // The tangent rows read and write 76 B a vertex (36 without tangents),
  // plus the write-allocate reads of cached stores: at 8k vertices (0.6
  // MB) every row's data stays in a 1 MiB L2, at 16k (1.2 MB) the tangent
  // rows' does not, at 100k everything streams from L3.
  for (uint32_t V : {8192u, 16384u, 100000u})
    for (uint32_t D : {0u, 1u})
      for (bool tangents : {false, true})
        for (SimdLevel L : levels)
          benchmark::RegisterBenchmark(("Tangents/V:" + std::to_string(V) + "/K:4/ffd:" + std::to_string(D) +
                                        "/tangents:" + std::to_string(int(tangents)) + "/threads:1/" +
                                        runtime::SimdLevelName(L))
                                           .c_str(),
                                       [=](benchmark::State& s) { RunTangents(s, V, D, tangents, 1, L); })
              ->UseRealTime();
  // The correctives' deltas as floats and as halves (DeltaPrecision).
  for (uint32_t D : {0u, 60u})
    for (runtime::DeltaPrecision P : {runtime::DeltaPrecision::kFloat, runtime::DeltaPrecision::kHalf})
      for (int T : {1, 2})
        for (SimdLevel L : levels) {
          if (D == 0 && P == runtime::DeltaPrecision::kHalf) continue;  // no deltas
          const std::string deltas = D == 0 ? "" : P == runtime::DeltaPrecision::kHalf ? "/half" : "/float";
          benchmark::RegisterBenchmark(("Character/V:20580/K:4/drivers:" + std::to_string(D) + deltas + "/threads:" +
                                        std::to_string(T) + "/" + runtime::SimdLevelName(L))
                                           .c_str(),
                                       [=](benchmark::State& s) { RunCharacter(s, D, 0, P, false, T, L); })
              ->UseRealTime();
        }
  // The same drivers as tables of 17 keys (what the fitter chose for Cesium
  // Man's walk: tables of 14 to 17 keys), one thread.
  for (runtime::DeltaPrecision P : {runtime::DeltaPrecision::kFloat, runtime::DeltaPrecision::kHalf})
    for (SimdLevel L : levels)
      benchmark::RegisterBenchmark(("Character/V:20580/K:4/drivers:60/tables:17" +
                                    std::string(P == runtime::DeltaPrecision::kHalf ? "/half" : "/float") +
                                    "/threads:1/" + runtime::SimdLevelName(L))
                                       .c_str(),
                                   [=](benchmark::State& s) { RunCharacter(s, 60, 17, P, false, 1, L); })
          ->UseRealTime();
  // The same rigs with their vertices ordered by driver set (OrderVertices-
  // ByDrivers), beside that order's LBS alone, one thread.
  for (uint32_t keys : {0u, 17u})
    for (uint32_t D : {0u, 60u})
      for (runtime::DeltaPrecision P : {runtime::DeltaPrecision::kFloat, runtime::DeltaPrecision::kHalf})
        for (SimdLevel L : levels) {
          if (D == 0 && (P == runtime::DeltaPrecision::kHalf || keys > 0)) continue;  // one LBS row
          const std::string deltas = D == 0 ? "" : P == runtime::DeltaPrecision::kHalf ? "/half" : "/float";
          const std::string tables = keys > 0 ? "/tables:" + std::to_string(keys) : "";
          benchmark::RegisterBenchmark(("Character/V:20580/K:4/drivers:" + std::to_string(D) + tables + deltas +
                                        "/ordered/threads:1/" + runtime::SimdLevelName(L))
                                           .c_str(),
                                       [=](benchmark::State& s) { RunCharacter(s, D, keys, P, true, 1, L); })
              ->UseRealTime();
        }
  // A fitted rig from a file, when SKINFFD_BENCH_RIG names one: LBS alone,
  // then the correctives with float and with half deltas, one thread; then
  // the same with the vertices ordered by driver set.
  if (FittedRigFixture* f = GetFittedRigFixture()) {
    const runtime::Rig& rig = f->file.rig();
    const std::string base = "FittedRig/" + f->stem + "/V:" + std::to_string(rig.vertex_count) +
                             "/K:" + std::to_string(rig.weights.influences) + "/drivers:";
    const std::string drivers = std::to_string(rig.drivers.size());
    // Quaternion poses for the ordered variants (an engine's glTF animation).
    for (const bool quaternion : {false, true})
      for (int variant = quaternion ? 3 : 0; variant < FittedRigFixture::kVariants; ++variant)
        for (SimdLevel L : levels) {
          const std::string deltas = variant % 3 == 0 ? "0" : drivers + (variant % 3 == 1 ? "/float" : "/half");
          benchmark::RegisterBenchmark((base + deltas + (variant >= 3 ? "/ordered" : "") +
                                        (quaternion ? "/quaternion" : "") + "/threads:1/" + runtime::SimdLevelName(L))
                                           .c_str(),
                                       [=](benchmark::State& s) { RunFittedRig(s, *f, variant, quaternion, L); })
              ->UseRealTime();
        }
  }
  // 16k stays in L2 (the kernel's compute bound); 12M (about 900 MB) exceeds
  // the last-level cache of the guests measured (480 and 508 MiB), the
  // DRAM-bound case; 1M (about 80 MB) does not.
  for (uint32_t V : {2440u, 16384u, 100000u, 1000000u, 12000000u}) {
    const bool full = V == 2440 || V == 100000 || V == 1000000;  // the sizes: the whole matrix
    const std::string v = "/V:" + std::to_string(V);
    for (uint32_t K : {1u, 2u, 4u, 8u}) {
      if (!full && K != 4) continue;
      const std::string k = "/K:" + std::to_string(K);
      benchmark::RegisterBenchmark(("Reference" + v + k).c_str(),
                                   [=](benchmark::State& s) { RunReference(s, V, K); })
          ->UseRealTime();
#if defined(__x86_64__)
      if (K > 1)
        benchmark::RegisterBenchmark(("AosReference" + v + k).c_str(),
                                     [=](benchmark::State& s) { RunAosReference(s, V, K); })
            ->UseRealTime();
#endif
      for (uint32_t D : {0u, 1u})
        for (int T : {1, 2})
          for (SimdLevel L : levels) {
            if (!full && L != SimdLevel::kAvx512) continue;
            benchmark::RegisterBenchmark(("Evaluator" + v + k + "/ffd:" + std::to_string(D) +
                                          "/threads:" + std::to_string(T) + "/" + runtime::SimdLevelName(L))
                                             .c_str(),
                                         [=](benchmark::State& s) {
                                           RunEvaluator(s, V, K, D, T, L, 32, StreamingStores::kAuto);
                                         })
                ->UseRealTime();
          }
    }
    if (V == 2440) continue;
    // More joints than the register-permute paths hold: the per-vertex kernel.
    if (full)
      for (uint32_t D : {0u, 1u})
        for (SimdLevel L : levels)
          benchmark::RegisterBenchmark(("Joints128" + v + "/K:4/ffd:" + std::to_string(D) + "/threads:1/" +
                                        runtime::SimdLevelName(L))
                                           .c_str(),
                                       [=](benchmark::State& s) {
                                         RunEvaluator(s, V, 4, D, 1, L, 128, StreamingStores::kAuto);
                                       })
              ->UseRealTime();
    // Streaming stores on and off (the kAuto threshold's evidence).
    for (StreamingStores S : {StreamingStores::kAlways, StreamingStores::kNever})
      for (int T : {1, 2})
        benchmark::RegisterBenchmark(("Stream" + v + "/K:4/ffd:0/threads:" + std::to_string(T) + "/avx512/" +
                                      (S == StreamingStores::kAlways ? "nt" : "cached"))
                                         .c_str(),
                                     [=](benchmark::State& s) {
                                       RunEvaluator(s, V, 4, 0, T, SimdLevel::kAvx512, 32, S);
                                     })
            ->UseRealTime();
  }
}

}  // namespace

int main(int argc, char** argv) {
  RegisterAll();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
