#pragma once
// The robot a command works with, from its --urdf and --hand-offset options (shared by the mapper's
// commands).

#include <memory>
#include <string>

#include "mapper/robot_model.hpp"

namespace h3d::cli {

/// @brief The bundled NAO when `urdf` is empty and `hand` is "seed" (the shared instance); else the
/// model loaded from `urdf` (default: the bundled URDF) with the seed's hand point or, for hand ==
/// "urdf", the URDF's gripper frames. `owned` keeps a loaded model alive.
/// @throws h3d::Error when the file cannot be loaded.
inline const mapper::RobotModel* robot_for(const std::string& urdf, const std::string& hand,
                                           std::unique_ptr<mapper::RobotModel>& owned,
                                           bool load_meshes = false) {
  const mapper::JointMap& nao = mapper::JointMap::nao();
  const bool urdf_hands = hand == "urdf";
  if (urdf.empty() && !urdf_hands) return &mapper::RobotModel::nao();
  const std::string path = urdf.empty() ? mapper::RobotModel::nao().source() : urdf;
  mapper::LoadOptions lo;
  lo.load_meshes = load_meshes;
  owned = std::make_unique<mapper::RobotModel>(
      mapper::RobotModel::from_urdf_file(path, urdf_hands ? nao.with_urdf_hands() : nao, lo));
  return owned.get();
}

}  // namespace h3d::cli
