#include "converters/plausibility.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>

namespace h3d::converters {

std::vector<std::string> plausibility_warnings(const double* joints, std::size_t frames,
                                               const Skeleton& skel,
                                               const PlausibilityLimits& lim) {
  std::vector<std::string> out;
  if (frames == 0) return out;
  const std::size_t J = skel.joints();
  // Medians over at most 64 evenly spaced frames: enough to tell a wrong normalisation from a
  // person.
  const std::size_t n = std::min<std::size_t>(frames, 64);
  std::array<std::size_t, 64> frame_of{};
  for (std::size_t i = 0; i < n; ++i) frame_of[i] = n == frames ? i : i * (frames - 1) / (n - 1);
  auto frame = [&frame_of](std::size_t i) { return frame_of[i]; };
  std::array<double, 64> lens{};
  auto median = [&lens, n] {
    const auto mid = lens.begin() + static_cast<long>(n / 2);
    std::nth_element(lens.begin(), mid, lens.begin() + static_cast<long>(n));
    return *mid;
  };
  double worst = 0;
  std::size_t worst_j = 0;
  double worst_len = 0;
  for (std::size_t j = 1; j < J; ++j) {
    const std::size_t p = static_cast<std::size_t>(skel.parents[j]);
    for (std::size_t i = 0; i < n; ++i) {
      const double* a = joints + (frame(i) * J + j) * 3;
      const double* b = joints + (frame(i) * J + p) * 3;
      // Squared: the median of the squares is the square of the median (sqrt is monotonic), so
      // one sqrt per bone gives exactly the length sqrt would give that frame.
      lens[i] = (a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                (a[2] - b[2]) * (a[2] - b[2]);
    }
    const double m = std::sqrt(median());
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
    std::snprintf(
        buf, sizeof buf,
        "implausible motion: bone %s -> %s is %.3g m long (median) where the skeleton has %.3g m; "
        "wrong Mean/Std pair, or features that need --denorm?",
        skel.names[p].c_str(), skel.names[worst_j].c_str(), worst_len,
        skel.target_lengths[worst_j]);
    out.emplace_back(buf);
  }
  for (std::size_t i = 0; i < n; ++i) lens[i] = joints[frame(i) * J * 3 + 1];
  const double h = median();
  if (!(h >= lim.root_min && h <= lim.root_max)) {
    std::snprintf(
        buf, sizeof buf,
        "implausible motion: median root height %.3g m is outside [%.2f, %.2f] m; wrong Mean/Std "
        "pair, or features that need --denorm?",
        h, lim.root_min, lim.root_max);
    out.emplace_back(buf);
  }
  return out;
}

}  // namespace h3d::converters
