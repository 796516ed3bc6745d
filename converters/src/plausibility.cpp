#include "converters/plausibility.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define H3D_PLAUSIBILITY_AVX 1
#endif

namespace h3d::converters {

namespace {

// The bounds of passes_by_counting() for one bone: its squared length in (lo2, hi2) passes.
template <class V>
struct BoneBounds {
  V lo2, hi2;
  bool ok;
};
template <class V>
BoneBounds<V> bone_bounds(const Skeleton& skel, std::size_t j, double tol) {
  const double margin = sizeof(V) == 4 ? 1e-6 : 1e-9;
  const double t = skel.target_lengths[j];
  if (!(t > 0) || !std::isfinite(t)) return {0, 0, false};
  const double lo = t * (1 - tol), hi = t * (1 + tol);
  return {static_cast<V>(lo * lo * (1 + margin)), static_cast<V>(hi * hi * (1 - margin)), true};
}

#ifdef H3D_PLAUSIBILITY_AVX
// Eight rows of 8 floats (r[0..8), each at its own address) into eight columns (c[k] holds value
// k of every row, row i in lane i).
__attribute__((target("avx2"))) inline void transpose8(const float* const* r, std::size_t col,
                                                      __m256* c) {
  const __m256 r0 = _mm256_loadu_ps(r[0] + col), r1 = _mm256_loadu_ps(r[1] + col),
               r2 = _mm256_loadu_ps(r[2] + col), r3 = _mm256_loadu_ps(r[3] + col),
               r4 = _mm256_loadu_ps(r[4] + col), r5 = _mm256_loadu_ps(r[5] + col),
               r6 = _mm256_loadu_ps(r[6] + col), r7 = _mm256_loadu_ps(r[7] + col);
  const __m256 t0 = _mm256_unpacklo_ps(r0, r1), t1 = _mm256_unpackhi_ps(r0, r1),
               t2 = _mm256_unpacklo_ps(r2, r3), t3 = _mm256_unpackhi_ps(r2, r3),
               t4 = _mm256_unpacklo_ps(r4, r5), t5 = _mm256_unpackhi_ps(r4, r5),
               t6 = _mm256_unpacklo_ps(r6, r7), t7 = _mm256_unpackhi_ps(r6, r7);
  const __m256 u0 = _mm256_shuffle_ps(t0, t2, _MM_SHUFFLE(1, 0, 1, 0)),
               u1 = _mm256_shuffle_ps(t0, t2, _MM_SHUFFLE(3, 2, 3, 2)),
               u2 = _mm256_shuffle_ps(t1, t3, _MM_SHUFFLE(1, 0, 1, 0)),
               u3 = _mm256_shuffle_ps(t1, t3, _MM_SHUFFLE(3, 2, 3, 2)),
               u4 = _mm256_shuffle_ps(t4, t6, _MM_SHUFFLE(1, 0, 1, 0)),
               u5 = _mm256_shuffle_ps(t4, t6, _MM_SHUFFLE(3, 2, 3, 2)),
               u6 = _mm256_shuffle_ps(t5, t7, _MM_SHUFFLE(1, 0, 1, 0)),
               u7 = _mm256_shuffle_ps(t5, t7, _MM_SHUFFLE(3, 2, 3, 2));
  c[0] = _mm256_permute2f128_ps(u0, u4, 0x20);
  c[1] = _mm256_permute2f128_ps(u1, u5, 0x20);
  c[2] = _mm256_permute2f128_ps(u2, u6, 0x20);
  c[3] = _mm256_permute2f128_ps(u3, u7, 0x20);
  c[4] = _mm256_permute2f128_ps(u0, u4, 0x31);
  c[5] = _mm256_permute2f128_ps(u1, u5, 0x31);
  c[6] = _mm256_permute2f128_ps(u2, u6, 0x31);
  c[7] = _mm256_permute2f128_ps(u3, u7, 0x31);
}

// passes_by_counting()'s bone loop for float32 joints, eight frames per instruction: the sampled
// frames' joints transposed (8 x 8 blocks) to one row of frames per value, then each bone's
// squared length in the same operations as the scalar loop ((dx dx + dy dy) + dz dz in float, no
// fused multiply-add: the same bits, the same counts). For 3 to 32 joints.
constexpr std::size_t kMaxVecJoints = 32;
__attribute__((target("avx2"))) bool bones_pass_avx2(const float* joints, std::size_t J,
                                                    std::size_t n, const std::size_t* frame_of,
                                                    std::size_t k, const Skeleton& skel,
                                                    double tol) {
  alignas(32) float col[3 * kMaxVecJoints][64];
  const std::size_t L = 3 * J, groups = (n + 7) / 8;
  for (std::size_t g = 0; g < groups; ++g) {
    const float* rows[8];
    for (std::size_t i = 0; i < 8; ++i)  // past n: the last frame again (its lanes do not count)
      rows[i] = joints + frame_of[std::min(8 * g + i, n - 1)] * L;
    __m256 c[8];
    // Blocks of 8 values; the last one ends at the row's end (overlapping the one before).
    for (std::size_t b = 0; b < L; b += 8) {
      const std::size_t at = std::min(b, L - 8);
      transpose8(rows, at, c);
      for (std::size_t v = 0; v < 8; ++v) _mm256_store_ps(&col[at + v][8 * g], c[v]);
    }
  }
  // The last group's lanes past n do not count.
  const unsigned last = n % 8 == 0 ? 0xFFu : (1u << (n % 8)) - 1;
  for (std::size_t j = 1; j < J; ++j) {
    const BoneBounds<float> b = bone_bounds<float>(skel, j, tol);
    if (!b.ok) return false;
    const __m256 lo2 = _mm256_set1_ps(b.lo2), hi2 = _mm256_set1_ps(b.hi2);
    const float* cj = col[3 * j];
    const float* pj = col[3 * static_cast<std::size_t>(skel.parents[j])];
    std::size_t below = 0, above = 0;
    for (std::size_t g = 0; g < groups; ++g) {
      const std::size_t o = 8 * g;
      const __m256 dx = _mm256_sub_ps(_mm256_load_ps(cj + o), _mm256_load_ps(pj + o));
      const __m256 dy = _mm256_sub_ps(_mm256_load_ps(cj + 64 + o), _mm256_load_ps(pj + 64 + o));
      const __m256 dz = _mm256_sub_ps(_mm256_load_ps(cj + 128 + o), _mm256_load_ps(pj + 128 + o));
      const __m256 d2 = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)),
                                      _mm256_mul_ps(dz, dz));
      const unsigned valid = g + 1 == groups ? last : 0xFFu;
      below += static_cast<std::size_t>(__builtin_popcount(
          static_cast<unsigned>(_mm256_movemask_ps(_mm256_cmp_ps(d2, lo2, _CMP_NGE_UQ))) & valid));
      above += static_cast<std::size_t>(__builtin_popcount(
          static_cast<unsigned>(_mm256_movemask_ps(_mm256_cmp_ps(d2, hi2, _CMP_NLE_UQ))) & valid));
    }
    if (below > k || above > n - 1 - k) return false;
  }
  return true;
}

bool have_avx2() {
  static const bool avx2 = __builtin_cpu_supports("avx2");
  return avx2;
}
#endif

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
  // tightened (bone_bounds()).
#ifdef H3D_PLAUSIBILITY_AVX
  if constexpr (sizeof(V) == 4)
    if (J >= 3 && J <= kMaxVecJoints && n >= 1 && n <= 64 && have_avx2())
      return bones_pass_avx2(joints, J, n, frame_of, k, skel, tol);
#endif
  std::array<const V*, 64> rows{};
  for (std::size_t i = 0; i < n; ++i) rows[i] = joints + frame_of[i] * J * 3;
  for (std::size_t j = 1; j < J; ++j) {
    const BoneBounds<V> b = bone_bounds<V>(skel, j, tol);
    if (!b.ok) return false;
    const std::size_t cj = j * 3, pj = static_cast<std::size_t>(skel.parents[j]) * 3;
    std::size_t below = 0, above = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const V* a = rows[i] + cj;
      const V* c = rows[i] + pj;
      const V dx = a[0] - c[0], dy = a[1] - c[1], dz = a[2] - c[2];
      const V d2 = dx * dx + dy * dy + dz * dz;
      below += !(d2 >= b.lo2);
      above += !(d2 <= b.hi2);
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
