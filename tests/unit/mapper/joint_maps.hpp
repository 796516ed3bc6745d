#pragma once
// Joint maps of the mapper tests' small URDFs: the base link "base" and every limb's frame on the
// link "tip".

#include <string>
#include <utility>
#include <vector>

#include "mapper/robot_model.hpp"

namespace h3d::mapper::testing_maps {

/// @brief The joint map of a test robot: base link "base", the controlled `joints` in order, the
/// four limbs' frames all on link "tip" (length 1, no offset), the default pose all zeros.
inline JointMap tip_limbs_map(const std::string& robot, std::vector<std::string> joints) {
  JointMap map;
  map.robot = robot;
  map.base_link = "base";
  map.default_pose.assign(joints.size(), 0.0);
  map.joints = std::move(joints);
  for (const char* n : {"left_arm", "right_arm", "left_leg", "right_leg"}) {
    LimbFrame f;
    f.name = n;
    f.link = "tip";
    f.length = 1;
    map.limbs.push_back(f);
  }
  return map;
}

}  // namespace h3d::mapper::testing_maps
