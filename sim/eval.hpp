#pragma once
/// @file
/// @brief Playback of joint clips on the simulated NAO: each clip is played as a sequence of
/// targets at its own rate (the environment of sim/env.hpp in TargetMode::kSequence, from the
/// crouch, blended in from the crouch over EvalOptions::blend_s, the clip's last frame held for
/// EvalOptions::hold_s), either open loop (the targets
/// sent to the PD actuators, what a plain controller does) or tracked by a policy. Episodes of a
/// clip run side by side, each with its own randomisation stream.
///
/// Per clip: episodes, falls (the base tilted beyond 60 degrees), joint_error_rad (mean |q -
/// q_target| over the 21 joints and the steps the robot stood, all episodes), the undesired
/// contacts (policy steps with a torso, thigh or forearm contact above 10 N, per second stood),
/// feet_flat (the environment's feet-flat score averaged, 0..2, 2 = both feet flat), the time
/// stood.

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "nn/ppo.hpp"
#include "sim/env.hpp"

namespace h3d::sim {

struct EvalOptions {
  int episodes = 1;
  bool randomize = true;
  std::uint64_t seed = 1;
  int threads = 0;
  double hold_s = 1.0;   ///< the last frame held this long after the clip
  /// @brief s from the crouch to the clip's first frame before it plays (minimum jerk), as a
  /// controller starts a clip (h3d export blends in the same way); 0: the first frame at once.
  double blend_s = 1.0;
  int snapshots = 0;     ///< body positions of episode 0 at this many evenly spaced times
  int animation_every = 0;  ///< body positions of episode 0 every this many policy steps (0: none)
  bool zero_actions = false;  ///< without a policy: zero actions (env.action_base's baseline), not open loop
  EnvOptions env;       ///< target_mode, episode length and randomisation are set per clip
};

struct ClipEval {
  std::string name, source;
  std::size_t frames = 0;
  double fps = 20;
  double seconds = 0;  ///< played per episode (the clip and the hold)
  int episodes = 0, falls = 0;
  double joint_error_rad = 0;
  long undesired_contacts = 0;  ///< policy steps (all episodes, while standing) with an undesired contact
  double undesired_contacts_per_s = 0;
  double feet_flat = 0;
  double stood_s = 0;  ///< mean over the episodes
  double first_fall_s = -1;  ///< earliest fall over the episodes (-1: none)
  /// @brief Per policy step of episode 0: joint error and tilt (for the page's figure).
  std::vector<float> error_curve, tilt_curve;
  /// @brief EvalOptions::snapshots of episode 0: time (s) and the bodies' world positions.
  std::vector<std::pair<double, std::vector<float>>> snapshots;
  std::vector<int> body_parents;
  /// @brief EvalOptions::animation_every: the bodies' world positions of episode 0, in order.
  std::vector<std::vector<float>> animation;
  double animation_dt = 0;  ///< s between animation frames
};

/// @brief A policy for playback: actions (n rows of 21) for n raw observations (rows of 66).
using PolicyFn = std::function<void(const float* obs, int n, float* actions)>;

/// @brief Plays one clip. policy == nullptr: open loop (or zero actions, EvalOptions).
ClipEval eval_clip(const mapper::RobotModel& robot, const TargetSet::Clip& clip,
                   const PolicyFn* policy, const EvalOptions& opt);

/// @brief A strip of side views (x forward, z up) of the robot's bodies at the clip's snapshots:
/// PNG bytes (validate's plots). Empty when the clip has no snapshots.
std::string snapshot_strip_png(const ClipEval& c);

/// @brief The clip's animation (ClipEval::animation) as an animated GIF: side view (x forward, z
/// up) and front view (y, z) of the robot's links, the floor line, at the simulated rate; drawn
/// by h3dkit's own rasteriser, encoded by validate's GIF encoder. Empty without frames.
std::string animation_gif(const ClipEval& c);

/// @brief eval.json's text for the clips (and the policy's description).
std::string eval_json(const std::vector<ClipEval>& clips, const std::string& policy,
                      const EvalOptions& opt, const std::vector<std::string>& failures);
/// @brief eval.html: a table per clip and each clip's error and tilt curves (inline PNGs).
std::string eval_html(const std::vector<ClipEval>& clips, const std::string& policy,
                      const EvalOptions& opt, const std::vector<std::string>& failures);

}  // namespace h3d::sim
