#pragma once
/// @file
/// @brief Speed probe for `h3d sim bench`: bare mj_step on the environment's model against the
/// environment's own physics steps (policy step = decimation physics steps plus observation,
/// rewards, resets).

#include <cstddef>

#include "mapper/robot_model.hpp"
#include "sim/env.hpp"

namespace h3d::sim {

struct BenchOptions {
  double seconds = 2;      ///< per measurement (each runs at least one batch)
  int threads = 1;         ///< 0 = all cores
  std::size_t envs = 0;    ///< environments of the VecEnv; 0 = 16 per thread
  bool randomize = false;  ///< domain randomisation on in the environment
  EnvOptions env;          ///< the environment's options (randomisation set from `randomize`)
};

struct BenchResult {
  int threads = 1;
  std::size_t envs = 0;
  double mj_step_per_s = 0;          ///< bare mj_step, one thread, the crouch held
  double mj_step_per_s_threads = 0;  ///< bare mj_step on every thread at once (own mjData each), total
  double env_steps_per_s = 0;        ///< VecEnv policy steps per second (all environments)
  double env_physics_per_s = 0;      ///< env_steps_per_s x decimation
  /// @brief env_physics_per_s / mj_step_per_s_threads: the environment's own overhead (1 = none).
  double efficiency() const {
    return mj_step_per_s_threads > 0 ? env_physics_per_s / mj_step_per_s_threads : 0;
  }
};

/// @brief Measures the NAO model of `robot` (nao_mjcf(robot, opt.env.mjcf)), zero actions from the
/// crouch, the default pose as the target. @throws h3d::Error as VecEnv.
BenchResult bench(const mapper::RobotModel& robot, const BenchOptions& opt = {});

}  // namespace h3d::sim
