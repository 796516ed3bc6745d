// Generation latency of a generator (the bundled one by default, $H3D_GENERATOR otherwise) at 196
// frames on one thread: consistency sampling at 1, 2 and 4 steps and, for a diffusion model or as
// the denoiser's cost, 50 ODE steps (DDIM: one network evaluation a step, no guidance); and one
// training iteration's worth of network work (forward + backward of a batch of 16 x 196 frames).
//   build/release/tests/bench/h3d_bench_generate --benchmark_min_time=2
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <memory>

#include "diffusion/generator.hpp"
#include "formats/files.hpp"

namespace {

using h3d::diffusion::Generator;

const Generator& generator() {
  static const Generator g = [] {
    const char* env = std::getenv("H3D_GENERATOR");
    return Generator::load(env ? env : h3d::files::data_dir() + "/diffusion/generator.npz");
  }();
  return g;
}

// The network alone as a sampler sees it: `steps` evaluations of one 196-frame clip.
void BM_Denoiser196(benchmark::State& state) {
  const Generator& g = generator();
  const int T = 196, D = g.info().spec.features;
  h3d::nn::Mat<float> x = h3d::nn::Mat<float>::Random(D, T), x0;
  const std::vector<std::vector<int>> words{g.vocab().ids("a person raises the right arm")};
  for (auto _ : state) {
    for (int s = 0; s < state.range(0); ++s) {
      g.predict(x, 0.5, words, {}, {T}, T, x0);
      benchmark::DoNotOptimize(x0.data());
    }
  }
  state.SetLabel(std::to_string(state.range(0)) + " network evaluations");
}
BENCHMARK(BM_Denoiser196)->Arg(1)->Arg(2)->Arg(4)->Arg(50)->Unit(benchmark::kMillisecond);

// Whole generate() calls (noise, sampling, denormalisation) at the model's own sampler.
void BM_Generate196(benchmark::State& state) {
  const Generator& g = generator();
  h3d::diffusion::GenerateOptions o;
  o.frames = 196;
  o.steps = static_cast<int>(state.range(0));
  o.guidance = 1.0;
  if (!g.info().consistency) o.sampler = "ddim";
  for (auto _ : state) benchmark::DoNotOptimize(g.generate("a person raises the right arm", o));
  state.SetLabel(std::string(g.info().consistency ? "consistency" : "ddim") + ", " +
                 std::to_string(state.range(0)) + " steps, no guidance");
}
BENCHMARK(BM_Generate196)->Arg(1)->Arg(2)->Arg(4)->Unit(benchmark::kMillisecond);

// Training throughput: forward + backward of the denoiser on 16 clips of 196 frames.
void BM_TrainStep16x196(benchmark::State& state) {
  const Generator& g = generator();
  h3d::diffusion::Denoiser<float> net(g.info().spec);
  h3d::nn::Rng rng(1);
  net.init(rng);
  const int B = 16, T = 196;
  h3d::diffusion::DenoiserBatch b;
  b.T = T;
  b.t.assign(B, 0.5);
  b.lengths.assign(B, T);
  b.words.assign(B, g.vocab().ids("a person walks forward"));
  const h3d::nn::Mat<float> x = h3d::nn::Mat<float>::Random(g.info().spec.features, B * T);
  for (auto _ : state) {
    const auto& y = net.forward(x, b);
    net.backward(y);
  }
  state.SetItemsProcessed(state.iterations() * B * T);
  state.SetLabel("frames/s = items/s, one thread");
}
BENCHMARK(BM_TrainStep16x196)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
