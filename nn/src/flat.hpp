#pragma once
// Internal to h3d::nn: a matrix's values in row-major order (as numpy and PyTorch store tensors),
// for the model-file tensors of nn.cpp and layers.cpp.

#include <Eigen/Core>
#include <cstddef>
#include <vector>

namespace h3d::nn::detail {

template <class M>
std::vector<double> flat(const M& m) {
  std::vector<double> out(static_cast<std::size_t>(m.size()));
  std::size_t k = 0;
  for (Eigen::Index r = 0; r < m.rows(); ++r)
    for (Eigen::Index c = 0; c < m.cols(); ++c) out[k++] = static_cast<double>(m(r, c));
  return out;
}

}  // namespace h3d::nn::detail
