#include "converters/motion_ops.hpp"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "formats/error.hpp"

namespace h3d::converters {

std::vector<double> gaussian_kernel(double sigma, double truncate) {
  const int radius = static_cast<int>(truncate * sigma + 0.5);
  std::vector<double> w(static_cast<std::size_t>(2 * radius + 1));
  double sum = 0;
  for (int x = -radius; x <= radius; ++x) {
    const double v =
        std::exp(-0.5 / (sigma * sigma) * static_cast<double>(x) * static_cast<double>(x));
    w[static_cast<std::size_t>(x + radius)] = v;
    sum += v;
  }
  for (double& v : w) v /= sum;
  return w;
}

namespace {

// One column: out[t] = sum_k w[k] in[clamp(t + k - r)]. The column is first padded with its edge
// values
// ("nearest"), then outputs are computed four at a time (independent sums, each in the kernel's
// order) so that the adds pipeline.
void filter_column(const double* ext, std::size_t n, const std::vector<double>& w, double* out) {
  const std::size_t len = w.size();
  std::size_t t = 0;
  for (; t + 4 <= n; t += 4) {
    double a0 = 0, a1 = 0, a2 = 0, a3 = 0;
    const double* p = ext + t;
    for (std::size_t k = 0; k < len; ++k) {
      const double wk = w[k];
      a0 += wk * p[k];
      a1 += wk * p[k + 1];
      a2 += wk * p[k + 2];
      a3 += wk * p[k + 3];
    }
    out[t] = a0, out[t + 1] = a1, out[t + 2] = a2, out[t + 3] = a3;
  }
  for (; t < n; ++t) {
    double acc = 0;
    for (std::size_t k = 0; k < len; ++k) acc += w[k] * ext[t + k];
    out[t] = acc;
  }
}

}  // namespace

void gaussian_filter_time(double* data, std::size_t frames, std::size_t cols, double sigma,
                          std::vector<double>& scratch) {
  if (!(sigma > 0) || frames == 0 || cols == 0) return;
  const std::vector<double> w = gaussian_kernel(sigma);
  const std::size_t r = w.size() / 2;
  scratch.resize(frames + 2 * r + frames);
  double* ext = scratch.data();
  double* res = scratch.data() + frames + 2 * r;
  for (std::size_t c = 0; c < cols; ++c) {
    for (std::size_t i = 0; i < r; ++i) ext[i] = data[c];
    for (std::size_t t = 0; t < frames; ++t) ext[r + t] = data[t * cols + c];
    for (std::size_t i = 0; i < r; ++i) ext[r + frames + i] = data[(frames - 1) * cols + c];
    filter_column(ext, frames, w, res);
    for (std::size_t t = 0; t < frames; ++t) data[t * cols + c] = res[t];
  }
}

void denormalize(double* features, std::size_t frames, std::size_t dim,
                 const corpus::Normalization& n) {
  if (n.dim() != dim)
    throw Error("the Mean/Std pair has " + std::to_string(n.dim()) +
                " entries but the features have " + std::to_string(dim) + " columns");
  for (std::size_t t = 0; t < frames; ++t)
    for (std::size_t c = 0; c < dim; ++c)
      features[t * dim + c] = features[t * dim + c] * n.std[c] + n.mean[c];
}

void normalize(double* features, std::size_t frames, std::size_t dim,
               const corpus::Normalization& n) {
  if (n.dim() != dim)
    throw Error("the Mean/Std pair has " + std::to_string(n.dim()) +
                " entries but the features have " + std::to_string(dim) + " columns");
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

double fix_bone_lengths(double* joints, std::size_t frames, const Skeleton& skel) {
  const std::size_t J = skel.joints();
  if (frames == 0) return 0;
  std::vector<double> len(J, 0.0), col(frames);
  for (std::size_t j = 1; j < J; ++j) {
    const std::size_t p = static_cast<std::size_t>(skel.parents[j]);
    if (p >= j) throw Error("fix_bone_lengths: a parent after its child in the skeleton");
    for (std::size_t t = 0; t < frames; ++t) {
      const double* a = joints + (t * J + p) * 3;
      const double* b = joints + (t * J + j) * 3;
      col[t] = std::sqrt((b[0] - a[0]) * (b[0] - a[0]) + (b[1] - a[1]) * (b[1] - a[1]) +
                         (b[2] - a[2]) * (b[2] - a[2]));
    }
    std::nth_element(col.begin(), col.begin() + static_cast<std::ptrdiff_t>(frames / 2), col.end());
    len[j] = col[frames / 2];
  }
  double worst = 0;
  std::vector<double> orig(J * 3);
  for (std::size_t t = 0; t < frames; ++t) {
    double* f = joints + t * J * 3;
    std::copy(f, f + J * 3, orig.begin());  // directions from the joints as given
    for (std::size_t j = 1; j < J; ++j) {
      const std::size_t p = static_cast<std::size_t>(skel.parents[j]);
      double d[3] = {orig[j * 3] - orig[p * 3], orig[j * 3 + 1] - orig[p * 3 + 1],
                     orig[j * 3 + 2] - orig[p * 3 + 2]};
      const double n = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
      worst = std::max(worst, std::abs(n - len[j]));
      if (n > 1e-12) {
        for (double& x : d) x /= n;
      } else {
        for (int k = 0; k < 3; ++k) d[k] = skel.raw_offsets[j][static_cast<std::size_t>(k)];
      }
      for (int k = 0; k < 3; ++k) f[j * 3 + k] = f[p * 3 + k] + len[j] * d[k];
    }
  }
  return worst;
}

}  // namespace h3d::converters
