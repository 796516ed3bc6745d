#pragma once
/// @file
/// @brief Mapping-quality metrics of a clip (human motion -> robot joint angles), per frame, per
/// clip and per corpus.
///
/// Robot side, from the joint angles by forward kinematics of the model:
/// - NPR position (normalised and in metres) and rotation (degrees) errors per limb: the seed's
///   numbers of mapper::npr_report() of robot_spec(FK(angles)) against the human limb spec,
///   exactly as `h3d map` reports them;
/// - end-effector trajectories: the hand and sole paths (normalised spec positions) against the
///   human's, mean/RMS/max distance, velocity error and path lengths;
/// - joint-limit margins and violations;
/// - joint velocity, acceleration and jerk by central finite differences at the clip rate
///   (numpy.gradient applied once, twice, three times), against the model's velocity limits;
/// - the hip coupling: NAO's one HipYawPitch motor turns both feet in opposite senses, so a
///   common foot heading the human asks for is out of reach;
/// - self-collision between the model's collision primitives (SelfCollision).
/// Human side, from the (T, 22, 3) joints when given: bone-length consistency and foot sliding.

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <string>
#include <vector>

#include "mapper/collision.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "mapper/npr.hpp"
#include "mapper/robot_model.hpp"

namespace h3d::validate {

/// @brief Names of the spec's limbs, in row order: left_arm, right_arm, left_leg, right_leg.
extern const std::array<const char*, 4> kLimbNames;

/// @brief One clip to measure. The arrays are row-major; the human spec is the target the angles
/// were mapped to.
struct ClipInput {
  std::string name;
  std::size_t frames = 0;      ///< T >= 1
  double fps = 20;             ///< frames per second (HumanML3D: 20)
  std::vector<double> angles;  ///< T x dof, rad, in the model's joint order (nao.md's table)
  /// T x 28 human limb specification (pipeline.md section 2); empty: computed from `joints` with
  /// MetricsOptions::spec (paper mode by default, as `h3d map` does).
  std::vector<double> spec;
  /// T x 22 x 3 HumanML3D joints, m, Y up (optional: without them there are no human metrics and
  /// no human stick figures).
  std::vector<double> joints;
  std::vector<std::string> warnings;  ///< carried into the report (e.g. from decoding)
};

/// @brief Options of compute_clip_metrics(). In-class defaults are what `h3d report` uses.
struct MetricsOptions {
  /// The robot; nullptr = mapper::RobotModel::nao() (the seed's hand offset, as `h3d map`).
  const mapper::RobotModel* model = nullptr;
  mapper::SpecOptions spec;      ///< how the human spec is computed when ClipInput::spec is empty
  double near_limit_rad = 0.05;  ///< a joint closer than this to a limit counts as "near"
  bool collisions = true;        ///< check self-collision
  /// Pairs of links whose primitives are closer than this (m) at the default pose or at the zero
  /// pose are not checked (they touch by design, e.g. torso and thighs).
  double collision_exclude_m = 0.001;
  /// Contacts shallower than this (m) are not counted (0: every overlap of the primitives).
  double collision_tolerance_m = 0;
  double foot_height_m = 0.05;  ///< a foot joint this close (m) to the clip's floor is on it
  /// The self-collision checker, built once by a caller that measures many clips (it is
  /// immutable and thread-safe): it must be SelfCollision(model, collision_exclude_m) of the
  /// same model; nullptr: built for each clip.
  const mapper::SelfCollision* collision = nullptr;

  /// @brief On false, *why (when given) says what is wrong.
  bool IsValid(std::string* why) const;
};

/// The self-collision model is the mapper's (mapper/collision.hpp): what the IK and the network
/// avoid is what the report measures.
using mapper::Capsule;
using mapper::capsule_distance;
using mapper::SelfCollision;

/// @brief Summary of one limb's errors over a clip.
struct LimbSummary {
  mapper::LimbError mean;       ///< mean over frames (normalised, m, degrees)
  mapper::LimbError max;        ///< max over frames
  std::size_t worst_frame = 0;  ///< frame of the largest position error
  // End-effector trajectory (normalised spec positions, human vs robot).
  double path_rms = 0;           ///< RMS distance between the paths
  double velocity_error = 0;     ///< mean |v_robot - v_human|, normalised units / s
  double path_length_human = 0;  ///< sum of |p_t+1 - p_t|, normalised units
  double path_length_robot = 0;
};

/// @brief Summary of one joint over a clip.
struct JointSummary {
  std::string name;
  double lower = 0, upper = 0, velocity_limit = 0;  ///< rad, rad/s
  double min = 0, max = 0;                          ///< rad, the range used
  double min_margin = 0;  ///< rad, min over frames of min(q - lower, upper - q); < 0 outside
  std::size_t violation_frames = 0;      ///< frames outside the limits
  std::size_t near_limit_frames = 0;     ///< frames within near_limit_rad of a limit (inside)
  double peak_velocity = 0;              ///< rad/s, max |dq/dt|
  double peak_velocity_ratio = 0;        ///< peak_velocity / velocity_limit (0 when no limit)
  std::size_t over_velocity_frames = 0;  ///< frames with |dq/dt| > velocity_limit
  double rms_velocity = 0;               ///< rad/s
  double peak_acceleration = 0;          ///< rad/s^2, max |d2q/dt2|
  double peak_jerk = 0;                  ///< rad/s^3, max |d3q/dt3|
};

/// @brief The hip coupling over a clip. Foot headings are the yaw (about the spec frame's z) of
/// the legs' spec rotations; common = (left + right) / 2, differential = (left - right) / 2.
/// HipYawPitch (one motor, RHipYawPitch = LHipYawPitch) can follow the differential heading (toes
/// in / out) but not the common one (both feet turned the same way).
struct HipCouplingSummary {
  double human_common_mean_deg = 0;  ///< mean |common heading| the human asks for
  double human_common_max_deg = 0;
  double robot_common_mean_deg = 0;        ///< mean |common heading| the robot reaches
  double common_error_mean_deg = 0;        ///< mean |human common - robot common|
  double differential_error_mean_deg = 0;  ///< mean |human differential - robot differential|
  double hip_yaw_pitch_min = 0, hip_yaw_pitch_max = 0;  ///< rad, the shared joint's range
};

/// @brief One pair of links that came into contact.
struct ContactPair {
  std::string name;
  int link_a = -1, link_b = -1;  ///< link indices in the model
  std::size_t frames = 0;        ///< frames in contact
  std::size_t first_frame = 0;   ///< first frame in contact
  std::size_t worst_frame = 0;   ///< frame of the deepest penetration
  double max_depth = 0;          ///< m, deepest penetration
};

/// @brief Self-collision over a clip.
struct CollisionSummary {
  bool checked = false;
  std::size_t pairs_checked = 0;
  std::size_t frames_affected = 0;    ///< frames with at least one pair in contact
  double max_depth = 0;               ///< m
  std::vector<ContactPair> pairs;     ///< pairs that were in contact, deepest first
  std::vector<std::string> excluded;  ///< "A-B: reason"
};

/// @brief Length statistics of one human bone.
struct BoneSummary {
  std::string name;   ///< the joint the bone ends at ("left_knee": left hip -> left knee)
  double mean = 0;    ///< m
  double cv = 0;      ///< coefficient of variation (std / mean)
  double target = 0;  ///< m, HumanML3D's target length
  double ratio = 0;   ///< mean / target
};

/// @brief Foot sliding of one foot over a clip (human side).
struct FootSummary {
  std::size_t contact_frames = 0;  ///< frames with the ankle or toe joint on the floor
  double mean_speed = 0;           ///< m/s, mean horizontal speed in contact
  double max_speed = 0;            ///< m/s
  double distance = 0;             ///< m, sliding distance (speed x dt summed in contact)
};

/// @brief The human input's consistency (only with joints).
struct HumanSummary {
  bool available = false;
  std::vector<BoneSummary> bones;  ///< 21 bones
  double max_cv = 0;               ///< worst bone's coefficient of variation
  std::string max_cv_bone;
  double ratio_min = 0, ratio_max = 0;  ///< range of mean / target over bones
  std::array<FootSummary, 2> feet{};    ///< left, right
};

/// @brief A clip's metrics in a few numbers (what a corpus keeps of each clip).
struct ClipSummary {
  std::string name;
  std::size_t frames = 0;
  double fps = 20;
  mapper::NprReport npr;        ///< mean over frames: the seed's numbers and per-limb errors
  double npr_max = 0;           ///< max over frames of the total NPR
  std::size_t worst_frame = 0;  ///< frame of the largest total NPR
  std::array<LimbSummary, 4> limbs{};
  std::vector<JointSummary> joints;
  std::size_t limit_violation_frames = 0;  ///< frames with any joint outside its limits
  std::size_t over_velocity_frames = 0;    ///< frames with any joint over its velocity limit
  double peak_velocity_ratio = 0;          ///< max over joints
  std::string peak_velocity_joint;
  HipCouplingSummary hip;
  CollisionSummary collision;
  HumanSummary human;
  std::vector<std::string> warnings;
};

/// @brief Everything measured on a clip: the summary and the per-frame series.
struct ClipMetrics {
  ClipSummary summary;
  std::size_t dof = 0;
  std::vector<mapper::NprReport> npr;                ///< T: per frame
  std::vector<double> angles;                        ///< T x dof, rad (as given)
  std::vector<double> target_spec;                   ///< T x 28, the human spec
  std::vector<double> robot_spec;                    ///< T x 28, FK of the angles
  std::vector<double> velocity, acceleration, jerk;  ///< T x dof: rad/s, rad/s^2, rad/s^3
  std::vector<double> min_margin;                    ///< T: min limit margin over joints, rad
  std::vector<double> velocity_ratio;                ///< T: max |v| / limit over joints
  std::vector<double> human_common_yaw_deg, robot_common_yaw_deg;  ///< T
  std::vector<int> contacts;                                       ///< T: pairs in contact
  std::vector<double> penetration;                                 ///< T: deepest penetration, m
  std::vector<std::vector<int>> contact_pairs;  ///< T: indices into summary.collision.pairs
  std::vector<double> bone_deviation;       ///< T: max over bones |length / clip mean - 1| (human)
  std::vector<double> foot_speed;           ///< T x 2: horizontal speed in contact, else 0, m/s
  std::vector<unsigned char> foot_contact;  ///< T x 2

  /// @brief JSON: the summary (as ClipSummary::to_json) and, when `per_frame`, the series.
  /// @param summary_text when given, also receives summary_json(summary), from the same
  /// serialisation.
  std::string to_json(bool per_frame = true, std::string* summary_text = nullptr) const;
};

/// @brief Measures a clip. Thread-safe (the model is shared, everything else is local).
/// @throws h3d::Error (naming the clip) for inconsistent sizes, non-finite values, no spec and no
/// joints, or a spec the seed's formulas cannot compute.
ClipMetrics compute_clip_metrics(const ClipInput& clip, const MetricsOptions& options = {});

/// @brief Summary as a JSON object (nlohmann-compatible text, no trailing newline).
std::string summary_json(const ClipSummary& s);

/// @brief One clip of a corpus: its summary when it was measured, else the reason it was not.
struct ClipEntry {
  std::string name;
  bool ok = false;
  std::string error;    ///< when !ok
  std::string page;     ///< the clip's page relative to the report root ("" = none)
  ClipSummary summary;  ///< when ok
  std::vector<std::string> warnings;
  /// The summary as JSON text (summary_json()), made with the entry by ok_entry() in the worker
  /// that measured the clip, so that corpus_json() does not serialise every clip on one thread
  /// at the end; "" = made by corpus_json(). Set it again after changing `summary`.
  std::string summary_text;
};

/// @brief A failed clip. @param error the reason, shown in the report.
ClipEntry failed_entry(const std::string& name, const std::string& error);

/// @brief Corpus totals. Means of frame quantities are frame-weighted over the measured clips.
struct CorpusMetrics {
  std::size_t clips = 0, ok = 0, failed = 0, frames = 0;
  mapper::NprReport npr;     ///< frame-weighted mean (as `h3d map`'s closing line)
  double npr_clip_mean = 0;  ///< mean over clips of their mean NPR
  double npr_clip_max = 0;   ///< worst clip's mean NPR
  std::string worst_clip;
  std::size_t clips_with_limit_violations = 0;
  std::size_t clips_over_velocity = 0;
  std::size_t clips_with_collisions = 0;
  std::size_t collision_frames = 0;
  double max_penetration = 0;    ///< m
  double foot_sliding_mean = 0;  ///< m/s, contact-frame-weighted mean over clips with joints
  double bone_cv_max = 0;        ///< worst bone CV over clips
  /// @brief Totals of a list of clips.
  static CorpusMetrics from(const std::vector<ClipEntry>& entries);
  /// @brief JSON object of the totals.
  std::string to_json() const;
};

/// @brief metrics.json of a corpus: {"corpus": totals, "clips": [each clip's summary or error,
/// worst first]}, with the limb and joint names.
std::string corpus_json(const std::vector<ClipEntry>& entries, const CorpusMetrics& totals);

/// @brief Entries in report order: failed first, then by mean NPR, worst first (stable).
std::vector<std::size_t> worst_first(const std::vector<ClipEntry>& entries);

}  // namespace h3d::validate
