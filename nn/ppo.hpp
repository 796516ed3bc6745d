#pragma once
/// @file
/// @brief Proximal Policy Optimisation (rsl_rl's PPO, as IsaacLab's locomotion agents use it) on the
/// project's one neural-network core: a Gaussian policy with a learned, state-independent log-std,
/// an actor MLP for the mean and a critic MLP for the value, GAE(lambda) with time-out
/// bootstrapping, the clipped surrogate, the clipped value loss, the entropy bonus, the
/// learning rate adapted to the KL divergence, epochs of shuffled minibatches, gradient-norm
/// clipping and running observation normalisation.
///
/// Precision: acting (the rollout, export) runs a float copy of the networks; training runs in
/// double (Mlp<double>). Everything is reproducible for a seed.
///
/// Scale-out: nn knows no MPI. A caller running R processes sets an all-reduce hook
/// (set_allreduce_mean) that averages a flat double buffer across them; every process then holds
/// the same parameters after every update. With options.shards = S one process splits its
/// envs into S contiguous blocks that behave as S such processes would (each block its own random
/// stream for action noise and minibatch shuffling), so "R processes x N envs" equals "one process
/// x R*N envs with shards = R" (bit for bit where the hook computes (a + b) * 0.5 for two ranks
/// and the GEMMs do not split the batch dimension; to rounding otherwise). A shard mode process
/// computes every reduced quantity (observation moments, advantage moments, gradients and loss
/// terms, episode counters) per block, sums the blocks in order and scales by 1 / S, as the hook
/// would: the observation count is therefore per block (per process). The blocks' minibatch
/// losses and gradients are computed side by side (update_threads), each from zero on its own
/// copy of the networks, and summed in block order, as MPI_Allreduce sums ranks' buffers.

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "nn/nn.hpp"
#include "nn/running_norm.hpp"

namespace h3d::nn {

/// @brief PPO's hyperparameters. The defaults are the seed's (rsl_rl / IsaacLab).
struct PpoOptions {
  // Networks.
  std::vector<int> actor_hidden{128, 128, 128};   ///< actor MLP hidden widths (no BatchNorm)
  std::vector<int> critic_hidden{128, 128, 128};  ///< critic MLP hidden widths (no BatchNorm)
  Activation activation = Activation::kELU;
  double init_std = 1.0;  ///< initial action std (the learned parameter is its log)
  /// @brief The actor's output layer weights are scaled by this after the Xavier init, so that
  /// the initial policy's mean is near 0 (the default pose, or the target with residual actions)
  /// instead of O(1) (CleanRL's and Stable-Baselines' 0.01 policy-head gain; 1 = plain Xavier).
  double actor_output_gain = 0.01;

  // Rollout and optimisation.
  int steps_per_env = 24;   ///< env steps per env and iteration
  int epochs = 5;           ///< passes over the rollout per update
  int minibatches = 4;      ///< minibatches per epoch
  double lr = 1e-3;         ///< initial Adam learning rate
  bool adaptive_lr = true;  ///< rsl_rl's "adaptive" schedule (else the lr stays fixed)
  double desired_kl = 0.01;
  double lr_factor = 1.5;                   ///< kl > 2 desired: lr /= factor; < desired/2: *=
  double lr_min = 1e-5, lr_max = 1e-2;      ///< bounds of the adaptive lr
  double adam_eps = 1e-8;                   ///< PyTorch's default
  double clip = 0.2;                        ///< ratio clip, also the value clip
  double entropy_coef = 0.008;
  double value_loss_coef = 1.0;
  bool clipped_value_loss = true;
  double gamma = 0.99, lambda = 0.95;
  double max_grad_norm = 1.0;               ///< global L2 norm over all parameters; <= 0: off
  bool normalize_advantages = true;         ///< per batch (the whole rollout, across processes)

  // Observations.
  bool normalize_obs = true;  ///< running mean/var, updated over every rollout step
  double obs_eps = 1e-2;      ///< (x - mean) / (std + obs_eps), rsl_rl's eps
  double obs_clip = 5.0;      ///< clip after normalisation to [-obs_clip, obs_clip]; <= 0: off

  // Scale-out.
  int shards = 1;       ///< contiguous env blocks of this process, each one random stream
  /// @brief Threads computing the blocks' losses and gradients side by side (0: the cores; the
  /// results do not depend on it).
  int update_threads = 0;
  int shard_index = 0;  ///< stream of this process's first block: rank * shards in an R-rank run

  bool IsValid(std::string* why) const;
};

/// @brief log N(x; mean, exp(log_std)^2) of an n-dimensional diagonal Gaussian.
double gaussian_log_prob(const double* x, const double* mean, const double* log_std, int n);
/// @brief Entropy of an n-dimensional diagonal Gaussian: sum(0.5 + 0.5 log(2 pi) + log_std).
double gaussian_entropy(const double* log_std, int n);
/// @brief rsl_rl's adaptive learning-rate rule: kl > 2 desired -> lr / factor (not below lr_min);
/// 0 < kl < desired / 2 -> lr * factor (not above lr_max); else lr unchanged.
double adapt_lr(double lr, double kl, const PpoOptions& o);

/// @brief GAE(lambda) over a rollout of T steps of N envs (index t * N + e). rewards already hold
/// the time-out bootstrap; dones[i] != 0 ends the episode after step i (no value flows back over
/// it). last_values are the values of the observations after the last step. Writes advantages and
/// returns (= advantages + values).
void compute_gae(int T, int N, const double* rewards, const std::uint8_t* dones,
                 const double* values, const double* last_values, double gamma, double lambda,
                 double* advantages, double* returns);

/// @brief The Gaussian actor-critic: obs normaliser -> actor MLP -> action mean; a learned log-std
/// per action dimension; critic MLP -> value (same normalised observations). Arrays passed in and
/// out are row-major (one row per env: a sample's features contiguous).
class ActorCritic {
 public:
  ActorCritic() = default;
  ActorCritic(int n_obs, int n_act, const PpoOptions& o);

  int n_obs() const { return n_obs_; }
  int n_act() const { return n_act_; }
  /// @brief Xavier-normal weights, zero biases, log_std = log(init_std); refreshes the float copy.
  void init(Rng& rng, double init_std, double actor_output_gain = 1.0);

  /// @brief Normalised observations (no update of the statistics).
  void normalize(const float* obs, int n, float* obs_norm) const;
  /// @brief Samples actions ~ N(mean, std^2) for n normalised observations, with their log-probs,
  /// the values and (optional, may be null) the means; float path. rng draws n * n_act normals, env
  /// by env.
  void act(const float* obs_norm, int n, Rng& rng, float* actions, float* log_probs, float* values,
           float* means) const;
  /// @brief The deterministic action (the mean) for n RAW observations (normalised here).
  void mean_action(const float* obs, int n, float* actions) const;
  /// @brief Values of n normalised observations (float path).
  void value(const float* obs_norm, int n, float* values) const;
  /// @brief The action std (exp(log_std)).
  std::vector<double> action_std() const;

  /// @brief Training parameters in a fixed order: actor's, critic's, log_std.
  std::vector<Param<double>*> params();
  /// @brief Copies the double parameters to the float inference networks (after every change).
  void sync();

  /// @brief Named tensors: "actor.network.K.*", "critic.network.K.*" (as Mlp::state), "log_std"
  /// and "std" (n_act), "obs_norm.count|mean|var|eps|clip".
  std::vector<Tensor> state() const;
  /// @brief Loads state() ("log_std" preferred, else log of "std"); refreshes the float copy.
  void load_state(const std::vector<Tensor>& tensors, const std::string& source);

  Mlp<double> actor, critic;  ///< training networks (double)
  Param<double> log_std;      ///< n_act x 1
  RunningNorm norm;           ///< observation statistics
  bool normalize_obs = true;  ///< false: normalize() passes observations through unchanged

 private:
  int n_obs_ = 0, n_act_ = 0;
  Mlp<float> actor_f_, critic_f_;
  Vec<float> std_f_, log_std_f_;
};

/// @brief One minibatch of training data (columns are samples).
struct PpoBatch {
  Mat<double> obs;          ///< n_obs x B, normalised
  Mat<double> actions;      ///< n_act x B
  Mat<double> old_mean;     ///< n_act x B, the acting policy's means
  Vec<double> old_log_std;  ///< n_act, the acting policy's log-std
  Vec<double> old_log_prob, old_value, advantage, ret;  ///< B each
};

/// @brief The terms of the PPO loss of one minibatch (means over its samples).
struct PpoLoss {
  double total = 0;      ///< surrogate + value_loss_coef * value - entropy_coef * entropy
  double surrogate = 0;  ///< mean max(-A r, -A clip(r, 1 - c, 1 + c))
  double value = 0;      ///< mean max((v - R)^2, (v_clipped - R)^2) (or the plain one)
  double entropy = 0;    ///< of the current policy
  double kl = 0;         ///< mean KL(old || current), rsl_rl's formula
  double clip_fraction = 0;  ///< share of samples with |r - 1| > clip
};

/// @brief Evaluates the PPO loss of a minibatch with the current (double) parameters; with
/// accumulate_grads, adds its gradients to the parameters' grad (zero them first yourself).
PpoLoss ppo_loss(ActorCritic& ac, const PpoBatch& batch, const PpoOptions& o, bool accumulate_grads);

/// @brief What one update() did (means over its minibatches, identical on every process).
struct PpoStats {
  double value_loss = 0, surrogate_loss = 0, entropy = 0, kl = 0;
  double lr = 0;              ///< the learning rate after the update
  double grad_norm = 0;       ///< mean global gradient norm before clipping
  double clip_fraction = 0;
  double mean_std = 0;        ///< mean action std after the update
  double mean_episode_return = 0, mean_episode_length = 0;  ///< episodes ended in this rollout
  double episodes = 0;        ///< how many (averaged across processes)
  double mean_reward = 0;     ///< mean raw reward per step in this rollout
  long iteration = 0;         ///< updates done, this one included
};

/// @brief The PPO trainer: a rollout of steps_per_env steps of n_envs envs (act, record, act,
/// record, ...), then update(); repeat.
class Ppo {
 public:
  /// @throws h3d::Error on invalid options or sizes (n_envs must be a multiple of shards).
  Ppo(int n_obs, int n_act, int n_envs, const PpoOptions& o, std::uint64_t seed);

  /// @brief One step of all envs: obs is n_envs rows of n_obs floats. Updates the observation
  /// statistics with them (merged across processes), normalises, samples actions (n_envs rows of
  /// n_act) and stores what the update needs.
  /// @throws h3d::Error when the rollout is already full (call update()).
  void act(const float* obs, float* actions);
  /// @brief The outcome of the step just acted: rewards (n_envs), dones (episode ended: terminated
  /// OR timed out) and timeouts (ended by the time limit; may be null). A time-out step's reward
  /// gets + gamma * V(s_t) (rsl_rl's bootstrap); a time-out also counts as done.
  void record(const float* rewards, const std::uint8_t* dones, const std::uint8_t* timeouts);
  /// @brief After steps_per_env act/record pairs: values of last_obs (the observations after the
  /// last step, n_envs rows; normalised without updating the statistics, the next act() does),
  /// GAE, then epochs x minibatches of Adam steps.
  PpoStats update(const float* last_obs);

  /// @brief The scale-out hook: averages a flat double buffer across processes in place (every
  /// process calls it at the same points with the same sizes). Unset: one process.
  void set_allreduce_mean(std::function<void(double*, std::size_t)> f) { allreduce_ = std::move(f); }

  ActorCritic& model() { return ac_; }
  const ActorCritic& model() const { return ac_; }
  const PpoOptions& options() const { return o_; }
  double lr() const { return adam_.lr(); }
  long iteration() const { return iteration_; }
  int n_envs() const { return n_envs_; }
  /// @brief Steps acted in the current rollout (0 after update()).
  int rollout_step() const { return step_; }
  /// @brief The current rollout's rewards (index t * n_envs + e, with the time-out bootstrap)
  /// and values, for tests.
  const std::vector<double>& rollout_rewards() const { return rewards_; }
  const std::vector<double>& rollout_values() const { return values_; }

  /// @brief Everything needed to continue exactly: ActorCritic::state(), Adam's moments
  /// ("adam.m.<i>", "adam.v.<i>") and step count, the lr, the iteration, the random streams and
  /// the episode counters. Only between update() and the next act().
  /// @throws h3d::Error inside a rollout.
  std::vector<Tensor> checkpoint() const;
  /// @brief Restores a checkpoint() of a Ppo with the same sizes and options.
  /// @throws h3d::Error naming the missing or mismatched tensor.
  void restore(const std::vector<Tensor>& tensors, const std::string& source);

 private:
  int n_obs_, n_act_, n_envs_, block_;
  PpoOptions o_;
  ActorCritic ac_;
  Adam<double> adam_;
  std::vector<Rng> streams_;  // one per block
  std::vector<ActorCritic> workers_;  // shards > 1: the networks of each block's minibatch pass
  std::function<void(double*, std::size_t)> allreduce_;
  long iteration_ = 0;
  int step_ = 0;
  // Rollout storage, sample index t * n_envs + e.
  std::vector<float> obs_, actions_, means_;  // normalised obs (n_obs per sample), ...
  std::vector<double> logp_, values_, rewards_;
  std::vector<std::uint8_t> dones_;
  Vec<double> old_log_std_;
  // Episode bookkeeping.
  std::vector<double> ep_return_, ep_length_;
  double done_return_ = 0, done_length_ = 0, done_count_ = 0, raw_reward_ = 0;
  void reduce(std::vector<double>& buf) const;
};

}  // namespace h3d::nn
