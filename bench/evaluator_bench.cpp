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
//                         drivers (or none: LBS alone, the ratio's base)
//        Memory/read, Memory/copy   this machine's bandwidth, 1 thread
// Counters: vertices/s; B/vertex, the bytes a vertex moves to or from memory
// (kernel reads, output writes, and the write-allocate read of the output
// unless streaming stores are used); DRAM, the achieved fraction of
// kDramBytesPerSecond, the machine's bandwidth (meaningful where the
// data does not fit in cache). bench_table.py adds the fraction of this
// machine's own limit, Memory/copy's bytes per second.
// bench/run_bench.sh runs this with repetitions and prints a table.
#include <algorithm>
#include <cstdlib>
#include <map>
#include <memory>
#include <string>
#include <tuple>
#include <vector>

#include <benchmark/benchmark.h>
#if defined(__SSE2__)
#include <immintrin.h>
#endif

#include "runtime/deformer.h"
#include "runtime/kernel.h"
#include "runtime_rigs.h"

namespace {

using namespace skinffd;

// Measured single-thread DRAM bandwidth of the target machine class (issue 3).
constexpr double kDramBytesPerSecond = 36e9;

using AlignedFloats = std::vector<float, runtime::kernel::AlignedAllocator<float>>;

struct Fixture {
  testing::TestRig rig;
  std::unique_ptr<runtime::Deformer> deformer;
  std::vector<float> euler, translations;
  AlignedFloats positions, normals;  // 64-byte aligned, as a vertex buffer would be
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

void SetCounters(benchmark::State& state, double vertices, double bytes_per_vertex) {
  state.counters["vertices/s"] = benchmark::Counter(vertices, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["B/vertex"] = bytes_per_vertex;
  state.counters["DRAM"] =
      benchmark::Counter(vertices * bytes_per_vertex / kDramBytesPerSecond, benchmark::Counter::kIsIterationInvariantRate);
}

// Times Evaluator::Run at `options.simd_level` (skipped where the CPU lacks
// it) and sets the throughput counters: the kernel's bytes read per vertex,
// the outputs written and, where not streamed, their write-allocate reads.
void TimeEvaluator(benchmark::State& state, const runtime::Deformer& deformer, const runtime::EvaluatorOptions& options,
                   const runtime::EulerPose& pose, const runtime::MeshOutput& out) {
  runtime::Evaluator evaluator(deformer, options);
  if (evaluator.simd_level() != options.simd_level) {
    state.SkipWithError("SIMD level not supported on this CPU");
    return;
  }
  if (!evaluator.Validate(pose, out).ok()) std::abort();
  for (auto _ : state) {
    evaluator.Run(pose, out);
    benchmark::DoNotOptimize(out.positions.data());
    benchmark::ClobberMemory();
  }
  const double written = 24, write_allocate = (evaluator.streamed_positions() ? 0 : 12) +
                                              (evaluator.streamed_normals() ? 0 : 12);
  SetCounters(state, deformer.vertex_count(), deformer.kernel_bytes_per_vertex() + written + write_allocate);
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
// moved/driver counter; 1/18 at the box's corners, 1/7.5 inside). Every
// driver is active (the pose's angles are all non-zero). drivers:0 is the
// same rig without drivers (LBS alone), so the two rows give the ratio
// LBS + correctives / LBS.
struct CharacterFixture {
  testing::TestRig rig;
  std::unique_ptr<runtime::Deformer> deformer;
  std::vector<float> euler, translations;
  AlignedFloats positions, normals;
};

CharacterFixture& GetCharacterFixture(uint32_t drivers) {
  static std::map<uint32_t, std::unique_ptr<CharacterFixture>> cache;
  auto& slot = cache[drivers];
  if (!slot) {
    slot = std::make_unique<CharacterFixture>();
    testing::RegionRigOptions o;
    o.drivers = drivers;
    slot->rig = testing::MakeRegionRig(o);
    if (!runtime::Deformer::Create(slot->rig.view(), &slot->deformer).ok()) std::abort();
    testing::MakeRandomPose(slot->rig, 1, &slot->euler, &slot->translations);
    for (const runtime::Driver& d : slot->rig.drivers)
      if (slot->euler[3 * d.joint + d.axis] == 0.0f) std::abort();  // all active
    slot->positions.assign(3 * size_t(slot->rig.vertex_count), 0.0f);
    slot->normals.assign(3 * size_t(slot->rig.vertex_count), 0.0f);
  }
  return *slot;
}

void RunCharacter(benchmark::State& state, uint32_t drivers, int threads, runtime::SimdLevel level) {
  CharacterFixture& f = GetCharacterFixture(drivers);
  runtime::EvaluatorOptions options;
  options.max_threads = threads;
  options.simd_level = level;
  TimeEvaluator(state, *f.deformer, options, runtime::EulerPose{f.euler, f.translations},
                runtime::MeshOutput{f.positions, 3, f.normals, 3});
  const uint32_t V = f.rig.vertex_count, blocks = (V + runtime::kernel::kBlock - 1) / runtime::kernel::kBlock;
  // Basis functions read per block (of 60), and the vertices a driver moves
  // on average, as a fraction of the mesh.
  state.counters["entries/block"] = double(f.deformer->ffd_entry_count()) / blocks;
  if (drivers > 0) {
    const auto dp = f.deformer->delta_positions();
    size_t moved = 0;
    for (size_t i = 0; i < dp.size(); i += 3) moved += dp[i] != 0.0f || dp[i + 1] != 0.0f || dp[i + 2] != 0.0f;
    state.counters["moved/driver"] = double(moved) / drivers / V;
  }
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
  evaluator.Run(runtime::EulerPose{f.euler, f.translations}, runtime::MeshOutput{f.positions, 3, {}, 3});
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
  SetCounters(state, V, 24.0 + 6.0 * K + 48.0);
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

// This machine's memory bandwidth, one thread, over buffers far larger than
// any cache: the reference for the DRAM-bound case. Memory/copy writes as
// many bytes as it reads, near the kernel's mix (30 B read, 24 written per
// vertex at K = 4); bench_table.py divides each large case's bytes per
// second by its rate.
void RunMemory(benchmark::State& state, bool copy) {
  const size_t bytes = size_t(1) << 30;  // moved per iteration
  AlignedFloats src((copy ? bytes / 2 : bytes) / sizeof(float), 1.0f), dst(copy ? src.size() : 0, 0.0f);
  for (auto _ : state) {
    if (copy) StreamCopy(src.data(), dst.data(), src.size());
    else benchmark::DoNotOptimize(Sum(src.data(), src.size()));
    benchmark::ClobberMemory();
  }
  state.counters["bytes/s"] = benchmark::Counter(double(bytes), benchmark::Counter::kIsIterationInvariantRate);
}

void RegisterAll() {
  using runtime::SimdLevel;
  using runtime::StreamingStores;
  const SimdLevel levels[] = {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512};
  benchmark::RegisterBenchmark("Memory/read", [](benchmark::State& s) { RunMemory(s, false); })->UseRealTime();
  benchmark::RegisterBenchmark("Memory/copy", [](benchmark::State& s) { RunMemory(s, true); })->UseRealTime();
  for (uint32_t D : {0u, 60u})
    for (int T : {1, 2})
      for (SimdLevel L : levels)
        benchmark::RegisterBenchmark(("Character/V:20580/K:4/drivers:" + std::to_string(D) + "/threads:" +
                                      std::to_string(T) + "/" + runtime::SimdLevelName(L))
                                         .c_str(),
                                     [=](benchmark::State& s) { RunCharacter(s, D, T, L); })
            ->UseRealTime();
  // 16k stays in L2 (the kernel's compute bound); 12M exceeds this VM's
  // 480 MiB last-level cache (the DRAM-bound case; 1M does not).
  for (uint32_t V : {2440u, 16384u, 100000u, 1000000u, 12000000u}) {
    const bool full = V == 2440 || V == 100000 || V == 1000000;  // the sizes: the whole matrix
    const std::string v = "/V:" + std::to_string(V);
    for (uint32_t K : {1u, 2u, 4u, 8u}) {
      if (!full && K != 4) continue;
      const std::string k = "/K:" + std::to_string(K);
      benchmark::RegisterBenchmark(("Reference" + v + k).c_str(),
                                   [=](benchmark::State& s) { RunReference(s, V, K); })
          ->UseRealTime();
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
