// PPO on the network core: the Gaussian's log-prob and entropy, the loss gradient against central
// finite differences, GAE with dones and time-out bootstrapping, the running observation
// normaliser, the adaptive learning rate, gradient clipping, learning on a toy point-mass task,
// determinism and checkpoints, and two emulated processes against one process with two shards.

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <condition_variable>
#include <iostream>
#include <mutex>
#include <thread>

#include "nn/ppo.hpp"

using namespace h3d::nn;

namespace {

// A vectorised 2-D point mass: obs (pos, goal - pos), action a velocity command clipped to
// [-1, 1], pos += 0.2 a, reward -|goal - pos|, a time-out after `horizon` steps (then a new
// episode). Every env has its own random stream (by its global index), so any split of the envs
// over processes steps the same episodes.
struct PointMass {
  static constexpr int kObs = 4, kAct = 2;
  int n, horizon;
  std::vector<Rng> rng;
  std::vector<double> pos, goal;
  std::vector<int> t;

  PointMass(int n_envs, int first_env, std::uint64_t seed, int horizon_steps = 16)
      : n(n_envs), horizon(horizon_steps), pos(2 * n_envs), goal(2 * n_envs), t(n_envs, 0) {
    for (int e = 0; e < n; ++e) {
      rng.emplace_back(seed * 1000003 + static_cast<std::uint64_t>(first_env + e));
      reset(e);
    }
  }
  void reset(int e) {
    for (int k = 0; k < 2; ++k) {
      pos[2 * e + k] = 2 * rng[e].uniform() - 1;
      goal[2 * e + k] = 2 * rng[e].uniform() - 1;
    }
    t[e] = 0;
  }
  void observe(float* obs) const {
    for (int e = 0; e < n; ++e)
      for (int k = 0; k < 2; ++k) {
        obs[kObs * e + k] = static_cast<float>(pos[2 * e + k]);
        obs[kObs * e + 2 + k] = static_cast<float>(goal[2 * e + k] - pos[2 * e + k]);
      }
  }
  void step(const float* act, float* reward, std::uint8_t* done, std::uint8_t* timeout) {
    for (int e = 0; e < n; ++e) {
      double d2 = 0;
      for (int k = 0; k < 2; ++k) {
        pos[2 * e + k] += 0.2 * std::clamp(static_cast<double>(act[kAct * e + k]), -1.0, 1.0);
        const double d = goal[2 * e + k] - pos[2 * e + k];
        d2 += d * d;
      }
      reward[e] = static_cast<float>(-std::sqrt(d2));
      timeout[e] = ++t[e] >= horizon;
      done[e] = timeout[e];
      if (done[e]) reset(e);
    }
  }
};

// One rollout + update of a Ppo on an env (obs holds the current observations).
PpoStats iterate(Ppo& ppo, PointMass& env, std::vector<float>& obs) {
  const int n = env.n;
  std::vector<float> act(static_cast<std::size_t>(n) * PointMass::kAct), rew(n);
  std::vector<std::uint8_t> done(n), to(n);
  for (int s = 0; s < ppo.options().steps_per_env; ++s) {
    ppo.act(obs.data(), act.data());
    env.step(act.data(), rew.data(), done.data(), to.data());
    ppo.record(rew.data(), done.data(), to.data());
    env.observe(obs.data());
  }
  return ppo.update(obs.data());
}

PpoOptions small_options() {
  PpoOptions o;
  o.actor_hidden = {32, 32};
  o.critic_hidden = {32, 32};
  o.steps_per_env = 16;
  return o;
}

std::vector<double> flat_params(Ppo& ppo) {
  std::vector<double> v;
  for (Param<double>* p : ppo.model().params())
    v.insert(v.end(), p->value.data(), p->value.data() + p->value.size());
  const std::vector<double> s = ppo.model().norm.stats();
  v.insert(v.end(), s.begin(), s.end());
  return v;
}

Mat<double> randn(Rng& rng, Eigen::Index r, Eigen::Index c, double scale = 1) {
  Mat<double> m(r, c);
  for (Eigen::Index k = 0; k < m.size(); ++k) m.data()[k] = scale * rng.normal();
  return m;
}

}  // namespace

TEST(Ppo, GaussianLogProbAndEntropyMatchClosedForms) {
  const double x[3] = {0.3, -1.2, 2.0}, mu[3] = {0.1, 0.4, 1.5}, ls[3] = {-0.5, 0.0, 0.7};
  double density = 1, det = 1;
  for (int j = 0; j < 3; ++j) {
    const double s = std::exp(ls[j]);
    density *= std::exp(-(x[j] - mu[j]) * (x[j] - mu[j]) / (2 * s * s)) / (s * std::sqrt(2 * M_PI));
    det *= s * s;
  }
  EXPECT_NEAR(gaussian_log_prob(x, mu, ls, 3), std::log(density), 1e-12);
  // 0.5 log((2 pi e)^n det(Sigma)).
  EXPECT_NEAR(gaussian_entropy(ls, 3), 0.5 * std::log(std::pow(2 * M_PI * M_E, 3) * det), 1e-12);

  // The float acting path: log-probs of its own samples, and -E[log p] = entropy.
  PpoOptions o = small_options();
  o.init_std = 0.6;
  ActorCritic ac(3, 2, o);
  Rng init(3), rng(4);
  ac.init(init, o.init_std);
  const int n = 4000;
  std::vector<float> obs(3 * n), a(2 * n), lp(n), v(n), m(2 * n);
  for (float& f : obs) f = static_cast<float>(rng.normal());
  ac.act(obs.data(), n, rng, a.data(), lp.data(), v.data(), m.data());
  const std::vector<double> lsv{ac.log_std.value(0, 0), ac.log_std.value(1, 0)};
  double mean_nlp = 0;
  for (int e = 0; e < n; ++e) {
    const double xe[2] = {a[2 * e], a[2 * e + 1]}, me[2] = {m[2 * e], m[2 * e + 1]};
    EXPECT_NEAR(lp[e], gaussian_log_prob(xe, me, lsv.data(), 2), 1e-4);
    mean_nlp -= lp[e] / n;
  }
  EXPECT_NEAR(mean_nlp, gaussian_entropy(lsv.data(), 2), 0.05);
  // Deterministic action = the mean; the float path agrees with the double networks.
  std::vector<float> det_a(2 * n);
  ac.normalize_obs = false;
  ac.mean_action(obs.data(), n, det_a.data());
  const Mat<double> X = Eigen::Map<const Mat<float>>(obs.data(), 3, n).cast<double>();
  const Mat<double> mu_d = ac.actor.forward(X, false);
  for (int e = 0; e < 20; ++e)
    for (int j = 0; j < 2; ++j) {
      EXPECT_EQ(det_a[2 * e + j], m[2 * e + j]);
      EXPECT_NEAR(det_a[2 * e + j], mu_d(j, e), 1e-5);
    }
}

TEST(Ppo, MlpPredictMatchesForward) {
  MlpSpec spec{5, {6, 4}, 3, true, Activation::kELU};
  Mlp<double> net(spec);
  Rng rng(9);
  net.init(rng);
  for (auto& l : net.layers)
    if (l.bn) {
      l.running_mean = randn(rng, l.running_mean.size(), 1, 0.2);
      l.running_var = (randn(rng, l.running_var.size(), 1, 0.2).array().abs() + 0.5).matrix();
    }
  const Mat<double> X = randn(rng, 5, 9);
  Mat<double> out;
  net.predict(X, out);
  EXPECT_EQ(out, net.forward(X, false));
}

TEST(Ppo, LossGradientMatchesFiniteDifferences) {
  PpoOptions o;
  o.actor_hidden = {6, 5};
  o.critic_hidden = {5, 4};
  o.init_std = 0.8;
  ActorCritic ac(3, 2, o);
  Rng rng(11);
  ac.init(rng, o.init_std);
  ac.log_std.value(1, 0) = -0.3;
  for (auto* p : ac.params())
    for (Eigen::Index k = 0; k < p->value.size(); ++k) p->value.data()[k] += 0.1 * rng.normal();
  const int B = 9;
  PpoBatch b;
  b.obs = randn(rng, 3, B);
  b.old_mean = ac.actor.forward(b.obs, false) + randn(rng, 2, B, 0.2);
  b.actions = b.old_mean + randn(rng, 2, B, 0.8);
  b.old_log_std = ac.log_std.value.col(0) + randn(rng, 2, 1, 0.1);
  // Old log-probs near the current ones, so that some ratios fall outside the clip range.
  const Mat<double> mu = ac.actor.forward(b.obs, false);
  b.old_log_prob.resize(B);
  for (int i = 0; i < B; ++i)
    b.old_log_prob[i] = gaussian_log_prob(b.actions.col(i).data(), mu.col(i).data(),
                                          ac.log_std.value.data(), 2) +
                        0.3 * rng.normal();
  b.old_value = ac.critic.forward(b.obs, false).row(0).transpose() + randn(rng, B, 1, 0.3);
  b.advantage = randn(rng, B, 1);
  b.ret = b.old_value + randn(rng, B, 1);

  for (bool clipped_value : {true, false}) {
    o.clipped_value_loss = clipped_value;
    for (auto* p : ac.params()) p->grad.setZero();
    const PpoLoss L = ppo_loss(ac, b, o, true);
    EXPECT_GT(L.clip_fraction, 0.0);
    EXPECT_LT(L.clip_fraction, 1.0);
    const double h = 1e-6;
    double worst = 0;
    int checked = 0;
    std::vector<Param<double>*> ps = ac.params();
    for (std::size_t pi = 0; pi < ps.size(); ++pi) {
      Param<double>* p = ps[pi];
      for (Eigen::Index k = 0; k < p->value.size(); k += 2) {
        const double v = p->value.data()[k];
        p->value.data()[k] = v + h;
        const double lp = ppo_loss(ac, b, o, false).total;
        p->value.data()[k] = v - h;
        const double lm = ppo_loss(ac, b, o, false).total;
        p->value.data()[k] = v;
        const double fd = (lp - lm) / (2 * h);
        worst = std::max(worst, std::fabs(fd - p->grad.data()[k]) / (1 + std::fabs(fd)));
        ++checked;
      }
    }
    EXPECT_GT(checked, 40);
    EXPECT_LT(worst, 1e-6) << "clipped value loss " << clipped_value;
    // The log-std gradient is not trivially the entropy's alone.
    EXPECT_GT(std::fabs(ac.log_std.grad(0, 0) + o.entropy_coef), 1e-4);
  }
}

TEST(Ppo, GaeHandExampleWithDones) {
  // Env 0: no done. Env 1: done after step 1. gamma 0.9, lambda 0.8 (gamma lambda = 0.72).
  const double rewards[6] = {1, 1, 2, 1, 3, 1};  // index t * 2 + e
  const std::uint8_t dones[6] = {0, 0, 0, 1, 0, 0};
  const double values[6] = {0.5, 1, 1.0, 2, 1.5, 3};
  const double last[2] = {2, 4};
  double adv[6], ret[6];
  compute_gae(3, 2, rewards, dones, values, last, 0.9, 0.8, adv, ret);
  // Env 0: delta = (3.3, 2.35, 1.4) backwards; A2 = 3.3, A1 = 2.35 + 0.72 * 3.3, A0 = 1.4 + 0.72 A1.
  EXPECT_NEAR(adv[4], 3.3, 1e-12);
  EXPECT_NEAR(adv[2], 4.726, 1e-12);
  EXPECT_NEAR(adv[0], 4.80272, 1e-12);
  // Env 1: A2 = 1 + 0.9 * 4 - 3 = 1.6; step 1 ends the episode: A1 = 1 - 2 = -1;
  // A0 = 1 + 0.9 * 2 - 1 + 0.72 * (-1) = 1.08.
  EXPECT_NEAR(adv[5], 1.6, 1e-12);
  EXPECT_NEAR(adv[3], -1.0, 1e-12);
  EXPECT_NEAR(adv[1], 1.08, 1e-12);
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(ret[i], adv[i] + values[i], 1e-12);
}

TEST(Ppo, TimeOutsBootstrapTheRewardWithTheValue) {
  PpoOptions o = small_options();
  o.steps_per_env = 2;
  o.minibatches = 1;
  Ppo ppo(4, 2, 3, o, 5);
  PointMass env(3, 0, 1);
  std::vector<float> obs(12), act(6);
  env.observe(obs.data());
  ppo.act(obs.data(), act.data());
  const float rew[3] = {0.5f, -1.0f, 2.0f};
  const std::uint8_t done[3] = {0, 1, 1}, timeout[3] = {0, 0, 1};
  ppo.record(rew, done, timeout);
  const auto& r = ppo.rollout_rewards();
  const auto& v = ppo.rollout_values();
  EXPECT_DOUBLE_EQ(r[0], 0.5);
  EXPECT_DOUBLE_EQ(r[1], -1.0);  // terminated: no bootstrap
  EXPECT_NEAR(r[2], 2.0 + o.gamma * v[2], 1e-12);
  EXPECT_NE(v[2], 0.0);
  // Time-outs alone also end the episode.
  ppo.act(obs.data(), act.data());
  const std::uint8_t none[3] = {0, 0, 0};
  ppo.record(rew, none, timeout);
  EXPECT_NEAR(r[5], 2.0 + o.gamma * v[5], 1e-12);
  EXPECT_THROW(ppo.act(obs.data(), act.data()), std::exception);  // the rollout is full
  const PpoStats st = ppo.update(obs.data());
  EXPECT_EQ(st.episodes, 3);  // env 1 (terminated), env 2 twice (time-outs)
  EXPECT_EQ(ppo.rollout_step(), 0);
}

TEST(Ppo, RunningNormMergesExactly) {
  Rng rng(21);
  const int F = 3, n1 = 37, n2 = 53;
  std::vector<float> X((n1 + n2) * F);
  for (int i = 0; i < n1 + n2; ++i)
    for (int j = 0; j < F; ++j)
      X[i * F + j] = static_cast<float>(3.0 * j + 1 + (j + 1) * rng.normal());
  RunningNorm whole(F), seq(F), a(F), b(F), reduced(F);
  whole.update(X.data(), n1 + n2);
  seq.update(X.data(), n1);
  seq.update(X.data() + n1 * F, n2);
  a.update(X.data(), n1);
  b.update(X.data() + n1 * F, n2);
  a.merge(b);
  // Two "processes" with the same statistics, their moments summed by the all-reduce.
  reduced.update(X.data(), 10);
  RunningNorm other = reduced;
  std::vector<double> other_moments = other.batch_moments(X.data() + 10 * F, n1 + n2 - 10);
  std::function<void(double*, std::size_t)> sum = [&](double* m, std::size_t k) {
    for (std::size_t i = 0; i < k; ++i) m[i] += other_moments[i];
  };
  RunningNorm ref(F);
  ref.update(X.data(), 10);
  reduced.update(nullptr, 0, &sum);  // its own batch empty: the other's moments alone
  ref.update(X.data() + 10 * F, n1 + n2 - 10);
  for (int j = 0; j < F; ++j) {
    double m = 0, v = 0;
    for (int i = 0; i < n1 + n2; ++i) m += X[i * F + j];
    m /= n1 + n2;
    for (int i = 0; i < n1 + n2; ++i) v += (X[i * F + j] - m) * (X[i * F + j] - m);
    v /= n1 + n2;
    EXPECT_NEAR(whole.mean()[j], m, 1e-12);
    EXPECT_NEAR(whole.var()[j], v, 1e-10);
    for (const RunningNorm* r : {&seq, &a}) {
      EXPECT_NEAR(r->mean()[j], m, 1e-12);
      EXPECT_NEAR(r->var()[j], v, 1e-10);
    }
    EXPECT_NEAR(reduced.mean()[j], ref.mean()[j], 1e-12);
    EXPECT_NEAR(reduced.var()[j], ref.var()[j], 1e-10);
  }
  EXPECT_EQ(a.count(), n1 + n2);
  EXPECT_EQ(reduced.count(), n1 + n2);
  // Averaging instead of summing (all entries scaled alike) gives the same mean and variance.
  RunningNorm s1(F), s2(F);
  std::vector<double> m1 = s1.batch_moments(X.data(), n1);
  for (double& x : m1) x *= 0.5;
  s1.apply_moments(m1);
  s2.update(X.data(), n1);
  for (int j = 0; j < F; ++j) {
    EXPECT_NEAR(s1.mean()[j], s2.mean()[j], 1e-12);
    EXPECT_NEAR(s1.var()[j], s2.var()[j], 1e-10);
  }
  // Normalisation and clipping.
  RunningNorm c(1, 1e-2, 2.0);
  const float xs[4] = {0, 2, 4, 6};  // mean 3, var 5
  c.update(xs, 4);
  float y[3];
  const float in[3] = {3.0f, 5.0f, 100.0f};
  c.normalize(in, 3, y);
  EXPECT_NEAR(y[0], 0.0, 1e-7);
  EXPECT_NEAR(y[1], 2.0 / (std::sqrt(5.0) + 1e-2), 1e-6);
  EXPECT_EQ(y[2], 2.0f);
  RunningNorm restored(1);
  restored.load_state(c.state("n."), "n.", "test");
  EXPECT_EQ(restored.stats(), c.stats());
  EXPECT_EQ(restored.clip(), 2.0);
}

TEST(Ppo, AdaptiveLearningRateRule) {
  PpoOptions o;  // desired 0.01, factor 1.5, [1e-5, 1e-2]
  EXPECT_DOUBLE_EQ(adapt_lr(1e-3, 0.03, o), 1e-3 / 1.5);
  EXPECT_DOUBLE_EQ(adapt_lr(1e-3, 0.004, o), 1e-3 * 1.5);
  EXPECT_DOUBLE_EQ(adapt_lr(1e-3, 0.01, o), 1e-3);
  EXPECT_DOUBLE_EQ(adapt_lr(1e-3, 0.02, o), 1e-3);  // exactly 2 desired: unchanged
  EXPECT_DOUBLE_EQ(adapt_lr(1e-3, 0.0, o), 1e-3);   // rsl_rl: kl must be > 0 to raise it
  EXPECT_DOUBLE_EQ(adapt_lr(1.2e-5, 1.0, o), 1e-5);
  EXPECT_DOUBLE_EQ(adapt_lr(9e-3, 1e-4, o), 1e-2);
  // In an update: a fixed schedule keeps the lr; the adaptive one moves it within the bounds.
  PpoOptions f = small_options();
  f.adaptive_lr = false;
  Ppo fixed(4, 2, 8, f, 1);
  PointMass env(8, 0, 2);
  std::vector<float> obs(32);
  env.observe(obs.data());
  iterate(fixed, env, obs);
  EXPECT_DOUBLE_EQ(fixed.lr(), f.lr);
  Ppo adaptive(4, 2, 8, small_options(), 1);
  const PpoStats st = iterate(adaptive, env, obs);
  EXPECT_NE(adaptive.lr(), f.lr);
  EXPECT_EQ(st.lr, adaptive.lr());
  EXPECT_GE(st.lr, 1e-5);
  EXPECT_LE(st.lr, 1e-2);
}

TEST(Ppo, GradientClippingIsApplied) {
  PpoOptions o = small_options();
  o.max_grad_norm = 1e-3;
  Ppo ppo(4, 2, 8, o, 3);
  PointMass env(8, 0, 2);
  std::vector<float> obs(32);
  env.observe(obs.data());
  const PpoStats st = iterate(ppo, env, obs);
  EXPECT_GT(st.grad_norm, 10 * o.max_grad_norm);
  double sq = 0;  // the last minibatch's gradients, after clipping
  for (Param<double>* p : ppo.model().params()) sq += p->grad.squaredNorm();
  EXPECT_LE(std::sqrt(sq), o.max_grad_norm * (1 + 1e-9));
  EXPECT_GT(std::sqrt(sq), 0.99 * o.max_grad_norm);
}

TEST(Ppo, LearnsToReachThePointMassTarget) {
  PpoOptions o = small_options();
  const int n = 32;
  Ppo ppo(PointMass::kObs, PointMass::kAct, n, o, 7);
  PointMass env(n, 0, 8);
  std::vector<float> obs(n * PointMass::kObs);
  env.observe(obs.data());
  const double first = iterate(ppo, env, obs).mean_reward;
  PpoStats st;
  for (int it = 0; it < 60; ++it) st = iterate(ppo, env, obs);
  std::cout << "point mass: mean reward per step " << first << " -> " << st.mean_reward
            << ", episode return " << st.mean_episode_return << ", std " << st.mean_std
            << ", lr " << st.lr << ", kl " << st.kl << "\n";
  EXPECT_GT(st.mean_reward, first + 0.3);
  EXPECT_GT(st.mean_reward, -0.6);
  EXPECT_LT(st.mean_std, 1.0);
  EXPECT_EQ(st.iteration, 61);
}

TEST(Ppo, DeterministicAndCheckpointResumesExactly) {
  PpoOptions o = small_options();
  const int n = 8;
  auto run = [&](int iters, std::uint64_t seed) {
    Ppo ppo(4, 2, n, o, seed);
    PointMass env(n, 0, 3);
    std::vector<float> obs(n * 4);
    env.observe(obs.data());
    for (int i = 0; i < iters; ++i) iterate(ppo, env, obs);
    return flat_params(ppo);
  };
  const std::vector<double> a = run(4, 17);
  EXPECT_EQ(a, run(4, 17));
  EXPECT_NE(a, run(4, 18));

  // 2 iterations, checkpoint, a new trainer (another seed: restore must replace everything),
  // 2 more, against the uninterrupted 4.
  Ppo first(4, 2, n, o, 17);
  PointMass env(n, 0, 3);
  std::vector<float> obs(n * 4);
  env.observe(obs.data());
  for (int i = 0; i < 2; ++i) iterate(first, env, obs);
  const std::vector<Tensor> ck = first.checkpoint();
  Ppo second(4, 2, n, o, 999);
  second.restore(ck, "checkpoint");
  EXPECT_EQ(second.iteration(), 2);
  for (int i = 0; i < 2; ++i) iterate(second, env, obs);
  EXPECT_EQ(flat_params(second), a);

  // The model's tensors alone carry the policy (export): same deterministic actions.
  ActorCritic exported(4, 2, o);
  exported.load_state(second.model().state(), "model");
  std::vector<float> a1(n * 2), a2(n * 2);
  exported.mean_action(obs.data(), n, a1.data());
  second.model().mean_action(obs.data(), n, a2.data());
  EXPECT_EQ(a1, a2);
  std::vector<Tensor> broken = ck;
  broken.erase(broken.begin());
  EXPECT_THROW(second.restore(broken, "broken"), std::exception);
}

namespace {

// An all-reduce between two threads: each deposits its buffer, both compute (a + b) * 0.5.
class TwoRanks {
 public:
  void allreduce_mean(int rank, double* x, std::size_t n) {
    slot_[rank].assign(x, x + n);
    barrier();
    if (slot_[0].size() != slot_[1].size()) throw std::runtime_error("allreduce size mismatch");
    for (std::size_t i = 0; i < n; ++i) x[i] = (slot_[0][i] + slot_[1][i]) * 0.5;
    barrier();
    ++calls_[rank];
  }
  long calls(int rank) const { return calls_[rank]; }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  int arrived_ = 0;
  long generation_ = 0;
  std::vector<double> slot_[2];
  long calls_[2] = {0, 0};
  void barrier() {
    std::unique_lock<std::mutex> lk(mu_);
    const long g = generation_;
    if (++arrived_ == 2) {
      arrived_ = 0;
      ++generation_;
      cv_.notify_all();
    } else {
      cv_.wait(lk, [&] { return generation_ != g; });
    }
  }
};

}  // namespace

TEST(Ppo, TwoRanksEqualOneProcessWithTwoShards) {
  PpoOptions o = small_options();
  o.steps_per_env = 8;
  o.minibatches = 2;
  const int n = 6, iters = 3;  // envs per rank
  const std::uint64_t seed = 23;

  std::vector<double> rank_params[2];
  PpoStats rank_stats[2];
  TwoRanks world;
  std::vector<std::thread> threads;
  for (int r = 0; r < 2; ++r)
    threads.emplace_back([&, r] {
      PpoOptions ro = o;
      ro.shard_index = r;
      Ppo ppo(4, 2, n, ro, seed);
      ppo.set_allreduce_mean([&world, r](double* x, std::size_t k) { world.allreduce_mean(r, x, k); });
      PointMass env(n, r * n, 5);
      std::vector<float> obs(n * 4);
      env.observe(obs.data());
      for (int i = 0; i < iters; ++i) rank_stats[r] = iterate(ppo, env, obs);
      rank_params[r] = flat_params(ppo);
    });
  for (auto& t : threads) t.join();
  EXPECT_GT(world.calls(0), iters * o.steps_per_env);
  EXPECT_EQ(rank_params[0], rank_params[1]);  // identical on both ranks

  PpoOptions so = o;
  so.shards = 2;
  Ppo single(4, 2, 2 * n, so, seed);
  PointMass env(2 * n, 0, 5);
  std::vector<float> obs(2 * n * 4);
  env.observe(obs.data());
  PpoStats st;
  for (int i = 0; i < iters; ++i) st = iterate(single, env, obs);
  const std::vector<double> sp = flat_params(single);
  ASSERT_EQ(sp.size(), rank_params[0].size());
  double worst = 0;
  for (std::size_t i = 0; i < sp.size(); ++i)
    worst = std::max(worst, std::fabs(sp[i] - rank_params[0][i]) / (1e-3 + std::fabs(sp[i])));
  std::cout << "2 ranks vs 2 shards: worst relative parameter difference " << worst << "\n";
  EXPECT_LT(worst, 1e-5);
  EXPECT_NEAR(st.kl, rank_stats[0].kl, 1e-9);
  EXPECT_NEAR(st.value_loss, rank_stats[0].value_loss, 1e-9 * (1 + st.value_loss));
  EXPECT_NEAR(st.mean_reward, rank_stats[0].mean_reward, 1e-9);
  EXPECT_EQ(st.lr, rank_stats[0].lr);

  // And a single process with one shard is a different (but equally valid) run.
  Ppo one(4, 2, 2 * n, o, seed);
  PointMass env1(2 * n, 0, 5);
  env1.observe(obs.data());
  for (int i = 0; i < iters; ++i) iterate(one, env1, obs);
  EXPECT_NE(flat_params(one), sp);
}

TEST(Ppo, UpdateTimingSeedPolicy) {
  // The seed's policy size: 66 obs -> 3 x 128 ELU -> 21, 64 envs x 24 steps, 5 x 4 minibatches;
  // the second iteration is timed (the first one warms the allocations up).
  const int n = 64, n_obs = 66, n_act = 21;
  PpoOptions o;
  Ppo ppo(n_obs, n_act, n, o, 1);
  Rng rng(2);
  std::vector<float> obs(n * n_obs), act(n * n_act), rew(n);
  std::vector<std::uint8_t> done(n, 0);
  double act_s = 0, up_s = 0;
  PpoStats st;
  for (int it = 0; it < 2; ++it) {
    act_s = 0;
    for (int s = 0; s < o.steps_per_env; ++s) {
      for (float& f : obs) f = static_cast<float>(rng.normal());
      const auto t0 = std::chrono::steady_clock::now();
      ppo.act(obs.data(), act.data());
      act_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      for (int e = 0; e < n; ++e) rew[e] = -std::fabs(act[e * n_act]);
      ppo.record(rew.data(), done.data(), nullptr);
    }
    const auto t0 = std::chrono::steady_clock::now();
    st = ppo.update(obs.data());
    up_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  std::cout << "66->3x128->21, 64 envs x 24 steps: act " << 1e3 * act_s / o.steps_per_env
            << " ms per step (64 envs), update " << 1e3 * up_s << " ms (kl " << st.kl << ")\n";
  EXPECT_TRUE(std::isfinite(st.value_loss));
}
