#include "nn/ppo.hpp"

#include <algorithm>
#include <cmath>
#include <thread>

#include "formats/error.hpp"

namespace h3d::nn {

namespace {

constexpr double kLog2Pi = 1.8378770664093454836;  // log(2 pi)

MlpSpec net_spec(int in, const std::vector<int>& hidden, int out, Activation a) {
  MlpSpec s;
  s.inputs = in;
  s.hidden = hidden;
  s.outputs = out;
  s.batch_norm = false;
  s.activation = a;
  return s;
}

template <class D, class S>
void copy_values(const Mlp<S>& from, Mlp<D>& to) {
  for (std::size_t i = 0; i < from.layers.size(); ++i) {
    to.layers[i].W.value = from.layers[i].W.value.template cast<D>();
    to.layers[i].b.value = from.layers[i].b.value.template cast<D>();
  }
}

std::vector<Tensor> prefixed(std::vector<Tensor> t, const std::string& p) {
  for (Tensor& x : t) x.name = p + x.name;
  return t;
}

std::vector<Tensor> unprefixed(const std::vector<Tensor>& t, const std::string& p) {
  std::vector<Tensor> out;
  for (const Tensor& x : t)
    if (x.name.compare(0, p.size(), p) == 0) {
      out.push_back(x);
      out.back().name = x.name.substr(p.size());
    }
  return out;
}

const Tensor& find(const std::vector<Tensor>& t, const std::string& name, const std::string& src) {
  for (const Tensor& x : t)
    if (x.name == name) return x;
  throw Error(src, "has no tensor '" + name + "'");
}

const Tensor* find_opt(const std::vector<Tensor>& t, const std::string& name) {
  for (const Tensor& x : t)
    if (x.name == name) return &x;
  return nullptr;
}

Tensor mat_tensor(const std::string& name, const Mat<double>& m) {
  Tensor t{name, {static_cast<std::size_t>(m.rows()), static_cast<std::size_t>(m.cols())}, {}};
  t.data.reserve(static_cast<std::size_t>(m.size()));
  for (Eigen::Index r = 0; r < m.rows(); ++r)
    for (Eigen::Index c = 0; c < m.cols(); ++c) t.data.push_back(m(r, c));
  return t;
}

void load_mat(const std::vector<Tensor>& t, const std::string& name, Mat<double>& m,
              const std::string& src) {
  const Tensor& x = find(t, name, src);
  if (x.data.size() != static_cast<std::size_t>(m.size()))
    throw Error(src, "tensor '" + name + "' has " + std::to_string(x.data.size()) +
                         " values, expected " + std::to_string(m.size()));
  std::size_t k = 0;
  for (Eigen::Index r = 0; r < m.rows(); ++r)
    for (Eigen::Index c = 0; c < m.cols(); ++c) m(r, c) = x.data[k++];
}

std::uint64_t stream_seed(std::uint64_t seed, int stream) {
  Rng r(seed ^ (0xD1B54A32D192ED03ull * (static_cast<std::uint64_t>(stream) + 1)));
  r.next();
  return r.next();
}

}  // namespace

// --- Options, helpers
// -----------------------------------------------------------------------------------

bool PpoOptions::IsValid(std::string* why) const {
  auto no = [why](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  for (int h : actor_hidden)
    if (h < 1) return no("actor_hidden widths must be >= 1");
  for (int h : critic_hidden)
    if (h < 1) return no("critic_hidden widths must be >= 1");
  if (!(init_std > 0)) return no("init_std must be > 0");
  if (steps_per_env < 1) return no("steps_per_env must be >= 1");
  if (epochs < 1) return no("epochs must be >= 1");
  if (minibatches < 1) return no("minibatches must be >= 1");
  if (!(lr > 0)) return no("lr must be > 0");
  if (adaptive_lr) {
    if (!(desired_kl > 0)) return no("desired_kl must be > 0");
    if (!(lr_factor > 1)) return no("lr_factor must be > 1");
    if (!(lr_min > 0 && lr_min <= lr_max)) return no("need 0 < lr_min <= lr_max");
  }
  if (!(adam_eps > 0)) return no("adam_eps must be > 0");
  if (!(clip > 0)) return no("clip must be > 0");
  if (!(entropy_coef >= 0)) return no("entropy_coef must be >= 0");
  if (!(value_loss_coef >= 0)) return no("value_loss_coef must be >= 0");
  if (!(gamma >= 0 && gamma <= 1)) return no("gamma must be in [0, 1]");
  if (!(lambda >= 0 && lambda <= 1)) return no("lambda must be in [0, 1]");
  if (!(obs_eps > 0)) return no("obs_eps must be > 0");
  if (shards < 1) return no("shards must be >= 1");
  if (shard_index < 0) return no("shard_index must be >= 0");
  return true;
}

double gaussian_log_prob(const double* x, const double* mean, const double* log_std, int n) {
  double s = 0;
  for (int j = 0; j < n; ++j) {
    const double z = (x[j] - mean[j]) * std::exp(-log_std[j]);
    s += -0.5 * z * z - log_std[j] - 0.5 * kLog2Pi;
  }
  return s;
}

double gaussian_entropy(const double* log_std, int n) {
  double s = 0;
  for (int j = 0; j < n; ++j) s += 0.5 + 0.5 * kLog2Pi + log_std[j];
  return s;
}

double adapt_lr(double lr, double kl, const PpoOptions& o) {
  if (kl > 2 * o.desired_kl) return std::max(o.lr_min, lr / o.lr_factor);
  if (kl < o.desired_kl / 2 && kl > 0) return std::min(o.lr_max, lr * o.lr_factor);
  return lr;
}

void compute_gae(int T, int N, const double* rewards, const std::uint8_t* dones,
                 const double* values, const double* last_values, double gamma, double lambda,
                 double* advantages, double* returns) {
  for (int e = 0; e < N; ++e) {
    double adv = 0;
    for (int t = T; t-- > 0;) {
      const std::size_t i = static_cast<std::size_t>(t) * N + e;
      const double next_value =
          t == T - 1 ? last_values[e] : values[static_cast<std::size_t>(t + 1) * N + e];
      const double not_done = dones[i] ? 0.0 : 1.0;
      const double delta = rewards[i] + not_done * gamma * next_value - values[i];
      adv = delta + not_done * gamma * lambda * adv;
      advantages[i] = adv;
      returns[i] = adv + values[i];
    }
  }
}

// --- ActorCritic
// ----------------------------------------------------------------------------------------

ActorCritic::ActorCritic(int n_obs, int n_act, const PpoOptions& o)
    : actor(net_spec(n_obs, o.actor_hidden, n_act, o.activation)),
      critic(net_spec(n_obs, o.critic_hidden, 1, o.activation)),
      norm(n_obs, o.obs_eps, o.obs_clip > 0 ? o.obs_clip : 0),
      normalize_obs(o.normalize_obs),
      n_obs_(n_obs),
      n_act_(n_act),
      actor_f_(actor.spec()),
      critic_f_(critic.spec()) {
  log_std.resize(n_act, 1);
  log_std.value.setConstant(std::log(o.init_std));
  sync();
}

void ActorCritic::init(Rng& rng, double init_std, double actor_output_gain) {
  actor.init(rng);
  critic.init(rng);
  actor.layers.back().W.value *= actor_output_gain;
  log_std.value.setConstant(std::log(init_std));
  sync();
}

void ActorCritic::sync() {
  copy_values(actor, actor_f_);
  copy_values(critic, critic_f_);
  log_std_f_ = log_std.value.col(0).cast<float>();
  std_f_ = log_std.value.col(0).array().exp().matrix().cast<float>();
}

void ActorCritic::normalize(const float* obs, int n, float* obs_norm) const {
  if (normalize_obs)
    norm.normalize(obs, n, obs_norm);
  else if (obs_norm != obs)
    std::copy(obs, obs + static_cast<std::size_t>(n) * n_obs_, obs_norm);
}

void ActorCritic::act(const float* obs_norm, int n, Rng& rng, float* actions, float* log_probs,
                      float* values, float* means) const {
  const Eigen::Map<const Mat<float>> X(obs_norm, n_obs_, n);
  Mat<float> mu, v;
  actor_f_.predict(X, mu);
  critic_f_.predict(X, v);
  for (int e = 0; e < n; ++e) {
    double lp = 0;
    for (int j = 0; j < n_act_; ++j) {
      const float m = mu(j, e);
      const float a = m + std_f_[j] * static_cast<float>(rng.normal());
      actions[static_cast<std::size_t>(e) * n_act_ + j] = a;
      if (means) means[static_cast<std::size_t>(e) * n_act_ + j] = m;
      const double z = (static_cast<double>(a) - m) / static_cast<double>(std_f_[j]);
      lp += -0.5 * z * z - static_cast<double>(log_std_f_[j]) - 0.5 * kLog2Pi;
    }
    if (log_probs) log_probs[e] = static_cast<float>(lp);
    if (values) values[e] = v(0, e);
  }
}

void ActorCritic::mean_action(const float* obs, int n, float* actions) const {
  std::vector<float> x(static_cast<std::size_t>(n) * n_obs_);
  normalize(obs, n, x.data());
  const Eigen::Map<const Mat<float>> X(x.data(), n_obs_, n);
  Mat<float> mu;
  actor_f_.predict(X, mu);
  std::copy(mu.data(), mu.data() + mu.size(), actions);
}

void ActorCritic::value(const float* obs_norm, int n, float* values) const {
  const Eigen::Map<const Mat<float>> X(obs_norm, n_obs_, n);
  Mat<float> v;
  critic_f_.predict(X, v);
  std::copy(v.data(), v.data() + v.size(), values);
}

std::vector<double> ActorCritic::action_std() const {
  std::vector<double> s(static_cast<std::size_t>(n_act_));
  for (int j = 0; j < n_act_; ++j) s[j] = std::exp(log_std.value(j, 0));
  return s;
}

std::vector<Param<double>*> ActorCritic::params() {
  std::vector<Param<double>*> p = actor.params();
  for (Param<double>* q : critic.params()) p.push_back(q);
  p.push_back(&log_std);
  return p;
}

std::vector<Tensor> ActorCritic::state() const {
  std::vector<Tensor> t = prefixed(actor.state(), "actor.");
  for (Tensor& x : prefixed(critic.state(), "critic.")) t.push_back(std::move(x));
  const auto A = static_cast<std::size_t>(n_act_);
  Tensor ls{"log_std", {A}, {}}, sd{"std", {A}, {}};
  for (int j = 0; j < n_act_; ++j) {
    ls.data.push_back(log_std.value(j, 0));
    sd.data.push_back(std::exp(log_std.value(j, 0)));
  }
  t.push_back(ls);
  t.push_back(sd);
  for (Tensor& x : norm.state("obs_norm.")) t.push_back(std::move(x));
  t.push_back({"obs_norm.enabled", {}, {normalize_obs ? 1.0 : 0.0}});
  return t;
}

void ActorCritic::load_state(const std::vector<Tensor>& t, const std::string& source) {
  actor.load_state(unprefixed(t, "actor."), source);
  critic.load_state(unprefixed(t, "critic."), source);
  const Tensor* ls = find_opt(t, "log_std");
  const Tensor& x = ls ? *ls : find(t, "std", source);
  if (x.data.size() != static_cast<std::size_t>(n_act_))
    throw Error(source, "tensor '" + x.name + "' has " + std::to_string(x.data.size()) +
                            " values, the policy has " + std::to_string(n_act_) + " actions");
  for (int j = 0; j < n_act_; ++j) log_std.value(j, 0) = ls ? x.data[j] : std::log(x.data[j]);
  norm.load_state(t, "obs_norm.", source);
  if (const Tensor* en = find_opt(t, "obs_norm.enabled"); en && en->data.size() == 1)
    normalize_obs = en->data[0] != 0;
  sync();
}

// --- Loss
// -----------------------------------------------------------------------------------------------

PpoLoss ppo_loss(ActorCritic& ac, const PpoBatch& b, const PpoOptions& o, bool accumulate_grads) {
  const Eigen::Index B = b.obs.cols(), A = ac.n_act();
  if (b.actions.rows() != A || b.actions.cols() != B || b.old_mean.rows() != A ||
      b.old_mean.cols() != B || b.old_log_std.size() != A || b.old_log_prob.size() != B ||
      b.old_value.size() != B || b.advantage.size() != B || b.ret.size() != B || B < 1)
    throw Error("ppo_loss: inconsistent minibatch sizes");
  const double invB = 1.0 / static_cast<double>(B);
  const Mat<double> mu = ac.actor.forward(b.obs, true);
  const Mat<double> v = ac.critic.forward(b.obs, true);
  const Vec<double> ls = ac.log_std.value.col(0);
  const Vec<double> inv_var = (-2.0 * ls.array()).exp().matrix();
  const Mat<double> diff = b.actions - mu;
  const Mat<double> z2 = diff.array().square().colwise() * inv_var.array();
  const double logp_const = -ls.sum() - 0.5 * kLog2Pi * static_cast<double>(A);

  // KL(old || new), rsl_rl's per-sample sum over dimensions.
  const Vec<double> old_var = (2.0 * b.old_log_std.array()).exp().matrix();
  const double kl_const = (ls - b.old_log_std).sum() + (old_var.array() * inv_var.array()).sum() * 0.5 -
                          0.5 * static_cast<double>(A);

  PpoLoss L;
  Vec<double> g_logp(B);  // dL / dlogp_i
  Mat<double> dv(1, B);
  double clipped = 0, kl = 0;
  for (Eigen::Index i = 0; i < B; ++i) {
    const double logp = -0.5 * z2.col(i).sum() + logp_const;
    const double ratio = std::exp(logp - b.old_log_prob[i]);
    const double adv = b.advantage[i];
    const double s1 = -adv * ratio;
    const double s2 = -adv * std::clamp(ratio, 1.0 - o.clip, 1.0 + o.clip);
    L.surrogate += std::max(s1, s2);
    g_logp[i] = s1 >= s2 ? -adv * ratio * invB : 0.0;
    if (std::fabs(ratio - 1.0) > o.clip) clipped += 1;

    const double val = v(0, i), R = b.ret[i];
    const double l1 = (val - R) * (val - R);
    double dval = 2 * (val - R);
    if (o.clipped_value_loss) {
      const double vc = b.old_value[i] + std::clamp(val - b.old_value[i], -o.clip, o.clip);
      const double l2 = (vc - R) * (vc - R);
      L.value += std::max(l1, l2);
      if (l2 > l1) dval = 0;  // the clipped branch: constant in val
    } else {
      L.value += l1;
    }
    dv(0, i) = o.value_loss_coef * dval * invB;

    kl += kl_const + 0.5 * ((b.old_mean.col(i) - mu.col(i)).array().square() * inv_var.array()).sum();
  }
  L.surrogate *= invB;
  L.value *= invB;
  L.kl = kl * invB;
  L.clip_fraction = clipped * invB;
  L.entropy = gaussian_entropy(ls.data(), static_cast<int>(A));
  L.total = L.surrogate + o.value_loss_coef * L.value - o.entropy_coef * L.entropy;

  if (accumulate_grads) {
    // dlogp/dmu = diff / var; dlogp/dlog_std = z^2 - 1.
    const Mat<double> dmu = (diff.array().colwise() * inv_var.array()).rowwise() *
                            g_logp.transpose().array();
    ac.actor.backward(dmu);
    ac.critic.backward(dv);
    ac.log_std.grad.col(0) += ((z2.array() - 1.0).matrix() * g_logp).eval();
    ac.log_std.grad.col(0).array() -= o.entropy_coef;
  }
  return L;
}

// --- Ppo
// ------------------------------------------------------------------------------------------------

Ppo::Ppo(int n_obs, int n_act, int n_envs, const PpoOptions& o, std::uint64_t seed)
    : n_obs_(n_obs), n_act_(n_act), n_envs_(n_envs), block_(0), o_(o), adam_(AdamOptions{}) {
  std::string why;
  if (!o.IsValid(&why)) throw Error("invalid PPO options: " + why);
  if (n_obs < 1 || n_act < 1 || n_envs < 1) throw Error("PPO needs n_obs, n_act, n_envs >= 1");
  if (n_envs % o.shards != 0)
    throw Error("PPO: n_envs (" + std::to_string(n_envs) + ") is not a multiple of shards (" +
                std::to_string(o.shards) + ")");
  block_ = n_envs / o.shards;
  if (o.steps_per_env * block_ < o.minibatches)
    throw Error("PPO: fewer samples per shard than minibatches");
  ac_ = ActorCritic(n_obs, n_act, o);
  Rng init(seed);
  ac_.init(init, o.init_std, o.actor_output_gain);
  AdamOptions ao;
  ao.lr = o.lr;
  ao.eps = o.adam_eps;
  adam_ = Adam<double>(ao);
  for (int k = 0; k < o.shards; ++k) streams_.emplace_back(stream_seed(seed, o.shard_index + k));
  const std::size_t TN = static_cast<std::size_t>(o.steps_per_env) * n_envs;
  obs_.resize(TN * n_obs);
  actions_.resize(TN * n_act);
  means_.resize(TN * n_act);
  logp_.resize(TN);
  values_.resize(TN);
  rewards_.resize(TN);
  dones_.resize(TN);
  ep_return_.assign(n_envs, 0.0);
  ep_length_.assign(n_envs, 0.0);
}

void Ppo::reduce(std::vector<double>& buf) const {
  if (allreduce_) allreduce_(buf.data(), buf.size());
}

void Ppo::act(const float* obs, float* actions) {
  if (step_ >= o_.steps_per_env)
    throw Error("Ppo::act: the rollout is full (" + std::to_string(step_) +
                " steps); call update()");
  const int S = o_.shards;
  const std::size_t no = static_cast<std::size_t>(n_obs_), na = static_cast<std::size_t>(n_act_);
  if (ac_.normalize_obs) {
    // Per block, summed in order and scaled as the all-reduce of S processes would.
    std::vector<double> m = ac_.norm.batch_moments(obs, block_);
    for (int k = 1; k < S; ++k) {
      const std::vector<double> mk =
          ac_.norm.batch_moments(obs + static_cast<std::size_t>(k) * block_ * no, block_);
      for (std::size_t i = 0; i < m.size(); ++i) m[i] += mk[i];
    }
    if (S > 1)
      for (double& x : m) x *= 1.0 / S;
    reduce(m);
    ac_.norm.apply_moments(m);
  }
  if (step_ == 0) old_log_std_ = ac_.log_std.value.col(0);
  const std::size_t base = static_cast<std::size_t>(step_) * n_envs_;
  float* on = obs_.data() + base * no;
  ac_.normalize(obs, n_envs_, on);
  std::vector<float> lp(block_), val(block_);
  for (int k = 0; k < S; ++k) {
    const std::size_t e0 = static_cast<std::size_t>(k) * block_;
    ac_.act(on + e0 * no, block_, streams_[k], actions_.data() + (base + e0) * na, lp.data(),
            val.data(), means_.data() + (base + e0) * na);
    for (int e = 0; e < block_; ++e) {
      logp_[base + e0 + e] = lp[e];
      values_[base + e0 + e] = val[e];
    }
  }
  std::copy(actions_.data() + base * na, actions_.data() + (base + n_envs_) * na, actions);
}

void Ppo::record(const float* rewards, const std::uint8_t* dones, const std::uint8_t* timeouts) {
  if (step_ >= o_.steps_per_env) throw Error("Ppo::record: the rollout is full; call update()");
  const std::size_t base = static_cast<std::size_t>(step_) * n_envs_;
  for (int e = 0; e < n_envs_; ++e) {
    const bool to = timeouts && timeouts[e];
    const bool done = (dones && dones[e]) || to;
    const double r = rewards[e];
    rewards_[base + e] = r + (to ? o_.gamma * values_[base + e] : 0.0);
    dones_[base + e] = done ? 1 : 0;
    raw_reward_ += r;
    ep_return_[e] += r;
    ep_length_[e] += 1;
    if (done) {
      done_return_ += ep_return_[e];
      done_length_ += ep_length_[e];
      done_count_ += 1;
      ep_return_[e] = 0;
      ep_length_[e] = 0;
    }
  }
  ++step_;
}

PpoStats Ppo::update(const float* last_obs) {
  const int T = o_.steps_per_env, N = n_envs_, S = o_.shards, M = o_.minibatches;
  if (step_ != T)
    throw Error("Ppo::update: the rollout has " + std::to_string(step_) + " of " +
                std::to_string(T) + " steps");
  const std::size_t no = static_cast<std::size_t>(n_obs_), na = static_cast<std::size_t>(n_act_);
  const std::size_t TN = static_cast<std::size_t>(T) * N;

  // Values of the observations after the last step, and GAE.
  std::vector<float> last_norm(static_cast<std::size_t>(N) * no), lv(N);
  ac_.normalize(last_obs, N, last_norm.data());
  for (int k = 0; k < S; ++k)
    ac_.value(last_norm.data() + static_cast<std::size_t>(k) * block_ * no, block_,
              lv.data() + static_cast<std::size_t>(k) * block_);
  const std::vector<double> last_values(lv.begin(), lv.end());
  std::vector<double> adv(TN), ret(TN);
  compute_gae(T, N, rewards_.data(), dones_.data(), values_.data(), last_values.data(), o_.gamma,
              o_.lambda, adv.data(), ret.data());

  // Block k's samples in a fixed order: t, then its envs.
  const std::size_t per_block = static_cast<std::size_t>(T) * block_;
  auto sample = [&](int k, std::size_t j) {
    return (j / block_) * N + static_cast<std::size_t>(k) * block_ + j % block_;
  };

  // Advantage normalisation over the whole rollout of all processes: per-block means, averaged.
  if (o_.normalize_advantages) {
    auto block_mean = [&](auto f) {
      std::vector<double> m{0.0};
      for (int k = 0; k < S; ++k) {
        double s = 0;
        for (std::size_t j = 0; j < per_block; ++j) s += f(adv[sample(k, j)]);
        m[0] += s / static_cast<double>(per_block);
      }
      if (S > 1) m[0] *= 1.0 / S;
      reduce(m);
      return m[0];
    };
    const double mean = block_mean([](double a) { return a; });
    const double var = block_mean([mean](double a) { return (a - mean) * (a - mean); });
    const double inv = 1.0 / (std::sqrt(var) + 1e-8);
    for (double& a : adv) a = (a - mean) * inv;
  }

  std::vector<Param<double>*> params = ac_.params();
  std::size_t n_grad = 0;
  for (Param<double>* p : params) n_grad += static_cast<std::size_t>(p->grad.size());
  constexpr std::size_t kTerms = 5;  // kl, surrogate, value, entropy, clip fraction
  std::vector<double> buf(n_grad + kTerms);

  const std::size_t piece = per_block / M;
  std::vector<std::vector<std::size_t>> perm(S, std::vector<std::size_t>(per_block));
  // One batch buffer per block; with several blocks each has its own copy of the networks (their
  // forward caches), so that the blocks' losses and gradients are computed side by side on
  // threads, each from zero, and summed in block order: the sum an all-reduce over that many
  // processes computes, whatever the thread count.
  std::vector<PpoBatch> batches(static_cast<std::size_t>(S));
  for (PpoBatch& b : batches) {
    b.obs.resize(n_obs_, static_cast<Eigen::Index>(piece));
    b.actions.resize(n_act_, static_cast<Eigen::Index>(piece));
    b.old_mean.resize(n_act_, static_cast<Eigen::Index>(piece));
    b.old_log_std = old_log_std_;
    for (Vec<double>* v : {&b.old_log_prob, &b.old_value, &b.advantage, &b.ret})
      v->resize(static_cast<Eigen::Index>(piece));
  }
  if (S > 1 && workers_.size() != static_cast<std::size_t>(S))
    workers_.assign(static_cast<std::size_t>(S), ac_);
  const int n_threads =
      S > 1 ? std::max(1, std::min<int>(S, o_.update_threads > 0
                                                ? o_.update_threads
                                                : static_cast<int>(std::thread::hardware_concurrency())))
            : 1;
  std::vector<PpoLoss> losses(static_cast<std::size_t>(S));

  PpoStats st;
  double sum_gn = 0;
  int n_mb = 0;
  for (int epoch = 0; epoch < o_.epochs; ++epoch) {
    for (int k = 0; k < S; ++k) {  // Fisher-Yates with block k's stream
      std::vector<std::size_t>& p = perm[k];
      for (std::size_t j = 0; j < per_block; ++j) p[j] = j;
      for (std::size_t j = per_block; j-- > 1;)
        std::swap(p[j], p[static_cast<std::size_t>(streams_[k].next() % (j + 1))]);
    }
    for (int mb = 0; mb < M; ++mb) {
      for (Param<double>* p : params) p->grad.setZero();
      auto fill = [&](int k) {
        PpoBatch& b = batches[static_cast<std::size_t>(k)];
        for (std::size_t c = 0; c < piece; ++c) {
          const std::size_t i = sample(k, perm[k][mb * piece + c]);
          const auto col = static_cast<Eigen::Index>(c);
          for (std::size_t f = 0; f < no; ++f) b.obs(f, col) = obs_[i * no + f];
          for (std::size_t a = 0; a < na; ++a) {
            b.actions(a, col) = actions_[i * na + a];
            b.old_mean(a, col) = means_[i * na + a];
          }
          b.old_log_prob[col] = logp_[i];
          b.old_value[col] = values_[i];
          b.advantage[col] = adv[i];
          b.ret[col] = ret[i];
        }
      };
      if (S == 1) {
        fill(0);
        losses[0] = ppo_loss(ac_, batches[0], o_, true);
      } else {
        for (ActorCritic& w : workers_) {
          std::vector<Param<double>*> wp = w.params();
          for (std::size_t q = 0; q < wp.size(); ++q) {
            wp[q]->value = params[q]->value;
            wp[q]->grad.setZero();
          }
        }
        auto run = [&](int tid) {
          for (int k = tid; k < S; k += n_threads) {
            fill(k);
            losses[static_cast<std::size_t>(k)] =
                ppo_loss(workers_[static_cast<std::size_t>(k)], batches[static_cast<std::size_t>(k)], o_, true);
          }
        };
        std::vector<std::thread> pool;
        for (int tid = 1; tid < n_threads; ++tid) pool.emplace_back(run, tid);
        run(0);
        for (std::thread& t : pool) t.join();
        for (ActorCritic& w : workers_) {  // in block order
          std::vector<Param<double>*> wp = w.params();
          for (std::size_t q = 0; q < wp.size(); ++q) params[q]->grad += wp[q]->grad;
        }
      }
      double terms[kTerms] = {0, 0, 0, 0, 0};
      for (const PpoLoss& L : losses) {
        terms[0] += L.kl;
        terms[1] += L.surrogate;
        terms[2] += L.value;
        terms[3] += L.entropy;
        terms[4] += L.clip_fraction;
      }
      // Flatten, scale the block sum to a mean, all-reduce, unflatten.
      const double scale = 1.0 / S;
      std::size_t q = 0;
      for (Param<double>* p : params)
        for (Eigen::Index j = 0; j < p->grad.size(); ++j) buf[q++] = p->grad.data()[j];
      for (std::size_t j = 0; j < kTerms; ++j) buf[q++] = terms[j];
      if (S > 1)
        for (double& x : buf) x *= scale;
      reduce(buf);
      q = 0;
      for (Param<double>* p : params)
        for (Eigen::Index j = 0; j < p->grad.size(); ++j) p->grad.data()[j] = buf[q++];
      const double kl = buf[q];
      st.kl += kl;
      st.surrogate_loss += buf[q + 1];
      st.value_loss += buf[q + 2];
      st.entropy += buf[q + 3];
      st.clip_fraction += buf[q + 4];

      if (o_.adaptive_lr) adam_.set_lr(adapt_lr(adam_.lr(), kl, o_));
      double gn;
      if (o_.max_grad_norm > 0) {
        gn = clip_grad_norm(params, o_.max_grad_norm);
      } else {
        double sq = 0;
        for (const Param<double>* p : params) sq += p->grad.squaredNorm();
        gn = std::sqrt(sq);
      }
      sum_gn += gn;
      adam_.step(params);
      ++n_mb;
    }
  }
  ac_.sync();
  const double inv_mb = 1.0 / n_mb;
  st.kl *= inv_mb;
  st.surrogate_loss *= inv_mb;
  st.value_loss *= inv_mb;
  st.entropy *= inv_mb;
  st.clip_fraction *= inv_mb;
  st.grad_norm = sum_gn * inv_mb;
  st.lr = adam_.lr();
  double sd = 0;
  for (double s : ac_.action_std()) sd += s;
  st.mean_std = sd / n_act_;

  // Episode counters: per-process sums are averaged (ratios are what matter).
  std::vector<double> ep{done_return_, done_length_, done_count_, raw_reward_,
                         static_cast<double>(TN)};
  reduce(ep);
  st.episodes = ep[2];
  st.mean_episode_return = ep[2] > 0 ? ep[0] / ep[2] : 0;
  st.mean_episode_length = ep[2] > 0 ? ep[1] / ep[2] : 0;
  st.mean_reward = ep[3] / ep[4];
  done_return_ = done_length_ = done_count_ = raw_reward_ = 0;

  step_ = 0;
  st.iteration = ++iteration_;
  return st;
}

// --- Checkpoints
// ----------------------------------------------------------------------------------------

std::vector<Tensor> Ppo::checkpoint() const {
  if (step_ != 0) throw Error("Ppo::checkpoint: only between update() and the next act()");
  std::vector<Tensor> t = ac_.state();
  auto& self = const_cast<Ppo&>(*this);  // params() is not const; nothing is changed
  const std::vector<Param<double>*> ps = self.ac_.params();
  for (std::size_t i = 0; i < ps.size(); ++i) {
    t.push_back(mat_tensor("adam.m." + std::to_string(i), ps[i]->m));
    t.push_back(mat_tensor("adam.v." + std::to_string(i), ps[i]->v));
  }
  t.push_back({"adam.steps", {}, {static_cast<double>(adam_.steps())}});
  t.push_back({"ppo.lr", {}, {adam_.lr()}});
  t.push_back({"ppo.iteration", {}, {static_cast<double>(iteration_)}});
  for (std::size_t k = 0; k < streams_.size(); ++k) {
    const Rng::State s = streams_[k].state();
    t.push_back({"rng." + std::to_string(k),
                 {4},
                 {static_cast<double>(s.counter & 0xFFFFFFFFull),
                  static_cast<double>(s.counter >> 32), s.have_spare ? 1.0 : 0.0, s.spare}});
  }
  const auto N = static_cast<std::size_t>(n_envs_);
  t.push_back({"episode.return", {N}, ep_return_});
  t.push_back({"episode.length", {N}, ep_length_});
  return t;
}

void Ppo::restore(const std::vector<Tensor>& t, const std::string& source) {
  ac_.load_state(t, source);
  const std::vector<Param<double>*> ps = ac_.params();
  for (std::size_t i = 0; i < ps.size(); ++i) {
    load_mat(t, "adam.m." + std::to_string(i), ps[i]->m, source);
    load_mat(t, "adam.v." + std::to_string(i), ps[i]->v, source);
  }
  adam_.set_steps(static_cast<long>(find(t, "adam.steps", source).data.at(0)));
  adam_.set_lr(find(t, "ppo.lr", source).data.at(0));
  iteration_ = static_cast<long>(find(t, "ppo.iteration", source).data.at(0));
  for (std::size_t k = 0; k < streams_.size(); ++k) {
    const Tensor& r = find(t, "rng." + std::to_string(k), source);
    if (r.data.size() != 4) throw Error(source, "tensor 'rng." + std::to_string(k) + "' is not 4 values");
    Rng::State s;
    s.counter = static_cast<std::uint64_t>(r.data[0]) | (static_cast<std::uint64_t>(r.data[1]) << 32);
    s.have_spare = r.data[2] != 0;
    s.spare = r.data[3];
    streams_[k].set_state(s);
  }
  const Tensor& er = find(t, "episode.return", source);
  const Tensor& el = find(t, "episode.length", source);
  if (er.data.size() != static_cast<std::size_t>(n_envs_) ||
      el.data.size() != static_cast<std::size_t>(n_envs_))
    throw Error(source, "episode tensors do not fit " + std::to_string(n_envs_) + " envs");
  ep_return_ = er.data;
  ep_length_ = el.data;
  step_ = 0;
  done_return_ = done_length_ = done_count_ = raw_reward_ = 0;
}

}  // namespace h3d::nn
