#pragma once
/// @file
/// @brief The whole-body tracking environment of pipeline.md section 4 on MuJoCo, vectorised over N
/// environments stepped by J threads (one mjData per environment). MuJoCo stays out of this header.
///
/// Per policy step (12 ms = decimation 3 x 4 ms physics):
/// - action a (21, the controlled joints in the joint map's order): joint command
///   q_cmd = default_pose + 0.2 a, clipped to the soft limits (the middle 95% of each range, the
///   model's ctrlrange); RHipYawPitch copies LHipYawPitch through the model's equality (only the
///   left joint is driven); the head is held at 0. Non-finite actions count as 0; |a| is capped at
///   1e3 so that the penalties stay finite.
/// - observation (66 floats): [0,3) projected gravity, the unit gravity direction in the torso frame
///   ((0,0,-1) upright); [3,24) the joint targets q_target (rad, absolute, the target pose of the
///   episode); [24,45) q - default_pose + U(-0.05, 0.05) noise per joint; [45,66) the last action
///   (as given to step(), 0 after a reset).
/// - rewards: the terms of the paper's table, each multiplied by its weight and, as IsaacLab's
///   reward manager does, by the policy step dt (0.012 s; EnvOptions::scale_by_dt), termination
///   included (-200 x 0.012 = -2.4 once). The terms (RewardTerm) are:
///   dof_torque  sum tau^2 over the 21 joints, tau = actuator + damping torque (qfrc_actuator +
///               qfrc_passive) at the last physics step;
///   ankle_torque the same over the 4 ankle joints; dof_acc sum qacc^2 (21 joints);
///   action_rate sum |a_t - a_{t-1}|; action sum |a_t|; torso_flat g_x^2 + g_y^2 of the projected
///   gravity; feet_flat sum over both feet of exp(-(f_x^2 + f_y^2) / 3.046e-4), f = the gravity
///   direction in the foot frame (l_ankle / r_ankle), so f_x, f_y are the foot's pitch and roll
///   in rad for small tilts (3.046e-4 = (1 deg)^2); undesired_contacts the number of bodies among
///   torso, thighs, forearms (wrist and hand: NAO's l_wrist / r_wrist have no shapes) whose touch
///   sensor reads more than 10 N at any physics step of the policy step; dof_target
///   exp(-sum |q - q_target| / 5); termination 1 when the episode ends by a fall (not a timeout).
/// - termination: base tilt beyond 60 deg about x or y (roll = atan2(-g_y, -g_z), pitch =
///   atan2(g_x, -g_z)), or MuJoCo reporting an unstable state; timeout after 15 s (1250 steps),
///   reported in `timeouts` so that PPO can bootstrap. A finished environment resets itself at
///   once: the observation returned is the first of its next episode.
/// - domain randomisation (EnvOptions::randomization, off by default), drawn at each reset from the
///   environment's own stream: MuJoCo has one sliding friction coefficient (no static/dynamic
///   pair): the static coefficient U(0.3, 1.1) is used as the sliding friction of every geom
///   (floor included: MuJoCo takes the larger of two geoms' coefficients), since the feet mostly
///   stick; the dynamic U(0.2, 0.7) is drawn and reported (EnvParams) but has no MuJoCo
///   counterpart. Base (torso) mass + U(0, 0.2) kg, each hand (l_wrist / r_wrist) + U(0, 0.1) kg,
///   inertias scaled with the mass. Pushes every U(4, 6) s: the base's world x and y velocity are
///   set to U(-0.2, 0.2) m/s each (legged_gym's push_robots).
/// - targets: a TargetSet of clips (T x 21 angles). By default each episode samples one clip
///   uniformly, then one frame uniformly; TargetMode::kSequence plays the clip from its first frame
///   at its frame rate instead (holding the last frame). Targets are clipped to the soft limits.
/// - determinism: environment i draws everything from its own stream, seeded from
///   (seed, first_env_index + i) at reset(seed); results do not depend on the thread count.

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "mapper/robot_model.hpp"
#include "sim/mjcf.hpp"

namespace h3d::sim {

inline constexpr int kActionSize = 21;
inline constexpr int kObsSize = 3 + 3 * kActionSize;  // 66

/// @brief Offsets of the observation's parts.
struct ObsLayout {
  static constexpr int kGravity = 0, kTargets = 3, kJointPos = 3 + kActionSize,
                       kLastAction = 3 + 2 * kActionSize;
};

/// @brief The reward terms, in the order of reward arrays.
enum RewardTerm : int {
  kDofTorque,
  kAnkleTorque,
  kDofAcc,
  kActionRate,
  kAction,
  kTorsoFlat,
  kFeetFlat,
  kUndesiredContacts,
  kDofTarget,
  kTermination,
  kRewardTerms
};

/// @brief "dof_torque", "ankle_torque", "dof_acc", "action_rate", "action", "torso_flat",
/// "feet_flat", "undesired_contacts", "dof_target", "termination".
const char* reward_term_name(int term);

/// @brief Weights of the paper's table, in RewardTerm order.
struct RewardWeights {
  std::array<double, kRewardTerms> w = {-8e-4, -2e-3, -2.5e-7, -2e-2, -6.5e-4,
                                        -1.2,  0.3,   -1.0,    10.0,  -200.0};
};

/// @brief Domain randomisation (pipeline.md section 4). Actuator gains are not randomised.
struct Randomization {
  bool enabled = false;
  double static_friction_min = 0.3, static_friction_max = 1.1;
  double dynamic_friction_min = 0.2, dynamic_friction_max = 0.7;
  double base_mass_max = 0.2;  ///< kg added to the torso, U(0, this)
  double hand_mass_max = 0.1;  ///< kg added to each hand (l_wrist / r_wrist), U(0, this)
  bool push = true;
  double push_interval_min = 4, push_interval_max = 6;  ///< s
  double push_velocity = 0.2;                           ///< m/s, U(-v, v) in x and in y
};

enum class TargetMode {
  kFrame,     ///< one frame of one clip per episode (the seed's choice)
  kSequence,  ///< the clip played from frame 0 at its frame rate, the last frame held
};

/// @brief What the policy's action is added to: the default pose (the seed's: q_cmd = default +
/// 0.2 a), the episode's current target (residual: q_cmd = q_target + 0.2 a, so that a = 0 plays
/// the target open loop and the policy learns the corrections), or the target for the arm joints
/// (Shoulder, Elbow, Wrist) and the default pose for the legs (a = 0 plays the arms and holds the
/// legs crouched, where balance lives), or the target made statically balanced (residual around
/// VecEnv::action_origin(): the arms on the target; the legs left-right symmetric
/// (symmetric_legs()), so that both feet stay on the floor; the hips' yaw-pitch within +-0.1 rad;
/// both ankle pitch joints turned by the same angle so that the pose's centre of mass, with the
/// model's nominal masses and the feet flat, lies above the middle of the foot boxes; the leg
/// joints of that pose through a first-order low-pass of 0.1 s, restarted every episode). The last
/// three are h3dkit's options.
enum class ActionBase { kDefaultPose, kTarget, kTargetArms, kTargetBalanced };

/// @brief "default", "target", "arms", "balanced".
const char* action_base_name(ActionBase b);
/// @brief The inverse of action_base_name(); false for an unknown name.
bool parse_action_base(const std::string& name, ActionBase* b);

/// @brief The legs of `pose` (robot.dof() values, joint map order) made left-right symmetric, in
/// place: for every pair of leg joints L<X>/R<X> (Hip, Knee, Ankle), pitch joints both take the
/// pair's mean, roll joints (mirrored: R = -L in a symmetric pose) take +-(L - R) / 2; joints
/// without a partner (LHipYawPitch, which drives both hips) and the arms are kept. A pose whose
/// legs are already symmetric is unchanged; a step or a kick becomes both knees half bent.
void symmetric_legs(const mapper::RobotModel& robot, float* pose);

struct EnvOptions {
  int decimation = 3;           ///< physics steps per policy step (physics dt is the model's)
  double episode_seconds = 15;  ///< then a timeout
  double action_scale = 0.2;
  double obs_noise = 0.05;            ///< rad, uniform noise on the joint positions
  double contact_threshold = 10;      ///< N
  double max_tilt = 1.0471975511965976;  ///< rad (60 deg) about x or y
  bool scale_by_dt = true;            ///< rewards x policy dt (IsaacLab)
  TargetMode target_mode = TargetMode::kFrame;
  ActionBase action_base = ActionBase::kDefaultPose;
  /// @brief The dof_target reward measures the joints against the action base's pose (for
  /// kTargetBalanced the balanced target, what the robot can play) instead of the target; the
  /// joint error of StepInfo stays the target's. h3dkit's option (the seed: false).
  bool reward_on_origin = false;
  /// @brief reset() gives each environment's first episode a time-out drawn uniformly from 1 ..
  /// the episode's steps (rsl_rl's init_at_random_ep_len), so that N environments started together
  /// do not stay in step: otherwise every rollout of a 15 s episode's first 52 iterations holds one
  /// phase of it, and all time out in the same iteration. Training turns it on.
  bool stagger_first_episodes = false;
  /// @brief s over which an episode's target moves from the crouch to the sampled frame (or to
  /// the clip's first frame in sequence mode, whose clock starts after it), minimum jerk, as a
  /// controller starts a clip; 0: the seed's jump to the target at the first step (which the
  /// PD servos alone cannot follow without falling).
  double target_blend_s = 0;
  Randomization randomization;
  RewardWeights weights;
  MjcfOptions mjcf;  ///< the model the environment builds (when not given an MJCF)
  /// Global index of environment 0: environment i draws from the stream of (seed,
  /// first_env_index + i), so that processes (MPI ranks) running N environments each with
  /// first_env_index = rank x N draw disjoint streams from one seed.
  std::size_t first_env_index = 0;
};

/// @brief Target clips: each T x 21 joint angles (rad, joint map order) with a frame rate.
class TargetSet {
 public:
  struct Clip {
    std::string name;
    std::size_t frames = 0;
    double fps = 20;
    std::vector<float> angles;  ///< frames x 21
  };
  /// @brief Adds a clip. @throws h3d::Error when `frames` is 0 or `fps` not positive.
  void add(std::string name, std::size_t frames, const float* angles, double fps = 20);
  /// @brief Reads a clip file: (T, 21) joint angles at `fps` (any float or integer dtype), or a
  /// controller clip of h3d export ((N, C) in the controller's joint order, C =
  /// robot.controller_size(), its rate from the NAME.npy.json sidecar's "rate_ms", else 12 ms);
  /// named by the file's stem. @throws h3d::Error naming the file: unreadable, another shape,
  /// empty, a non-finite angle, a damaged sidecar.
  static Clip read(const mapper::RobotModel& robot, const std::string& path, double fps = 20);
  /// @brief read() of every file, as clips of one set. @throws h3d::Error as read().
  static TargetSet from_npy_files(const mapper::RobotModel& robot,
                                  const std::vector<std::string>& paths, double fps = 20);
  /// @brief One clip of one frame: `pose` (21 values).
  static TargetSet single(const std::vector<double>& pose);
  std::size_t size() const { return clips_.size(); }
  bool empty() const { return clips_.empty(); }
  const Clip& clip(std::size_t i) const { return clips_[i]; }

 private:
  std::vector<Clip> clips_;
};

/// @brief Per-step information of one environment, for evaluation and tests.
struct StepInfo {
  float tilt = 0;         ///< rad, angle between the torso's z axis and the vertical
  float roll = 0, pitch = 0;  ///< rad, from the projected gravity (see the file's doc)
  float base_height = 0;  ///< m, torso origin
  bool fallen = false;    ///< the step ended the episode by a fall (or an unstable state)
  bool timeout = false;
  float joint_error = 0;  ///< rad, mean |q - q_target| over the 21 joints
  int undesired_contacts = 0;
  float feet_flat = 0;    ///< the feet_flat term, 0..2 (2 = both feet flat)
  int episode_step = 0;   ///< policy steps done in the episode (before an automatic reset)
  std::array<float, kRewardTerms> terms{};  ///< this step's weighted (and dt-scaled) terms
};

/// @brief What an episode summed, written when it ends.
struct EpisodeRecord {
  std::size_t env = 0;
  int steps = 0;
  bool timeout = false;
  std::array<double, kRewardTerms> sums{};  ///< per term, weighted and scaled as the rewards
  double total = 0;
};

/// @brief The physical parameters an environment drew at its last reset.
struct EnvParams {
  double static_friction = 1, dynamic_friction = 1;  ///< the first is MuJoCo's sliding friction
  double base_mass_added = 0, left_hand_mass_added = 0, right_hand_mass_added = 0;  ///< kg
  std::size_t clip = 0, frame = 0;  ///< the target (frame: the first in sequence mode)
};

/// @brief N environments on J threads. Not thread-safe itself (call from one thread).
class VecEnv {
 public:
  /// @brief Builds the MJCF from `robot` (nao_mjcf(robot, opt.mjcf)).
  /// @throws h3d::Error on an empty TargetSet, a clip whose width is not robot.dof(), n == 0.
  VecEnv(const mapper::RobotModel& robot, TargetSet targets, std::size_t n, int threads,
         const EnvOptions& opt = {});
  /// @brief Uses the given MJCF text (it must have nao_mjcf()'s names: the controlled joints'
  /// actuators first, the keyframe "crouch", torso, l_ankle, r_ankle, touch_* sensors).
  VecEnv(const mapper::RobotModel& robot, const std::string& mjcf, TargetSet targets,
         std::size_t n, int threads, const EnvOptions& opt = {});
  ~VecEnv();
  VecEnv(VecEnv&&) noexcept;
  VecEnv& operator=(VecEnv&&) noexcept;

  std::size_t size() const;
  int threads() const;
  /// @brief Policy steps of an episode (1250).
  int episode_steps() const;
  /// @brief Policy step dt (s).
  double dt() const;

  /// @brief Resets every environment (crouch keyframe, new randomisation and targets) with the
  /// streams of `seed`; writes the first observations (N x 66) when `obs` is given.
  void reset(std::uint64_t seed, float* obs = nullptr);
  /// @brief One policy step of every environment. actions N x 21; outputs N x 66, N, N, N (done =
  /// terminated or timed out, timeout = timed out). Finished environments reset themselves.
  void step(const float* actions, float* obs, float* rewards, std::uint8_t* dones,
            std::uint8_t* timeouts);
  /// @brief Open-loop playback: ctrl from joint angles directly, no policy. `joint_cmds` N x 21
  /// (rad, clipped to the soft limits), or nullptr to drive each environment to its own current
  /// target. The action terms see a = (q_cmd - default) / action_scale. Outputs as step() (any
  /// may be nullptr).
  void step_open_loop(const float* joint_cmds, float* obs, float* rewards, std::uint8_t* dones,
                      std::uint8_t* timeouts);

  /// @brief The last step's information of environment i.
  const StepInfo& info(std::size_t i) const;
  const EnvParams& params(std::size_t i) const;
  /// @brief Environment i's current joint target (21 values).
  const float* target(std::size_t i) const;
  /// @brief What environment i's action would be added to at its next step (21 values, before the
  /// soft limits): the default pose, its target, or the target's arms and the default legs, or the
  /// balanced pose of its target (see ActionBase; the legs' filter is looked at, not advanced).
  void action_origin(std::size_t i, float* q21);
  /// @brief Replaces environment i's target until its next reset (clipped to the soft limits; in
  /// sequence mode the clip stops advancing). The next observation shows it.
  void set_target(std::size_t i, const float* q21);
  /// @brief Sets environment i's base velocity in world x, y (m/s), as a push does.
  void push(std::size_t i, double vx, double vy);
  /// @brief Episodes finished since the last call, in order of (step, environment).
  std::vector<EpisodeRecord> take_episodes();
  /// @brief Joint positions (21, rad) of environment i, no noise.
  void joint_positions(std::size_t i, float* q21) const;
  /// @brief World positions (m, x y z) of the robot's bodies in environment i (MuJoCo's body
  /// order without the world body), and each one's parent in the same list (-1: the root).
  void body_positions(std::size_t i, std::vector<float>* xyz, std::vector<int>* parents) const;
  /// @brief The MJCF the environments run.
  const std::string& mjcf() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace h3d::sim
