// Runtime evaluation throughput: the Evaluator against a plain scalar
// reference loop (LBS with float weights, no FFD) in the same binary, so each
// figure comes with a ratio. Counters: vertices per second.
#include <map>
#include <memory>
#include <tuple>
#include <vector>

#include <benchmark/benchmark.h>

#include "runtime/deformer.h"
#include "test_rigs.h"

namespace {

using namespace skinffd;

struct Fixture {
  fitter::BakedRig rig;
  std::unique_ptr<runtime::Deformer> deformer;
  std::vector<float> euler, translations, positions, normals;
};

Fixture& GetFixture(uint32_t vertices, uint32_t influences, uint32_t drivers) {
  static std::map<std::tuple<uint32_t, uint32_t, uint32_t>, std::unique_ptr<Fixture>> cache;
  auto& slot = cache[{vertices, influences, drivers}];
  if (!slot) {
    slot = std::make_unique<Fixture>();
    testing::SyntheticRigOptions o;
    o.vertices = vertices;
    o.influences = influences;
    o.drivers = drivers;
    o.joints = 32;
    o.sparse_weights = false;
    slot->rig = testing::MakeSyntheticRig(o);
    if (!runtime::Deformer::Create(slot->rig.view(), &slot->deformer).ok()) std::abort();
    testing::MakeRandomPose(slot->rig, 1, &slot->euler, &slot->translations);
    slot->positions.resize(3 * size_t(vertices));
    slot->normals.resize(3 * size_t(vertices));
  }
  return *slot;
}

// Evaluator::Run: FK + FFD + LBS, positions and normals.
void BM_Evaluator(benchmark::State& state) {
  Fixture& f = GetFixture(uint32_t(state.range(0)), uint32_t(state.range(1)), uint32_t(state.range(2)));
  runtime::Evaluator evaluator(*f.deformer, runtime::EvaluatorOptions{int(state.range(3)), 16384});
  const runtime::EulerPose pose{f.euler, f.translations};
  const runtime::MeshOutput out{f.positions, 3, f.normals, 3};
  if (!evaluator.Validate(pose, out).ok()) std::abort();
  for (auto _ : state) {
    evaluator.Run(pose, out);
    benchmark::DoNotOptimize(f.positions.data());
    benchmark::ClobberMemory();
  }
  state.counters["vertices/s"] = benchmark::Counter(double(state.range(0)), benchmark::Counter::kIsIterationInvariantRate);
}

// The reference: the plain C++ loop a game would write first (single thread,
// float weights precomputed, LBS of positions and normals, no FFD).
void BM_ScalarReference(benchmark::State& state) {
  Fixture& f = GetFixture(uint32_t(state.range(0)), uint32_t(state.range(1)), 0);
  const uint32_t V = f.rig.vertex_count, K = f.rig.influences;
  std::vector<float> weights(f.rig.weights.size());
  for (size_t i = 0; i < weights.size(); ++i) weights[i] = f.rig.weights[i] / 65535.0f;
  runtime::Evaluator evaluator(*f.deformer);
  evaluator.Run(runtime::EulerPose{f.euler, f.translations}, runtime::MeshOutput{f.positions, 3, {}, 3});
  const auto skin = evaluator.skin_matrices();
  for (auto _ : state) {
    for (uint32_t v = 0; v < V; ++v) {
      float m[12] = {};
      for (uint32_t k = 0; k < K; ++k) {
        const float w = weights[v * K + k];
        const float* s = &skin[f.rig.joints[v * K + k]].m[0][0];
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
  state.counters["vertices/s"] = benchmark::Counter(double(V), benchmark::Counter::kIsIterationInvariantRate);
}

// Args: vertices, influences, drivers (0: LBS only), threads.
BENCHMARK(BM_Evaluator)->ArgsProduct({{2440, 100000}, {4}, {0, 1}, {1, 2}})->UseRealTime();
BENCHMARK(BM_ScalarReference)->ArgsProduct({{2440, 100000}, {4}})->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
