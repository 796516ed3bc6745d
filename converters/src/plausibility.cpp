#include "converters/plausibility.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>

namespace h3d::converters {

namespace {

template <class V>
bool passes_by_counting(const V* joints, std::size_t J, std::size_t n,
                        const std::size_t* frame_of, std::size_t k, const Skeleton& skel,
                        const PlausibilityLimits& lim) {
  const double tol = lim.bone_rel_error;
  if (!(tol > 0 && tol < 1)) return false;
  std::size_t root_below = 0, root_above = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double y = joints[frame_of[i] * J * 3 + 1];
    root_below += !(y >= lim.root_min);
    root_above += !(y <= lim.root_max);
  }
  if (root_below > k || root_above > n - 1 - k) return false;
  // Bone by bone (counters in registers), in the joints' own type: float32 joints give squared
  // lengths within 4e-7 (relative) of the exact ones, inside the 1e-6 by which the bounds are
  // tightened.
  const double margin = sizeof(V) == 4 ? 1e-6 : 1e-9;
  std::array<const V*, 64> rows{};
  for (std::size_t i = 0; i < n; ++i) rows[i] = joints + frame_of[i] * J * 3;
  for (std::size_t j = 1; j < J; ++j) {
    const double t = skel.target_lengths[j];
    if (!(t > 0) || !std::isfinite(t)) return false;
    const double lo = t * (1 - tol), hi = t * (1 + tol);
    const V lo2 = static_cast<V>(lo * lo * (1 + margin)), hi2 = static_cast<V>(hi * hi * (1 - margin));
    const std::size_t cj = j * 3, pj = static_cast<std::size_t>(skel.parents[j]) * 3;
    std::size_t below = 0, above = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const V* a = rows[i] + cj;
      const V* b = rows[i] + pj;
      const V dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
      const V d2 = dx * dx + dy * dy + dz * dz;
      below += !(d2 >= lo2);
      above += !(d2 <= hi2);
    }
    if (below > k || above > n - 1 - k) return false;
  }
  return true;
}

template <class V>
std::vector<std::string> warnings(const V* joints, std::size_t frames, const Skeleton& skel,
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
  // Fast path: the k-th smallest of n values (k = n/2, the median above) is >= L if at most k
  // values are below L, and <= H if at most n-1-k are above H. Counting decides a clip that
  // passes without the medians; the bone bounds are tightened (by 1e-9, 1e-6 for float32 joints)
  // so that every clip passing here passes the exact test below, and only clips near or past a
  // limit (or with NaN) compute medians, so that the warnings are exactly those of the medians.
  const std::size_t k = n / 2;
  if (passes_by_counting(joints, J, n, frame_of.data(), k, skel, lim)) return out;
  double worst = 0;
  std::size_t worst_j = 0;
  double worst_len = 0;
  for (std::size_t j = 1; j < J; ++j) {
    const std::size_t p = static_cast<std::size_t>(skel.parents[j]);
    for (std::size_t i = 0; i < n; ++i) {
      const V* a = joints + (frame(i) * J + j) * 3;
      const V* b = joints + (frame(i) * J + p) * 3;
      // Squared: the median of the squares is the square of the median (sqrt is monotonic), so
      // one sqrt per bone gives exactly the length sqrt would give that frame.
      const double dx = double(a[0]) - double(b[0]), dy = double(a[1]) - double(b[1]),
                   dz = double(a[2]) - double(b[2]);
      lens[i] = dx * dx + dy * dy + dz * dz;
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

}  // namespace

std::vector<std::string> plausibility_warnings(const double* joints, std::size_t frames,
                                               const Skeleton& skel,
                                               const PlausibilityLimits& lim) {
  return warnings(joints, frames, skel, lim);
}

std::vector<std::string> plausibility_warnings(const float* joints, std::size_t frames,
                                               const Skeleton& skel,
                                               const PlausibilityLimits& lim) {
  return warnings(joints, frames, skel, lim);
}

}  // namespace h3d::converters
