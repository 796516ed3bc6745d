#pragma once
/// @file
/// @brief Controller clips: NAO joint angles at the motion's frame rate (h3d map's (T,21) output)
/// resampled to the robot's control cycle, kept within the joint limits and the speed limits,
/// with RHipYawPitch == LHipYawPitch, blended in from and out to the default pose, and written as
/// .npy (+ JSON sidecar), CSV, JSON, NAOqi angleInterpolation lists or a ROS 2 JointTrajectory.
/// These are the packaged reference joint clips the simulator stage reads.

#include <cstddef>
#include <string>
#include <vector>

#include "mapper/robot_model.hpp"

namespace h3d::validate {

/// @brief How the angles are resampled from the input rate to the control cycle.
enum class ExportInterp {
  /// Shape-preserving piecewise cubic Hermite (Fritsch-Carlson PCHIP) through the frames: C1, and
  /// on every interval between two frames it stays between their two values, so it can neither
  /// overshoot a joint limit nor add extrema that the frames do not have (a C2 cubic spline or a
  /// Catmull-Rom curve overshoot near sharp turns, i.e. exactly near the limits). Minimum-jerk
  /// blends. The default.
  kPchip,
  /// Linear interpolation between frames (C0); minimum-jerk blends.
  kLinear,
  /// The seed's export, as measured on its 001_joint_commands_12ms_26.npy: a linear blend of
  /// round(blend_in_s / dt) rows from the default pose to frame 0 including both ends (so frame 0
  /// appears twice), then the frames upsampled `seed_upsample` x by linear interpolation onto
  /// linspace(0, T-1, seed_upsample * T) (160 Hz from 20 fps) and sampled at the control cycle by
  /// index floor(r * dt * fps * seed_upsample) while r * dt < T / fps (the seed plays the clip 1.7%
  /// slower than 20 fps: 52 intervals over 423 samples of 6.25 ms). The seed does not blend out;
  /// here a linear blend out of round(blend_out_s / dt) rows follows, so that the clip ends at the
  /// default pose like every other clip (blend_out_s 0: the fastest the speed limits allow).
  kSeed,
};

/// @brief Which speed limits bound |q[k+1] - q[k]| / dt.
enum class SpeedLimits {
  kStrictest,  ///< the lower of the two below, joint by joint (the default)
  kUrdf,       ///< the URDF's velocity limits (nao.md's joint table: 4.16 .. 24.6 rad/s)
  kActuator,   ///< the seed's actuator table (nao.md): head, arms 7.0; leg pitch 6.4; rolls and
               ///< HipYawPitch 4.0 rad/s (joints it does not name: the URDF's)
};

/// @brief Options of controller-clip export.
struct ExportOptions {
  double rate_ms = 12;      ///< control cycle (NAO: 12 ms, 83 Hz)
  double input_fps = 20;    ///< rate of the input angles (HumanML3D: 20 fps)
  double blend_in_s = 3;    ///< blend from the default pose to the first frame (extended if the
                            ///< speed limits need more; 0 = the fastest they allow)
  double blend_out_s = 3;   ///< blend from the last frame back to the default pose (likewise)
  ExportInterp interp = ExportInterp::kPchip;
  SpeedLimits speed_limits = SpeedLimits::kStrictest;
  double velocity_scale = 1;  ///< fraction of the speed limits used, in (0, 1]
  int seed_upsample = 8;      ///< kSeed: the upsampling factor (the seed: 8, 20 -> 160 Hz)

  /// @brief True when the options make sense; otherwise false with the reason in *why.
  bool IsValid(std::string* why) const;
};

/// @brief "pchip", "linear", "seed". @throws h3d::Error on another name.
ExportInterp parse_export_interp(const std::string& name);
/// @brief The name parse_export_interp() takes.
const char* export_interp_name(ExportInterp interp);
/// @brief "strictest", "urdf", "actuator". @throws h3d::Error on another name.
SpeedLimits parse_speed_limits(const std::string& name);
/// @brief The name parse_speed_limits() takes.
const char* speed_limits_name(SpeedLimits limits);

/// @brief The speed limit (rad/s) the seed's actuator table (nao.md) gives a NAO joint, by name;
/// 0 for joints it does not cover (LHand, RHand, other robots' joints).
double nao_actuator_speed(const std::string& joint);

/// @brief A controller clip: `rows` rows of the controller's joints (NAOqi's 26 for NAO, in its
/// order) at times k * dt.
struct ControllerClip {
  std::vector<std::string> names;  ///< controller joint names
  std::size_t rows = 0;
  double rate_ms = 12, dt = 0.012;  ///< control cycle; dt = rate_ms / 1000 s
  std::vector<float> angles;        ///< rows x names.size(), rad, float32 as written
  std::vector<double> lower, upper;  ///< per joint, rad: the limits the clip respects
  std::vector<double> velocity;      ///< per joint, rad/s: the speed limits it respects (0: none)
  std::vector<double> default_pose;  ///< per joint, rad: the first and last row
  // Where the rows come from: [0, blend_in_rows) blend in, then clip_rows resampled frames, then
  // blend_out_rows rows of the blend out (the last of them the default pose).
  std::size_t blend_in_rows = 0, clip_rows = 0, blend_out_rows = 0;
  double blend_in_s = 0, blend_out_s = 0;  ///< actual blend durations
  bool blend_in_extended = false, blend_out_extended = false;  ///< longer than asked (speed)
  std::size_t input_frames = 0;
  std::size_t clamped = 0;        ///< input angles outside the joint limits, clamped
  std::size_t speed_limited = 0;  ///< resampled values the speed limiter changed (row x joint)
  std::vector<std::string> warnings;

  /// @brief Time of row k, s: (k * rate_ms) / 1000.
  double time(std::size_t k) const;
  /// @brief Angle of joint j at row k.
  float at(std::size_t k, std::size_t j) const { return angles[k * names.size() + j]; }
};

/// @brief Makes controller clips for one robot: the limits, speed limits and default pose are
/// prepared once; make() is const and thread-safe.
class ClipExporter {
 public:
  /// @throws h3d::Error when the options are invalid or the robot's default pose is outside its
  /// joint limits (a clip could not both start there and respect them).
  ClipExporter(const mapper::RobotModel& model, const ExportOptions& opt);

  /// @brief Exports T frames of controlled-joint angles (T x model.dof(), rad, the joint map's
  /// order; h3d map's output) at opt.input_fps. Guarantees, on the float32 values: every angle
  /// within [lower, upper]; |q[k+1] - q[k]| <= velocity * dt for every joint (the resampled frames
  /// pass a forward-backward speed limiter that keeps the clip's timing and changes values only
  /// where a step is too large; the blends are long enough by construction); mimic joints
  /// (RHipYawPitch) equal to their masters, through RobotModel::to_controller; the first and last
  /// rows exactly the default pose (head and hands at their controller defaults).
  /// @throws h3d::Error when T == 0 or a value is not finite (naming the frame and joint).
  ControllerClip make(const double* q, std::size_t T) const;

  /// @brief Exports T frames given in the controller's order (T x controller_size(), e.g. the
  /// seed's 001_joint_angles_26.npy): controlled joints are taken from their columns; the other
  /// columns (mimics, head, hands) are ignored, with a warning where they disagree (a mimic differs
  /// from its master, or a fixed joint is not at its default).
  ControllerClip make_from_controller(const double* q26, std::size_t T) const;

  /// @brief Exports an array as `h3d export` reads a file: (T, dof) controlled joints, (dof,) one
  /// frame (make()), or (T, controller_size()) in the controller's order
  /// (make_from_controller()); leading dimensions of size 1 are ignored.
  /// @throws h3d::Error for another shape, and what make() throws.
  ControllerClip make_from_array(const std::vector<std::size_t>& shape, const double* q) const;

  const mapper::RobotModel& model() const { return model_; }
  const ExportOptions& options() const { return opt_; }

 private:
  const mapper::RobotModel& model_;
  ExportOptions opt_;
  std::size_t dof_ = 0, nc_ = 0;
  std::vector<double> lo_, hi_, step_;  // per dof: limits, the largest step per cycle
  std::vector<double> default_dof_;     // per dof
  std::vector<double> c_lo_, c_hi_, c_vel_, c_default_;  // per controller joint
};

/// @brief Checks a clip's guarantees on its float32 values (for tests and self-checks).
struct ClipCheck {
  double limit_excess = 0;   ///< largest distance outside [lower, upper], rad (0 = none)
  double speed_ratio = 0;    ///< largest |q[k+1] - q[k]| / (velocity * dt) (<= 1 = respected)
  double mimic_error = 0;    ///< largest |RHipYawPitch - LHipYawPitch| (any mimic pair)
  double start_error = 0, end_error = 0;  ///< largest |row - default pose| at the ends
  bool ok() const {
    return limit_excess == 0 && speed_ratio <= 1 && mimic_error == 0 && start_error == 0 &&
           end_error == 0;
  }
};

/// @brief Measures the guarantees of make() on `clip` (mimic pairs from `model`).
ClipCheck check_clip(const ControllerClip& clip, const mapper::RobotModel& model);

/// @brief Output formats.
enum class ExportFormat { kNpy, kCsv, kJson, kNaoqi, kRos2 };

/// @brief "npy", "csv", "json", "naoqi", "ros2". @throws h3d::Error on another name.
ExportFormat parse_export_format(const std::string& name);
/// @brief The output file's extension: ".npy", ".csv", ".json", ".naoqi.json", ".yaml".
const char* export_extension(ExportFormat format);

/// @brief The (rows, joints) float32 .npy image.
std::string clip_npy(const ControllerClip& clip);
/// @brief The .npy's sidecar JSON: names, rate_ms, dt, frames (rows), duration_s, source, input
/// frames and rate, the blends (asked and actual, rows), the options, the limits and speed limits
/// used, how many input angles were clamped and how many samples were speed-limited.
std::string clip_sidecar_json(const ControllerClip& clip, const ExportOptions& opt,
                              const std::string& source);
/// @brief CSV: a header `time_s,NAME,...` and one line per row.
std::string clip_csv(const ControllerClip& clip);
/// @brief JSON: {"names", "rate_ms", "dt", "times", "angles": [[row] ...]}.
std::string clip_json(const ControllerClip& clip);
/// @brief JSON of ALMotionProxy.angleInterpolation(names, angleLists, timeLists, isAbsolute):
/// {"names", "angleLists": [[per joint]], "timeLists": [[per joint]], "isAbsolute": true}. Times
/// are (k + 1) * dt: strictly increasing and > 0 as NAOqi requires; the first key, the default
/// pose, is reached one cycle after the call.
std::string clip_naoqi_json(const ControllerClip& clip);
/// @brief YAML of a trajectory_msgs/msg/JointTrajectory: header, joint_names, points with
/// positions, velocities (central differences; 0 at the two ends, where the clip rests) and
/// time_from_start {sec, nanosec} = k * dt.
std::string clip_ros2_yaml(const ControllerClip& clip);
/// @brief The main output's bytes in `format` (clip_npy() for kNpy).
std::string clip_bytes(const ControllerClip& clip, ExportFormat format);

}  // namespace h3d::validate
