#pragma once
/// @file
/// @brief Training the whole-body tracking policy: PPO (nn/ppo.hpp) on the vectorised NAO
/// environment (sim/env.hpp), with checkpoints, resume, a CSV log of every reward term, a
/// learning curve and the ONNX export; data-parallel over processes through an all-reduce hook
/// (the module runs it on Open MPI; one process without).
///
/// A run folder holds: checkpoint_NNNNNN.npz (float64 tensors of Ppo::checkpoint() and the run's
/// options as metadata; the last one is what --resume of the folder continues: the policy, the
/// optimiser, the normaliser and the random streams of PPO exactly, the environments with fresh
/// episodes; the same --envs, ranks and action base are required), policy.npz (the
/// actor-critic alone), policy.onnx (sim/onnx_export.hpp), train.csv (one row per iteration),
/// train.png (mean episode return and length) and train.json (summary). Only rank 0 writes.

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "nn/ppo.hpp"
#include "sim/env.hpp"
#include "sim/onnx_export.hpp"

namespace h3d::sim {

/// @brief The processes of a data-parallel run (rank 0 of 1 without MPI).
struct Ranks {
  int rank = 0, size = 1;
  /// @brief Averages a flat buffer across the processes in place (unset: one process).
  std::function<void(double*, std::size_t)> allreduce_mean;
  /// @brief Sums a flat buffer across the processes in place (unset: one process).
  std::function<void(double*, std::size_t)> allreduce_sum;
};

/// @brief One iteration's figures (identical on every rank).
struct IterationLog {
  long iteration = 0;
  double env_steps = 0;  ///< all ranks, since the start (resumed runs included)
  double seconds = 0;    ///< wall time of this process since the start of this run
  double steps_per_s = 0;  ///< env steps per second of this iteration, all ranks
  nn::PpoStats ppo;
  double episodes = 0;   ///< finished in this iteration, all ranks
  double mean_return = 0, mean_length_s = 0;  ///< over those episodes (NaN without one)
  double timeouts = 0;   ///< share of those episodes that ended by the time limit
  std::array<double, kRewardTerms> term_means{};  ///< per term, mean episode sum (weighted)
};

struct TrainOptions {
  EnvOptions env;
  nn::PpoOptions ppo;
  int envs = 64;        ///< per process
  int threads = 0;      ///< 0: all cores
  int iterations = 300;  ///< total, a resumed run's done iterations included
  std::uint64_t seed = 1;
  std::string output;    ///< run folder ("" writes nothing: tests)
  std::string resume;    ///< checkpoint file or run folder
  int checkpoint_every = 50;
  Ranks ranks;
  std::string command;   ///< for train.json
  bool IsValid(std::string* why) const;
};

struct TrainResult {
  std::vector<IterationLog> log;  ///< this run's iterations
  long first_iteration = 0;       ///< iterations done before (resumed)
  std::string checkpoint;         ///< the last checkpoint written ("" without output)
  nn::ActorCritic model;          ///< the final policy
  /// @brief The largest |parameter - mean over the ranks| of the final policy (0 on one
  /// process): the ranks' agreement, measured.
  double rank_max_deviation = 0;
};

/// @brief Trains. `progress` is called after every iteration (on every rank).
/// @throws h3d::Error on invalid options, an unreadable checkpoint or a failed write.
TrainResult train_policy(const mapper::RobotModel& robot, const TargetSet& targets,
                         const TrainOptions& opt,
                         const std::function<void(const IterationLog&)>& progress = {});

/// @brief The policy's mean path as the graph policy.onnx computes (normalisation inside).
PolicyGraph policy_graph(const nn::ActorCritic& ac, const std::string& doc = "");

/// @brief How a policy's actions become joint commands (stored with it).
struct PolicyInfo {
  ActionBase action_base = ActionBase::kDefaultPose;
  double action_scale = 0.2;
};

/// @brief Saves / loads an actor-critic (float64 tensors, metadata "h3d_policy").
void save_policy(const nn::ActorCritic& ac, const nn::PpoOptions& o, const PolicyInfo& info,
                 const std::string& path);
/// @brief Loads a policy file, a checkpoint, or a run folder (its policy.npz, else its last
/// checkpoint). @throws h3d::Error naming the file.
nn::ActorCritic load_policy(const std::string& path, std::string* resolved = nullptr,
                            PolicyInfo* info = nullptr);

/// @brief The last checkpoint_*.npz of a run folder ("" when it has none).
std::string last_checkpoint(const std::string& run);

/// @brief train.csv's header (one column per figure of IterationLog, the reward terms by name).
std::string train_csv_header();
std::string train_csv_row(const IterationLog& l);

}  // namespace h3d::sim
