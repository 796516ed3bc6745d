#include "diffusion/train.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <memory>
#include <thread>

#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npz.hpp"

namespace h3d::diffusion {
namespace fs = std::filesystem;
using MatF = nn::Mat<float>;

bool TrainGenOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (corpora.empty()) return fail("no training corpus given");
  if (output.empty()) return fail("no output model file given");
  if (iterations < 1) return fail("--iterations must be >= 1");
  if (distill_iterations < 0) return fail("--distill-iterations must be >= 0");
  if (batch < 1 || batch > 4096) return fail("--batch must be in [1, 4096]");
  if (!(lr > 0) || !(distill_lr > 0)) return fail("learning rates must be > 0");
  if (!(grad_clip > 0)) return fail("--grad-clip must be > 0");
  if (!(cond_drop >= 0 && cond_drop < 1)) return fail("--cond-drop must be in [0, 1)");
  if (distill_grid < 2 || distill_grid > 1000) return fail("--distill-grid must be in [2, 1000]");
  if (!(ema >= 0 && ema < 1)) return fail("--ema must be in [0, 1)");
  if (!(still_pad >= 0 && still_pad <= 4)) return fail("--still-pad must be in [0, 4]");
  if (!(word_drop >= 0 && word_drop < 1)) return fail("--word-drop must be in [0, 1)");
  if (lr_decay != "constant" && lr_decay != "cosine")
    return fail("--lr-decay must be constant or cosine, not '" + lr_decay + "'");
  if (!(lr_final > 0 && lr_final <= 1)) return fail("--lr-final must be in (0, 1]");
  if (!(distill_guidance >= 0 && distill_guidance <= 20))
    return fail("--distill-guidance must be in [0, 20]");
  if (validate_every < 1 || checkpoint_every < 1) return fail("record and checkpoint intervals must be >= 1");
  if (threads < 0) return fail("threads must be >= 0");
  if (!(data.validation >= 0 && data.validation < 1)) return fail("--validation must be in [0, 1)");
  if (data.max_frames < data.min_frames || data.max_frames > kMaxFrames)
    return fail("--max-frames must be in [min frames, 196]");
  DenoiserSpec s = spec;
  if (s.vocab < 1) s.vocab = 1;
  return s.IsValid(why);
}

double dsm_learning_rate(const TrainGenOptions& opt, int it) {
  if (opt.lr_decay != "cosine" || opt.iterations <= 1) return opt.lr;
  const double x = static_cast<double>(std::clamp(it, 1, opt.iterations) - 1) / (opt.iterations - 1);
  const double lo = opt.lr * opt.lr_final;
  return lo + (opt.lr - lo) * 0.5 * (1 + std::cos(3.14159265358979323846 * x));
}

std::string train_log_csv(const std::vector<TrainGenRecord>& log) {
  std::string s = "stage,iteration,loss,val_loss,lr,seconds\n";
  char buf[256];
  for (const TrainGenRecord& r : log) {
    std::snprintf(buf, sizeof buf, "%s,%d,%.8g,%.8g,%.6g,%.3f\n", r.stage.c_str(), r.iteration,
                  r.loss, r.val_loss, r.lr, r.seconds);
    s += buf;
  }
  return s;
}

namespace {

// One sequence of a batch, drawn centrally so that the run does not depend on the sharding.
struct Draw {
  int clip = 0, caption = 0, start = 0, length = 0;
  int pre = 0, post = 0;  // still frames added before and after the clip's `length` frames
  int k = 0;  // distillation interval
  double t = 0;
  bool drop = false;
  std::uint64_t noise_seed = 0;
  std::uint64_t word_seed = 0;  // the caption's words left out (word_drop > 0)
};

struct Shard {
  int T = 0;
  std::vector<int> lengths;
  std::vector<std::vector<int>> words;
  MatF external;  // E x B with external text embeddings (zero columns: the empty caption)
  MatF x0, eps, mask;
  // The batch of the denoiser for these sequences at times t.
  DenoiserBatch batch(const std::vector<double>& t) const {
    DenoiserBatch b;
    b.T = T;
    b.t = t;
    b.lengths = lengths;
    b.words = words;
    b.external = external;
    return b;
  }
};

class Trainer {
 public:
  Trainer(const TrainGenOptions& o, const std::function<void(const TrainGenRecord&)>& cb)
      : o_(o), cb_(cb), rng_(o.seed), sch_(Schedule::by_name(o.schedule)) {}

  TrainGenResult run();

 private:
  void load_data();
  std::vector<Draw> draw(bool distill);
  Shard make_shard(const std::vector<Draw>& d, std::size_t b0, std::size_t b1) const;
  double step(bool distill);  // one iteration: its loss
  double shard_dsm(Denoiser<float>& net, const std::vector<Draw>& d, std::size_t b0,
                   std::size_t b1, double N) const;
  double shard_distill(Denoiser<float>& net, const std::vector<Draw>& d, std::size_t b0,
                       std::size_t b1, double N) const;
  double validation_loss(const Denoiser<float>& net, bool consistency) const;
  void record(const std::string& stage, int it, int total, double lr, double* loss_sum, int* n);
  std::string fingerprint() const;
  void save_checkpoint(int stage, int it) const;
  bool load_checkpoint(int* stage, int* it);
  void write_model(bool consistency, const Denoiser<float>& net, TrainGenResult& res) const;
  std::unique_ptr<Denoiser<float>> make_net() const {
    auto n = std::make_unique<Denoiser<float>>(spec_);
    n->set_word_weights(vocab_.idf());
    return n;
  }
  double elapsed() const {
    return seconds0_ + std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
  }

  const TrainGenOptions& o_;
  std::function<void(const TrainGenRecord&)> cb_;
  nn::Rng rng_;
  Schedule sch_;
  MotionSet set_;
  std::vector<int> train_, val_;
  std::vector<std::vector<std::vector<int>>> words_;  // clip -> caption -> ids
  Vocabulary vocab_;
  std::vector<double> mean_, std_;
  DenoiserSpec spec_;
  int shards_ = 1;
  int external_ = 0;  // size of the external text embeddings (0: words)
  std::vector<std::unique_ptr<Denoiser<float>>> nets_;  // the trained network and its replicas
  std::unique_ptr<Denoiser<float>> teacher_, target_;
  std::unique_ptr<nn::Adam<float>> adam_;
  std::vector<TrainGenRecord> log_;
  std::string ckdir_;
  std::chrono::steady_clock::time_point t0_ = std::chrono::steady_clock::now();
  double seconds0_ = 0;
};

void Trainer::load_data() {
  set_ = load_motion_set(o_.corpora, o_.data);
  for (std::size_t i = 0; i < set_.clips.size(); ++i)
    (set_.clips[i].validation ? val_ : train_).push_back(static_cast<int>(i));
  if (train_.empty()) throw Error("no training clips (all of them are in the validation split)");
  std::vector<corpus::Caption> caps;
  for (int i : train_)
    for (const corpus::Caption& c : set_.clips[static_cast<std::size_t>(i)].captions) caps.push_back(c);
  external_ = o_.data.text_embeddings.empty()
                  ? 0
                  : static_cast<int>(set_.clips.front().embeddings.front().size());
  if (external_ == 0) {
    vocab_ = Vocabulary::build(caps, o_.min_word_count);
    if (vocab_.size() == 0) throw Error("the training captions hold no words");
  }
  for (const MotionClip& c : set_.clips) {
    std::vector<std::vector<int>> w;
    for (const corpus::Caption& cap : c.captions) w.push_back(vocab_.ids(cap));
    words_.push_back(std::move(w));
  }
  feature_statistics(set_, mean_, std_);
  spec_ = o_.spec;
  spec_.features = static_cast<int>(kFeatureDim);
  spec_.external_dim = external_;
  spec_.vocab = static_cast<int>(vocab_.size());
}

std::vector<Draw> Trainer::draw(bool distill) {
  std::vector<Draw> d(static_cast<std::size_t>(o_.batch));
  for (Draw& x : d) {
    x.clip = train_[rng_.next() % train_.size()];
    const MotionClip& c = set_.clips[static_cast<std::size_t>(x.clip)];
    x.caption = static_cast<int>(rng_.next() % c.captions.size());
    x.length = static_cast<int>(std::min(c.frames, o_.data.max_frames));
    x.start = static_cast<int>(rng_.next() % (c.frames - static_cast<std::size_t>(x.length) + 1));
    if (o_.still_pad > 0) {
      // Half of the draws: up to still_pad x the clip's length of standing still around it.
      const int room = static_cast<int>(o_.data.max_frames) - x.length;
      const double u = rng_.uniform(), v = rng_.uniform(), w = rng_.uniform();
      if (u < 0.5 && room > 0) {
        const int extra = std::min(room, static_cast<int>(v * o_.still_pad * x.length));
        x.pre = std::min(extra, static_cast<int>(w * (extra + 1)));
        x.post = extra - x.pre;
      }
    }
    if (distill) {
      x.k = static_cast<int>(rng_.next() % static_cast<std::uint64_t>(o_.distill_grid));
    } else {
      x.t = sch_.t_min() + (sch_.t_max() - sch_.t_min()) * rng_.uniform();
    }
    x.drop = rng_.uniform() < o_.cond_drop;
    x.noise_seed = rng_.next();
    if (o_.word_drop > 0) x.word_seed = rng_.next();  // (runs without it draw as before)
  }
  return d;
}

Shard Trainer::make_shard(const std::vector<Draw>& d, std::size_t b0, std::size_t b1) const {
  Shard s;
  for (std::size_t b = b0; b < b1; ++b) s.T = std::max(s.T, d[b].pre + d[b].length + d[b].post);
  const Eigen::Index B = static_cast<Eigen::Index>(b1 - b0), T = s.T;
  const int D = static_cast<int>(kFeatureDim);
  s.x0 = MatF::Zero(D, B * T);
  s.eps = MatF::Zero(D, B * T);
  for (std::size_t b = b0; b < b1; ++b) {
    const Draw& x = d[b];
    const MotionClip& c = set_.clips[static_cast<std::size_t>(x.clip)];
    const Eigen::Index col0 = static_cast<Eigen::Index>(b - b0) * T;
    nn::Rng noise(x.noise_seed);
    const int L = x.pre + x.length + x.post;
    std::vector<float> still(kFeatureDim);
    for (int t = 0; t < L; ++t) {
      const int src = std::clamp(t - x.pre, 0, x.length - 1);
      const float* f = c.features.data() + static_cast<std::size_t>(x.start + src) * kFeatureDim;
      if (t < x.pre || t >= x.pre + x.length) {
        // Standing still in the clip's first (last) pose: no root or joint velocity, both feet
        // on the ground.
        std::copy(f, f + kFeatureDim, still.begin());
        std::fill(still.begin(), still.begin() + 3, 0.0f);
        std::fill(still.begin() + 193, still.begin() + 259, 0.0f);
        std::fill(still.begin() + 259, still.end(), 1.0f);
        f = still.data();
      }
      for (int k = 0; k < D; ++k)
        s.x0(k, col0 + t) = static_cast<float>((f[k] - mean_[static_cast<std::size_t>(k)]) /
                                               std_[static_cast<std::size_t>(k)]);
    }
    noise.fill_normal(s.eps.data() + col0 * D, static_cast<std::size_t>(L) * D);  // L columns
    s.lengths.push_back(L);
    if (external_ == 0) {
      std::vector<int> w;
      if (!x.drop) {
        w = words_[static_cast<std::size_t>(x.clip)][static_cast<std::size_t>(x.caption)];
        if (o_.word_drop > 0 && w.size() > 1) {
          nn::Rng r(x.word_seed);
          const std::size_t keep = r.next() % w.size();  // kept whatever the draws
          std::vector<int> kept;
          for (std::size_t i = 0; i < w.size(); ++i)
            if (i == keep || !(r.uniform() < o_.word_drop)) kept.push_back(w[i]);
          w.swap(kept);
        }
      }
      s.words.push_back(std::move(w));
    }
  }
  if (external_ > 0) {
    s.external = MatF::Zero(external_, B);
    for (std::size_t b = b0; b < b1; ++b) {
      if (d[b].drop) continue;
      const auto& e = set_.clips[static_cast<std::size_t>(d[b].clip)]
                          .embeddings[static_cast<std::size_t>(d[b].caption)];
      for (int k = 0; k < external_; ++k)
        s.external(k, static_cast<Eigen::Index>(b - b0)) = e[static_cast<std::size_t>(k)];
    }
  }
  s.mask = frame_mask<float>(s.lengths, s.T);
  return s;
}

// x = a_b x0 + s_b eps per sequence b.
MatF mix(const MatF& x0, const MatF& eps, const std::vector<double>& a, const std::vector<double>& s,
         int T) {
  MatF x(x0.rows(), x0.cols());
  for (std::size_t b = 0; b < a.size(); ++b) {
    const Eigen::Index c = static_cast<Eigen::Index>(b) * T;
    x.middleCols(c, T) = static_cast<float>(a[b]) * x0.middleCols(c, T) +
                         static_cast<float>(s[b]) * eps.middleCols(c, T);
  }
  return x;
}

double Trainer::shard_dsm(Denoiser<float>& net, const std::vector<Draw>& d, std::size_t b0,
                          std::size_t b1, double N) const {
  const Shard s = make_shard(d, b0, b1);
  std::vector<double> a, g, ts;
  for (std::size_t b = b0; b < b1; ++b) {
    ts.push_back(d[b].t);
    a.push_back(sch_.alpha(d[b].t));
    g.push_back(sch_.sigma(d[b].t));
  }
  const DenoiserBatch batch = s.batch(ts);
  MatF x = mix(s.x0, s.eps, a, g, s.T);
  x.array().rowwise() *= s.mask.row(0).array();
  MatF diff = net.forward(x, batch) - s.x0;
  diff.array().rowwise() *= s.mask.row(0).array();
  const double loss = static_cast<double>(diff.squaredNorm()) / N;
  net.backward(diff * static_cast<float>(2.0 / N));
  return loss;
}

double Trainer::shard_distill(Denoiser<float>& net, const std::vector<Draw>& d, std::size_t b0,
                              std::size_t b1, double N) const {
  const Shard s = make_shard(d, b0, b1);
  const int T = s.T;
  const std::size_t B = b1 - b0;
  const double dt = (sch_.t_max() - sch_.t_min()) / o_.distill_grid;
  std::vector<double> thi, tlo, ahi, shi;
  for (std::size_t b = b0; b < b1; ++b) {
    thi.push_back(sch_.t_max() - d[b].k * dt);
    tlo.push_back(d[b].k + 1 == o_.distill_grid ? sch_.t_min() : sch_.t_max() - (d[b].k + 1) * dt);
    ahi.push_back(sch_.alpha(thi.back()));
    shi.push_back(sch_.sigma(thi.back()));
  }
  MatF xhi = mix(s.x0, s.eps, ahi, shi, T);
  xhi.array().rowwise() *= s.mask.row(0).array();
  // The guided teacher: conditional and unconditional halves in one batch.
  DenoiserBatch tb = s.batch(thi);
  tb.t.insert(tb.t.end(), thi.begin(), thi.end());
  tb.lengths.insert(tb.lengths.end(), s.lengths.begin(), s.lengths.end());
  if (external_ > 0) {
    tb.external = MatF::Zero(external_, 2 * static_cast<Eigen::Index>(B));
    tb.external.leftCols(static_cast<Eigen::Index>(B)) = s.external;
  } else {
    tb.words.resize(2 * B);
  }
  MatF xx(xhi.rows(), 2 * xhi.cols()), out;
  xx.leftCols(xhi.cols()) = xhi;
  xx.rightCols(xhi.cols()) = xhi;
  teacher_->predict(xx, tb, out);
  const MatF c = out.leftCols(xhi.cols()), u = out.rightCols(xhi.cols());
  MatF x0t = u + static_cast<float>(o_.distill_guidance) * (c - u);
  for (std::size_t b = 0; b < B; ++b)  // a dropped caption: the unconditional teacher
    if (d[b0 + b].drop) x0t.middleCols(static_cast<Eigen::Index>(b) * T, T) =
        u.middleCols(static_cast<Eigen::Index>(b) * T, T);
  // One DDIM step t_hi -> t_lo, then the target network's consistency output there.
  MatF xlo(xhi.rows(), xhi.cols());
  const DenoiserBatch lo = s.batch(tlo);
  for (std::size_t b = 0; b < B; ++b) {
    const Eigen::Index col = static_cast<Eigen::Index>(b) * T;
    const double r = sch_.sigma(tlo[b]) / shi[b];
    xlo.middleCols(col, T) = static_cast<float>(r) * xhi.middleCols(col, T) +
                             static_cast<float>(sch_.alpha(tlo[b]) - ahi[b] * r) *
                                 x0t.middleCols(col, T);
  }
  MatF ft;
  target_->predict(xlo, lo, ft);
  MatF y(xhi.rows(), xhi.cols());
  std::vector<double> co_hi(B);
  MatF pred;
  const DenoiserBatch hi = s.batch(thi);
  const MatF& F = net.forward(xhi, hi);
  pred.resize(xhi.rows(), xhi.cols());
  for (std::size_t b = 0; b < B; ++b) {
    const Eigen::Index col = static_cast<Eigen::Index>(b) * T;
    double cs = 0, co = 0;
    consistency_coefficients(sch_, tlo[b], &cs, &co);
    y.middleCols(col, T) = static_cast<float>(cs) * xlo.middleCols(col, T) +
                           static_cast<float>(co) * ft.middleCols(col, T);
    consistency_coefficients(sch_, thi[b], &cs, &co);
    co_hi[b] = co;
    pred.middleCols(col, T) = static_cast<float>(cs) * xhi.middleCols(col, T) +
                              static_cast<float>(co) * F.middleCols(col, T);
  }
  MatF diff = pred - y;
  diff.array().rowwise() *= s.mask.row(0).array();
  const double loss = static_cast<double>(diff.squaredNorm()) / N;
  MatF dF = diff * static_cast<float>(2.0 / N);
  for (std::size_t b = 0; b < B; ++b)
    dF.middleCols(static_cast<Eigen::Index>(b) * T, T) *= static_cast<float>(co_hi[b]);
  net.backward(dF);
  return loss;
}

double Trainer::step(bool distill) {
  const std::vector<Draw> d = draw(distill);
  double N = 0;
  for (const Draw& x : d) N += static_cast<double>(x.pre + x.length + x.post) * kFeatureDim;
  const std::size_t S = static_cast<std::size_t>(shards_), B = d.size();
  std::vector<double> losses(S, 0.0);
  for (auto& n : nets_) n->zero_grad();
  auto work = [&](std::size_t s) {
    const std::size_t b0 = s * B / S, b1 = (s + 1) * B / S;
    if (b0 == b1) return;
    losses[s] = distill ? shard_distill(*nets_[s], d, b0, b1, N) : shard_dsm(*nets_[s], d, b0, b1, N);
  };
  std::vector<std::thread> th;
  for (std::size_t s = 1; s < S; ++s) th.emplace_back(work, s);
  work(0);
  for (auto& t : th) t.join();
  // Sum the replicas' gradients into the master's, in a fixed order.
  auto master = nets_[0]->params();
  for (std::size_t s = 1; s < S; ++s) {
    auto p = nets_[s]->params();
    for (std::size_t i = 0; i < master.size(); ++i) master[i]->grad += p[i]->grad;
  }
  nn::clip_grad_norm(master, o_.grad_clip);
  adam_->step(master);
  for (std::size_t s = 1; s < S; ++s) nets_[s]->copy_values_from(*nets_[0]);
  if (distill) {
    auto tp = target_->params();
    const float e = static_cast<float>(o_.ema);
    for (std::size_t i = 0; i < master.size(); ++i)
      tp[i]->value = e * tp[i]->value + (1 - e) * master[i]->value;
  }
  double loss = 0;
  for (double l : losses) loss += l;
  return loss;
}

double Trainer::validation_loss(const Denoiser<float>& net, bool consistency) const {
  if (val_.empty()) return std::numeric_limits<double>::quiet_NaN();
  const double ts[] = {0.1, 0.3, 0.5, 0.7, 0.9};
  double sum = 0, n = 0;
  const std::size_t clips = std::min<std::size_t>(val_.size(), 64);
  for (std::size_t i = 0; i < clips; ++i) {
    Draw x;
    x.clip = val_[i];
    const MotionClip& c = set_.clips[static_cast<std::size_t>(x.clip)];
    x.length = static_cast<int>(std::min(c.frames, o_.data.max_frames));
    x.noise_seed = 1000003u * (i + 1);
    const Shard s = make_shard({x}, 0, 1);
    for (double f : ts) {
      const double t = sch_.t_min() + f * (sch_.t_max() - sch_.t_min());
      MatF xt = static_cast<float>(sch_.alpha(t)) * s.x0 + static_cast<float>(sch_.sigma(t)) * s.eps;
      const DenoiserBatch b = s.batch({t});
      MatF p;
      net.predict(xt, b, p);
      if (consistency) {
        double cs = 0, co = 0;
        consistency_coefficients(sch_, t, &cs, &co);
        p = static_cast<float>(cs) * xt + static_cast<float>(co) * p;
      }
      sum += static_cast<double>((p - s.x0).squaredNorm());
      n += static_cast<double>(s.T) * kFeatureDim;
    }
  }
  return sum / n;
}

void Trainer::record(const std::string& stage, int it, int total, double lr, double* loss_sum,
                     int* n) {
  TrainGenRecord r;
  r.stage = stage;
  r.iteration = it;
  r.total = total;
  r.loss = *n ? *loss_sum / *n : std::numeric_limits<double>::quiet_NaN();
  r.lr = lr;
  const bool distill = stage == "distill";
  r.val_loss = validation_loss(distill ? *target_ : *nets_[0], distill);
  r.seconds = elapsed();
  *loss_sum = 0;
  *n = 0;
  log_.push_back(r);
  if (cb_) cb_(r);
}

std::string Trainer::fingerprint() const {
  nlohmann::json j = {{"corpora", o_.corpora},
                      {"clips", set_.clips.size()},
                      {"vocab", vocab_.size()},
                      {"channels", spec_.channels},
                      {"blocks", spec_.blocks},
                      {"kernel", spec_.kernel},
                      {"heads", spec_.attention_heads},
                      {"word_dim", spec_.word_dim},
                      {"attention_pool", spec_.attention_pool},
                      {"schedule", o_.schedule},
                      {"batch", o_.batch},
                      {"lr", o_.lr},
                      {"distill_lr", o_.distill_lr},
                      {"cond_drop", o_.cond_drop},
                      {"grid", o_.distill_grid},
                      {"ema", o_.ema},
                      {"guidance", o_.distill_guidance},
                      {"seed", o_.seed},
                      {"mirror", o_.data.mirror},
                      {"validation", o_.data.validation},
                      {"max_frames", o_.data.max_frames},
                      {"text_embeddings", o_.data.text_embeddings},
                      {"speeds", o_.data.speeds},
                      {"still_pad", o_.still_pad},
                      {"word_drop", o_.word_drop},
                      {"lr_decay", o_.lr_decay},
                      {"lr_final", o_.lr_final}};
  return j.dump();
}

// The log in a checkpoint: JSON numbers (exact), NaN as null.
nlohmann::json log_json(const std::vector<TrainGenRecord>& log) {
  nlohmann::json a = nlohmann::json::array();
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); };
  for (const TrainGenRecord& r : log)
    a.push_back({r.stage, r.iteration, r.total, num(r.loss), num(r.val_loss), r.lr, r.seconds});
  return a;
}

std::vector<TrainGenRecord> log_from_json(const nlohmann::json& a) {
  std::vector<TrainGenRecord> out;
  auto num = [](const nlohmann::json& v) {
    return v.is_null() ? std::numeric_limits<double>::quiet_NaN() : v.get<double>();
  };
  for (const auto& e : a) {
    TrainGenRecord r;
    r.stage = e.at(0).get<std::string>();
    r.iteration = e.at(1).get<int>();
    r.total = e.at(2).get<int>();
    r.loss = num(e.at(3));
    r.val_loss = num(e.at(4));
    r.lr = e.at(5).get<double>();
    r.seconds = e.at(6).get<double>();
    out.push_back(r);
  }
  return out;
}

void add_net(npz::Writer& w, const std::string& prefix, Denoiser<float>& net, bool moments) {
  auto p = net.params();
  for (std::size_t i = 0; i < p.size(); ++i) {
    const std::string n = prefix + std::to_string(i);
    const std::vector<std::size_t> shape{static_cast<std::size_t>(p[i]->value.size())};
    w.add<float>(n, shape, p[i]->value.data());
    if (moments) {
      w.add<float>(n + ".m", shape, p[i]->m.data());
      w.add<float>(n + ".v", shape, p[i]->v.data());
    }
  }
}

void read_net(const npz::Archive& a, const std::string& path, const std::string& prefix,
              Denoiser<float>& net, bool moments) {
  auto p = net.params();
  auto get = [&](const std::string& n, nn::Mat<float>& m) {
    const npy::Array<float> v = a.get<float>(n);
    if (v.size() != static_cast<std::size_t>(m.size()))
      throw Error(path, "checkpoint tensor '" + n + "' does not fit this network");
    std::copy(v.data.begin(), v.data.end(), m.data());
  };
  for (std::size_t i = 0; i < p.size(); ++i) {
    const std::string n = prefix + std::to_string(i);
    get(n, p[i]->value);
    if (moments) {
      if (p[i]->m.size() != p[i]->value.size()) p[i]->m.setZero(p[i]->value.rows(), p[i]->value.cols());
      if (p[i]->v.size() != p[i]->value.size()) p[i]->v.setZero(p[i]->value.rows(), p[i]->value.cols());
      get(n + ".m", p[i]->m);
      get(n + ".v", p[i]->v);
    }
  }
}

void Trainer::save_checkpoint(int stage, int it) const {
  npz::Writer w;
  const nn::Rng::State rs = rng_.state();
  const nlohmann::json meta = {{"fingerprint", fingerprint()},
                               {"stage", stage},
                               {"iteration", it},
                               {"adam_steps", adam_->steps()},
                               {"rng_counter", rs.counter},
                               {"rng_have_spare", rs.have_spare},
                               {"rng_spare", rs.spare},
                               {"seconds", elapsed()},
                               {"log", log_json(log_)}};
  const std::string m = meta.dump();
  w.add<std::uint8_t>("meta", {m.size()}, reinterpret_cast<const std::uint8_t*>(m.data()));
  add_net(w, "net.", *nets_[0], true);
  if (stage == 2) {
    add_net(w, "teacher.", *teacher_, false);
    add_net(w, "target.", *target_, false);
  }
  char name[64];
  std::snprintf(name, sizeof name, "checkpoint_s%d_%06d.npz", stage, it);
  w.save(ckdir_ + "/" + name);
}

bool Trainer::load_checkpoint(int* stage, int* it) {
  std::vector<std::string> found;
  if (files::is_directory(ckdir_))
    for (const auto& e : fs::directory_iterator(ckdir_)) {
      const std::string n = e.path().filename().string();
      if (n.rfind("checkpoint_s", 0) == 0 && e.path().extension() == ".npz") found.push_back(n);
    }
  if (found.empty()) return false;
  std::sort(found.begin(), found.end());
  const std::string path = ckdir_ + "/" + found.back();
  const npz::Archive a = npz::Archive::load(path);
  nlohmann::json meta;
  try {
    const auto bytes = a.get<std::uint8_t>("meta");
    meta = nlohmann::json::parse(std::string(bytes.data.begin(), bytes.data.end()));
    if (meta.at("fingerprint").get<std::string>() != fingerprint())
      throw Error(path, "is a checkpoint of another run (other data or settings): start a new "
                        "run in another folder, or give the same corpora and options");
    *stage = meta.at("stage").get<int>();
    *it = meta.at("iteration").get<int>();
    nn::Rng::State rs;
    rs.counter = meta.at("rng_counter").get<std::uint64_t>();
    rs.have_spare = meta.at("rng_have_spare").get<bool>();
    rs.spare = meta.at("rng_spare").get<double>();
    rng_.set_state(rs);
    seconds0_ = meta.at("seconds").get<double>();
    log_ = log_from_json(meta.at("log"));
    if (*stage == 2) {
      teacher_ = make_net();
      target_ = make_net();
      read_net(a, path, "teacher.", *teacher_, false);
      read_net(a, path, "target.", *target_, false);
      nn::AdamOptions ao;
      ao.lr = o_.distill_lr;
      adam_ = std::make_unique<nn::Adam<float>>(ao);
    }
    read_net(a, path, "net.", *nets_[0], true);
    adam_->set_steps(meta.at("adam_steps").get<long>());
  } catch (const nlohmann::json::exception& e) {
    throw Error(path, std::string("damaged checkpoint settings: ") + e.what());
  }
  for (std::size_t s = 1; s < nets_.size(); ++s) nets_[s]->copy_values_from(*nets_[0]);
  t0_ = std::chrono::steady_clock::now();
  return true;
}

void Trainer::write_model(bool consistency, const Denoiser<float>& net, TrainGenResult& res) const {
  GeneratorInfo info;
  info.spec = spec_;
  info.schedule = o_.schedule;
  info.consistency = consistency;
  info.guidance_distilled = consistency ? o_.distill_guidance : 1.0;
  info.max_frames = static_cast<int>(o_.data.max_frames);
  std::string on;
  for (const std::string& c : o_.corpora) on += (on.empty() ? "" : ", ") + c;
  info.trained_on = on + " (" + std::to_string(train_.size()) + " training clips, " +
                    std::to_string(o_.iterations) + " + " + std::to_string(o_.distill_iterations) +
                    " iterations)";
  Generator g(info, vocab_, mean_, std_);
  g.net().copy_values_from(net);
  g.save(o_.output);
  res.generator = g;
}

TrainGenResult Trainer::run() {
  std::string why;
  if (!o_.IsValid(&why)) throw Error(why);
  load_data();
  ckdir_ = o_.checkpoint_dir.empty() ? o_.output + ".checkpoints" : o_.checkpoint_dir;
  int threads = o_.threads > 0 ? o_.threads : static_cast<int>(std::thread::hardware_concurrency());
  shards_ = std::max(1, std::min(threads, o_.batch));
  nn::Rng init_rng(o_.seed ^ 0x9e3779b97f4a7c15ull);
  for (int s = 0; s < shards_; ++s) nets_.push_back(make_net());
  nets_[0]->init(init_rng);
  for (int s = 1; s < shards_; ++s) nets_[static_cast<std::size_t>(s)]->copy_values_from(*nets_[0]);
  nn::AdamOptions ao;
  ao.lr = o_.lr;
  adam_ = std::make_unique<nn::Adam<float>>(ao);

  int stage = 1, start = 0;
  const bool have = files::is_directory(ckdir_) && !fs::is_empty(ckdir_);
  if (o_.resume) {
    if (!load_checkpoint(&stage, &start))
      throw Error(ckdir_, "--resume: no checkpoint in this folder");
  } else if (have) {
    for (const auto& e : fs::directory_iterator(ckdir_))
      if (e.path().filename().string().rfind("checkpoint_s", 0) == 0)
        throw Error(ckdir_, "holds checkpoints of an earlier run: give --resume to continue it, "
                            "or another output");
  }
  fs::create_directories(ckdir_);

  TrainGenResult res;
  res.train_clips = train_.size();
  res.validation_clips = val_.size();
  res.skipped = set_.skipped;
  res.parameters = nets_[0]->parameter_count();
  auto out_of_time = [&] { return o_.max_seconds > 0 && elapsed() >= o_.max_seconds; };

  double sum = 0;
  int n = 0;
  if (stage == 1) {
    for (int it = start + 1; it <= o_.iterations; ++it) {
      adam_->set_lr(dsm_learning_rate(o_, it));
      sum += step(false);
      ++n;
      const bool last = it == o_.iterations, stop = out_of_time();
      if (it % o_.validate_every == 0 || last || stop) record("dsm", it, o_.iterations, adam_->lr(), &sum, &n);
      if (it % o_.checkpoint_every == 0 || last || stop) save_checkpoint(1, it);
      if (stop && !last) {
        res.stopped_early = true;
        write_model(false, *nets_[0], res);
        res.log = log_;
        res.seconds = elapsed();
        return res;
      }
    }
    if (o_.distill_iterations == 0) {
      write_model(false, *nets_[0], res);
      res.log = log_;
      res.seconds = elapsed();
      return res;
    }
    // Stage 2 starts from the teacher.
    teacher_ = make_net();
    target_ = make_net();
    teacher_->copy_values_from(*nets_[0]);
    target_->copy_values_from(*nets_[0]);
    nn::AdamOptions ad;
    ad.lr = o_.distill_lr;
    adam_ = std::make_unique<nn::Adam<float>>(ad);
    for (auto& net : nets_)
      for (nn::Param<float>* p : net->params()) {
        p->m.setZero(p->value.rows(), p->value.cols());
        p->v.setZero(p->value.rows(), p->value.cols());
      }
    start = 0;
    stage = 2;
  }
  for (int it = start + 1; it <= o_.distill_iterations; ++it) {
    sum += step(true);
    ++n;
    const bool last = it == o_.distill_iterations, stop = out_of_time();
    if (it % o_.validate_every == 0 || last || stop)
      record("distill", it, o_.distill_iterations, adam_->lr(), &sum, &n);
    if (it % o_.checkpoint_every == 0 || last || stop) save_checkpoint(2, it);
    if (stop && !last) {
      res.stopped_early = true;
      break;
    }
  }
  write_model(true, *target_, res);
  res.log = log_;
  res.seconds = elapsed();
  return res;
}

}  // namespace

TrainGenResult train_generator(const TrainGenOptions& opt,
                               const std::function<void(const TrainGenRecord&)>& on_record) {
  Trainer t(opt, on_record);
  return t.run();
}

}  // namespace h3d::diffusion
