#pragma once
/// @file
/// @brief The human side of the limb specification (pipeline.md section 2): HumanML3D joints
/// (T, 22, 3) -> (T, 4, 7), rows [left arm, right arm, left leg, right leg], each
/// [px, py, pz, qw, qx, qy, qz], in the ROBOT axes (x forward, y left, z up). The robot side of the
/// same quantities is mapper::robot_spec (kinematics.hpp).
///
/// Three modes with the same layout:
///
/// - **heading** (the default) is paper mode with its two faults that make a playable mapping
///   impossible removed, and nothing else changed: every frame is expressed in the human's own
///   heading at that frame, a rotation about the world vertical only, R_t = Rz(-psi_t) with
///   psi_t = atan2 of the root's horizontal forward (the horizontal part of the hips' across
///   vector J_lhip - J_rhip turned by -90 degrees, i.e. the heading of paper mode's root forward
///   without its tilt; the chest normal fills in when the body lies on its side, and the previous
///   frame's heading, blended smoothly, when neither is measurable, as in robust mode), instead of Procedure 1 from f_t to f_0,
///   which degenerates for a body turned by 180 degrees and keeps frame 0's world heading; and
///   limb rotations by the exact shortest arc (rotation_between()) instead of Procedure 1, which
///   gives the identity for a forearm pointing backwards. The per-clip limb lengths and the
///   heading-only feet of paper mode stay. So the same motion facing any direction, or turning
///   in place, gives the same spec; on a clip that faces +Z throughout with an upright pelvis it
///   is paper mode (Procedure 1's 1e-2 threshold and the pelvis tilt that paper mode's f_t
///   carries are the only differences: see the tests).
///
/// - **paper** reproduces the seed's scripts exactly, quirks included: robot (x, y, z) = human
///   (z, x, y); root forward f_t = normalise((J_rhip - J_root) x (J_lhip - J_root)); R_t =
///   Procedure 1 (f_t -> f_0); limb lengths = per clip, the max over frames of upper + lower
///   segment, floored at 0.5 m; arm rotation = Procedure 1 ((1,0,0) -> R_t (wrist - elbow)); leg
///   rotation = Procedure 1 ((1,0,0) -> R_t (foot - ankle) with z set to 0); quaternions by the
///   seed's per-component formula (w >= 0). Degenerate input that makes the seed produce NaN (a
///   zero forward vector, a zero-length forearm, a foot pointing straight down) is an error here.
///
/// - **robust** fixes the weaknesses of paper mode, each for a reason:
///   1. *Opposite vectors.* Procedure 1 returns the identity when |v1 x v2| < 1e-2, which is right
///      for (nearly) parallel vectors but completely wrong (180 degrees off) for opposite ones: an
///      arm pointing backwards gets the rotation of an arm pointing forwards, and a person who has
///      turned around by 180 degrees is not turned back. Robust mode uses the exact shortest-arc
///      rotation (rotation_between()) for every pair; for exactly opposite vectors the axis is a
///      fixed choice (the world vertical, projected perpendicular to the vectors), so the result is
///      deterministic. It is continuous everywhere except at the antipode itself, where no map
///      from a direction to a rotation can be continuous (hairy-ball theorem); for the arm that is
///      the forearm pointing straight backwards, an uncommon posture.
///   2. *Heading.* The root-hip cross product vanishes when the hips are level with the root,
///      flips when they rise above it, tilts with the pelvis, and is measured relative to frame 0
///      (a clip that starts lying down expresses every later frame in a lying frame; a clip turned
///      about the vertical gives a turned spec). Robust mode removes only the HEADING, a rotation
///      about the world vertical that brings the body's forward onto +x: the forward is the
///      horizontal part of the left-right "across" vector (hips + shoulders, root not used) turned
///      by -90 degrees about z; when that is short (lying on one's side) the horizontal part of
///      the chest normal (across x spine) fills in; when both are short the heading of the
///      previous frame is kept, blended smoothly (SpecOptions::heading_lo/hi). The spec is then
///      invariant to where the clip starts and which way it faces, and limb directions keep their
///      relation to gravity (the robot's torso frame is upright).
///   3. *Per-clip lengths.* Normalising by the clip's maximum makes a frame's normalised position
///      depend on every other frame: appending a segment with a longer arm (a generated clip whose
///      bones stretch) changes all earlier frames, and the same pose gets different values in
///      different clips. Robust mode normalises each frame by that frame's own upper + lower
///      segment lengths: |p| <= 1 always (triangle inequality), |p| = 1 exactly when the limb is
///      straight, which is what the robot's normalisation by its straight-limb length (219.6 mm,
///      248.09 mm) means too; the value depends on that frame only and on no body size.
///   4. *Foot pitch.* Setting z to 0 keeps only the foot's heading: a foot pointing down (tiptoe,
///      a kick) gets the rotation of a flat foot. Robust mode keeps the whole foot direction: a
///      frame with x along ankle -> foot and y horizontal (no roll about x) while the sole faces
///      down, i.e. Rz(heading) Ry(pitch); the shin-foot plane's normal (the robot's ankle-pitch
///      axis at AnkleRoll 0) takes over, smoothly, when the foot points nearly straight up or down
///      or the sole faces up (kneeling), where "horizontal" is undefined or wrong. The frame is
///      then pitched back up by the rest pitch of a flat foot (SpecOptions::foot_rest_pitch; the
///      HumanML3D ankle joint sits above the toe-base joint), so a flat foot gives Rz(heading),
///      as in paper mode, and a foot pitched 30 degrees below flat gives 30 degrees of pitch.
///      Roll of the foot about its own direction is not observable from the 22 joints.
///   Degenerate segments never fail in robust mode: a zero-length limb gives position 0 and the
///   previous frame's rotation (identity in frame 0). The arms' rotations stay swings of (1,0,0)
///   (no twist): the elbow plane that would give a twist is undefined for a straight arm.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstddef>
#include <string>
#include <vector>

namespace h3d::mapper {

/// @brief Which human-side limb specification to compute.
enum class SpecMode { kPaper, kRobust, kHeading };

/// @brief "paper", "robust" or "heading".
const char* spec_mode_name(SpecMode m);
/// @brief Parses "paper" / "robust" / "heading". @return false for anything else.
bool parse_spec_mode(const std::string& s, SpecMode* m);

/// @brief HumanML3D joint indices the limb specification uses (SMPL order).
namespace hml {
inline constexpr int kRoot = 0, kLHip = 1, kRHip = 2, kLKnee = 4, kRKnee = 5, kLAnkle = 7,
                     kRAnkle = 8, kLFoot = 10, kRFoot = 11, kNeck = 12, kLShoulder = 16,
                     kRShoulder = 17, kLElbow = 18, kRElbow = 19, kLWrist = 20, kRWrist = 21;
inline constexpr int kJoints = 22;
}  // namespace hml

/// @brief Constants of the seed's pipeline (paper mode).
inline constexpr double kPaperMinLimbLength = 0.5;    ///< m, floor of the per-clip limb lengths
inline constexpr double kProcedure1Threshold = 1e-2;  ///< |v1 x v2| below it: identity

/// @brief Options of limb_spec().
struct SpecOptions {
  SpecMode mode = SpecMode::kHeading;
  /// Heading and robust modes: the measured forward direction's weight rises smoothly (smoothstep)
  /// from 0 to 1 as its horizontal strength (1 = upright body, 0 = no horizontal forward) goes from
  /// heading_lo to heading_hi; the remaining weight keeps the previous frame's heading.
  double heading_lo = 0.1;
  double heading_hi = 0.3;
  /// Robust mode: pitch (rad, down > 0) of the ankle -> foot vector when the foot is flat on the
  /// floor; the sole's orientation is the ankle -> foot frame pitched back up by it, so a flat foot
  /// gives the identity like the robot's flat sole. HumanML3D's ankle joint sits above its foot
  /// (toe-base) joint: over the reference clips' foot-on-floor frames the median is 15.7 degrees
  /// (10th-90th percentile 11-20), hence 16 degrees.
  double foot_rest_pitch = 16.0 * 3.14159265358979323846 / 180.0;
  /// Heading and robust modes: segments shorter than this (m) count as degenerate (zero-length
  /// limb, foot).
  double min_segment = 1e-9;

  /// @brief false, with the reason in *why, when an option is out of range.
  bool IsValid(std::string* why) const;
};

/// @brief What heading and robust modes had to make up (for warnings); paper mode leaves it at
/// zero.
struct SpecReport {
  std::size_t heading_held = 0;    ///< frames whose heading was partly carried over
  std::size_t heading_none = 0;    ///< frames before any heading could be measured (+x used)
  std::size_t rotations_held = 0;  ///< limb rotations kept from the previous frame (degenerate)
  /// Paper mode: how far (degrees, about Y) frame 0's root forward vector is from +Z, HumanML3D's
  /// canonical facing. Paper mode keeps frame 0's world heading in every frame's spec (the seed's
  /// quirk), so a clip that does not start facing +Z is mapped worse; warnings() says so above 15.
  double frame0_heading_deg = 0;
  /// @brief Human-readable lines, empty when nothing was made up.
  std::vector<std::string> warnings() const;
};

/// @brief Number of values per frame: 4 limbs x (3 position + 4 quaternion).
inline constexpr int kLimbSpecSize = 28;

/// @brief The human limb specification of a clip.
/// @param joints_W row-major (T, 22, 3) HumanML3D joint positions, m, world frame (Y up, faces +Z)
/// @param frames T >= 1
/// @param spec out: row-major (T, 4, 7), see the file comment
/// @param report optional: what robust mode made up
/// @throws h3d::Error (no file name) for invalid options, 0 frames, non-finite values, or, in
/// paper mode, input the seed's formulas cannot handle (the message names the frame and limb).
void limb_spec(const double* joints_W, std::size_t frames, const SpecOptions& opt, double* spec,
               SpecReport* report = nullptr);

/// @brief Convenience form: returns T * 28 values.
std::vector<double> limb_spec(const std::vector<double>& joints_W, std::size_t frames,
                              const SpecOptions& opt = {}, SpecReport* report = nullptr);

/// @brief HumanML3D world axes -> robot axes: robot (x, y, z) = human (z, x, y).
inline Eigen::Vector3d to_robot_axes(const double* p_W) {
  return {p_W[2], p_W[0], p_W[1]};
}

/// @brief The seed's Procedure 1: rotation taking v1's direction to v2's by Rodrigues' formula;
/// the identity when |v1^ x v2^| < 1e-2 (also, wrongly, for opposite vectors). Inputs non-zero.
Eigen::Matrix3d procedure1(const Eigen::Vector3d& v1, const Eigen::Vector3d& v2);

/// @brief The seed's matrix -> quaternion (w, x, y, z): w = sqrt(max(0, 1 + trace)) / 2 and each
/// vector component sqrt(max(0, 1 + 2 R_ii - trace)) / 2 with the sign of the matching
/// antisymmetric difference (w >= 0). Accurate except near 180-degree rotations, which Procedure
/// 1 never returns.
void paper_matrix_to_quaternion(const Eigen::Matrix3d& R, double* wxyz);

/// @brief Exact shortest-arc rotation taking unit u to unit v, for every pair: q = normalise(1 +
/// u.v, u x v); for opposite vectors a 180-degree turn about `preferred_axis` projected
/// perpendicular to u (any perpendicular when that is degenerate). w >= 0.
Eigen::Quaterniond rotation_between(const Eigen::Vector3d& u, const Eigen::Vector3d& v,
                                    const Eigen::Vector3d& preferred_axis = {0, 0, 1});

}  // namespace h3d::mapper
