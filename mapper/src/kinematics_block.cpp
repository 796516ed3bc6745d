// Forward kinematics of up to 8 frames at once (kinematics_block.hpp): the joints in the model's
// order, each link's frame as 12 registers of 8 lanes (R row-major, then p), the joint angles'
// sines and cosines 8 at a time.

#include "mapper/src/kinematics_block.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <string>
#include <vector>

#include "formats/error.hpp"

#if defined(__x86_64__)
#define H3D_FK_BLOCK 1
#include <immintrin.h>
#else
#define H3D_FK_BLOCK 0
#endif

namespace h3d::mapper::detail {

namespace {

std::atomic<int> block_limit{1};

}  // namespace

int limit_fk_block(int level) {
  return block_limit.exchange(level);
}

#if H3D_FK_BLOCK

namespace {

bool have_avx512() {
  static const bool avx512 = __builtin_cpu_supports("avx512f");
  return avx512;
}

#define H3D_AVX512 __attribute__((target("avx512f")))

// sin and cos of 8 values: x reduced by the nearest multiple n of pi/2 (pi/2 in three parts, the
// first of 33 bits, so that n times it is exact), the polynomials of the sine and the cosine on
// [-pi/4, pi/4] (the minimax coefficients of fdlibm's kernels), then the quadrant n mod 4.
H3D_AVX512 inline void sin_cos8_avx512(__m512d x, __m512d& s_out, __m512d& c_out) {
  const __m512d inv_pio2 = _mm512_set1_pd(6.36619772367581382433e-01);
  const __m512d pio2_1 = _mm512_set1_pd(1.57079632673412561417e+00);
  const __m512d pio2_2 = _mm512_set1_pd(6.07710050630396597660e-11);
  const __m512d pio2_3 = _mm512_set1_pd(2.02226624871116645580e-21);
  const __m512d fn = _mm512_maskz_roundscale_pd(0xff, _mm512_mul_pd(x, inv_pio2),
                                                _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m512d r = _mm512_fnmadd_pd(fn, pio2_1, x);  // exact: fn * pio2_1 has at most 53 bits
  r = _mm512_fnmadd_pd(fn, pio2_2, r);
  r = _mm512_fnmadd_pd(fn, pio2_3, r);
  const __m512d z = _mm512_mul_pd(r, r);
  auto poly = [&](double c0, double c1, double c2, double c3, double c4, double c5) H3D_AVX512 {
    __m512d p = _mm512_set1_pd(c5);
    p = _mm512_fmadd_pd(p, z, _mm512_set1_pd(c4));
    p = _mm512_fmadd_pd(p, z, _mm512_set1_pd(c3));
    p = _mm512_fmadd_pd(p, z, _mm512_set1_pd(c2));
    p = _mm512_fmadd_pd(p, z, _mm512_set1_pd(c1));
    return _mm512_fmadd_pd(p, z, _mm512_set1_pd(c0));
  };
  // sin r = r + r^3 S(z)
  const __m512d ps =
      poly(-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
           2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10);
  const __m512d sk = _mm512_fmadd_pd(_mm512_mul_pd(r, z), ps, r);
  // cos r = 1 - z/2 + z^2 C(z), the rounding of 1 - z/2 added back
  const __m512d pc =
      poly(4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
           -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11);
  const __m512d one = _mm512_set1_pd(1.0);
  const __m512d hz = _mm512_mul_pd(_mm512_set1_pd(0.5), z);
  const __m512d w = _mm512_sub_pd(one, hz);
  const __m512d ck = _mm512_add_pd(
      w, _mm512_fmadd_pd(_mm512_mul_pd(z, z), pc, _mm512_sub_pd(_mm512_sub_pd(one, w), hz)));
  // Quadrant n mod 4: 1 takes (cos, -sin), 2 (-sin, -cos), 3 (-cos, sin).
  alignas(64) double fq[8];
  _mm512_store_pd(fq, fn);
  unsigned swap = 0, neg_s = 0, neg_c = 0;
  for (int k = 0; k < 8; ++k) {
    // (lanes beyond 1e5 rad, NaN included, are libm's: their quadrant is not converted)
    const long long nk = fq[k] > -1e15 && fq[k] < 1e15 ? static_cast<long long>(fq[k]) : 0;
    const auto q = static_cast<unsigned>(nk & 3);
    swap |= (q & 1u) << k;
    neg_s |= (q >> 1) << k;
    neg_c |= (((q + 1) >> 1) & 1u) << k;
  }
  const auto msw = static_cast<__mmask8>(swap);
  __m512d s = _mm512_mask_blend_pd(msw, sk, ck);
  __m512d c = _mm512_mask_blend_pd(msw, ck, sk);
  const __m512d zero = _mm512_setzero_pd();
  s = _mm512_mask_sub_pd(s, static_cast<__mmask8>(neg_s), zero, s);
  c = _mm512_mask_sub_pd(c, static_cast<__mmask8>(neg_c), zero, c);
  s_out = s;
  c_out = c;
}

// sin_cos8_avx512(), and libm's for lanes beyond 1e5 rad (or not finite).
H3D_AVX512 inline void sin_cos_lanes(__m512d x, __m512d& s, __m512d& c) {
  sin_cos8_avx512(x, s, c);
  const __m512d ax = _mm512_castsi512_pd(
      _mm512_and_si512(_mm512_castpd_si512(x), _mm512_set1_epi64(0x7fffffffffffffffLL)));
  const __mmask8 far = _mm512_cmp_pd_mask(ax, _mm512_set1_pd(1e5), _CMP_NLE_UQ);
  if (far) {
    alignas(64) double xs[8], ss[8], cs[8];
    _mm512_store_pd(xs, x), _mm512_store_pd(ss, s), _mm512_store_pd(cs, c);
    for (int k = 0; k < 8; ++k)
      if (far >> k & 1) ss[k] = std::sin(xs[k]), cs[k] = std::cos(xs[k]);
    s = _mm512_load_pd(ss), c = _mm512_load_pd(cs);
  }
}

H3D_AVX512 void block_avx512(const RobotModel& model, const double* q, std::size_t stride,
                             std::size_t n, FkBlock& out) {
  const auto& links = model.links();
  const auto& joints = model.joints();
  const std::size_t L = links.size();
  std::vector<LaneFrame>& X = out.X;
  X.resize(L);
  auto load = [&](std::size_t l, int i) H3D_AVX512 { return _mm512_load_pd(X[l].v[i]); };
  auto store = [&](std::size_t l, int i, __m512d v) H3D_AVX512 { _mm512_store_pd(X[l].v[i], v); };
  // The angles, a register per controlled joint (lanes past n repeat the last frame).
  const std::size_t dof = model.dof();
  thread_local std::vector<LaneFrame> Q;  // 12 angles per entry
  Q.resize((dof + 11) / 12);
  for (std::size_t d = 0; d < dof; ++d)
    for (std::size_t f = 0; f < 8; ++f) Q[d / 12].v[d % 12][f] = q[std::min(f, n - 1) * stride + d];
  const __m512d zero = _mm512_setzero_pd(), one = _mm512_set1_pd(1.0);
  const std::size_t root = static_cast<std::size_t>(model.root_link());
  for (int i = 0; i < 12; ++i) store(root, i, (i == 0 || i == 4 || i == 8) ? one : zero);
  for (int ji : model.order()) {
    const Joint& j = joints[static_cast<std::size_t>(ji)];
    const auto P = static_cast<std::size_t>(j.parent), C = static_cast<std::size_t>(j.child);
    __m512d R[9], p[3];
    for (int i = 0; i < 9; ++i) R[i] = load(P, i);
    // p_C = p_P + R_P p_PJ
    for (int r = 0; r < 3; ++r) {
      __m512d v = load(P, 9 + r);
      for (int k = 0; k < 3; ++k)
        if (j.p_PJ[k] != 0) v = _mm512_fmadd_pd(R[3 * r + k], _mm512_set1_pd(j.p_PJ[k]), v);
      p[r] = v;
    }
    if (j.R_PJ != Eigen::Matrix3d::Identity()) {  // R_C = R_P R_PJ
      __m512d T[9];
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
          __m512d v = zero;
          for (int k = 0; k < 3; ++k)
            v = _mm512_fmadd_pd(R[3 * r + k], _mm512_set1_pd(j.R_PJ(k, c)), v);
          T[3 * r + c] = v;
        }
      std::copy(T, T + 9, R);
    }
    if (j.moves()) {
      __m512d value = _mm512_set1_pd(j.shift);
      if (j.value_dof >= 0) {
        const auto d = static_cast<std::size_t>(j.value_dof);
        value = _mm512_fmadd_pd(_mm512_set1_pd(j.scale), _mm512_load_pd(Q[d / 12].v[d % 12]),
                                _mm512_set1_pd(j.shift));
      }
      if (j.type == Joint::Type::kPrismatic) {  // p += R (axis value)
        for (int r = 0; r < 3; ++r)
          for (int k = 0; k < 3; ++k)
            if (j.axis[k] != 0)
              p[r] = _mm512_fmadd_pd(R[3 * r + k], _mm512_mul_pd(_mm512_set1_pd(j.axis[k]), value),
                                     p[r]);
      } else {
        int axis = -1;
        for (int i = 0; i < 3; ++i) {
          const double a = j.axis[i];
          if ((a == 1 || a == -1) && j.axis[(i + 1) % 3] == 0 && j.axis[(i + 2) % 3] == 0) axis = i;
        }
        __m512d sn, cs;
        if (axis >= 0) {
          if (j.axis[axis] < 0) value = _mm512_sub_pd(zero, value);
          sin_cos_lanes(value, sn, cs);
          // R <- R Rot(e_axis): columns u and v turn.
          const int u = (axis + 1) % 3, v = (axis + 2) % 3;
          for (int r = 0; r < 3; ++r) {
            const __m512d cu = R[3 * r + u], cv = R[3 * r + v];
            R[3 * r + u] = _mm512_fmadd_pd(cv, sn, _mm512_mul_pd(cu, cs));
            R[3 * r + v] = _mm512_fnmadd_pd(cu, sn, _mm512_mul_pd(cv, cs));
          }
        } else {  // R <- R A, A = the rotation about the unit axis k by value (Rodrigues)
          sin_cos_lanes(value, sn, cs);
          const __m512d t = _mm512_sub_pd(one, cs);
          const double kx = j.axis.x(), ky = j.axis.y(), kz = j.axis.z();
          auto c1 = [&](double a) H3D_AVX512 { return _mm512_set1_pd(a); };
          __m512d A[9];
          A[0] = _mm512_fmadd_pd(t, c1(kx * kx), cs);
          A[1] = _mm512_fmsub_pd(t, c1(kx * ky), _mm512_mul_pd(sn, c1(kz)));
          A[2] = _mm512_fmadd_pd(t, c1(kx * kz), _mm512_mul_pd(sn, c1(ky)));
          A[3] = _mm512_fmadd_pd(t, c1(kx * ky), _mm512_mul_pd(sn, c1(kz)));
          A[4] = _mm512_fmadd_pd(t, c1(ky * ky), cs);
          A[5] = _mm512_fmsub_pd(t, c1(ky * kz), _mm512_mul_pd(sn, c1(kx)));
          A[6] = _mm512_fmsub_pd(t, c1(kx * kz), _mm512_mul_pd(sn, c1(ky)));
          A[7] = _mm512_fmadd_pd(t, c1(ky * kz), _mm512_mul_pd(sn, c1(kx)));
          A[8] = _mm512_fmadd_pd(t, c1(kz * kz), cs);
          __m512d T[9];
          for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 3; ++c)
              T[3 * r + c] = _mm512_fmadd_pd(
                  R[3 * r + 2], A[6 + c],
                  _mm512_fmadd_pd(R[3 * r + 1], A[3 + c], _mm512_mul_pd(R[3 * r], A[c])));
          std::copy(T, T + 9, R);
        }
      }
    }
    for (int i = 0; i < 9; ++i) store(C, i, R[i]);
    for (int r = 0; r < 3; ++r) store(C, 9 + r, p[r]);
  }
  // X_BL = (R_B^T R, R_B^T (p - p_B)), or X_RL where the base link is the root.
  const std::size_t base = static_cast<std::size_t>(model.base_link());
  alignas(64) double B[12][8];
  for (int i = 0; i < 12; ++i) std::copy(X[base].v[i], X[base].v[i] + 8, B[i]);
  const bool at_root = base == root;
  for (std::size_t l = 0; l < L; ++l) {
    if (!at_root) {
      __m512d Rb[9], pb[3], R[9], p[3];
      for (int i = 0; i < 9; ++i) Rb[i] = _mm512_load_pd(B[i]), R[i] = load(l, i);
      for (int r = 0; r < 3; ++r)
        pb[r] = _mm512_load_pd(B[9 + r]), p[r] = _mm512_sub_pd(load(l, 9 + r), pb[r]);
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c)  // (R_B^T R)(r, c) = sum_k R_B(k, r) R(k, c)
          store(l, 3 * r + c,
                _mm512_fmadd_pd(Rb[6 + r], R[6 + c],
                                _mm512_fmadd_pd(Rb[3 + r], R[3 + c], _mm512_mul_pd(Rb[r], R[c]))));
        store(l, 9 + r,
              _mm512_fmadd_pd(Rb[6 + r], p[2],
                              _mm512_fmadd_pd(Rb[3 + r], p[1], _mm512_mul_pd(Rb[r], p[0]))));
      }
    }
  }
}

}  // namespace

#endif

std::size_t fk_block_lanes() {
#if H3D_FK_BLOCK
  if (have_avx512() && block_limit.load(std::memory_order_relaxed) >= 1) return 8;
#endif
  return 0;
}

void forward_kinematics_block(const RobotModel& model, const double* q, std::size_t stride,
                              std::size_t n, FkBlock& out) {
  if (n == 0 || n > fk_block_lanes())
    throw Error("forward_kinematics_block: no block path for " + std::to_string(n) + " frames");
#if H3D_FK_BLOCK
  block_avx512(model, q, stride, n, out);
#else
  (void)model, (void)q, (void)stride, (void)out;
#endif
}

void lane_frame(const double* frame, std::size_t lane, Frame<double>& X) {
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) X.R(r, c) = frame[8 * (3 * r + c) + lane];
    X.p[r] = frame[8 * (9 + r) + lane];
  }
}

void block_frame(const FkBlock& block, std::size_t lane, const std::vector<int>& links,
                 FkData<double>& fk) {
  fk.X_RL.resize(block.X.size());
  fk.X_BL.resize(block.X.size());
  for (int l : links)
    lane_frame(block.X[static_cast<std::size_t>(l)].v[0], lane,
               fk.X_BL[static_cast<std::size_t>(l)]);
}

void sin_cos8(const double* x, double* s, double* c) {
#if H3D_FK_BLOCK
  if (have_avx512()) {
    [&]() H3D_AVX512 {
      __m512d vs, vc;
      sin_cos_lanes(_mm512_loadu_pd(x), vs, vc);
      _mm512_storeu_pd(s, vs);
      _mm512_storeu_pd(c, vc);
    }();
    return;
  }
#endif
  for (int k = 0; k < 8; ++k) s[k] = std::sin(x[k]), c[k] = std::cos(x[k]);
}

}  // namespace h3d::mapper::detail
