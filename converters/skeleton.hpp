#pragma once
/// @file
/// @brief The HumanML3D target skeleton (22 joints, SMPL order) and the feature layout derived from
/// it.

#include <array>
#include <cstddef>
#include <string>
#include <utility>
#include <vector>

namespace h3d::converters {

/// @brief A skeleton as the HumanML3D processing code sees it: joints, parents, kinematic chains,
/// unit rest directions ("raw offsets"), target bone lengths and the joints its heuristics use.
struct Skeleton {
  std::vector<std::string> names;
  std::vector<int> parents;                        ///< -1 for the root
  std::vector<std::array<double, 3>> raw_offsets;  ///< unit direction of each bone (root: 0)
  std::vector<double> target_lengths;              ///< m, bone ending at each joint (root: 0)
  std::vector<std::vector<int>> chains;            ///< each starts at its root joint
  std::array<int, 4> face_joints{};  ///< right hip, left hip, right shoulder, left shoulder
  std::array<int, 2> leg_joints{};   ///< joints whose bones give the scale (knee, ankle)
  std::array<int, 2> feet_left{}, feet_right{};   ///< ankle and foot joints for contacts
  std::vector<std::pair<int, int>> mirror_pairs;  ///< (left, right)

  std::size_t joints() const { return names.size(); }
  /// @brief Index of a joint by name, or -1.
  int find(const std::string& name) const;

  /// @brief The HumanML3D ("t2m") skeleton of humanml3d.md.
  static const Skeleton& humanml3d();
};

/// @brief Width of a feature row for `joints` joints: 12 J - 1 (263 for 22, 251 for KIT's 21).
constexpr std::size_t feature_dim(std::size_t joints) {
  return 12 * joints - 1;
}

/// @brief Joints for a feature width, or 0 when `dim` is not 12 J - 1 for some J >= 2.
constexpr std::size_t joints_for_dim(std::size_t dim) {
  return (dim + 1) % 12 == 0 && dim >= 23 ? (dim + 1) / 12 : 0;
}

/// @brief Column offsets of the feature blocks for J joints (humanml3d.md, "The 263-dim frame
/// vector").
struct FeatureLayout {
  std::size_t joints;
  std::size_t root_rot_vel() const { return 0; }
  std::size_t root_lin_vel() const { return 1; }
  std::size_t root_height() const { return 3; }
  std::size_t ric() const { return 4; }
  std::size_t rot() const { return 4 + 3 * (joints - 1); }
  std::size_t local_vel() const { return 4 + 9 * (joints - 1); }
  std::size_t contacts() const { return 4 + 9 * (joints - 1) + 3 * joints; }
  std::size_t dim() const { return feature_dim(joints); }
};

}  // namespace h3d::converters
