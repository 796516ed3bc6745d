// Instantiates the kinematics for double and float (ceres::Jet is instantiated where Ceres is
// used).
#include "mapper/src/kinematics_impl.hpp"

namespace h3d::mapper {

template void forward_kinematics<double>(const RobotModel&, const double*, FkData<double>&);
template void forward_kinematics<float>(const RobotModel&, const float*, FkData<float>&);
template void robot_spec<double>(const RobotModel&, const FkData<double>&, double*);
template void robot_spec<float>(const RobotModel&, const FkData<float>&, float*);
template void robot_spec<double>(const RobotModel&, const double*, FkData<double>&, double*);
template void robot_spec<float>(const RobotModel&, const float*, FkData<float>&, float*);
template void matrix_to_quaternion<double>(const Mat3<double>&, double*);
template void matrix_to_quaternion<float>(const Mat3<float>&, float*);

}  // namespace h3d::mapper
