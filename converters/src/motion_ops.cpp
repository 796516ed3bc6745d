#include "converters/motion_ops.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "formats/error.hpp"

namespace h3d::converters {

std::vector<double> gaussian_kernel(double sigma, double truncate) {
  const int radius = static_cast<int>(truncate * sigma + 0.5);
  std::vector<double> w(static_cast<std::size_t>(2 * radius + 1));
  double sum = 0;
  for (int x = -radius; x <= radius; ++x) {
    const double v = std::exp(-0.5 / (sigma * sigma) * static_cast<double>(x) * static_cast<double>(x));
    w[static_cast<std::size_t>(x + radius)] = v;
    sum += v;
  }
  for (double& v : w) v /= sum;
  return w;
}

void gaussian_filter_time(double* data, std::size_t frames, std::size_t cols, double sigma,
                          std::vector<double>& scratch) {
  if (!(sigma > 0) || frames == 0 || cols == 0) return;
  const std::vector<double> w = gaussian_kernel(sigma);
  const long radius = static_cast<long>(w.size() / 2);
  scratch.assign(data, data + frames * cols);
  const long last = static_cast<long>(frames) - 1;
  for (std::size_t t = 0; t < frames; ++t) {
    double* out = data + t * cols;
    std::fill(out, out + cols, 0.0);
    for (long k = -radius; k <= radius; ++k) {
      const long s = std::clamp(static_cast<long>(t) + k, 0L, last);
      const double wk = w[static_cast<std::size_t>(k + radius)];
      const double* in = scratch.data() + static_cast<std::size_t>(s) * cols;
      for (std::size_t c = 0; c < cols; ++c) out[c] += wk * in[c];
    }
  }
}

void denormalize(double* features, std::size_t frames, std::size_t dim, const corpus::Normalization& n) {
  if (n.dim() != dim)
    throw Error("the Mean/Std pair has " + std::to_string(n.dim()) + " entries but the features have " +
                std::to_string(dim) + " columns");
  for (std::size_t t = 0; t < frames; ++t)
    for (std::size_t c = 0; c < dim; ++c) features[t * dim + c] = features[t * dim + c] * n.std[c] + n.mean[c];
}

void normalize(double* features, std::size_t frames, std::size_t dim, const corpus::Normalization& n) {
  if (n.dim() != dim)
    throw Error("the Mean/Std pair has " + std::to_string(n.dim()) + " entries but the features have " +
                std::to_string(dim) + " columns");
  for (std::size_t t = 0; t < frames; ++t)
    for (std::size_t c = 0; c < dim; ++c)
      features[t * dim + c] = (features[t * dim + c] - n.mean[c]) / n.std[c];
}

void mirror_joints(double* joints, std::size_t frames, const Skeleton& skel) {
  const std::size_t J = skel.joints();
  for (std::size_t t = 0; t < frames; ++t) {
    double* f = joints + t * J * 3;
    for (std::size_t j = 0; j < J; ++j) f[3 * j] = -f[3 * j];
    for (auto [l, r] : skel.mirror_pairs)
      for (int c = 0; c < 3; ++c) std::swap(f[3 * l + c], f[3 * r + c]);
  }
}

}  // namespace h3d::converters
