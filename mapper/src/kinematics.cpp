// Instantiates the kinematics for double and float (ceres::Jet is instantiated where Ceres is
// used).
#include "mapper/src/kinematics_impl.hpp"

#include <cmath>

#include "formats/error.hpp"
#include "formats/npy.hpp"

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

std::size_t robot_spec_clip(const RobotModel& model, const std::vector<std::size_t>& shape,
                            const double* q, FkData<double>& fk, std::vector<double>& spec,
                            std::vector<std::string>& warnings) {
  const std::size_t dof = model.dof();
  std::vector<std::size_t> s = shape;
  while (s.size() > 2 && s.front() == 1) s.erase(s.begin());
  std::size_t T = 0;
  if (s.size() == 1 && s[0] == dof)
    T = 1;
  else if (s.size() == 2 && s[1] == dof)
    T = s[0];
  else
    throw Error("expected (T, " + std::to_string(dof) +
                ") joint angles in radians (the order of docs/nao.md's table), got shape " +
                npy::shape_str(shape));
  if (T == 0) throw Error("empty clip (0 frames)");
  std::vector<std::size_t> outside(dof, 0);
  std::size_t n_outside = 0, first = 0;
  for (std::size_t t = 0; t < T; ++t)
    for (std::size_t i = 0; i < dof; ++i) {
      const double v = q[t * dof + i];
      if (!std::isfinite(v))
        throw Error(std::string(std::isnan(v) ? "contains NaN" : "contains infinity") +
                    " (first at frame " + std::to_string(t) + ", joint " + model.map().joints[i] +
                    ")");
      // 1e-6 rad of slack: limits written as float32 round by up to 1e-7.
      const Eigen::Index k = static_cast<Eigen::Index>(i);
      if (v < model.lower()[k] - 1e-6 || v > model.upper()[k] + 1e-6) {
        if (n_outside++ == 0) first = t;
        ++outside[i];
      }
    }
  spec.resize(T * kSpecSize);
  for (std::size_t t = 0; t < T; ++t)
    robot_spec<double>(model, q + t * dof, fk, spec.data() + t * kSpecSize);
  warnings.clear();
  if (n_outside) {
    std::string m = std::to_string(n_outside) + " of " + std::to_string(T * dof) +
                    " angles outside the joint limits (not clamped; first at frame " +
                    std::to_string(first) + "):";
    for (std::size_t i = 0; i < dof; ++i)
      if (outside[i]) m += " " + model.map().joints[i] + " x" + std::to_string(outside[i]);
    warnings.push_back(m);
  }
  return T;
}

}  // namespace h3d::mapper
