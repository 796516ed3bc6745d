// Throughput of the IK mappers, one thread (Google Benchmark; figures in docs/performance.md), with the
// objective each reaches. The clips are real human motion: the reference HumanML3D new_joints
// (../shared/reference, or $H3D_REFERENCE_DIR: 7 clips, 1081 frames; walking, kicking, sitting
// down,
// ...) and the bundled synth motions (converters::synthesize of data/motions), turned into the
// default limb specification (heading mode) and mapped as `h3d map` does: frame 0 cold, then warm
// starts from the previous frame.
//
//   BM_Map/CORPUS/VARIANT   every clip of the corpus, one iteration = the corpus (at least 1 s)
//     counters: frames/s; NPR (mean of the seed's loss); pos (mean position error over frames and
//     limbs, normalised); rot (mean rotation error, degrees); it (iterations per frame; NLopt:
//     evaluations); conv (fraction of frames converged)
//   BM_ColdRoundTrip/VARIANT   one frame from a cold start (default strategy) on the spec of random
//     angles within the limits; ok = fraction recovered within 1e-4 and 0.05 degree
//
//   BM_Net/CORPUS/MODEL   the angle signal network on the same clips (one batched pass per clip:
//     what `h3d map --method net` does), MODEL = default (data/nao/angle_net.npz) or seed (the
//     seed's weights, ../shared/reference/text2motion-nao/angle_signal_net_best.npz); counters as
//     BM_Map, the errors measured by the same forward kinematics afterwards (not timed); more
//     models: H3D_BENCH_MODELS=NAME=PATH[,NAME=PATH...] adds BM_Net/CORPUS/NAME
//   BM_NetRefine/CORPUS/N   the default model's angles refined by N IK evaluations per frame
//     (mapper::ClipMapper, what `h3d map --method net --refine N` runs)
//   BM_NetClip/MODEL/T   the network on clips of T frames (the reference corpus cut into pieces of
//     T, one predict() per piece), to show the cost per call next to the cost per frame; MODEL =
//     default, fast, seed
//   BM_NetMap/CORPUS   what `h3d map --method net` runs per clip (mapper::ClipMapper: the network
//     and each frame's NPR by forward kinematics for the summary)
//
// Variants: nlopt (LD_LBFGS, analytic gradients: the default), nlopt_slsqp, nlopt_jets (gradients
// by ceres::Jet), nlopt_bobyqa (derivative-free), ceres (Levenberg-Marquardt, analytic Jacobians,
// limits as a penalty), ceres_jets, ceres_box (Ceres's own bounds), nlopt_smooth2 (smoothness
// weight 2).

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "converters/synth.hpp"
#include "formats/npy.hpp"
#include "mapper/angle_net.hpp"
#include "mapper/clip_mapper.hpp"
#include "mapper/ik.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"

#ifndef H3D_BENCH_REFERENCE_DIR
#define H3D_BENCH_REFERENCE_DIR "../shared/reference"
#endif

namespace {

namespace fs = std::filesystem;
using namespace h3d;
using namespace h3d::mapper;

struct Corpus {
  std::vector<std::vector<double>> specs;  // per clip, T x 28
  std::size_t frames = 0;
};

void add_clip(Corpus& c, const std::vector<double>& joints, std::size_t T) {
  c.specs.push_back(limb_spec(joints, T, SpecOptions{}));
  c.frames += T;
}

const Corpus& reference_corpus() {
  static const Corpus c = [] {
    Corpus r;
    const char* env = std::getenv("H3D_REFERENCE_DIR");
    const fs::path dir = fs::path(env ? env : H3D_BENCH_REFERENCE_DIR) / "humanml3d" / "new_joints";
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) return r;
    std::vector<std::string> files;
    for (const auto& e : fs::directory_iterator(dir, ec))
      if (e.path().extension() == ".npy") files.push_back(e.path().string());
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      const auto j = npy::load<double>(f);
      add_clip(r, j.data, j.shape[0]);
    }
    return r;
  }();
  return c;
}

const Corpus& synth_corpus() {
  static const Corpus c = [] {
    Corpus r;
    for (const auto& m : converters::load_motions(converters::default_motion_dir())) {
      std::size_t T = 0;
      const std::vector<double> j = converters::synthesize(m, T);
      add_clip(r, j, T);
    }
    return r;
  }();
  return c;
}

struct Variant {
  const char* name;
  std::function<void(IkOptions&)> set;
};

const std::vector<Variant>& variants() {
  static const std::vector<Variant> v = {
      {"nlopt", [](IkOptions&) {}},
      {"nlopt_slsqp", [](IkOptions& o) { o.algorithm = "LD_SLSQP"; }},
      {"nlopt_jets", [](IkOptions& o) { o.derivatives = IkDerivatives::kAutoDiff; }},
      {"nlopt_bobyqa",
       [](IkOptions& o) {
         o.algorithm = "LN_BOBYQA";
         o.max_iterations = 2000;
       }},
      {"ceres", [](IkOptions& o) { o.method = IkMethod::kCeres; }},
      {"ceres_jets",
       [](IkOptions& o) {
         o.method = IkMethod::kCeres;
         o.derivatives = IkDerivatives::kAutoDiff;
       }},
      {"ceres_box",
       [](IkOptions& o) {
         o.method = IkMethod::kCeres;
         o.ceres_box_bounds = true;
       }},
      {"nlopt_smooth2", [](IkOptions& o) { o.smooth_weight = 2; }},
  };
  return v;
}

// frames/s over the run, and the mean NPR, position and rotation errors over frames and limbs.
void set_counters(benchmark::State& state, double frames, const NprReport& r) {
  double pos = 0, rot = 0;
  for (const auto& l : r.limbs) pos += l.position / 4, rot += l.rotation_deg / 4;
  state.counters["frames/s"] = benchmark::Counter(frames * static_cast<double>(state.iterations()),
                                                  benchmark::Counter::kIsRate);
  state.counters["NPR"] = r.total;
  state.counters["pos"] = pos;
  state.counters["rot"] = rot;
}

void BM_Map(benchmark::State& state, const Corpus& (*get)(), const Variant* v) {
  const Corpus* corpus = &get();
  if (corpus->specs.empty()) {
    state.SkipWithError("corpus absent (set H3D_REFERENCE_DIR)");
    return;
  }
  IkOptions o;
  v->set(o);
  const RobotModel& m = RobotModel::nao();
  IkSolver ik(m, o);
  std::vector<double> q;
  IkClipSummary cs;
  NprMean mean;
  double iterations = 0, converged = 0;
  for (auto _ : state) {
    mean = NprMean{};
    iterations = converged = 0;
    for (const auto& spec : corpus->specs) {
      const std::size_t T = spec.size() / 28;
      q.resize(T * m.dof());
      ik.solve_clip(spec.data(), T, q.data(), cs);
      for (const auto& f : cs.frames) mean.add(f.npr);
      iterations += static_cast<double>(cs.iterations);
      converged += static_cast<double>(cs.converged);
      benchmark::DoNotOptimize(q.data());
    }
  }
  const double frames = static_cast<double>(corpus->frames);
  set_counters(state, frames, mean.mean());
  state.counters["it"] = iterations / frames;
  state.counters["conv"] = converged / frames;
}

void BM_ColdRoundTrip(benchmark::State& state, const Variant* v) {
  IkOptions o;
  v->set(o);
  const RobotModel& m = RobotModel::nao();
  IkSolver ik(m, o);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<std::vector<double>> targets;
  FkData<double> fk;
  for (int t = 0; t < 200; ++t) {
    Eigen::VectorXd q(static_cast<Eigen::Index>(m.dof()));
    for (Eigen::Index i = 0; i < q.size(); ++i)
      q[i] = m.lower()[i] + u(rng) * (m.upper()[i] - m.lower()[i]);
    std::vector<double> s(28);
    robot_spec(m, q.data(), fk, s.data());
    targets.push_back(s);
  }
  std::vector<double> q(m.dof());
  IkFrameSummary s;
  std::size_t i = 0, ok = 0, n = 0;
  for (auto _ : state) {
    ik.solve(targets[i % targets.size()].data(), q.data(), false, nullptr, s);
    double ep = 0, er = 0;
    for (const auto& l : s.npr.limbs)
      ep = std::max(ep, l.position), er = std::max(er, l.rotation_deg);
    ok += ep <= 1e-4 && er <= 0.05;
    ++n;
    ++i;
  }
  state.counters["frames/s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["ok"] = static_cast<double>(ok) / static_cast<double>(n);
}

std::string seed_model_path() {
  const char* env = std::getenv("H3D_REFERENCE_DIR");
  return (fs::path(env ? env : H3D_BENCH_REFERENCE_DIR) / "text2motion-nao" /
          "angle_signal_net_best.npz")
      .string();
}

void BM_Net(benchmark::State& state, const Corpus& (*get)(), std::string path) {
  const Corpus* corpus = &get();
  std::error_code ec;
  if (corpus->specs.empty() || !fs::exists(path, ec)) {
    state.SkipWithError("corpus or model absent (set H3D_REFERENCE_DIR)");
    return;
  }
  AngleNet net;
  try {
    net = AngleNet::load(path);
  } catch (const std::exception& e) {
    state.SkipWithError(e.what());
    return;
  }
  AnglePredictor predictor(net);
  const RobotModel& m = RobotModel::nao();
  std::vector<std::vector<float>> specf, qf;
  for (const auto& spec : corpus->specs) {
    specf.emplace_back(spec.begin(), spec.end());
    qf.emplace_back(spec.size() / 28 * m.dof());
  }
  for (auto _ : state) {
    for (std::size_t c = 0; c < specf.size(); ++c) {
      predictor.predict(specf[c].data(), specf[c].size() / 28, qf[c].data());
      benchmark::DoNotOptimize(qf[c].data());
    }
  }
  // The errors, by the same kinematics as the IK's.
  NprMean mean;
  FkData<double> fk;
  const std::array<double, 4> lengths = limb_lengths(m);
  std::vector<double> q(m.dof());
  double pred[28];
  for (std::size_t c = 0; c < specf.size(); ++c)
    for (std::size_t t = 0; t < specf[c].size() / 28; ++t) {
      for (std::size_t i = 0; i < m.dof(); ++i) q[i] = qf[c][t * m.dof() + i];
      robot_spec(m, q.data(), fk, pred);
      mean.add(npr_report(pred, corpus->specs[c].data() + t * 28, lengths));
    }
  set_counters(state, static_cast<double>(corpus->frames), mean.mean());
}

void BM_NetClip(benchmark::State& state, std::string path, std::size_t T) {
  const Corpus* corpus = &reference_corpus();
  std::error_code ec;
  if (corpus->specs.empty() || !fs::exists(path, ec)) {
    state.SkipWithError("corpus or model absent (set H3D_REFERENCE_DIR)");
    return;
  }
  const AngleNet net = AngleNet::load(path);
  AnglePredictor predictor(net);
  std::vector<std::vector<float>> pieces;
  for (const auto& spec : corpus->specs)
    for (std::size_t t0 = 0; t0 + T <= spec.size() / 28; t0 += T)
      pieces.emplace_back(spec.begin() + static_cast<std::ptrdiff_t>(t0 * 28),
                          spec.begin() + static_cast<std::ptrdiff_t>((t0 + T) * 28));
  std::vector<float> q(T * static_cast<std::size_t>(net.outputs()));
  for (auto _ : state)
    for (const auto& p : pieces) {
      predictor.predict(p.data(), T, q.data());
      benchmark::DoNotOptimize(q.data());
    }
  const double frames = static_cast<double>(pieces.size() * T);
  state.counters["frames/s"] =
      benchmark::Counter(frames * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["calls/s"] = benchmark::Counter(
      static_cast<double>(pieces.size()) * static_cast<double>(state.iterations()),
      benchmark::Counter::kIsRate);
}

void BM_NetRefine(benchmark::State& state, const Corpus& (*get)(), int refine) {
  const Corpus* corpus = &get();
  std::error_code ec;
  if (corpus->specs.empty() || !fs::exists(default_model_path(), ec)) {
    state.SkipWithError("corpus or model absent (set H3D_REFERENCE_DIR)");
    return;
  }
  const AngleNet net = AngleNet::load(default_model_path());
  const RobotModel& m = RobotModel::nao();
  MappingSetup setup;
  setup.use_net = true;
  setup.net = &net;
  setup.refine_iterations = refine;
  ClipMapper mapper(m, setup);
  std::vector<double> q;
  IkClipSummary cs;
  NprMean mean;
  for (auto _ : state) {
    mean = NprMean{};
    for (const auto& spec : corpus->specs) {
      const std::size_t T = spec.size() / 28;
      q.resize(T * m.dof());
      mapper.map(spec.data(), T, q.data(), cs);
      for (const auto& f : cs.frames) mean.add(f.npr);
      benchmark::DoNotOptimize(q.data());
    }
  }
  set_counters(state, static_cast<double>(corpus->frames), mean.mean());
}

void BM_NetMap(benchmark::State& state, const Corpus& (*get)()) { BM_NetRefine(state, get, 0); }

const bool registered = [] {
  for (const Variant& v : variants()) {
    benchmark::RegisterBenchmark(("BM_Map/reference/" + std::string(v.name)).c_str(), BM_Map,
                                 &reference_corpus, &v)
        ->Unit(benchmark::kMillisecond)
        ->MinTime(1.0);
  }
  for (const Variant& v : variants()) {
    benchmark::RegisterBenchmark(("BM_Map/synth/" + std::string(v.name)).c_str(), BM_Map,
                                 &synth_corpus, &v)
        ->Unit(benchmark::kMillisecond)
        ->MinTime(1.0);
  }
  for (const Variant& v : variants()) {
    if (std::string(v.name) == "nlopt_smooth2") continue;
    benchmark::RegisterBenchmark(("BM_ColdRoundTrip/" + std::string(v.name)).c_str(),
                                 BM_ColdRoundTrip, &v)
        ->Unit(benchmark::kMicrosecond)
        ->Iterations(std::string(v.name).find("jets") != std::string::npos ||
                             std::string(v.name) == "nlopt_bobyqa"
                         ? 40
                         : 200);
  }
  // Models: the bundled one, the seed's, and NAME=PATH pairs of $H3D_BENCH_MODELS (comma-separated).
  std::vector<std::pair<std::string, std::string>> models{{"default", default_model_path()},
                                                          {"seed", seed_model_path()}};
  if (const char* extra = std::getenv("H3D_BENCH_MODELS")) {
    std::string list = extra;
    std::size_t a = 0;
    while (a < list.size()) {
      std::size_t b = list.find(',', a);
      if (b == std::string::npos) b = list.size();
      const std::string item = list.substr(a, b - a);
      const std::size_t eq = item.find('=');
      if (eq != std::string::npos) models.emplace_back(item.substr(0, eq), item.substr(eq + 1));
      a = b + 1;
    }
  }
  for (const char* corpus : {"reference", "synth"})
    for (const auto& [name, path] : models)
      benchmark::RegisterBenchmark(("BM_Net/" + std::string(corpus) + "/" + name).c_str(), BM_Net,
                                   std::string(corpus) == "reference" ? &reference_corpus
                                                                      : &synth_corpus,
                                   path)
          ->Unit(benchmark::kMillisecond)
          ->MinTime(1.0);
  for (const auto& [name, path] :
       std::vector<std::pair<std::string, std::string>>{{"default", default_model_path()},
                                                        {"fast", fast_model_path()},
                                                        {"seed", seed_model_path()}})
    for (const std::size_t T : {1, 8, 16, 40, 100, 199})
      benchmark::RegisterBenchmark(("BM_NetClip/" + name + "/" + std::to_string(T)).c_str(),
                                   BM_NetClip, path, T)
          ->Unit(benchmark::kMicrosecond)
          ->MinTime(0.5);
  for (const char* corpus : {"reference", "synth"})
    benchmark::RegisterBenchmark(("BM_NetMap/" + std::string(corpus)).c_str(), BM_NetMap,
                                 std::string(corpus) == "reference" ? &reference_corpus
                                                                    : &synth_corpus)
        ->Unit(benchmark::kMillisecond)
        ->MinTime(1.0);
  for (const char* corpus : {"reference", "synth"})
    for (const int refine : {5, 10})
      benchmark::RegisterBenchmark(
          ("BM_NetRefine/" + std::string(corpus) + "/" + std::to_string(refine)).c_str(),
          BM_NetRefine, std::string(corpus) == "reference" ? &reference_corpus : &synth_corpus,
          refine)
          ->Unit(benchmark::kMillisecond)
          ->MinTime(1.0);
  return true;
}();

}  // namespace

BENCHMARK_MAIN();
