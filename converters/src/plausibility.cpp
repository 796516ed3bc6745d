#include "converters/plausibility.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <vector>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define H3D_PLAUSIBILITY_AVX 1
#endif

namespace h3d::converters {

namespace {

// The joints of skeletons whose sampled frames fit the stack buffers and the vector paths.
constexpr std::size_t kMaxPlausibilityJoints = 32;

// v as printf would print it with the conversion (general: %g, fixed: %f) and the precision.
std::string printed(double v, std::chars_format f, int precision) {
  char b[400];  // %.2f of the largest double: 309 digits
  const auto r = std::to_chars(b, b + sizeof b, v, f, precision);
  return std::string(b, r.ptr);
}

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

// The sampled frames' joints (3 <= J <= kMaxPlausibilityJoints), transposed in 8 x 8 blocks:
// col[v][i] is value v (joint v / 3, coordinate v % 3) of sampled frame i; lanes past n up to the
// next multiple of 8 hold the last frame again.
__attribute__((target("avx2"))) void transpose_frames(const float* joints, std::size_t J,
                                                      std::size_t n, const std::size_t* frame_of,
                                                      float (*col)[64]) {
  const std::size_t L = 3 * J, groups = (n + 7) / 8;
  for (std::size_t g = 0; g < groups; ++g) {
    const float* rows[8];
    for (std::size_t i = 0; i < 8; ++i) rows[i] = joints + frame_of[std::min(8 * g + i, n - 1)] * L;
    __m256 c[8];
    // Blocks of 8 values; the last one ends at the row's end (overlapping the one before).
    for (std::size_t b = 0; b < L; b += 8) {
      const std::size_t at = std::min(b, L - 8);
      transpose8(rows, at, c);
      for (std::size_t v = 0; v < 8; ++v) _mm256_store_ps(&col[at + v][8 * g], c[v]);
    }
  }
}

// The exact path's squared bone lengths of float32 joints, d2[64 j + i] for bones j >= 1 (rows of
// 64, the lanes past n up to the next multiple of 4 filled too), four frames per instruction: the
// values read as the doubles they are and combined in the scalar loop's operations ((dx dx + dy dy)
// + dz dz in double): the same bits. sum[j]: the sum of bone j's n values (in some order).
// col: transpose_frames()'s.
__attribute__((target("avx2"))) void squared_lengths_avx2(const float (*col)[64], std::size_t J,
                                                          std::size_t n, const Skeleton& skel,
                                                          double* d2, double* sum) {
  for (std::size_t j = 1; j < J; ++j) {
    const float* cj = col[3 * j];
    const float* pj = col[3 * static_cast<std::size_t>(skel.parents[j])];
    __m256d acc = _mm256_setzero_pd();
    for (std::size_t o = 0; o < n; o += 4) {
      const __m256d dx = _mm256_sub_pd(_mm256_cvtps_pd(_mm_loadu_ps(cj + o)),
                                       _mm256_cvtps_pd(_mm_loadu_ps(pj + o)));
      const __m256d dy = _mm256_sub_pd(_mm256_cvtps_pd(_mm_loadu_ps(cj + 64 + o)),
                                       _mm256_cvtps_pd(_mm_loadu_ps(pj + 64 + o)));
      const __m256d dz = _mm256_sub_pd(_mm256_cvtps_pd(_mm_loadu_ps(cj + 128 + o)),
                                       _mm256_cvtps_pd(_mm_loadu_ps(pj + 128 + o)));
      const __m256d v = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
                                      _mm256_mul_pd(dz, dz));
      _mm256_storeu_pd(d2 + 64 * j + o, v);
      // Lanes past n hold the last frame again: left out of the sum.
      const int keep = n - o >= 4 ? 0xF : (1 << (n - o)) - 1;
      const __m256d m = _mm256_castsi256_pd(_mm256_set_epi64x(
          keep & 8 ? -1 : 0, keep & 4 ? -1 : 0, keep & 2 ? -1 : 0, keep & 1 ? -1 : 0));
      acc = _mm256_add_pd(acc, _mm256_and_pd(v, m));
    }
    alignas(32) double a[4];
    _mm256_store_pd(a, acc);
    sum[j] = (a[0] + a[1]) + (a[2] + a[3]);
  }
}

// How many of n values (readable up to the next multiple of 4; of 8 for the AVX-512 version) are
// below lo2 and above hi2.
__attribute__((target("avx2"))) void count_outside_avx2(const double* v, std::size_t n, double lo2,
                                                        double hi2, std::size_t& below,
                                                        std::size_t& above) {
  const __m256d lo = _mm256_set1_pd(lo2), hi = _mm256_set1_pd(hi2);
  below = above = 0;
  for (std::size_t o = 0; o < n; o += 4) {
    const __m256d x = _mm256_loadu_pd(v + o);
    const unsigned keep = n - o >= 4 ? 0xFu : (1u << (n - o)) - 1;
    below += static_cast<std::size_t>(__builtin_popcount(
        static_cast<unsigned>(_mm256_movemask_pd(_mm256_cmp_pd(x, lo, _CMP_LT_OQ))) & keep));
    above += static_cast<std::size_t>(__builtin_popcount(
        static_cast<unsigned>(_mm256_movemask_pd(_mm256_cmp_pd(x, hi, _CMP_GT_OQ))) & keep));
  }
}

// squared_lengths_avx2() and count_outside_avx2() eight doubles per instruction (the same
// operations: the same squared lengths and counts). (-Wmaybe-uninitialized: GCC 12 takes the
// undefined vectors of its own conversions for uninitialised values.)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
__attribute__((target("avx512f"))) void squared_lengths_avx512(const float (*col)[64],
                                                               std::size_t J, std::size_t n,
                                                               const Skeleton& skel, double* d2,
                                                               double* sum) {
  for (std::size_t j = 1; j < J; ++j) {
    const float* cj = col[3 * j];
    const float* pj = col[3 * static_cast<std::size_t>(skel.parents[j])];
    __m512d acc = _mm512_setzero_pd();
    for (std::size_t o = 0; o < n; o += 8) {
      const __m512d dx = _mm512_sub_pd(_mm512_cvtps_pd(_mm256_load_ps(cj + o)),
                                       _mm512_cvtps_pd(_mm256_load_ps(pj + o)));
      const __m512d dy = _mm512_sub_pd(_mm512_cvtps_pd(_mm256_load_ps(cj + 64 + o)),
                                       _mm512_cvtps_pd(_mm256_load_ps(pj + 64 + o)));
      const __m512d dz = _mm512_sub_pd(_mm512_cvtps_pd(_mm256_load_ps(cj + 128 + o)),
                                       _mm512_cvtps_pd(_mm256_load_ps(pj + 128 + o)));
      const __m512d v = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)),
                                      _mm512_mul_pd(dz, dz));
      _mm512_storeu_pd(d2 + 64 * j + o, v);
      // Lanes past n hold the last frame again: left out of the sum.
      const auto keep = static_cast<__mmask8>(n - o >= 8 ? 0xFF : (1u << (n - o)) - 1);
      acc = _mm512_mask_add_pd(acc, keep, acc, v);
    }
    sum[j] = _mm512_reduce_add_pd(acc);
  }
}

__attribute__((target("avx512f"))) void count_outside_avx512(const double* v, std::size_t n,
                                                             double lo2, double hi2,
                                                             std::size_t& below,
                                                             std::size_t& above) {
  const __m512d lo = _mm512_set1_pd(lo2), hi = _mm512_set1_pd(hi2);
  below = above = 0;
  for (std::size_t o = 0; o < n; o += 8) {
    const __m512d x = _mm512_loadu_pd(v + o);
    const unsigned keep = n - o >= 8 ? 0xFFu : (1u << (n - o)) - 1;
    below += static_cast<std::size_t>(
        __builtin_popcount(static_cast<unsigned>(_mm512_cmp_pd_mask(x, lo, _CMP_LT_OQ)) & keep));
    above += static_cast<std::size_t>(
        __builtin_popcount(static_cast<unsigned>(_mm512_cmp_pd_mask(x, hi, _CMP_GT_OQ)) & keep));
  }
}
#pragma GCC diagnostic pop

// passes_by_counting()'s bone loop for float32 joints, eight frames per instruction: the sampled
// frames' joints transposed (8 x 8 blocks) to one row of frames per value, then each bone's
// squared length in the same operations as the scalar loop ((dx dx + dy dy) + dz dz in float, no
// fused multiply-add: the same bits, the same counts). For 3 to 32 joints.
// col: transpose_frames()'s.
__attribute__((target("avx2"))) bool bones_pass_avx2(const float (*col)[64], std::size_t J,
                                                     std::size_t n, std::size_t k,
                                                     const Skeleton& skel, double tol) {
  const std::size_t groups = (n + 7) / 8;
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

// detail::limit_plausibility_vectors()'s cap.
std::atomic<int> vector_limit{2};

bool have_avx2() {
  static const bool avx2 = __builtin_cpu_supports("avx2");
  return avx2 && vector_limit.load(std::memory_order_relaxed) >= 1;
}
bool have_avx512() {
  static const bool avx512 = __builtin_cpu_supports("avx512f");
  return avx512 && vector_limit.load(std::memory_order_relaxed) >= 2;
}
#endif

template <class V>
// cols: the sampled frames transposed (transpose_frames()) where the vector path takes the clip,
// else null.
bool passes_by_counting(const V* joints, std::size_t J, std::size_t n, const std::size_t* frame_of,
                        std::size_t k, const Skeleton& skel, const PlausibilityLimits& lim,
                        const float (*cols)[64]) {
  const double tol = lim.bone_rel_error;
  if (!(tol > 0 && tol < 1)) return false;
  std::size_t root_below = 0, root_above = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double y = joints[frame_of[i] * J * 3 + 1];
    root_below += !(y >= lim.root_min);
    root_above += !(y <= lim.root_max);
  }
  if (root_below > k || root_above > n - 1 - k) return false;
#ifdef H3D_PLAUSIBILITY_AVX
  if (cols) return bones_pass_avx2(cols, J, n, k, skel, tol);
#endif
  // Bone by bone (counters in registers), in the joints' own type: float32 joints give squared
  // lengths within 4e-7 (relative) of the exact ones, inside the 1e-6 by which the bounds are
  // tightened (bone_bounds()).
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
  // The vector paths' transposed frames, made once for the counting and the exact path.
  const float(*cols)[64] = nullptr;
#ifdef H3D_PLAUSIBILITY_AVX
  alignas(32) float col[3 * kMaxPlausibilityJoints][64];
  if constexpr (sizeof(V) == 4) {
    if (J >= 3 && J <= kMaxPlausibilityJoints && have_avx2()) {
      transpose_frames(reinterpret_cast<const float*>(joints), J, n, frame_of.data(), col);
      cols = col;
    }
  }
#endif
  if (passes_by_counting(joints, J, n, frame_of.data(), k, skel, lim, cols)) return out;
  double worst = 0;
  std::size_t worst_j = 0;
  double worst_len = 0;
  // Squared lengths, rows of 64: the median of the squares is the square of the median (sqrt is
  // monotonic), so one sqrt per bone gives exactly the length sqrt would give that frame.
  constexpr std::size_t S = 64;
  // (On the stack for the skeletons the vector path takes: no allocation, no zeroing.) The bones'
  // squared lengths and their sums, and below their order and estimates.
  std::array<double, kMaxPlausibilityJoints * S> d2_stack;
  std::array<double, kMaxPlausibilityJoints> sums_stack, estimate_stack;
  std::array<std::size_t, kMaxPlausibilityJoints> order_stack;
  std::vector<double> d2_heap, sums_heap, estimate_heap;
  std::vector<std::size_t> order_heap;
  double* d2 = d2_stack.data();
  double* sums = sums_stack.data();
  double* estimate = estimate_stack.data();
  std::size_t* order = order_stack.data();
  if (J > kMaxPlausibilityJoints) {
    d2_heap.resize(J * S);
    sums_heap.resize(J);
    estimate_heap.resize(J);
    order_heap.resize(J);
    d2 = d2_heap.data();
    sums = sums_heap.data();
    estimate = estimate_heap.data();
    order = order_heap.data();
  }
  std::fill(sums, sums + J, 0.0);
  bool vectorised = false;
#ifdef H3D_PLAUSIBILITY_AVX
  // One choice for the squared lengths and their counts (the AVX-512 rows are filled, and read, up
  // to the next multiple of 8).
  const bool wide = cols && have_avx512();
  if (cols) {
    if (wide)
      squared_lengths_avx512(cols, J, n, skel, d2, sums);
    else
      squared_lengths_avx2(cols, J, n, skel, d2, sums);
    vectorised = true;
  }
#endif
  if (!vectorised) {
    for (std::size_t j = 1; j < J; ++j) {
      const std::size_t p = static_cast<std::size_t>(skel.parents[j]);
      for (std::size_t i = 0; i < n; ++i) {
        const V* a = joints + (frame(i) * J + j) * 3;
        const V* b = joints + (frame(i) * J + p) * 3;
        const double dx = double(a[0]) - double(b[0]), dy = double(a[1]) - double(b[1]),
                     dz = double(a[2]) - double(b[2]);
        d2[j * S + i] = dx * dx + dy * dy + dz * dz;
        sums[j] += d2[j * S + i];
      }
    }
  }
  // Finite sums of non-negative values: every value finite (and a sum that overflows only turns
  // the shortcuts below off).
  bool finite = true;
  for (std::size_t j = 1; j < J; ++j) {
    const double t = skel.target_lengths[j];
    finite = finite && std::isfinite(sums[j]) && t > 0 && std::isfinite(t);
  }
  // The worst bone (the first of the largest |median / target - 1|): its median, and the medians of
  // the bones that might beat it, exactly; a bone that counting shows to be strictly better than
  // the worst so far (or than the tolerance, below which no bone is reported) needs none. Bones
  // in the order of a cheap estimate (their mean squared length's), so that the worst tends to
  // come first; the bounds are tightened by 1e-9 so that a bone passing them is better by more
  // than any rounding, and the outcome (the bone, its length, the warning) is the medians'.
  const double tol = lim.bone_rel_error;
  auto strictly_better = [&](std::size_t j, double w) {
    const double t = skel.target_lengths[j];
    const double hi = t * (1 + w) * (1 - 1e-9);
    double lo = 0;
    if (w < 1)
      lo = t * (1 - w) * (1 + 1e-9);
    else if (!(w > 1 + 1e-9))
      return false;
    if (!(lo < hi)) return false;
    const double lo2 = lo * lo, hi2 = hi * hi;
    std::size_t below = 0, above = 0;
#ifdef H3D_PLAUSIBILITY_AVX
    if (vectorised) {
      if (wide)
        count_outside_avx512(d2 + j * S, n, lo2, hi2, below, above);
      else
        count_outside_avx2(d2 + j * S, n, lo2, hi2, below, above);
      return below <= k && above <= n - 1 - k;
    }
#endif
    for (std::size_t i = 0; i < n; ++i) {
      below += d2[j * S + i] < lo2;
      above += d2[j * S + i] > hi2;
    }
    return below <= k && above <= n - 1 - k;
  };
  for (std::size_t j = 1; j < J; ++j) {
    order[j - 1] = j;
    estimate[j] =
        std::fabs(std::sqrt(sums[j] / static_cast<double>(n)) / skel.target_lengths[j] - 1.0);
  }
  std::size_t* const order_end = order + (J - 1);
  if (finite)
    std::stable_sort(order, order_end,
                     [&](std::size_t x, std::size_t y) { return estimate[x] > estimate[y]; });
  for (const std::size_t* it = order; it != order_end; ++it) {
    const std::size_t j = *it;
    if (finite && strictly_better(j, (tol >= 0 && tol > worst) ? tol : worst)) continue;
    std::copy(d2 + j * S, d2 + j * S + n, lens.begin());
    const double m = std::sqrt(median());
    const double rel = std::fabs(m / skel.target_lengths[j] - 1.0);
    // As bone by bone in order: a larger one replaces, an equal one only if it comes first (and
    // NaN, which is not finite, goes in order).
    if (!(rel <= worst) || (finite && rel == worst && worst_j != 0 && j < worst_j)) {
      worst = rel;
      worst_j = j;
      worst_len = m;
    }
  }
  // The messages as printf's %.3g and %.2f would write their numbers (std::to_chars with a
  // precision is specified so), without printf's cost on every implausible clip.
  if (!(worst <= lim.bone_rel_error)) {
    const std::size_t p = static_cast<std::size_t>(skel.parents[worst_j]);
    out.push_back("implausible motion: bone " + skel.names[p] + " -> " + skel.names[worst_j] +
                  " is " + printed(worst_len, std::chars_format::general, 3) +
                  " m long (median) where the skeleton has " +
                  printed(skel.target_lengths[worst_j], std::chars_format::general, 3) +
                  " m; wrong Mean/Std pair, or features that need --denorm?");
  }
  for (std::size_t i = 0; i < n; ++i) lens[i] = joints[frame(i) * J * 3 + 1];
  const double h = median();
  if (!(h >= lim.root_min && h <= lim.root_max)) {
    out.push_back("implausible motion: median root height " +
                  printed(h, std::chars_format::general, 3) + " m is outside [" +
                  printed(lim.root_min, std::chars_format::fixed, 2) + ", " +
                  printed(lim.root_max, std::chars_format::fixed, 2) +
                  "] m; wrong Mean/Std pair, or features that need --denorm?");
  }
  return out;
}

}  // namespace

std::vector<std::string> plausibility_warnings(const double* joints, std::size_t frames,
                                               const Skeleton& skel,
                                               const PlausibilityLimits& lim) {
  return warnings(joints, frames, skel, lim);
}

namespace detail {
int limit_plausibility_vectors(int level) {
#ifdef H3D_PLAUSIBILITY_AVX
  return vector_limit.exchange(level);
#else
  (void)level;
  return 0;
#endif
}
}  // namespace detail

std::vector<std::string> plausibility_warnings(const float* joints, std::size_t frames,
                                               const Skeleton& skel,
                                               const PlausibilityLimits& lim) {
  return warnings(joints, frames, skel, lim);
}

}  // namespace h3d::converters
