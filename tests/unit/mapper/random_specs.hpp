#pragma once
// Specs of random robot poses for the network tests: angles uniform within the limits, so that
// every value is reachable and in its natural range.

#include <cstdint>
#include <vector>

#include "mapper/angle_net.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/robot_model.hpp"

namespace h3d::mapper::testing_poses {

/// @brief The robot specs of n random poses of NAO, one per column (28 x n).
inline nn::Mat<double> random_specs(int n, std::uint64_t seed) {
  const RobotModel& m = RobotModel::nao();
  nn::Rng rng(seed);
  FkData<double> fk;
  std::vector<double> q(m.dof());
  nn::Mat<double> X(28, n);
  double s[28];
  for (int c = 0; c < n; ++c) {
    for (std::size_t j = 0; j < m.dof(); ++j) {
      const auto jj = static_cast<Eigen::Index>(j);
      q[j] = m.lower()[jj] + (m.upper()[jj] - m.lower()[jj]) * rng.uniform();
    }
    robot_spec(m, q.data(), fk, s);
    for (int k = 0; k < 28; ++k) X(k, c) = s[k];
  }
  return X;
}

}  // namespace h3d::mapper::testing_poses
