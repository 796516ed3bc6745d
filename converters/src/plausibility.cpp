#include "converters/plausibility.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace h3d::converters {

std::vector<std::string> plausibility_warnings(const double* joints, std::size_t frames, const Skeleton& skel,
                                               const PlausibilityLimits& lim) {
  std::vector<std::string> out;
  if (frames == 0) return out;
  const std::size_t J = skel.joints();
  auto median = [](std::vector<double> v) {
    const auto mid = v.begin() + static_cast<long>(v.size() / 2);
    std::nth_element(v.begin(), mid, v.end());
    return *mid;
  };
  std::vector<double> lens(frames);
  double worst = 0;
  std::size_t worst_j = 0;
  double worst_len = 0;
  for (std::size_t j = 1; j < J; ++j) {
    const std::size_t p = static_cast<std::size_t>(skel.parents[j]);
    for (std::size_t t = 0; t < frames; ++t) {
      const double* a = joints + (t * J + j) * 3;
      const double* b = joints + (t * J + p) * 3;
      lens[t] = std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                          (a[2] - b[2]) * (a[2] - b[2]));
    }
    const double m = median(lens);
    const double rel = std::fabs(m / skel.target_lengths[j] - 1.0);
    if (!(rel <= worst)) {
      worst = rel;
      worst_j = j;
      worst_len = m;
    }
  }
  char buf[320];
  if (!(worst <= lim.bone_rel_error)) {
    const std::size_t p = static_cast<std::size_t>(skel.parents[worst_j]);
    std::snprintf(buf, sizeof buf,
                  "implausible motion: bone %s -> %s is %.3g m long (median) where the skeleton has %.3g m; "
                  "wrong Mean/Std pair, or features that need --denorm?",
                  skel.names[p].c_str(), skel.names[worst_j].c_str(), worst_len, skel.target_lengths[worst_j]);
    out.emplace_back(buf);
  }
  for (std::size_t t = 0; t < frames; ++t) lens[t] = joints[t * J * 3 + 1];
  const double h = median(lens);
  if (!(h >= lim.root_min && h <= lim.root_max)) {
    std::snprintf(buf, sizeof buf,
                  "implausible motion: median root height %.3g m is outside [%.2f, %.2f] m; wrong Mean/Std "
                  "pair, or features that need --denorm?",
                  h, lim.root_min, lim.root_max);
    out.emplace_back(buf);
  }
  return out;
}

}  // namespace h3d::converters
