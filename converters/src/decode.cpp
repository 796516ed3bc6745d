// Decoding (humanml3d.md, "Decoding: features -> 22 joint positions"): the root's heading and
// position integrated frame by frame, then every joint's root-relative position rotated into the
// world. The rotation of the joints is the work: on x86 with AVX it runs four values per
// instruction, with AVX-512 eight, in the same operations as the portable loop (hence the same
// bits; see rotate4(), rotate4_joints() and the AVX-512 section). The converters are compiled
// with -ffp-contract=off, so that no multiply and add is fused where the target has FMA.

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define H3D_DECODE_AVX 1
#endif

#include "converters/features.hpp"
#include "converters/src/finite.hpp"

namespace h3d::converters {

namespace {

// The rotation of a frame: x' = C x - S z + px, y' = y, z' = S x + C z + pz.
struct FrameRotation {
  double C, S, px, pz;
};

// sin and cos of the heading, in the same operations on every path (scalar and four lanes at a
// time below: the same bits): the angle reduced by the nearest multiple k of pi/2 (pi/2 in three
// parts, the first two of 33 bits, so that k * part is exact for |k| < 2^20), then the Taylor
// series of sin and cos to the 15th and 16th power on |r| <= pi/4 (truncation below 0.5 ulp),
// the quadrant k mod 4 choosing and negating. Within 2 ulp of libm's; |angle| >= 2^20 (and NaN,
// infinity) go to libm.
constexpr double kTwoOverPi = 0.6366197723675814;
constexpr double kPio2a = 1.5707963267341256, kPio2b = 6.077100506303966e-11,
                 kPio2c = 2.0222662487959506e-21;
constexpr double kSinLimit = 1048576.0;  // 2^20
constexpr double kS3 = 0.16666666666666666, kS5 = 0.008333333333333333, kS7 = 0.0001984126984126984,
                 kS9 = 2.7557319223985893e-06, kS11 = 2.505210838544172e-08,
                 kS13 = 1.6059043836821613e-10, kS15 = 7.647163731819816e-13;
constexpr double kC4 = 0.041666666666666664, kC6 = 0.001388888888888889, kC8 = 2.48015873015873e-05,
                 kC10 = 2.755731922398589e-07, kC12 = 2.08767569878681e-09,
                 kC14 = 1.1470745597729725e-11, kC16 = 4.779477332387385e-14;

void sin_cos(double a, double& s, double& c) {
  if (!(std::fabs(a) < kSinLimit)) {
    s = std::sin(a);
    c = std::cos(a);
    return;
  }
  const double k = std::nearbyint(a * kTwoOverPi);
  const double r = ((a - k * kPio2a) - k * kPio2b) - k * kPio2c;
  const double r2 = r * r;
  const double ps =
      r +
      r * r2 *
          (-kS3 + r2 * (kS5 + r2 * (-kS7 + r2 * (kS9 + r2 * (-kS11 + r2 * (kS13 - r2 * kS15))))));
  const double pc =
      (1.0 - 0.5 * r2) +
      r2 * r2 *
          (kC4 + r2 * (-kC6 + r2 * (kC8 + r2 * (-kC10 + r2 * (kC12 + r2 * (-kC14 + r2 * kC16))))));
  const int q = static_cast<int>(k) & 3;
  const double sa = (q & 1) ? pc : ps, ca = (q & 1) ? ps : pc;
  s = (q & 2) ? -sa : sa;
  c = ((q + 1) & 2) ? -ca : ca;
}

// Rotates n joints (3n values) of `ric` into `o`, each value read as the double it is exactly.
template <class F, class O>
void rotate_portable(const F* ric, std::size_t n, const FrameRotation& r, O* o) {
  for (std::size_t j = 0; j < n; ++j) {
    const double x = ric[3 * j], y = ric[3 * j + 1], z = ric[3 * j + 2];
    o[3 * j] = static_cast<O>(r.C * x - r.S * z + r.px);
    o[3 * j + 1] = static_cast<O>(y);
    o[3 * j + 2] = static_cast<O>(r.S * x + r.C * z + r.pz);
  }
}

#ifdef H3D_DECODE_AVX
template <class F>
__attribute__((target("avx"))) inline __m256d load4(const F* p) {
  if constexpr (sizeof(F) == 4)
    return _mm256_cvtps_pd(_mm_loadu_ps(p));
  else
    return _mm256_loadu_pd(p);
}

template <class O>
__attribute__((target("avx"))) inline void store4(O* p, __m256d v) {
  if constexpr (sizeof(O) == 4)
    _mm_storeu_ps(p, _mm256_cvtpd_ps(v));
  else
    _mm256_storeu_pd(p, v);
}

__attribute__((target("avx"))) inline __m256d mul(__m256d u, __m256d v) {
  return _mm256_mul_pd(u, v);
}
__attribute__((target("avx"))) inline __m256d add(__m256d u, __m256d v) {
  return _mm256_add_pd(u, v);
}
__attribute__((target("avx"))) inline __m256d sub(__m256d u, __m256d v) {
  return _mm256_sub_pd(u, v);
}
__attribute__((target("avx"))) inline __m256d k1(double v) {
  return _mm256_set1_pd(v);
}
// Integer lanes 0 or not -> 64-bit lanes all zero or all one.
__attribute__((target("avx"))) inline __m256d lanes(__m128i bits) {
  return _mm256_cmp_pd(_mm256_cvtepi32_pd(bits), _mm256_setzero_pd(), _CMP_NEQ_OQ);
}

// sin_cos() of four angles, lane by lane the same operations.
__attribute__((target("avx"))) void sin_cos4(const double* a, double* s, double* c) {
  const __m256d x = _mm256_loadu_pd(a);
  const __m256d lim = _mm256_set1_pd(kSinLimit);
  const __m256d ax = _mm256_andnot_pd(_mm256_set1_pd(-0.0), x);
  if (_mm256_movemask_pd(_mm256_cmp_pd(ax, lim, _CMP_LT_OQ)) != 0xF) {
    for (int i = 0; i < 4; ++i) sin_cos(a[i], s[i], c[i]);
    return;
  }
  const __m256d k =
      _mm256_round_pd(mul(x, k1(kTwoOverPi)), _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  const __m256d r = sub(sub(sub(x, mul(k, k1(kPio2a))), mul(k, k1(kPio2b))), mul(k, k1(kPio2c)));
  const __m256d r2 = mul(r, r);
  // -kS3 + ... as in sin_cos(): a + (-b) is a - b exactly, so negated constants stand for minus.
  __m256d ps = sub(k1(kS13), mul(r2, k1(kS15)));
  ps = add(k1(-kS11), mul(r2, ps));
  ps = add(k1(kS9), mul(r2, ps));
  ps = add(k1(-kS7), mul(r2, ps));
  ps = add(k1(kS5), mul(r2, ps));
  ps = add(k1(-kS3), mul(r2, ps));
  ps = add(r, mul(mul(r, r2), ps));
  __m256d pc = add(k1(-kC14), mul(r2, k1(kC16)));
  pc = add(k1(kC12), mul(r2, pc));
  pc = add(k1(-kC10), mul(r2, pc));
  pc = add(k1(kC8), mul(r2, pc));
  pc = add(k1(-kC6), mul(r2, pc));
  pc = add(k1(kC4), mul(r2, pc));
  pc = add(sub(k1(1.0), mul(k1(0.5), r2)), mul(mul(r2, r2), pc));
  const __m128i q = _mm256_cvtpd_epi32(k);  // k is whole: exact
  const __m256d swap = lanes(_mm_and_si128(q, _mm_set1_epi32(1)));
  const __m256d neg_s = lanes(_mm_and_si128(q, _mm_set1_epi32(2)));
  const __m256d neg_c =
      lanes(_mm_and_si128(_mm_add_epi32(q, _mm_set1_epi32(1)), _mm_set1_epi32(2)));
  const __m256d sa = _mm256_blendv_pd(ps, pc, swap), ca = _mm256_blendv_pd(pc, ps, swap);
  const __m256d sign = _mm256_set1_pd(-0.0);
  _mm256_storeu_pd(s, _mm256_xor_pd(sa, _mm256_and_pd(neg_s, sign)));
  _mm256_storeu_pd(c, _mm256_xor_pd(ca, _mm256_and_pd(neg_c, sign)));
}

// Four values of the interleaved (x, y, z) layout at a time, k0 = 0, 4, 8, ...: lane k's partner
// is its joint's z (k + 2) where k is an x, its x (k - 2) where k is a z, so
//   out = C v + s S partner + P,  s = -1 for x lanes, +1 for z lanes, P = px or pz,
// and y lanes keep v (a blend, so that -0 stays -0). C x + (-S) z is C x - S z exactly and
// C z + S x is S x + C z (IEEE addition commutes), and AVX without FMA contracts nothing, so
// every value has the bits of rotate_portable(). The k - 2 and k + 2 loads stay inside the
// feature row (ric starts at column 4 and is followed by the rotations).
template <int kZLanes, int kYLanes, class F, class O>
__attribute__((target("avx"))) inline void rotate4(const F* v, __m256d C, __m256d sS, __m256d P,
                                                   O* o) {
  const __m256d x = load4(v);
  const __m256d partner = _mm256_blend_pd(load4(v + 2), load4(v - 2), kZLanes);
  const __m256d r =
      _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(C, x), _mm256_mul_pd(sS, partner)), P);
  store4(o, _mm256_blend_pd(r, x, kYLanes));
}

// Four joints' x and z lanes rotated in double as rotate_portable() does (the same operations in
// the same order: the same bits) and rounded to float32.
struct RotatedXZ {
  __m128 x, z;
};
__attribute__((target("avx"))) inline RotatedXZ rotate_xz(__m256d x, __m256d z, __m256d C,
                                                          __m256d S, __m256d px, __m256d pz) {
  return {
      _mm256_cvtpd_ps(_mm256_add_pd(_mm256_sub_pd(_mm256_mul_pd(C, x), _mm256_mul_pd(S, z)), px)),
      _mm256_cvtpd_ps(_mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(S, x), _mm256_mul_pd(C, z)), pz))};
}

// Stores four joints (12 float32 values x y z ...): the rotated x and z put back around the y
// values, which ya holds in lane 1, yb in lanes 0 and 3, yc in lane 2 (the lanes of the y values
// in the three 4-value blocks x0 y0 z0 x1 | y1 z1 x2 y2 | z2 x3 y3 z3).
__attribute__((target("avx"))) inline void store_joints(const RotatedXZ& r, __m128 ya, __m128 yb,
                                                        __m128 yc, float* o) {
  const __m128 lo = _mm_unpacklo_ps(r.x, r.z);  // x0 z0 x1 z1
  const __m128 hi = _mm_unpackhi_ps(r.z, r.x);  // z2 x2 z3 x3
  _mm_storeu_ps(o, _mm_blend_ps(_mm_permute_ps(lo, _MM_SHUFFLE(2, 1, 0, 0)), ya, 0b0010));
  _mm_storeu_ps(o + 4, _mm_blend_ps(yb, _mm_shuffle_ps(r.z, r.x, _MM_SHUFFLE(2, 2, 1, 1)), 0b0110));
  _mm_storeu_ps(o + 8, _mm_blend_ps(_mm_permute_ps(hi, _MM_SHUFFLE(2, 0, 3, 0)), yc, 0b0100));
}

// Float32 features into float32 joints, four joints (12 values) at a time: their x and z gathered
// into lanes by shuffles, rotated, and put back around the y values (copied as they are). Fewer
// operations than rotate4(), whose y lanes are computed for nothing. (Float64 features go through
// rotate4(): for them a version of this one, pairs of values shuffled into lanes, was 12% slower.)
__attribute__((target("avx"))) inline void rotate4_joints(const float* v, __m256d C, __m256d S,
                                                          __m256d px, __m256d pz, float* o) {
  const __m128 a = _mm_loadu_ps(v), b = _mm_loadu_ps(v + 4), c = _mm_loadu_ps(v + 8);
  // a = x0 y0 z0 x1, b = y1 z1 x2 y2, c = z2 x3 y3 z3
  const __m128 x012 = _mm_shuffle_ps(a, b, _MM_SHUFFLE(2, 2, 3, 0));  // x0 x1 x2 x2
  const __m128 X = _mm_blend_ps(x012, _mm_permute_ps(c, _MM_SHUFFLE(1, 1, 1, 1)), 0b1000);
  const __m128 z01 = _mm_shuffle_ps(a, b, _MM_SHUFFLE(1, 1, 2, 2));    // z0 z0 z1 z1
  const __m128 z23 = _mm_shuffle_ps(c, c, _MM_SHUFFLE(3, 3, 0, 0));    // z2 z2 z3 z3
  const __m128 Z = _mm_shuffle_ps(z01, z23, _MM_SHUFFLE(2, 0, 2, 0));  // z0 z1 z2 z3
  store_joints(rotate_xz(_mm256_cvtps_pd(X), _mm256_cvtps_pd(Z), C, S, px, pz), a, b, c, o);
}

// The finite check of one feature row, a filter run inside the row's rotation while the row is in
// the cache (measured, the two still take the sum of their times): the sum of the row's values
// (`d` >= 32 / sizeof(F) of them, in eight sums; the last vector overlapping the one before where
// d is not a multiple of the lanes) is NaN or infinite if one value is, and finite sums of finite
// values stay finite unless they overflow, which only sends the clip to the exact check. One
// addition per vector (reading memory), in chains as long as a row. (One body for both types,
// through overloads, was measured 25% slower than these two.)
template <class F>
__attribute__((target("avx"))) inline __m256d row_sum(const F* row, std::size_t d) {
  if constexpr (sizeof(F) == 8) {
    std::size_t k = 0;
    __m256d a[8];
    for (int u = 0; u < 8; ++u) a[u] = _mm256_setzero_pd();
    for (; k + 32 <= d; k += 32)
      for (int u = 0; u < 8; ++u) a[u] = _mm256_add_pd(a[u], _mm256_loadu_pd(row + k + 4 * u));
    for (int u = 0; k + 4 <= d; k += 4, ++u) a[u] = _mm256_add_pd(a[u], _mm256_loadu_pd(row + k));
    if (k < d) a[7] = _mm256_add_pd(a[7], _mm256_loadu_pd(row + d - 4));
    return _mm256_add_pd(_mm256_add_pd(_mm256_add_pd(a[0], a[1]), _mm256_add_pd(a[2], a[3])),
                         _mm256_add_pd(_mm256_add_pd(a[4], a[5]), _mm256_add_pd(a[6], a[7])));
  } else {
    std::size_t k = 0;
    __m256 a[8];
    for (int u = 0; u < 8; ++u) a[u] = _mm256_setzero_ps();
    for (; k + 64 <= d; k += 64)
      for (int u = 0; u < 8; ++u) a[u] = _mm256_add_ps(a[u], _mm256_loadu_ps(row + k + 8 * u));
    for (int u = 0; k + 8 <= d; k += 8, ++u) a[u] = _mm256_add_ps(a[u], _mm256_loadu_ps(row + k));
    if (k < d) a[7] = _mm256_add_ps(a[7], _mm256_loadu_ps(row + d - 8));
    return _mm256_castps_pd(
        _mm256_add_ps(_mm256_add_ps(_mm256_add_ps(a[0], a[1]), _mm256_add_ps(a[2], a[3])),
                      _mm256_add_ps(_mm256_add_ps(a[4], a[5]), _mm256_add_ps(a[6], a[7]))));
  }
}

// The sums of row_sum() added lane by lane (float lanes for float32 features).
template <class F>
__attribute__((target("avx"))) inline __m256d add_sums(__m256d a, __m256d b) {
  if constexpr (sizeof(F) == 8)
    return _mm256_add_pd(a, b);
  else
    return _mm256_castps_pd(_mm256_add_ps(_mm256_castpd_ps(a), _mm256_castpd_ps(b)));
}

// Whether every lane of the sums is finite: |x| < infinity is false for NaN and infinity.
template <class F>
__attribute__((target("avx"))) inline bool sums_finite(__m256d a) {
  if constexpr (sizeof(F) == 8) {
    const __m256d m = _mm256_andnot_pd(_mm256_set1_pd(-0.0), a);
    return _mm256_movemask_pd(_mm256_cmp_pd(m, _mm256_set1_pd(HUGE_VAL), _CMP_LT_OQ)) == 0xF;
  } else {
    const __m256 m = _mm256_andnot_ps(_mm256_set1_ps(-0.0f), _mm256_castpd_ps(a));
    return _mm256_movemask_ps(_mm256_cmp_ps(m, _mm256_set1_ps(HUGE_VALF), _CMP_LT_OQ)) == 0xFF;
  }
}

// Rotates the joints of n frames (features rows `stride` apart, ric at column 4 of each; joints
// rows `out_stride` apart, from joint 1), frame i by rot[i]. kCheck: each frame's whole feature
// row goes through row_sum() on the way; returns false if a sum is not finite (a value is not, or
// the sum overflowed: the caller checks the values; the joints are garbage if one is not).
template <bool kCheck, class F, class O>
__attribute__((target("avx"))) bool rotate_frames_avx(const F* ric, std::size_t stride,
                                                      std::size_t frames, std::size_t n,
                                                      const FrameRotation* rot, O* o,
                                                      std::size_t out_stride) {
  __m256d acc = _mm256_setzero_pd();
  for (std::size_t i = 0; i < frames; ++i, ric += stride, o += out_stride) {
    if constexpr (kCheck) acc = add_sums<F>(acc, row_sum(ric - 4, stride));
    const FrameRotation& r = rot[i];
    const __m256d C = _mm256_set1_pd(r.C);
    std::size_t j = 0;
    if constexpr (sizeof(O) == 4 && sizeof(F) == 4) {
      const __m256d S = _mm256_set1_pd(r.S), px = _mm256_set1_pd(r.px), pz = _mm256_set1_pd(r.pz);
      for (; j + 4 <= n; j += 4) rotate4_joints(ric + 3 * j, C, S, px, pz, o + 3 * j);
    } else {
      // Lanes of the three 4-value blocks of 4 joints: (x y z x) (y z x y) (z x y z).
      const __m256d s0 = _mm256_setr_pd(-r.S, 0, r.S, -r.S),
                    p0 = _mm256_setr_pd(r.px, 0, r.pz, r.px);
      const __m256d s1 = _mm256_setr_pd(0, r.S, -r.S, 0), p1 = _mm256_setr_pd(0, r.pz, r.px, 0);
      const __m256d s2 = _mm256_setr_pd(r.S, -r.S, 0, r.S),
                    p2 = _mm256_setr_pd(r.pz, r.px, 0, r.pz);
      for (; j + 4 <= n; j += 4) {
        const F* v = ric + 3 * j;
        O* w = o + 3 * j;
        rotate4<0b0100, 0b0010>(v, C, s0, p0, w);
        rotate4<0b0010, 0b1001>(v + 4, C, s1, p1, w + 4);
        rotate4<0b1001, 0b0100>(v + 8, C, s2, p2, w + 8);
      }
    }
    rotate_portable(ric + 3 * j, n - j, r, o + 3 * j);
  }
  return !kCheck || sums_finite<F>(acc);
}

// The AVX-512 path, the same operations as the portable loops (the same bits): into float32
// joints, eight joints per instruction by permutes (rotate8_joints(), masked for a row's last
// joints); into double joints, rotate8() (rotate4() over eight lanes), the leftover joints four at
// a time and then one by one; the finite check's sums over whole aligned 64-byte chunks
// (chunk_sums512()); the headings' sines and cosines and the frames' displacements eight frames
// per instruction (sin_cos8(), displacements8()). (-Wpsabi: these pass 512-bit vectors between
// functions of this file, all compiled for AVX-512; -Wmaybe-uninitialized: GCC 12 takes the
// undefined vectors of its own casts and conversions for uninitialised values.)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
template <class F>
__attribute__((target("avx512f"))) inline __m512d load8(const F* p) {
  if constexpr (sizeof(F) == 4)
    return _mm512_cvtps_pd(_mm256_loadu_ps(p));
  else
    return _mm512_loadu_pd(p);
}

template <class O>
__attribute__((target("avx512f"))) inline void store8(O* p, __m512d v) {
  if constexpr (sizeof(O) == 4)
    _mm256_storeu_ps(p, _mm512_cvtpd_ps(v));
  else
    _mm512_storeu_pd(p, v);
}

// Eight values of the interleaved layout, k0 = 0, 8, 16, ... (rotate4()'s rule: x lanes take the
// z two lanes on, z lanes the x two lanes back, y lanes keep v; masks bit i = lane i).
template <__mmask8 kZLanes, __mmask8 kYLanes, class F, class O>
__attribute__((target("avx512f"))) inline void rotate8(const F* v, __m512d C, __m512d sS, __m512d P,
                                                       O* o) {
  const __m512d x = load8(v);
  const __m512d partner = _mm512_mask_blend_pd(kZLanes, load8(v + 2), load8(v - 2));
  const __m512d r =
      _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(C, x), _mm512_mul_pd(sS, partner)), P);
  store8(o, _mm512_mask_blend_pd(kYLanes, r, x));
}

// acc + the 64 bytes at p, in lanes of F.
template <class F>
__attribute__((target("avx512f"))) inline __m512d add(__m512d acc, const F* p) {
  if constexpr (sizeof(F) == 8)
    return _mm512_add_pd(acc, _mm512_loadu_pd(p));
  else
    return _mm512_castps_pd(_mm512_add_ps(_mm512_castpd_ps(acc), _mm512_loadu_ps(p)));
}

// m <= 8 joints (3m values x y z ...) into float32 joints, their x and z (and, from double, y)
// gathered into lanes by permutes, rotated in double as rotate_portable() does (the same
// operations: the same bits), rounded, and permuted back around the y values; masked loads and
// stores for m < 8. Half the operations of rotate8() three times.
struct Rot8 {
  __m512d C, S, px, pz;
};
__attribute__((target("avx512f"))) inline __m512 rotated_xz(__m512d x, __m512d z, const Rot8& r) {
  const __m256 xr = _mm512_cvtpd_ps(
      _mm512_add_pd(_mm512_sub_pd(_mm512_mul_pd(r.C, x), _mm512_mul_pd(r.S, z)), r.px));
  const __m256 zr = _mm512_cvtpd_ps(
      _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(r.S, x), _mm512_mul_pd(r.C, z)), r.pz));
  return _mm512_castpd_ps(_mm512_insertf64x4(_mm512_castpd256_pd512(_mm256_castps_pd(xr)),
                                             _mm256_castps_pd(zr), 1));  // x'0..7 z'0..7
}

// Where value p (0..23) of 8 joints comes from in [x'0..7 z'0..7 | y0..7]: x (p % 3 == 0) lane
// p / 3, z lane 8 + p / 3, y lane 16 + p / 3.
constexpr int src_lane(int p) {
  return p % 3 == 0 ? p / 3 : p % 3 == 2 ? 8 + p / 3 : 16 + p / 3;
}
constexpr __mmask16 kNotY16 = 0xFFFF & ~(1 << 1 | 1 << 4 | 1 << 7 | 1 << 10 | 1 << 13);
constexpr __mmask16 kNotY8 = 0xFF & ~(1 << 0 | 1 << 3 | 1 << 6);  // values 16..23

__attribute__((target("avx512f"))) inline __mmask16 first_lanes(std::size_t k) {
  return static_cast<__mmask16>(k >= 16 ? 0xFFFF : (1u << k) - 1);
}

inline __mmask8 first_lanes8(std::size_t k) {
  return static_cast<__mmask8>(k >= 8 ? 0xFF : (1u << k) - 1);
}

__attribute__((target("avx512f"))) inline void rotate8_joints(const float* v, std::size_t m,
                                                              const Rot8& r, float* o) {
  const __mmask16 ma = first_lanes(3 * m), mb = first_lanes(3 * m > 16 ? 3 * m - 16 : 0);
  const __m512 a = _mm512_maskz_loadu_ps(ma, v), b = _mm512_maskz_loadu_ps(mb, v + 16);
  // Values 16..23 are b's lanes 0..7, index 16 + k in the pair (a, b): index = value.
  const __m512i ix = _mm512_setr_epi32(0, 3, 6, 9, 12, 15, 18, 21, 0, 0, 0, 0, 0, 0, 0, 0);
  const __m512i iz = _mm512_setr_epi32(2, 5, 8, 11, 14, 17, 20, 23, 0, 0, 0, 0, 0, 0, 0, 0);
  const __m512 x = _mm512_permutex2var_ps(a, ix, b), z = _mm512_permutex2var_ps(a, iz, b);
  const __m512 xz = rotated_xz(_mm512_cvtps_pd(_mm512_castps512_ps256(x)),
                               _mm512_cvtps_pd(_mm512_castps512_ps256(z)), r);
  const __m512i i0 = _mm512_setr_epi32(src_lane(0), 0, src_lane(2), src_lane(3), 0, src_lane(5),
                                       src_lane(6), 0, src_lane(8), src_lane(9), 0, src_lane(11),
                                       src_lane(12), 0, src_lane(14), src_lane(15));
  const __m512i i1 = _mm512_setr_epi32(0, src_lane(17), src_lane(18), 0, src_lane(20), src_lane(21),
                                       0, src_lane(23), 0, 0, 0, 0, 0, 0, 0, 0);
  _mm512_mask_storeu_ps(o, ma, _mm512_mask_permutexvar_ps(a, kNotY16, i0, xz));
  _mm512_mask_storeu_ps(o + 16, mb, _mm512_mask_permutexvar_ps(b, kNotY8, i1, xz));
}

__attribute__((target("avx512f"))) inline void rotate8_joints(const double* v, std::size_t m,
                                                              const Rot8& r, float* o) {
  const std::size_t k = 3 * m;
  const __mmask8 ma = first_lanes8(k), mb = first_lanes8(k > 8 ? k - 8 : 0),
                 mc = first_lanes8(k > 16 ? k - 16 : 0);
  const __m512d a = _mm512_maskz_loadu_pd(ma, v), b = _mm512_maskz_loadu_pd(mb, v + 8),
                c = _mm512_maskz_loadu_pd(mc, v + 16);
  // Value p is lane p of (a, b) for p < 16, lane p - 16 of c.
  const __m512d x = _mm512_mask_permutexvar_pd(
      _mm512_permutex2var_pd(a, _mm512_setr_epi64(0, 3, 6, 9, 12, 15, 0, 0), b), 0xC0,
      _mm512_setr_epi64(0, 0, 0, 0, 0, 0, 2, 5), c);
  const __m512d z = _mm512_mask_permutexvar_pd(
      _mm512_permutex2var_pd(a, _mm512_setr_epi64(2, 5, 8, 11, 14, 0, 0, 0), b), 0xE0,
      _mm512_setr_epi64(0, 0, 0, 0, 0, 1, 4, 7), c);
  const __m512d y = _mm512_mask_permutexvar_pd(
      _mm512_permutex2var_pd(a, _mm512_setr_epi64(1, 4, 7, 10, 13, 0, 0, 0), b), 0xE0,
      _mm512_setr_epi64(0, 0, 0, 0, 0, 0, 3, 6), c);
  const __m512 xz = rotated_xz(x, z, r);
  const __m512 yf = _mm512_castps256_ps512(_mm512_cvtpd_ps(y));
  const __m512i i0 = _mm512_setr_epi32(src_lane(0), src_lane(1), src_lane(2), src_lane(3),
                                       src_lane(4), src_lane(5), src_lane(6), src_lane(7),
                                       src_lane(8), src_lane(9), src_lane(10), src_lane(11),
                                       src_lane(12), src_lane(13), src_lane(14), src_lane(15));
  const __m512i i1 =
      _mm512_setr_epi32(src_lane(16), src_lane(17), src_lane(18), src_lane(19), src_lane(20),
                        src_lane(21), src_lane(22), src_lane(23), 0, 0, 0, 0, 0, 0, 0, 0);
  _mm512_mask_storeu_ps(o, first_lanes(k), _mm512_permutex2var_ps(xz, i0, yf));
  _mm512_mask_storeu_ps(o + 16, first_lanes(k > 16 ? k - 16 : 0),
                        _mm512_permutex2var_ps(xz, i1, yf));
}

// The finite check's sums (see row_sum()) over a block of rows, with loads of whole, aligned
// 64-byte chunks (a load across two cache lines costs two): row by row, the chunks that start in
// [from, to) and end by `end` (the block's end) go into the four sums `a`. The block's first and
// last 64 bytes, which the chunks may miss, are added by the caller.
template <class F>
__attribute__((target("avx512f"))) inline void chunk_sums512(const F* from, const F* to,
                                                             const F* end, __m512d (&a)[4]) {
  const std::uintptr_t last = reinterpret_cast<std::uintptr_t>(end) - 64;  // chunks start <= last
  std::uintptr_t p = (reinterpret_cast<std::uintptr_t>(from) + 63) & ~std::uintptr_t{63};
  const std::uintptr_t stop = std::min(reinterpret_cast<std::uintptr_t>(to), last + 1);
  for (; p + 192 < stop; p += 256)
    for (int u = 0; u < 4; ++u) a[u] = add(a[u], reinterpret_cast<const F*>(p + 64 * u));
  for (; p < stop; p += 64) a[0] = add(a[0], reinterpret_cast<const F*>(p));
}

template <class F>
__attribute__((target("avx512f"))) inline bool sums_finite512(__m512d a) {
  if constexpr (sizeof(F) == 8)
    return _mm512_cmp_pd_mask(_mm512_abs_pd(a), _mm512_set1_pd(HUGE_VAL), _CMP_LT_OQ) == 0xFF;
  else
    return _mm512_cmp_ps_mask(_mm512_abs_ps(_mm512_castpd_ps(a)), _mm512_set1_ps(HUGE_VALF),
                              _CMP_LT_OQ) == 0xFFFF;
}

template <bool kCheck, class F, class O>
__attribute__((target("avx512f"))) bool rotate_frames_avx512(const F* ric, std::size_t stride,
                                                             std::size_t frames, std::size_t n,
                                                             const FrameRotation* rot, O* o,
                                                             std::size_t out_stride) {
  __m512d acc[4];
  const F* const end = ric - 4 + frames * stride;
  if constexpr (kCheck) {
    acc[0] = add(_mm512_setzero_pd(), ric - 4);
    acc[1] = add(_mm512_setzero_pd(), end - 64 / sizeof(F));
    acc[2] = acc[3] = _mm512_setzero_pd();
  }
  for (std::size_t i = 0; i < frames; ++i, ric += stride, o += out_stride) {
    if constexpr (kCheck) chunk_sums512(ric - 4, ric - 4 + stride, end, acc);
    const FrameRotation& r = rot[i];
    const __m512d C = _mm512_set1_pd(r.C);
    const double S = r.S, X = r.px, Z = r.pz;
    // Lanes of the three 8-value blocks of 8 joints: (x y z x y z x y) (z x y z x y z x)
    // (y z x y z x y z).
    const __m512d s0 = _mm512_setr_pd(-S, 0, S, -S, 0, S, -S, 0),
                  p0 = _mm512_setr_pd(X, 0, Z, X, 0, Z, X, 0);
    const __m512d s1 = _mm512_setr_pd(S, -S, 0, S, -S, 0, S, -S),
                  p1 = _mm512_setr_pd(Z, X, 0, Z, X, 0, Z, X);
    const __m512d s2 = _mm512_setr_pd(0, S, -S, 0, S, -S, 0, S),
                  p2 = _mm512_setr_pd(0, Z, X, 0, Z, X, 0, Z);
    std::size_t j = 0;
    if constexpr (sizeof(O) == 4) {
      const Rot8 r8{C, _mm512_set1_pd(S), _mm512_set1_pd(X), _mm512_set1_pd(Z)};
      for (; j < n; j += 8)
        rotate8_joints(ric + 3 * j, std::min<std::size_t>(8, n - j), r8, o + 3 * j);
      continue;
    }
    for (; j + 8 <= n; j += 8) {
      const F* v = ric + 3 * j;
      O* w = o + 3 * j;
      rotate8<0x24, 0x92>(v, C, s0, p0, w);
      rotate8<0x49, 0x24>(v + 8, C, s1, p1, w + 8);
      rotate8<0x92, 0x49>(v + 16, C, s2, p2, w + 16);
    }
    if (j + 4 <= n) {
      const __m256d C4 = _mm256_set1_pd(r.C);
      if constexpr (sizeof(O) == 4 && sizeof(F) == 4) {
        rotate4_joints(ric + 3 * j, C4, _mm256_set1_pd(S), _mm256_set1_pd(X), _mm256_set1_pd(Z),
                       o + 3 * j);
      } else {
        const F* v = ric + 3 * j;
        O* w = o + 3 * j;
        rotate4<0b0100, 0b0010>(v, C4, _mm256_setr_pd(-S, 0, S, -S), _mm256_setr_pd(X, 0, Z, X), w);
        rotate4<0b0010, 0b1001>(v + 4, C4, _mm256_setr_pd(0, S, -S, 0), _mm256_setr_pd(0, Z, X, 0),
                                w + 4);
        rotate4<0b1001, 0b0100>(v + 8, C4, _mm256_setr_pd(S, -S, 0, S), _mm256_setr_pd(Z, X, 0, Z),
                                w + 8);
      }
      j += 4;
    }
    rotate_portable(ric + 3 * j, n - j, r, o + 3 * j);
  }
  if constexpr (!kCheck) return true;
  if constexpr (sizeof(F) == 8)
    return sums_finite512<F>(
        _mm512_add_pd(_mm512_add_pd(acc[0], acc[1]), _mm512_add_pd(acc[2], acc[3])));
  else
    return sums_finite512<F>(_mm512_castps_pd(
        _mm512_add_ps(_mm512_add_ps(_mm512_castpd_ps(acc[0]), _mm512_castpd_ps(acc[1])),
                      _mm512_add_ps(_mm512_castpd_ps(acc[2]), _mm512_castpd_ps(acc[3])))));
}
// sin_cos() of eight angles, lane by lane the same operations (sin_cos4() over eight lanes).
__attribute__((target("avx512f"))) void sin_cos8(const double* a, double* s, double* c) {
  const __m512d x = _mm512_loadu_pd(a);
  if (_mm512_cmp_pd_mask(_mm512_abs_pd(x), _mm512_set1_pd(kSinLimit), _CMP_LT_OQ) != 0xFF) {
    for (int i = 0; i < 8; ++i) sin_cos(a[i], s[i], c[i]);
    return;
  }
  const __m512d k = _mm512_roundscale_pd(_mm512_mul_pd(x, _mm512_set1_pd(kTwoOverPi)),
                                         _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  const __m512d r =
      _mm512_sub_pd(_mm512_sub_pd(_mm512_sub_pd(x, _mm512_mul_pd(k, _mm512_set1_pd(kPio2a))),
                                  _mm512_mul_pd(k, _mm512_set1_pd(kPio2b))),
                    _mm512_mul_pd(k, _mm512_set1_pd(kPio2c)));
  const __m512d r2 = _mm512_mul_pd(r, r);
  // Horner steps p = a + r2 * p, in sin_cos()'s order.
  const double ks[] = {-kS11, kS9, -kS7, kS5, -kS3};
  __m512d ps = _mm512_sub_pd(_mm512_set1_pd(kS13), _mm512_mul_pd(r2, _mm512_set1_pd(kS15)));
  for (double v : ks) ps = _mm512_add_pd(_mm512_set1_pd(v), _mm512_mul_pd(r2, ps));
  ps = _mm512_add_pd(r, _mm512_mul_pd(_mm512_mul_pd(r, r2), ps));
  const double kc[] = {kC12, -kC10, kC8, -kC6, kC4};
  __m512d pc = _mm512_add_pd(_mm512_set1_pd(-kC14), _mm512_mul_pd(r2, _mm512_set1_pd(kC16)));
  for (double v : kc) pc = _mm512_add_pd(_mm512_set1_pd(v), _mm512_mul_pd(r2, pc));
  pc = _mm512_add_pd(_mm512_sub_pd(_mm512_set1_pd(1.0), _mm512_mul_pd(_mm512_set1_pd(0.5), r2)),
                     _mm512_mul_pd(_mm512_mul_pd(r2, r2), pc));
  // k is whole: exact; the quadrant's bits as lane masks (lanes 8-15 of q are not used).
  const __m512i q = _mm512_castsi256_si512(_mm512_cvtpd_epi32(k));
  const __m512i one = _mm512_set1_epi32(1), two = _mm512_set1_epi32(2);
  const auto swap = static_cast<__mmask8>(_mm512_test_epi32_mask(q, one));
  const auto neg_s = static_cast<__mmask8>(_mm512_test_epi32_mask(q, two));
  const auto neg_c = static_cast<__mmask8>(_mm512_test_epi32_mask(_mm512_add_epi32(q, one), two));
  const __m512d sa = _mm512_mask_blend_pd(swap, ps, pc), ca = _mm512_mask_blend_pd(swap, pc, ps);
  const __m512i sign = _mm512_set1_epi64(static_cast<long long>(0x8000000000000000ULL));
  _mm512_storeu_pd(s, _mm512_castsi512_pd(_mm512_mask_xor_epi64(_mm512_castpd_si512(sa), neg_s,
                                                                _mm512_castpd_si512(sa), sign)));
  _mm512_storeu_pd(c, _mm512_castsi512_pd(_mm512_mask_xor_epi64(_mm512_castpd_si512(ca), neg_c,
                                                                _mm512_castpd_si512(ca), sign)));
}

// C, S and the root's displacements (dx, dz) of a block of n <= 16 frames from their headings'
// sines and cosines, eight frames per instruction: decode_impl()'s scalar loop in the same
// operations (the same bits); decode_impl() adds the displacements in order.
template <class F>
__attribute__((target("avx512f"))) void displacements8(const F* f, std::size_t D, std::size_t t0,
                                                       std::size_t n, const double* sines,
                                                       const double* cosines, double* C, double* S,
                                                       double* dx, double* dz) {
  alignas(64) double vx[16], vz[16];
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t t = t0 + i;
    vx[i] = t > 0 ? static_cast<double>(f[(t - 1) * D + 1]) : 0.0;
    vz[i] = t > 0 ? static_cast<double>(f[(t - 1) * D + 2]) : 0.0;
  }
  for (std::size_t i = 0; i < n; i += 8) {
    const __mmask8 m = first_lanes8(n - i);
    const __m512d s = _mm512_maskz_loadu_pd(m, sines + i),
                  c = _mm512_maskz_loadu_pd(m, cosines + i);
    const __m512d two = _mm512_set1_pd(2.0);
    const __m512d Cv = _mm512_sub_pd(_mm512_set1_pd(1.0), _mm512_mul_pd(_mm512_mul_pd(two, s), s));
    const __m512d Sv = _mm512_mul_pd(_mm512_mul_pd(two, c), s);
    const __m512d x = _mm512_load_pd(vx + i), z = _mm512_load_pd(vz + i);
    _mm512_mask_storeu_pd(C + i, m, Cv);
    _mm512_mask_storeu_pd(S + i, m, Sv);
    _mm512_mask_storeu_pd(dx + i, m, _mm512_sub_pd(_mm512_mul_pd(Cv, x), _mm512_mul_pd(Sv, z)));
    _mm512_mask_storeu_pd(dz + i, m, _mm512_add_pd(_mm512_mul_pd(Sv, x), _mm512_mul_pd(Cv, z)));
  }
}
#pragma GCC diagnostic pop

bool have_avx() {
  static const bool avx = __builtin_cpu_supports("avx");
  return avx;
}
bool have_avx512() {
  static const bool avx512 = __builtin_cpu_supports("avx512f");
  return avx512;
}
#endif

// detail::limit_decode_vectors()'s limit.
std::atomic<int> vector_limit{2};

// F: the features' type (float or double); O: the joints'. Frames go in blocks: first their
// rotations (the heading and root position integrated in order), then their joints. kCheck: each
// block's rows are checked to be finite (on the vector path, row by row inside the rotation,
// row_sum(); otherwise the block first); returns the index of the first value that is not
// (kAllFinite when none).
template <bool kCheck = false, class F, class O>
std::size_t decode_impl(const F* f, std::size_t frames, std::size_t joints, O* out, bool portable) {
  const std::size_t D = feature_dim(joints);
#ifdef H3D_DECODE_AVX
  const int limit = portable ? 0 : vector_limit.load(std::memory_order_relaxed);
  const bool avx = limit >= 1 && have_avx() && D >= 3 * joints + 3;
  // (The AVX-512 check reads whole aligned 64-byte chunks as values: it needs the values at
  // multiples of their size, as every caller's arrays are.)
  const bool avx512 =
      avx && limit >= 2 && have_avx512() && reinterpret_cast<std::uintptr_t>(f) % sizeof(F) == 0;
#else
  (void)portable;
  constexpr bool avx = false, avx512 = false;
  (void)vector_limit;
#endif
  constexpr std::size_t kBlock = 16;
  FrameRotation rot[kBlock];
  double thetas[kBlock], sines[kBlock], cosines[kBlock];
  double theta = 0, px = 0, pz = 0;
  for (std::size_t t0 = 0; t0 < frames; t0 += kBlock) {
    const std::size_t n = std::min(kBlock, frames - t0);
    // The index of the first value of the block that is not finite.
    auto first_bad = [&] {
      const F* b = f + t0 * D;
      std::size_t k = 0;
      while (std::isfinite(b[k])) ++k;
      return t0 * D + k;
    };
    const bool checked_in_rotation = avx && joints >= 2 && D >= 8;
    if constexpr (kCheck) {
      if (!checked_in_rotation && !detail::all_finite(f + t0 * D, n * D)) return first_bad();
    }
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t t = t0 + i;
      if (t > 0) theta += f[(t - 1) * D];  // theta[t] = sum_{k<t} f[k,0]
      thetas[i] = theta;
    }
    std::size_t i0 = 0;
#ifdef H3D_DECODE_AVX
    if (avx512)
      for (; i0 + 8 <= n; i0 += 8) sin_cos8(thetas + i0, sines + i0, cosines + i0);
    if (avx)
      for (; i0 + 4 <= n; i0 += 4) sin_cos4(thetas + i0, sines + i0, cosines + i0);
#endif
    for (std::size_t i = i0; i < n; ++i) sin_cos(thetas[i], sines[i], cosines[i]);
    // q[t] = (cos theta, 0, sin theta, 0); rotating by q^-1 is a rotation about Y by -2 theta:
    // x' = C x - S z, z' = S x + C z with C = 1 - 2 sin^2, S = 2 sin cos (the reference's qrot,
    // expanded); the root moves by the rotated velocity (dx, dz) of the frame before.
    alignas(64) double C[kBlock], S[kBlock], dx[kBlock], dz[kBlock];
#ifdef H3D_DECODE_AVX
    if (avx512)
      displacements8(f, D, t0, n, sines, cosines, C, S, dx, dz);
    else
#endif
      for (std::size_t i = 0; i < n; ++i) {
        const std::size_t t = t0 + i;
        const double c = cosines[i], s = sines[i];
        C[i] = 1.0 - 2.0 * s * s;
        S[i] = 2.0 * c * s;
        const double vx = t > 0 ? static_cast<double>(f[(t - 1) * D + 1]) : 0.0,
                     vz = t > 0 ? static_cast<double>(f[(t - 1) * D + 2]) : 0.0;
        dx[i] = C[i] * vx - S[i] * vz;
        dz[i] = S[i] * vx + C[i] * vz;
      }
    for (std::size_t i = 0; i < n; ++i) {  // in order: the same sums on every path
      const std::size_t t = t0 + i;
      if (t > 0) {
        px += dx[i];
        pz += dz[i];
      }
      rot[i] = {C[i], S[i], px, pz};
      O* o = out + t * joints * 3;
      o[0] = static_cast<O>(px);
      o[1] = static_cast<O>(static_cast<double>(f[t * D + 3]));
      o[2] = static_cast<O>(pz);
    }
    if (joints < 2) continue;
    const F* ric = f + t0 * D + 4;
    O* o = out + t0 * joints * 3 + 3;
#ifdef H3D_DECODE_AVX
    if (avx) {
      // A sum that is not finite: a value that is not, or finite values whose sum overflows.
      const bool sums_ok =
          avx512 && D >= 64 / sizeof(F)
              ? rotate_frames_avx512<kCheck>(ric, D, n, joints - 1, rot, o, joints * 3)
              : rotate_frames_avx<kCheck>(ric, D, n, joints - 1, rot, o, joints * 3);
      if (!sums_ok && !detail::all_finite(f + t0 * D, n * D)) return first_bad();
      continue;
    }
#endif
    for (std::size_t i = 0; i < n; ++i)
      rotate_portable(ric + i * D, joints - 1, rot[i], o + i * joints * 3);
  }
  return kAllFinite;
}

}  // namespace

void decode(const double* f, std::size_t frames, std::size_t joints, double* out) {
  decode_impl(f, frames, joints, out, false);
}
void decode(const float* f, std::size_t frames, std::size_t joints, double* out) {
  decode_impl(f, frames, joints, out, false);
}
void decode(const double* f, std::size_t frames, std::size_t joints, float* out) {
  decode_impl(f, frames, joints, out, false);
}
void decode(const float* f, std::size_t frames, std::size_t joints, float* out) {
  decode_impl(f, frames, joints, out, false);
}

std::size_t decode_finite(const double* f, std::size_t frames, std::size_t joints, float* out) {
  return decode_impl<true>(f, frames, joints, out, false);
}
std::size_t decode_finite(const float* f, std::size_t frames, std::size_t joints, float* out) {
  return decode_impl<true>(f, frames, joints, out, false);
}

namespace detail {
void decode_portable(const double* f, std::size_t frames, std::size_t joints, double* out) {
  decode_impl(f, frames, joints, out, true);
}
void decode_portable(const float* f, std::size_t frames, std::size_t joints, float* out) {
  decode_impl(f, frames, joints, out, true);
}
int limit_decode_vectors(int level) {
  return vector_limit.exchange(level);
}
void heading_sin_cos(double angle, double& sine, double& cosine) {
  sin_cos(angle, sine, cosine);
}
}  // namespace detail

}  // namespace h3d::converters
