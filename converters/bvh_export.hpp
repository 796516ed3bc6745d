#pragma once
/// @file
/// @brief BVH export of 22-joint HumanML3D clips: the HumanML3D skeleton (its joint names and
/// parents), offsets from the clip's bones, rotations by inverse kinematics on the positions.
///
/// The rest pose (all rotations zero) is a T-pose: legs and spine along -Y / +Y, feet along +Z,
/// arms along +-X, so that no common pose sits at the singular point of a shortest-arc rotation
/// (HumanML3D's own rest directions hang the arms down, singular for raised arms). Bone lengths are
/// the clip's (mean over frames). Each joint with one child turns that child's rest offset onto the
/// bone, by the encoder's shortest-arc ("between") rotation taken in the parent's frame (so that a
/// body that turns around is not at a singular point either). The two joints with three children
/// (pelvis; spine3) get the rotation of the frame their children span (x along left minus right
/// hip or collar, y along the spine or neck bone made orthogonal to x); those children's offsets
/// are their mean positions in that frame. A clip with constant bone lengths and rigid branching
/// joints (every HumanML3D clip) re-imports to the same positions; for others the largest
/// deviation is reported.

#include <cstddef>
#include <string>
#include <vector>

namespace h3d::converters {

/// @brief Options of export_bvh().
struct BvhExportOptions {
  double fps = 20;            ///< frames per second written as the Frame Time (no resampling)
  double units = 0.01;        ///< m per BVH unit (0.01: centimetres, 1: metres)
  std::string order = "ZXY";  ///< rotation channel order (any permutation of XYZ)
  /// @brief false with a reason when an option is out of range.
  bool IsValid(std::string* why) const;
};

/// @brief What export_bvh() measured.
struct BvhExportReport {
  double max_error = 0;  ///< m, largest distance between a joint and its BVH forward kinematics
  std::size_t worst_frame = 0, worst_joint = 0;
  std::vector<std::string> warnings;
};

/// @brief Writes a BVH of a (T, 22, 3) clip (m, Y up, T >= 1).
/// @throws h3d::Error for an empty clip, non-finite values or invalid options.
std::string export_bvh(const double* joints, std::size_t frames, const BvhExportOptions& opt,
                       BvhExportReport* report = nullptr);

/// @brief Rotation matrix (row-major) of Euler angles in degrees, applied in `order`: for "ZXY",
/// R = Rz(a[0]) Rx(a[1]) Ry(a[2]) (the BVH convention: channels multiply in the order listed).
void euler_to_matrix(const std::string& order, const double deg[3], double R[9]);

/// @brief Euler angles in degrees of a rotation matrix (inverse of euler_to_matrix; the middle
/// angle in [-90, 90]).
void matrix_to_euler(const std::string& order, const double R[9], double deg[3]);

}  // namespace h3d::converters
