#include "diffusion/generator.hpp"

#include <cmath>

#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "formats/npz.hpp"

namespace h3d::diffusion {

using nn::Mat;

void consistency_coefficients(const Schedule& sch, double t, double* c_skip, double* c_out) {
  const double s = 0.5, u = 10000.0 * (t - sch.t_min());
  *c_skip = s * s / (s * s + u * u);
  *c_out = u / std::sqrt(s * s + u * u);
}

Generator::Generator(const GeneratorInfo& info, Vocabulary vocab, std::vector<double> mean,
                     std::vector<double> std)
    : info_(info),
      vocab_(std::move(vocab)),
      schedule_(Schedule::by_name(info.schedule)),
      mean_(std::move(mean)),
      std_(std::move(std)),
      net_(std::make_shared<Denoiser<float>>(info.spec)) {
  if (mean_.size() != static_cast<std::size_t>(info.spec.features) || std_.size() != mean_.size())
    throw Error("generator: the feature statistics do not match the network's features");
  if (info.spec.external_dim == 0 && static_cast<std::size_t>(info.spec.vocab) != vocab_.size())
    throw Error("generator: the vocabulary does not match the word embeddings");
  net_->set_word_weights(vocab_.idf());
}

namespace {

constexpr const char* kFormat = "h3dkit-generator";

nlohmann::json spec_json(const DenoiserSpec& s) {
  return {{"features", s.features},   {"channels", s.channels},
          {"blocks", s.blocks},       {"kernel", s.kernel},
          {"attention_heads", s.attention_heads}, {"vocab", s.vocab},
          {"word_dim", s.word_dim},   {"external_dim", s.external_dim},
          {"text_pool", s.attention_pool ? "attention" : "mean"}};
}

DenoiserSpec spec_from(const nlohmann::json& j) {
  DenoiserSpec s;
  s.features = j.at("features").get<int>();
  s.channels = j.at("channels").get<int>();
  s.blocks = j.at("blocks").get<int>();
  s.kernel = j.at("kernel").get<int>();
  s.attention_heads = j.at("attention_heads").get<int>();
  s.vocab = j.at("vocab").get<int>();
  s.word_dim = j.at("word_dim").get<int>();
  s.external_dim = j.at("external_dim").get<int>();
  const std::string pool = j.value("text_pool", std::string("mean"));
  if (pool != "attention" && pool != "mean") throw std::invalid_argument("text_pool '" + pool + "'");
  s.attention_pool = pool == "attention";
  return s;
}

std::string bytes_of(const npy::Array<std::uint8_t>& a) {
  return std::string(a.data.begin(), a.data.end());
}

}  // namespace

void Generator::save(const std::string& path) const {
  npz::Writer w;
  const nlohmann::json meta = {{"format", kFormat},
                               {"version", 1},
                               {"spec", spec_json(info_.spec)},
                               {"schedule", info_.schedule},
                               {"consistency", info_.consistency},
                               {"guidance_distilled", info_.guidance_distilled},
                               {"max_frames", info_.max_frames},
                               {"trained_on", info_.trained_on}};
  const std::string m = meta.dump();
  w.add<std::uint8_t>("h3d_generator", {m.size()}, reinterpret_cast<const std::uint8_t*>(m.data()));
  const std::string v = vocab_.serialize();
  w.add<std::uint8_t>("vocabulary", {v.size()}, reinterpret_cast<const std::uint8_t*>(v.data()));
  if (!vocab_.idf().empty()) w.add<double>("vocabulary_idf", {vocab_.idf().size()}, vocab_.idf().data());
  w.add<double>("mean", {mean_.size()}, mean_.data());
  w.add<double>("std", {std_.size()}, std_.data());
  for (const nn::Tensor& t : net_->state()) {
    std::vector<float> f(t.data.begin(), t.data.end());
    w.add<float>("net." + t.name, t.shape, f.data());
  }
  w.save(path);
}

Generator Generator::load(const std::string& path) {
  const npz::Archive a = npz::Archive::load(path);
  if (!a.contains("h3d_generator"))
    throw Error(path, "is not an h3dkit generator (no 'h3d_generator' entry)");
  GeneratorInfo info;
  try {
    const nlohmann::json meta = nlohmann::json::parse(bytes_of(a.get<std::uint8_t>("h3d_generator")));
    if (meta.at("format").get<std::string>() != kFormat || meta.at("version").get<int>() != 1)
      throw Error(path, "is not a version-1 h3dkit generator");
    info.spec = spec_from(meta.at("spec"));
    info.schedule = meta.at("schedule").get<std::string>();
    info.consistency = meta.at("consistency").get<bool>();
    info.guidance_distilled = meta.at("guidance_distilled").get<double>();
    info.max_frames = meta.at("max_frames").get<int>();
    info.trained_on = meta.value("trained_on", std::string());
  } catch (const nlohmann::json::exception& e) {
    throw Error(path, std::string("damaged generator settings: ") + e.what());
  } catch (const std::invalid_argument& e) {
    throw Error(path, std::string("damaged generator settings: ") + e.what());
  }
  std::string why;
  if (!info.spec.IsValid(&why)) throw Error(path, "generator settings: " + why);
  if (info.max_frames < 1 || info.max_frames > 100000)
    throw Error(path, "generator settings: max_frames out of range");
  Vocabulary vocab;
  if (info.spec.external_dim == 0) {
    vocab = Vocabulary::deserialize(bytes_of(a.get<std::uint8_t>("vocabulary")), path);
    if (a.contains("vocabulary_idf")) {
      try {
        vocab.set_idf(a.get<double>("vocabulary_idf").data);
      } catch (const Error& e) {
        throw Error(path, e.problem());
      }
    }
  }
  const auto mean = a.get<double>("mean"), sd = a.get<double>("std");
  if (mean.size() != static_cast<std::size_t>(info.spec.features) || sd.size() != mean.size())
    throw Error(path, "mean and std must have " + std::to_string(info.spec.features) + " values");
  for (std::size_t i = 0; i < sd.size(); ++i)
    if (!std::isfinite(mean.data[i]) || !std::isfinite(sd.data[i]) || !(sd.data[i] > 0))
      throw Error(path, "mean and std must be finite with std > 0");
  Generator g;
  try {
    g = Generator(info, vocab, mean.data, sd.data);
  } catch (const Error& e) {
    throw Error(path, e.problem());
  }
  std::vector<nn::Tensor> tensors;
  for (const std::string& n : a.names()) {
    if (n.rfind("net.", 0) != 0) continue;
    const npy::Array<double> t = a.get<double>(n);
    for (double x : t.data)
      if (!std::isfinite(x)) throw Error(path, "tensor '" + n + "' holds non-finite values");
    tensors.push_back({n.substr(4), t.shape, t.data});
  }
  g.net_->load_state(tensors, path);
  return g;
}

void Generator::predict(const Mat<float>& x, double t, const std::vector<std::vector<int>>& words,
                        const Mat<float>& external, const std::vector<int>& lengths, int T,
                        Mat<float>& x0) const {
  DenoiserBatch b;
  b.T = T;
  b.t.assign(lengths.size(), t);
  b.lengths = lengths;
  b.words = words;
  b.external = external;
  net_->predict(x, b, x0);
  if (info_.consistency) {
    double cs = 0, co = 0;
    consistency_coefficients(schedule_, t, &cs, &co);
    x0 = static_cast<float>(cs) * x + static_cast<float>(co) * x0;
    x0.array().rowwise() *= frame_mask<float>(lengths, T).row(0).array();
  }
}

std::vector<GeneratedSample> Generator::generate(const std::string& text,
                                                 const GenerateOptions& opt,
                                                 std::vector<std::string>* unknown) const {
  if (info_.spec.external_dim > 0)
    throw Error("this generator was trained on external text embeddings: give one (.npy)");
  return sample(vocab_.ids(text, unknown), {}, opt);
}

std::vector<GeneratedSample> Generator::generate(const std::vector<float>& embedding,
                                                 const GenerateOptions& opt) const {
  if (info_.spec.external_dim == 0)
    throw Error("this generator reads words, not external text embeddings");
  if (embedding.size() != static_cast<std::size_t>(info_.spec.external_dim))
    throw Error("the text embedding has " + std::to_string(embedding.size()) +
                " values, the generator needs " + std::to_string(info_.spec.external_dim));
  for (float v : embedding)
    if (!std::isfinite(v)) throw Error("the text embedding holds non-finite values");
  return sample({}, embedding, opt);
}

std::vector<GeneratedSample> Generator::sample(const std::vector<int>& words,
                                               const std::vector<float>& embedding,
                                               const GenerateOptions& opt) const {
  if (opt.frames < 2 || opt.frames > info_.max_frames)
    throw Error("--frames must be in [2, " + std::to_string(info_.max_frames) + "]");
  if (opt.samples < 1 || opt.samples > 1024) throw Error("--samples must be in [1, 1024]");
  std::string sampler = opt.sampler;
  if (sampler == "auto") sampler = info_.consistency ? "consistency" : "dpm++2m";
  const bool consistency = sampler == "consistency";
  if (consistency && !info_.consistency)
    throw Error("consistency sampling needs a distilled generator (this one is not): use an ODE "
                "solver (--sampler dpm++2m)");
  if (!consistency && info_.consistency)
    throw Error("this generator is a consistency model: sample it with --sampler consistency");
  const Solver solver = consistency ? Solver::kDdim : solver_by_name(sampler);
  const int steps = opt.steps > 0 ? opt.steps : (consistency ? 4 : 20);
  if (steps > 1000) throw Error("--steps must be at most 1000");
  const double w = opt.guidance >= 0 ? opt.guidance : (consistency ? 1.0 : 2.5);
  if (!std::isfinite(w) || w > 100) throw Error("--guidance must be in [0, 100]");

  const int B = opt.samples, T = opt.frames, D = info_.spec.features;
  const bool guide = w != 1.0;
  std::vector<std::vector<int>> ws;
  Mat<float> ext;
  const int n = guide ? 2 * B : B;
  if (info_.spec.external_dim > 0) {
    ext = Mat<float>::Zero(info_.spec.external_dim, n);
    for (int b = 0; b < B; ++b)
      for (int k = 0; k < info_.spec.external_dim; ++k) ext(k, b) = embedding[k];
  } else {
    ws.assign(static_cast<std::size_t>(n), {});
    for (int b = 0; b < B; ++b) ws[static_cast<std::size_t>(b)] = words;
  }
  const std::vector<int> lengths(static_cast<std::size_t>(n), T);
  // Conditional and unconditional halves in one batch: x0 = x0_u + w (x0_c - x0_u).
  auto model = [&](const Mat<float>& x, double t, Mat<float>& x0) {
    if (!guide) {
      predict(x, t, ws, ext, lengths, T, x0);
      return;
    }
    Mat<float> xx(D, 2 * static_cast<Eigen::Index>(B) * T), out;
    xx.leftCols(x.cols()) = x;
    xx.rightCols(x.cols()) = x;
    predict(xx, t, ws, ext, lengths, T, out);
    const Mat<float> c = out.leftCols(x.cols()), u = out.rightCols(x.cols());
    x0 = u + static_cast<float>(w) * (c - u);
  };
  nn::Rng rng(opt.seed);
  Mat<float> x(D, static_cast<Eigen::Index>(B) * T);
  fill_normal(x, rng);
  if (consistency) {
    consistency_sample<float>(schedule_, model, x, consistency_times(schedule_, steps), rng);
  } else {
    solve_ode<float>(schedule_, model, x, {solver, steps, Spacing::kLambda});
  }
  std::vector<GeneratedSample> out(static_cast<std::size_t>(B));
  for (int b = 0; b < B; ++b) {
    GeneratedSample& s = out[static_cast<std::size_t>(b)];
    s.frames = T;
    s.features.resize(static_cast<std::size_t>(T) * D);
    for (int t = 0; t < T; ++t)
      for (int d = 0; d < D; ++d)
        s.features[static_cast<std::size_t>(t) * D + d] = static_cast<float>(
            x(d, static_cast<Eigen::Index>(b) * T + t) * std_[d] + mean_[d]);
  }
  return out;
}

}  // namespace h3d::diffusion
