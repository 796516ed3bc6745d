#pragma once
/// @file
/// @brief Forward kinematics and the robot side of the limb specification, templated on the scalar
/// (double, float, ceres::Jet) so that one implementation serves evaluation, IK gradients and
/// training. The model is const; each thread owns its FkData.

#include <Eigen/Core>
#include <cstddef>
#include <string>
#include <vector>

#include "mapper/robot_model.hpp"

namespace h3d::mapper {

template <class S>
using Vec3 = Eigen::Matrix<S, 3, 1>;
template <class S>
using Mat3 = Eigen::Matrix<S, 3, 3>;

/// @brief A rigid frame: X = (R, p), p in metres.
template <class S>
struct Frame {
  Mat3<S> R = Mat3<S>::Identity();
  Vec3<S> p = Vec3<S>::Zero();
};

/// @brief Workspace of forward_kinematics().
template <class S>
struct FkData {
  std::vector<Frame<S>> X_RL;  ///< every link's frame in the root link's frame
  std::vector<Frame<S>> X_BL;  ///< every link's frame in the base link's frame (map().base_link)
};

/// @brief Frames of every link for the controlled joint angles q (model.dof() values, rad; mimic
/// joints follow their masters, uncontrolled joints stay at 0).
template <class S>
void forward_kinematics(const RobotModel& model, const S* q, FkData<S>& data);

/// @brief forward_kinematics() of some chains only: `chain` lists, in the order of model.order(),
/// joints whose child frames are wanted together with every joint above them and above the base
/// link (chain_joints() builds it). Only the frames of the root, the base and those joints' child
/// links are written; the others keep their values. For IK, where a group of limbs needs a few
/// chains of a larger tree.
template <class S>
void forward_kinematics(const RobotModel& model, const S* q, FkData<S>& data,
                        const std::vector<int>& chain);

/// @brief The joints on the paths from the root to `links` and to the base link, in the order of
/// model.order(): the `chain` of the restricted forward_kinematics().
std::vector<int> chain_joints(const RobotModel& model, const std::vector<int>& links);

/// @brief Number of values of a limb specification: 4 limbs x (3 position + 4 quaternion).
inline constexpr int kSpecSize = 28;

/// @brief The robot's limb specification (pipeline.md section 2) from computed frames: for each
/// limb of the joint map, [(end point - base) / length (in the spec frame), quaternion (w,x,y,z) of
/// the limb link's orientation with w >= 0].
template <class S>
void robot_spec(const RobotModel& model, const FkData<S>& data, S* spec28);

/// @brief forward_kinematics() then robot_spec().
template <class S>
void robot_spec(const RobotModel& model, const S* q, FkData<S>& data, S* spec28);

/// @brief A clip of joint angles as `h3d fk` (and the Python module's fk) takes it: checks the
/// values and computes the robot's limb specification of every frame.
/// @param shape the array's shape: (T, dof) or one frame (dof,); leading size-1 dimensions ignored
/// @param q the values, row-major, rad, in the model's joint order (docs/nao.md's table)
/// @param spec out: T x 28
/// @param warnings out: a line counting the angles outside the joint limits (not clamped; 1e-6
/// rad of slack, for limits written as float32), per joint, when there are any
/// @return T
/// @throws h3d::Error for another shape, 0 frames, or a NaN or infinity (naming frame and joint).
std::size_t robot_spec_clip(const RobotModel& model, const std::vector<std::size_t>& shape,
                            const double* q, FkData<double>& fk, std::vector<double>& spec,
                            std::vector<std::string>& warnings);

/// @brief Unit quaternion (w,x,y,z), w >= 0, of a rotation matrix (Shepperd's method).
template <class S>
void matrix_to_quaternion(const Mat3<S>& R, S* wxyz);

extern template void forward_kinematics<double>(const RobotModel&, const double*, FkData<double>&);
extern template void forward_kinematics<float>(const RobotModel&, const float*, FkData<float>&);
extern template void forward_kinematics<double>(const RobotModel&, const double*, FkData<double>&,
                                                const std::vector<int>&);
extern template void forward_kinematics<float>(const RobotModel&, const float*, FkData<float>&,
                                               const std::vector<int>&);
extern template void robot_spec<double>(const RobotModel&, const FkData<double>&, double*);
extern template void robot_spec<float>(const RobotModel&, const FkData<float>&, float*);
extern template void robot_spec<double>(const RobotModel&, const double*, FkData<double>&, double*);
extern template void robot_spec<float>(const RobotModel&, const float*, FkData<float>&, float*);
extern template void matrix_to_quaternion<double>(const Mat3<double>&, double*);
extern template void matrix_to_quaternion<float>(const Mat3<float>&, float*);

}  // namespace h3d::mapper
