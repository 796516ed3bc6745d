#pragma once
/// @file
/// @brief The simulator stage's commands as library calls: what `h3d sim model|train|eval|bench`
/// run. They live in the module libh3d_sim.so (formats/plugin.hpp), loaded by `h3d sim` on first
/// use, so that no other command loads MuJoCo, ONNX or MPI at start-up; this header has no
/// dependency on them. Each call prints its progress and messages, writes its outputs atomically,
/// catches its own errors, and returns the exit status of the conventions (0 done, 1 some inputs
/// failed, 2 usage or fatal error).

#include <cstdint>
#include <string>
#include <vector>

namespace h3d::sim {

/// @brief `h3d sim model`: the MJCF of NAO.
struct ModelArgs {
  std::string output;          ///< nao.xml
  bool no_self_collision = false;
  double ankle_sphere_mm = 45;
  bool quiet = false;
};

/// @brief `h3d sim train`: PPO on the vectorised NAO environment.
struct TrainArgs {
  std::vector<std::string> clips;  ///< angle clips (T,21) .npy, folders of them; empty: bundled
  std::string output;              ///< RUN folder
  int envs = 64;                   ///< environments (per MPI rank)
  int iterations = 300;
  int steps_per_env = 24;
  int epochs = 5, minibatches = 4;
  double lr = 1e-3, entropy = 0.008;
  bool fixed_lr = false;           ///< no KL-adaptive schedule
  bool no_obs_norm = false;        ///< no running observation normalisation
  double init_std = 1.0;           ///< initial action std
  std::uint64_t seed = 1;
  int threads = 0;                 ///< 0: all cores (divided among the ranks of one host)
  int shards = 1;                  ///< env blocks that act as that many MPI ranks (tests)
  std::string resume;              ///< checkpoint file, or RUN folder (its last checkpoint)
  int checkpoint_every = 50;       ///< iterations
  bool sequence = false;           ///< targets: the clip played as a sequence, not one frame
  std::string action_base = "default";  ///< "default" (the seed's) or "target" (residual)
  double target_blend_s = 0;       ///< the target blended in from the crouch (0: the seed's jump)
  bool reward_on_base = false;     ///< dof_target against the action base's pose, not the target
  bool randomize = true;           ///< domain randomisation
  double episode_s = 15;
  bool quiet = false;
  std::string json;                ///< a JSON summary here too ("-": stdout)
  std::string command;             ///< the command line, for train.json
};

/// @brief `h3d sim eval`: plays clips on the simulated robot.
struct EvalArgs {
  std::string policy = "default";  ///< RUN folder, checkpoint, FILE.onnx, "default", "none" or "zero"
  std::vector<std::string> clips;  ///< angle clips (T,21) .npy, controller clips, folders; empty: bundled
  std::string output;              ///< OUT folder: eval.json, eval.html
  int episodes = 1;                ///< per clip
  bool randomize = true;
  std::uint64_t seed = 1;
  int threads = 0;
  double rate_hz = 20;             ///< frame rate of (T,21) angle clips
  bool animation = false;          ///< a PNG strip / animation per clip (headless)
  std::string action_base = "default";  ///< for --policy zero: what the zero action holds
  bool quiet = false;
  std::string json;
};

/// @brief `h3d sim bench`: environment throughput against a bare mj_step loop.
struct BenchArgs {
  int envs = 64;
  int threads = 0;
  double seconds = 3;
  std::string json;
  bool quiet = false;
};

/// @brief The module's table (formats/plugin.hpp: load_api<Api>("sim", H3D_STAMP_SIM)).
struct Api {
  int (*model)(const ModelArgs&);
  int (*train)(const TrainArgs&);
  int (*eval)(const EvalArgs&);
  int (*bench)(const BenchArgs&);
};

}  // namespace h3d::sim
