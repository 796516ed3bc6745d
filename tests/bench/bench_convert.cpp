// In-memory throughput of the HumanML3D converters (Google Benchmark; run by scripts/bench.sh,
// figures in docs/performance.md). The clips are realistic: the bundled sample motions (data/motions) played
// through the skeleton by converters::synthesize, looped back and forth to 200 frames from random
// start frames, turned about Y and moved by random amounts; their features are the encoder's output
// of the same motions.
//
//   BM_Decode            decode(): (200, 263) features -> (200, 22, 3) joints, double in and out
//   BM_Encode            encode(): (200, 22, 3) joints -> (199, 263) features
//   BM_ConvertFile/...   everything `h3d convert` does to one file except the file system: parse a
//   float32
//                        .npy image, convert_clip() (checks, decode/encode, plausibility, float32
//                        output) and serialise the output .npy image
//   BM_CopyFileImage     memcpy of the same float32 features image: the in-memory floor
//
// Each runs with 1 thread and with one thread per CPU. "frames/s" is the total over threads,
// "frames/s/thread" the per-thread rate (compare the latter with single-core reference figures).

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "converters/convert_job.hpp"
#include "converters/features.hpp"
#include "converters/skeleton.hpp"
#include "converters/synth.hpp"
#include "formats/npy.hpp"

namespace {

using namespace h3d;
using namespace h3d::converters;

constexpr std::size_t kFrames = 200;
constexpr std::size_t kJ = 22;
constexpr std::size_t kD = feature_dim(kJ);
constexpr int kClips = 24;

struct Clip {
  std::vector<double> joints;            // (kFrames, 22, 3)
  std::vector<double> features;          // (kFrames, 263): the encoding of kFrames + 1 frames
  std::string joints_npy, features_npy;  // float32 .npy images of the same
};

// kFrames + 1 frames of a motion, played forward and backward from `start`, turned and moved.
std::vector<double> make_clip(const std::vector<double>& m, std::size_t T, std::size_t start,
                              double yaw, double dx, double dz, std::size_t frames) {
  std::vector<double> out(frames * kJ * 3);
  const double c = std::cos(yaw), s = std::sin(yaw);
  const std::size_t period = T > 1 ? 2 * (T - 1) : 1;
  for (std::size_t t = 0; t < frames; ++t) {
    std::size_t k = (start + t) % period;
    if (k >= T) k = period - k;
    for (std::size_t j = 0; j < kJ; ++j) {
      const double* p = &m[(k * kJ + j) * 3];
      double* o = &out[(t * kJ + j) * 3];
      o[0] = c * p[0] + s * p[2] + dx;
      o[1] = p[1];
      o[2] = -s * p[0] + c * p[2] + dz;
    }
  }
  return out;
}

template <class T>
std::string npy_image(const std::vector<std::size_t>& shape, const std::vector<double>& v) {
  std::vector<T> f(v.begin(), v.end());
  std::string bytes;
  npy::encode(shape, f.data(), bytes);
  return bytes;
}

const std::vector<Clip>& clips() {
  static const std::vector<Clip> all = [] {
    const std::vector<SynthMotion> motions = load_motions(default_motion_dir());
    std::vector<std::vector<double>> played;
    std::vector<std::size_t> lengths;
    for (const SynthMotion& m : motions) {
      std::size_t T = 0;
      played.push_back(synthesize(m, T));
      lengths.push_back(T);
    }
    std::mt19937 rng(20240611);
    std::uniform_real_distribution<double> angle(0, 6.283185307179586), shift(-5, 5);
    const Skeleton& skel = Skeleton::humanml3d();
    std::vector<Clip> v;
    for (int i = 0; i < kClips; ++i) {
      const std::size_t m = static_cast<std::size_t>(i) % played.size();
      const std::size_t start = rng() % (2 * lengths[m]);
      const std::vector<double> j =
          make_clip(played[m], lengths[m], start, angle(rng), shift(rng), shift(rng), kFrames + 1);
      Clip c;
      c.features = encode(j, kFrames + 1, skel);
      c.joints.assign(j.begin(), j.begin() + static_cast<long>(kFrames * kJ * 3));
      c.joints_npy = npy_image<float>({kFrames, kJ, 3}, c.joints);
      c.features_npy = npy_image<float>({kFrames, kD}, c.features);
      v.push_back(std::move(c));
    }
    return v;
  }();
  return all;
}

void report(benchmark::State& state, std::size_t frames_per_iteration) {
  const double frames =
      static_cast<double>(state.iterations() * static_cast<long>(frames_per_iteration));
  state.SetItemsProcessed(static_cast<int64_t>(frames));
  state.counters["frames/s"] = benchmark::Counter(frames, benchmark::Counter::kIsRate);
  state.counters["frames/s/thread"] =
      benchmark::Counter(frames, benchmark::Counter::kAvgThreadsRate);
}

void BM_Decode(benchmark::State& state) {
  const std::vector<Clip>& cs = clips();
  std::vector<double> out(kFrames * kJ * 3);
  std::size_t i = static_cast<std::size_t>(state.thread_index());
  for (auto _ : state) {
    decode(cs[i % cs.size()].features.data(), kFrames, kJ, out.data());
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
    ++i;
  }
  report(state, kFrames);
}

void BM_Encode(benchmark::State& state) {
  const std::vector<Clip>& cs = clips();
  const Skeleton& skel = Skeleton::humanml3d();
  const EncodeOptions opt;
  EncodeWorkspace ws;
  std::vector<double> out((kFrames - 1) * kD);
  std::size_t i = static_cast<std::size_t>(state.thread_index());
  for (auto _ : state) {
    encode(cs[i % cs.size()].joints.data(), kFrames, skel, opt, ws, out.data());
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
    ++i;
  }
  report(state, kFrames);
}

void BM_ConvertFile(benchmark::State& state, Target to) {
  const std::vector<Clip>& cs = clips();
  ClipOptions opt;
  opt.to = to;
  ClipWorkspace ws;
  ClipOutput out;
  std::string image;
  std::size_t i = static_cast<std::size_t>(state.thread_index());
  for (auto _ : state) {
    const Clip& c = cs[i % cs.size()];
    const std::string& in = to == Target::kJoints ? c.features_npy : c.joints_npy;
    npy::decode(in.data(), in.size(), "clip", ws.input);
    convert_clip(opt, ws, out);
    npy::encode(out.shape, out.data.data(), image);
    benchmark::DoNotOptimize(image.data());
    ++i;
  }
  report(state, kFrames);
}

void BM_CopyFileImage(benchmark::State& state) {
  const std::vector<Clip>& cs = clips();
  std::vector<char> dst(cs[0].features_npy.size());
  std::size_t i = static_cast<std::size_t>(state.thread_index());
  for (auto _ : state) {
    const std::string& src = cs[i % cs.size()].features_npy;
    std::memcpy(dst.data(), src.data(), std::min(src.size(), dst.size()));
    benchmark::DoNotOptimize(dst.data());
    benchmark::ClobberMemory();
    ++i;
  }
  report(state, kFrames);
}

BENCHMARK(BM_Decode)->Threads(1)->ThreadPerCpu()->UseRealTime();
BENCHMARK(BM_Encode)->Threads(1)->ThreadPerCpu()->UseRealTime();
BENCHMARK_CAPTURE(BM_ConvertFile, to_joints, Target::kJoints)
    ->Threads(1)
    ->ThreadPerCpu()
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_ConvertFile, to_features, Target::kFeatures)
    ->Threads(1)
    ->ThreadPerCpu()
    ->UseRealTime();
BENCHMARK(BM_CopyFileImage)->Threads(1)->ThreadPerCpu()->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
