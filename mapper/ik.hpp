#pragma once
/// @file
/// @brief Inverse kinematics baselines: per frame, joint angles within the limits whose robot limb
/// specification best matches a target one under the NPR objective (npr.hpp), solved by NLopt
/// (gradient-based or derivative-free) or by Ceres (Levenberg-Marquardt). Solver outcomes are data:
/// every frame returns an IkFrameSummary.
///
/// The problem splits into groups of limbs that share no joint (NAO: left arm, right arm, and both
/// legs, which share HipYawPitch through the model's mimic coupling); each group is its own small
/// problem, solved from its own best start, legs first (they carry the robot), then the arms. A
/// self-collision pair between two groups (a forearm and a thigh) belongs to the group solved
/// later, which avoids the other as it was solved. Gradients and Jacobians are analytic
/// (geometric Jacobians of the model's forward kinematics) or, on request, ceres::Jet through the
/// templated forward kinematics; both are checked against finite differences by the tests.
///
/// What is minimised, per frame: the sum of squared residuals of npr_residuals() (w_trans L_trans +
/// w_quat * mean pseudo-Huber(rotation error), see npr.hpp) + the self-collision penalty
/// (collision.hpp) + smooth_weight * |q - q_prev|^2 (rad^2) when a previous frame is given (Ceres
/// minimises the same sum with the rotation residual linear in the angle under a SoftLOneLoss, and
/// the limits as a quadratic penalty plus a clamp). What is reported: the seed's exact NPR numbers
/// of the result.

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "mapper/collision.hpp"
#include "mapper/npr.hpp"
#include "mapper/robot_model.hpp"

namespace h3d::mapper {

enum class IkMethod { kNlopt, kCeres };
/// @brief How gradients (NLopt) and Jacobians (Ceres) are computed.
enum class IkDerivatives {
  kAnalytic,  ///< geometric Jacobians of one double forward-kinematics pass (fast)
  kAutoDiff,  ///< ceres::Jet through the templated forward kinematics
};
/// @brief Starting points of a cold start.
enum class IkSeed {
  kDefaultPose,  ///< the joint map's default (crouch) pose
  kZero,         ///< all angles 0, clamped to the limits
  kMidRange,     ///< the middle of every joint's range
};

/// @brief "nlopt" / "ceres"; parse_ik_method() throws h3d::Error on anything else.
const char* ik_method_name(IkMethod m);
IkMethod parse_ik_method(const std::string& name);

/// @brief Options of the IK. In-class defaults are the ones `h3d map` uses.
struct IkOptions {
  IkMethod method = IkMethod::kNlopt;
  /// NLopt: LD_LBFGS (default), LD_SLSQP, LD_TNEWTON_PRECOND_RESTART, LD_VAR2 (gradient-based),
  /// LN_BOBYQA, LN_COBYLA, LN_NELDERMEAD, LN_SBPLX (derivative-free, much slower).
  /// Ceres: LEVENBERG_MARQUARDT (default), DOGLEG. "" = the method's default.
  std::string algorithm;
  IkDerivatives derivatives = IkDerivatives::kAnalytic;
  NprWeights weights;                 ///< the NPR objective's weights (seed: all 1)
  double rotation_smoothing_deg = 1;  ///< delta of the pseudo-Huber rotation term (> 0)
  /// Weight of |q - q_prev|^2 (rad^2) against the previous frame's solution (0 = none, the seed).
  /// The default's small pull fixes what the target leaves loose (the elbow yaw of a straight arm,
  /// an ankle roll at a limit) to the previous frame instead of to the last bits of the target, so
  /// that the same motion turned or moved maps to the same angles (4e-5 rad, against 0.1 rad
  /// without it), at no cost in NPR on the reference clips.
  double smooth_weight = 0.05;
  /// The self-collision term (collision.hpp): weight ((margin - d) / margin)^2 for every capsule
  /// pair closer than the margin (weight 0 = off, the seed). On by default: a controller that
  /// plays the angles must not drive a forearm into a thigh.
  CollisionPenalty collision;
  /// Pairs of links closer than this (m) at the default or the zero pose are not checked (they
  /// touch by design), as in the reports.
  double collision_exclude_m = 0.001;
  bool warm_start = true;  ///< clips: start each frame from the previous frame's solution
  /// Per group and start: Ceres iterations, NLopt objective evaluations.
  int max_iterations = 200;
  double function_tolerance = 1e-12;   ///< relative change of the cost (NLopt ftol_rel, Ceres)
  double parameter_tolerance = 1e-10;  ///< relative step (NLopt xtol_rel, Ceres)
  double gradient_tolerance = 1e-14;   ///< Ceres only
  /// A group whose cost falls below this is solved: the solver stops (NLopt stopval, a Ceres
  /// callback) and no further start is tried.
  double target_cost = 1e-12;
  std::vector<IkSeed> cold_seeds{IkSeed::kDefaultPose, IkSeed::kZero, IkSeed::kMidRange};
  /// Random starts (uniform within the limits, reproducible) tried after the cold seeds while no
  /// start of a group has reached target_cost. (Round trips from a cold start: 91.5% of random
  /// configurations with the 3 seeds alone, 100% with 4 random starts.)
  int random_starts = 4;
  std::uint64_t random_seed = 1;
  /// Clips: a warm-started group ending above this cost also tries the cold starts (inf = never).
  double reseed_cost = std::numeric_limits<double>::infinity();
  /// Solve independent limb groups separately (false: one problem over every joint).
  bool decouple = true;
  /// Ceres only: the joint limits as Ceres's parameter bounds (which project each step onto the
  /// box and stall where several limits are active) instead of the default, a quadratic penalty
  /// outside the limits and a clamp (see ik_ceres.cpp).
  bool ceres_box_bounds = false;

  /// @brief On false, *why (when given) says what is wrong.
  bool IsValid(std::string* why) const;
};

/// @brief The outcome of one frame.
struct IkFrameSummary {
  /// Every group's solver reported convergence (NLopt: a success code other than maxeval/maxtime;
  /// Ceres: CONVERGENCE or the target cost reached) for the start that was kept.
  bool converged = false;
  int iterations = 0;   ///< total over groups and starts (Ceres iterations, NLopt evaluations)
  int evaluations = 0;  ///< objective (NLopt) or residual/Jacobian (Ceres) evaluations
  int starts = 0;       ///< starting points tried, over all groups
  bool warm_started = false;
  double initial_cost = 0;  ///< the minimised objective at the (first) start
  double cost = 0;          ///< the minimised objective at the result
  NprReport npr;            ///< the seed's NPR numbers of the result (seed weights)
  /// Self-collision of the result: the smallest signed distance (m) over the checked pairs (+inf
  /// without the collision term or pairs).
  double min_distance = std::numeric_limits<double>::infinity();
  std::string message;  ///< termination of the group that did worst
};

/// @brief The outcome of a clip.
struct IkClipSummary {
  std::vector<IkFrameSummary> frames;
  NprReport mean;  ///< mean over frames
  std::size_t converged = 0;
  long iterations = 0;
  double seconds = 0;  ///< wall time of solve_clip()
  /// Self-collision of the result (with the collision term): frames with a pair in contact, the
  /// smallest signed distance (m, +inf without the term), frames the network mapper's guard
  /// re-solved (clip_mapper.hpp).
  std::size_t contact_frames = 0;
  double min_distance = std::numeric_limits<double>::infinity();
  std::size_t guarded_frames = 0;
  /// @brief Recomputes mean, converged, iterations and the self-collision figures from frames.
  void finish();
  /// @brief JSON: method, options, the clip's mean NPR numbers and per-limb errors (normalised,
  /// metres, degrees), the frames that did not converge, the self-collision figures and, with
  /// JsonOptions::per_frame, per frame: converged, iterations, starts, cost, NPR, per-limb position
  /// (normalised) and rotation (degrees) errors, the closest pair's distance, message.
  /// Deterministic (no timing).
  struct JsonOptions {
    bool per_frame = true;
    /// JSON members (comma-separated, without braces) in place of the IK's method, algorithm and
    /// derivatives (the network mapper's own).
    std::string method_members;
    bool iterations = true;  ///< the clip's total iterations
    std::string spec_mode;   ///< recorded after the method when given
  };
  std::string to_json(const IkOptions& options, const JsonOptions& json) const;
  std::string to_json(const IkOptions& options) const { return to_json(options, JsonOptions{}); }
};

/// @brief One thread's IK: holds its workspaces (forward kinematics, solver state); use one per
/// thread. The model must outlive it.
class IkSolver {
 public:
  /// @throws h3d::Error when the options are invalid or the model has no limbs.
  IkSolver(const RobotModel& model, const IkOptions& options = {});
  ~IkSolver();
  IkSolver(IkSolver&&) noexcept;
  IkSolver& operator=(IkSolver&&) noexcept;

  const IkOptions& options() const;
  const RobotModel& model() const;

  /// @brief Solves one frame.
  /// @param target28 the target limb specification (4,7); quaternions are normalised here.
  /// @param q model.dof() angles (rad): in, the start when `warm` (clamped first), ignored on a
  /// cold start; out, the solution, always within the limits.
  /// @param q_prev the previous frame's angles for the smoothness term, or nullptr.
  /// @throws h3d::Error when the target is not finite or a quaternion is zero.
  void solve(const double* target28, double* q, bool warm, const double* q_prev,
             IkFrameSummary& summary);
  IkFrameSummary solve(const double* target28, double* q, bool warm = false,
                       const double* q_prev = nullptr);

  /// @brief Solves a clip: frame 0 cold, each next frame warm-started from the previous solution
  /// (when options().warm_start), with the smoothness term against it (when smooth_weight > 0).
  /// @param targets frames x 28 values; @param q_out frames x model.dof() angles.
  /// @throws h3d::Error naming the frame of a bad target.
  void solve_clip(const double* targets, std::size_t frames, double* q_out, IkClipSummary& summary);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// @brief Robot limb lengths (m) of a model's joint map, in spec row order (for metres in reports).
std::array<double, 4> limb_lengths(const RobotModel& model);

}  // namespace h3d::mapper
