// Instantiates the kinematics for double and float (ceres::Jet is instantiated where Ceres is
// used).
#include "mapper/src/kinematics_impl.hpp"

namespace h3d::mapper {

template void forward_kinematics<double>(const RobotModel&, const double*, FkData<double>&);
template void forward_kinematics<float>(const RobotModel&, const float*, FkData<float>&);
template void forward_kinematics<double>(const RobotModel&, const double*, FkData<double>&,
                                         const std::vector<int>&);
template void forward_kinematics<float>(const RobotModel&, const float*, FkData<float>&,
                                        const std::vector<int>&);
template void robot_spec<double>(const RobotModel&, const FkData<double>&, double*);
template void robot_spec<float>(const RobotModel&, const FkData<float>&, float*);
template void robot_spec<double>(const RobotModel&, const double*, FkData<double>&, double*);
template void robot_spec<float>(const RobotModel&, const float*, FkData<float>&, float*);
template void matrix_to_quaternion<double>(const Mat3<double>&, double*);
template void matrix_to_quaternion<float>(const Mat3<float>&, float*);

std::vector<int> chain_joints(const RobotModel& model, const std::vector<int>& links) {
  std::vector<bool> wanted(model.joints().size(), false);
  std::vector<int> ends = links;
  ends.push_back(model.base_link());
  for (int l : ends) {
    int j = model.links()[static_cast<std::size_t>(l)].parent_joint;
    while (j >= 0 && !wanted[static_cast<std::size_t>(j)]) {
      wanted[static_cast<std::size_t>(j)] = true;
      const int parent = model.joints()[static_cast<std::size_t>(j)].parent;
      j = model.links()[static_cast<std::size_t>(parent)].parent_joint;
    }
  }
  std::vector<int> chain;
  for (int j : model.order())
    if (wanted[static_cast<std::size_t>(j)]) chain.push_back(j);
  return chain;
}

}  // namespace h3d::mapper
