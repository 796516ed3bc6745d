// Self-collision of the robot's capsules: distances, pairs and the penalty with its gradient
// (mapper/collision.hpp).

#include "mapper/collision.hpp"

#include "formats/error.hpp"
#include "mapper/src/kinematics_block.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <numeric>
#include <string>

#if defined(__x86_64__)
#define H3D_COLLISION_AVX512 1
#include <immintrin.h>
#else
#define H3D_COLLISION_AVX512 0
#endif

namespace h3d::mapper {

namespace {

// detail::limit_collision_vectors()'s cap.
std::atomic<int> vector_limit{2};

[[maybe_unused]] bool have_avx512() {
  static const bool avx512 = __builtin_cpu_supports("avx512f");
  return avx512 && vector_limit.load(std::memory_order_relaxed) >= 2;
}

std::string link_pair_name(const RobotModel& m, int a, int b) {
  std::string x = m.links()[static_cast<std::size_t>(a)].name;
  std::string y = m.links()[static_cast<std::size_t>(b)].name;
  if (y < x) std::swap(x, y);
  return x + "-" + y;
}

// Capsule end points in the base frame, transformed once per configuration (stack storage for the
// usual sizes: the class is immutable and shared between threads).
struct Ends {
  static constexpr std::size_t kStack = 64;
  Eigen::Vector3d sa[kStack], sb[kStack];
  std::vector<Eigen::Vector3d> va, vb;
  Eigen::Vector3d* a;
  Eigen::Vector3d* b;
  Ends(const std::vector<Capsule>& caps, const FkData<double>& fk) {
    a = sa, b = sb;
    if (caps.size() > kStack) {
      va.resize(caps.size()), vb.resize(caps.size());
      a = va.data(), b = vb.data();
    }
    for (std::size_t i = 0; i < caps.size(); ++i) {
      const Frame<double>& X = fk.X_BL[static_cast<std::size_t>(caps[i].link)];
      a[i] = X.R * caps[i].a + X.p;
      b[i] = X.R * caps[i].b + X.p;
    }
  }
};

}  // namespace

double capsule_closest(const Eigen::Vector3d& a0, const Eigen::Vector3d& a1, double r0,
                       const Eigen::Vector3d& b0, const Eigen::Vector3d& b1, double r1,
                       Eigen::Vector3d& pa, Eigen::Vector3d& pb) {
  // Closest points of the segments a0 + s (a1 - a0) and b0 + t (b1 - b0), s, t in [0, 1].
  const Eigen::Vector3d u = a1 - a0, v = b1 - b0, w = a0 - b0;
  const double uu = u.squaredNorm(), vv = v.squaredNorm(), uv = u.dot(v), uw = u.dot(w),
               vw = v.dot(w);
  constexpr double eps = 1e-18;
  double s = 0, t = 0;
  if (uu <= eps && vv <= eps) {
    s = t = 0;
  } else if (uu <= eps) {
    t = std::clamp(vw / vv, 0.0, 1.0);
  } else if (vv <= eps) {
    s = std::clamp(-uw / uu, 0.0, 1.0);
  } else {
    const double den = uu * vv - uv * uv;  // >= 0; 0 for parallel segments
    s = den > eps * uu * vv ? std::clamp((uv * vw - vv * uw) / den, 0.0, 1.0) : 0.0;
    t = (uv * s + vw) / vv;
    if (t < 0) {
      t = 0;
      s = std::clamp(-uw / uu, 0.0, 1.0);
    } else if (t > 1) {
      t = 1;
      s = std::clamp((uv - uw) / uu, 0.0, 1.0);
    }
  }
  pa = a0 + s * u;
  pb = b0 + t * v;
  return (pa - pb).norm() - r0 - r1;
}

double capsule_distance(const Eigen::Vector3d& a0, const Eigen::Vector3d& a1, double r0,
                        const Eigen::Vector3d& b0, const Eigen::Vector3d& b1, double r1) {
  Eigen::Vector3d pa, pb;
  return capsule_closest(a0, a1, r0, b0, b1, r1, pa, pb);
}

bool CollisionPenalty::IsValid(std::string* why) const {
  auto fail = [&](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (!(weight >= 0) || !std::isfinite(weight))
    return fail("the self-collision weight must be finite and >= 0, got " + std::to_string(weight));
  if (!(margin_m > 0) || !(margin_m < 0.2))
    return fail("the self-collision margin must be in (0, 0.2) m, got " + std::to_string(margin_m));
  return true;
}

SelfCollision::SelfCollision(const RobotModel& model, double exclude_m) : model_(&model) {
  const std::size_t L = model.links().size();
  by_link_.assign(L, {});
  for (std::size_t l = 0; l < L; ++l) {
    for (const Shape& sh : model.links()[l].collision) {
      auto add = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b, double r) {
        Capsule c;
        c.link = static_cast<int>(l);
        c.a = sh.pose * a;
        c.b = sh.pose * b;
        c.radius = r;
        by_link_[l].push_back(static_cast<int>(capsules_.size()));
        capsules_.push_back(c);
      };
      switch (sh.kind) {
        case Shape::Kind::kSphere:
          add({0, 0, 0}, {0, 0, 0}, sh.size.x());
          break;
        case Shape::Kind::kCylinder: {
          const double r = sh.size.x(), h = std::max(0.0, sh.size.y() / 2 - r);
          add({0, 0, -h}, {0, 0, h}, r);
          break;
        }
        case Shape::Kind::kBox: {
          // Axes sorted by extent: longest i, middle j, thinnest k.
          std::array<int, 3> ax{0, 1, 2};
          std::sort(ax.begin(), ax.end(), [&](int p, int q) { return sh.size[p] > sh.size[q]; });
          const double r = sh.size[ax[2]] / 2;
          const double hi = std::max(0.0, sh.size[ax[0]] / 2 - r);
          const double hj = std::max(0.0, sh.size[ax[1]] / 2 - r);
          const int rows = hj > 0 ? static_cast<int>(std::ceil(2 * hj / (2 * r))) + 1 : 1;
          for (int k = 0; k < rows; ++k) {
            Eigen::Vector3d a = Eigen::Vector3d::Zero(), b = Eigen::Vector3d::Zero();
            const double off = rows == 1 ? 0.0 : -hj + 2 * hj * k / (rows - 1);
            a[ax[0]] = -hi, b[ax[0]] = hi;
            a[ax[1]] = b[ax[1]] = off;
            add(a, b, r);
          }
          break;
        }
        case Shape::Kind::kMesh:
          break;  // not approximated (NAO's model has primitives only)
      }
    }
  }
  // The controlled joints above each link (mimic joints through their master's dof).
  chains_.assign(L, {});
  for (std::size_t l = 0; l < L; ++l) {
    int j = model.links()[l].parent_joint;
    while (j >= 0) {
      const Joint& jt = model.joints()[static_cast<std::size_t>(j)];
      if (jt.moves() && jt.value_dof >= 0 && jt.scale != 0)
        chains_[l].push_back({j, jt.value_dof, jt.scale, jt.type == Joint::Type::kPrismatic});
      j = model.links()[static_cast<std::size_t>(jt.parent)].parent_joint;
    }
  }
  // Links joined by one joint.
  std::vector<std::pair<int, int>> adjacent;
  for (const Joint& j : model.joints())
    adjacent.emplace_back(std::min(j.parent, j.child), std::max(j.parent, j.child));
  // Poses at which touching pairs are taken to touch by design.
  FkData<double> fk_default, fk_zero;
  std::vector<double> q_default(model.default_pose().data(),
                                model.default_pose().data() + model.dof());
  std::vector<double> q_zero(model.dof(), 0.0);
  model.clamp(q_zero.data());
  forward_kinematics(model, q_default.data(), fk_default);
  forward_kinematics(model, q_zero.data(), fk_zero);
  char buf[64];
  for (std::size_t a = 0; a < L; ++a) {
    if (by_link_[a].empty()) continue;
    for (std::size_t b = a + 1; b < L; ++b) {
      if (by_link_[b].empty()) continue;
      Pair p;
      p.link_a = static_cast<int>(a);
      p.link_b = static_cast<int>(b);
      p.name = link_pair_name(model, p.link_a, p.link_b);
      if (std::find(adjacent.begin(), adjacent.end(), std::make_pair(p.link_a, p.link_b)) !=
          adjacent.end()) {
        p.reason = "adjacent (one joint apart)";
      } else {
        const double dd = pair_distance(fk_default, p.link_a, p.link_b);
        const double dz = pair_distance(fk_zero, p.link_a, p.link_b);
        if (dd < exclude_m) {
          std::snprintf(buf, sizeof buf, "in contact at the default pose (%.1f mm)", dd * 1e3);
          p.reason = buf;
        } else if (dz < exclude_m) {
          std::snprintf(buf, sizeof buf, "in contact at the zero pose (%.1f mm)", dz * 1e3);
          p.reason = buf;
        }
      }
      if (p.reason.empty()) {
        for (int ia : by_link_[a])
          for (int ib : by_link_[b])
            capsule_pairs_.push_back({ia, ib, static_cast<int>(pairs_.size())});
        pairs_.push_back(p);
      } else {
        excluded_.push_back(p);
      }
    }
  }
  for (const Capsule& c : capsules_) bound_.push_back((c.b - c.a).norm() / 2 + c.radius);
  // min_distance() visits the pairs that are close in most poses first, so that its bound prunes
  // the rest: ordered by their distance at the default pose.
  const Ends e(capsules_, fk_default);
  std::vector<double> at_default;
  for (const CapsulePair& cp : capsule_pairs_) {
    const auto ia = static_cast<std::size_t>(cp.a), ib = static_cast<std::size_t>(cp.b);
    at_default.push_back(capsule_distance(e.a[ia], e.b[ia], capsules_[ia].radius, e.a[ib], e.b[ib],
                                          capsules_[ib].radius));
  }
  // Per link, a sphere around its capsules (centre: the mean of their midpoints).
  link_sphere_.assign(L, {});
  for (std::size_t l = 0; l < L; ++l) {
    if (by_link_[l].empty()) continue;
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (int i : by_link_[l])
      c += 0.5 *
           (capsules_[static_cast<std::size_t>(i)].a + capsules_[static_cast<std::size_t>(i)].b);
    c /= static_cast<double>(by_link_[l].size());
    double r = 0;
    for (int i : by_link_[l]) {
      const Capsule& cap = capsules_[static_cast<std::size_t>(i)];
      r = std::max(r, (0.5 * (cap.a + cap.b) - c).norm() + bound_[static_cast<std::size_t>(i)]);
    }
    link_sphere_[l] = {c, r};
    collision_links_.push_back(static_cast<int>(l));
  }
  // The link pairs and their capsule pairs, closest at the default pose first.
  pair_capsules_.assign(pairs_.size(), {});
  std::vector<double> pair_default(pairs_.size(), std::numeric_limits<double>::infinity());
  for (std::size_t k = 0; k < capsule_pairs_.size(); ++k) {
    const auto pi = static_cast<std::size_t>(capsule_pairs_[k].pair);
    pair_capsules_[pi].push_back(static_cast<int>(k));
    pair_default[pi] = std::min(pair_default[pi], at_default[k]);
  }
  for (auto& v : pair_capsules_)
    std::stable_sort(v.begin(), v.end(), [&](int x, int y) {
      return at_default[static_cast<std::size_t>(x)] < at_default[static_cast<std::size_t>(y)];
    });
  pair_order_.resize(pairs_.size());
  std::iota(pair_order_.begin(), pair_order_.end(), 0);
  std::stable_sort(pair_order_.begin(), pair_order_.end(), [&](int x, int y) {
    return pair_default[static_cast<std::size_t>(x)] < pair_default[static_cast<std::size_t>(y)];
  });
}

#if H3D_COLLISION_AVX512
namespace {

// A lambda inside an AVX-512 function is compiled for AVX-512 too.
#define H3D_AVX512_LAMBDA __attribute__((target("avx512f")))

// std::clamp(x, lo, hi) lane by lane, NaN kept as std::clamp keeps it.
__attribute__((target("avx512f"))) inline __m512d clamp8(__m512d x, __m512d lo, __m512d hi) {
  x = _mm512_mask_blend_pd(_mm512_cmp_pd_mask(x, lo, _CMP_LT_OQ), x, lo);
  return _mm512_mask_blend_pd(_mm512_cmp_pd_mask(hi, x, _CMP_LT_OQ), x, hi);
}

// a . b as Eigen's dot of two 3-vectors: (ax bx + ay by) + az bz, not contracted (the file is
// compiled with -ffp-contract=off).
__attribute__((target("avx512f"))) inline __m512d dot3(__m512d ax, __m512d ay, __m512d az,
                                                       __m512d bx, __m512d by, __m512d bz) {
  return _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(ax, bx), _mm512_mul_pd(ay, by)),
                       _mm512_mul_pd(az, bz));
}

// capsule_closest()'s distance for 8 pairs of capsules at once, operation for operation (its
// branches as lane masks): the same bits.
__attribute__((target("avx512f"))) inline __m512d capsule_distance8(const __m512d a0[3],
                                                                    const __m512d a1[3], __m512d ra,
                                                                    const __m512d b0[3],
                                                                    const __m512d b1[3],
                                                                    __m512d rb) {
  const __m512d zero = _mm512_setzero_pd(), one = _mm512_set1_pd(1.0);
  const __m512d eps = _mm512_set1_pd(1e-18);
  __m512d u[3], v[3], w[3];
  for (int q = 0; q < 3; ++q) {
    u[q] = _mm512_sub_pd(a1[q], a0[q]);
    v[q] = _mm512_sub_pd(b1[q], b0[q]);
    w[q] = _mm512_sub_pd(a0[q], b0[q]);
  }
  const __m512d uu = dot3(u[0], u[1], u[2], u[0], u[1], u[2]);
  const __m512d vv = dot3(v[0], v[1], v[2], v[0], v[1], v[2]);
  const __m512d uv = dot3(u[0], u[1], u[2], v[0], v[1], v[2]);
  const __m512d uw = dot3(u[0], u[1], u[2], w[0], w[1], w[2]);
  const __m512d vw = dot3(v[0], v[1], v[2], w[0], w[1], w[2]);
  const __mmask8 upoint = _mm512_cmp_pd_mask(uu, eps, _CMP_LE_OQ);
  const __mmask8 vpoint = _mm512_cmp_pd_mask(vv, eps, _CMP_LE_OQ);
  const __m512d neg_uw = _mm512_castsi512_pd(  // -uw: the sign bit flipped, as unary minus
      _mm512_xor_si512(_mm512_castpd_si512(uw), _mm512_set1_epi64(INT64_MIN)));
  // Two segments: s from the lines' closest points, t from s, then the ends' cases.
  const __m512d den = _mm512_sub_pd(_mm512_mul_pd(uu, vv), _mm512_mul_pd(uv, uv));
  const __mmask8 skew =
      _mm512_cmp_pd_mask(den, _mm512_mul_pd(_mm512_mul_pd(eps, uu), vv), _CMP_GT_OQ);
  __m512d s = _mm512_maskz_mov_pd(
      skew, clamp8(_mm512_div_pd(_mm512_sub_pd(_mm512_mul_pd(uv, vw), _mm512_mul_pd(vv, uw)), den),
                   zero, one));
  __m512d t = _mm512_div_pd(_mm512_add_pd(_mm512_mul_pd(uv, s), vw), vv);
  const __mmask8 t_low = _mm512_cmp_pd_mask(t, zero, _CMP_LT_OQ);
  const auto t_high = static_cast<__mmask8>(_mm512_cmp_pd_mask(t, one, _CMP_GT_OQ) & ~t_low);
  const __m512d s_low = clamp8(_mm512_div_pd(neg_uw, uu), zero, one);
  const __m512d s_high = clamp8(_mm512_div_pd(_mm512_sub_pd(uv, uw), uu), zero, one);
  s = _mm512_mask_blend_pd(t_low, s, s_low);
  s = _mm512_mask_blend_pd(t_high, s, s_high);
  t = _mm512_mask_blend_pd(t_low, t, zero);
  t = _mm512_mask_blend_pd(t_high, t, one);
  // A point and a segment, or two points.
  const __m512d t_point = clamp8(_mm512_div_pd(vw, vv), zero, one);
  const auto only_u = static_cast<__mmask8>(upoint & ~vpoint);
  const auto only_v = static_cast<__mmask8>(vpoint & ~upoint);
  const auto both = static_cast<__mmask8>(upoint & vpoint);
  s = _mm512_mask_blend_pd(only_u, s, zero);
  t = _mm512_mask_blend_pd(only_u, t, t_point);
  s = _mm512_mask_blend_pd(only_v, s, s_low);
  t = _mm512_mask_blend_pd(only_v, t, zero);
  s = _mm512_mask_blend_pd(both, s, zero);
  t = _mm512_mask_blend_pd(both, t, zero);
  __m512d dp[3];
  for (int q = 0; q < 3; ++q)
    dp[q] = _mm512_sub_pd(_mm512_add_pd(a0[q], _mm512_mul_pd(s, u[q])),
                          _mm512_add_pd(b0[q], _mm512_mul_pd(t, v[q])));
  const __m512d norm = _mm512_maskz_sqrt_pd(0xff, dot3(dp[0], dp[1], dp[2], dp[0], dp[1], dp[2]));
  return _mm512_sub_pd(_mm512_sub_pd(norm, ra), rb);
}

// Capsule end points (and midpoints) of up to 8 frames, a frame per lane.
struct LaneCapsules {
  __m512d a[32][3], b[32][3], m[32][3];
};

// The smallest signed distance over the capsule pairs in each lane of `lanes`, below `below`
// exactly (`below` where none beats it): each pair's sphere test as the scalar search's beyond()
// and, where a lane passes, its exact distance in all 8 (capsule_distance8(): the same bits as
// capsule_closest()); std::min(best, d) in the lanes that pass.
__attribute__((target("avx512f"))) __m512d closest8(
    const LaneCapsules& c, const std::vector<Capsule>& caps,
    const std::vector<SelfCollision::CapsulePair>& pairs, const std::vector<double>& bound,
    __mmask8 lanes, double below) {
  __m512d best = _mm512_set1_pd(below);
  for (const SelfCollision::CapsulePair& cp : pairs) {
    const auto ia = static_cast<std::size_t>(cp.a), ib = static_cast<std::size_t>(cp.b);
    const double reach = bound[ia] + bound[ib] + below;
    if (reach < 0) continue;  // as the scalar search's beyond()
    __mmask8 near = lanes;
    if (std::isfinite(reach)) {
      const __m512d dx = _mm512_sub_pd(c.m[ia][0], c.m[ib][0]),
                    dy = _mm512_sub_pd(c.m[ia][1], c.m[ib][1]),
                    dz = _mm512_sub_pd(c.m[ia][2], c.m[ib][2]);
      near &= _mm512_cmp_pd_mask(dot3(dx, dy, dz, dx, dy, dz), _mm512_set1_pd(reach * reach),
                                 _CMP_LE_OQ);
    }
    if (!near) continue;
    const __m512d d = capsule_distance8(c.a[ia], c.b[ia], _mm512_set1_pd(caps[ia].radius), c.a[ib],
                                        c.b[ib], _mm512_set1_pd(caps[ib].radius));
    // vminpd returns its second operand on a NaN: best kept, as std::min(best, d) keeps it.
    best = _mm512_mask_min_pd(best, near, d, best);
  }
  return best;
}

}  // namespace

// One frame in every lane, its end points as the scalar search computes them (Eigen's X.R e +
// X.p): the same distances to the bit (Collision.MinDistanceIsTheMinimumOfTheDistances checks
// both paths), without the scalar search's branches, which the varying cases of the segments
// mispredict.
__attribute__((target("avx512f"))) double SelfCollision::min_distance_avx512(
    const FkData<double>& fk, double below) const {
  LaneCapsules c;
  for (std::size_t i = 0; i < capsules_.size(); ++i) {
    const Frame<double>& X = fk.X_BL[static_cast<std::size_t>(capsules_[i].link)];
    const Eigen::Vector3d a = X.R * capsules_[i].a + X.p, b = X.R * capsules_[i].b + X.p;
    const Eigen::Vector3d m = 0.5 * (a + b);
    for (int r = 0; r < 3; ++r)
      c.a[i][r] = _mm512_set1_pd(a[r]), c.b[i][r] = _mm512_set1_pd(b[r]),
      c.m[i][r] = _mm512_set1_pd(m[r]);
  }
  alignas(64) double o[8];
  _mm512_store_pd(o, closest8(c, capsules_, capsule_pairs_, bound_, 1, below));
  return o[0];
}

// min_distance() of up to 8 frames, a frame per lane: every capsule's end points for the 8
// frames from the lanes, then closest8() (the frames of a clip's block are close: the same pairs
// pass in most of them).
__attribute__((target("avx512f"))) void SelfCollision::min_distance8_avx512(const double* frames,
                                                                            std::size_t n,
                                                                            double below,
                                                                            double* out) const {
  LaneCapsules c;
  const __m512d half = _mm512_set1_pd(0.5);
  for (std::size_t i = 0; i < capsules_.size(); ++i) {
    const Capsule& cap = capsules_[i];
    const double* X = frames + 96 * static_cast<std::size_t>(cap.link);  // R rows, then p
    for (int r = 0; r < 3; ++r) {
      const __m512d R0 = _mm512_loadu_pd(X + 8 * (3 * r)),
                    R1 = _mm512_loadu_pd(X + 8 * (3 * r + 1)),
                    R2 = _mm512_loadu_pd(X + 8 * (3 * r + 2)), p = _mm512_loadu_pd(X + 8 * (9 + r));
      // X.R * e + X.p as ((R0 ex + R1 ey) + R2 ez) + p, not fused: the scalar search's end points
      // to the bit in most frames, within an ulp in the rest.
      auto end = [&](const Eigen::Vector3d& e) H3D_AVX512_LAMBDA {
        const __m512d t = _mm512_add_pd(_mm512_mul_pd(R0, _mm512_set1_pd(e.x())),
                                        _mm512_mul_pd(R1, _mm512_set1_pd(e.y())));
        return _mm512_add_pd(_mm512_add_pd(t, _mm512_mul_pd(R2, _mm512_set1_pd(e.z()))), p);
      };
      c.a[i][r] = end(cap.a);
      c.b[i][r] = end(cap.b);
      c.m[i][r] = _mm512_mul_pd(half, _mm512_add_pd(c.a[i][r], c.b[i][r]));
    }
  }
  const auto lanes = static_cast<__mmask8>((1u << n) - 1);
  alignas(64) double o[8];
  _mm512_store_pd(o, closest8(c, capsules_, capsule_pairs_, bound_, lanes, below));
  std::copy(o, o + n, out);
}
#endif

void SelfCollision::min_distance8(const double* frames, std::size_t n, double below,
                                  double* out) const {
  if (n == 0) return;
  if (n > 8) throw Error("min_distance8: at most 8 frames, got " + std::to_string(n));
#if H3D_COLLISION_AVX512
  if (capsules_.size() <= 32 && have_avx512()) {
    min_distance8_avx512(frames, n, below, out);
    return;
  }
#endif
  // Frame by frame from the lanes.
  const std::size_t L = model_->links().size();
  FkData<double> fk;
  fk.X_BL.resize(L);
  for (std::size_t f = 0; f < n; ++f) {
    for (std::size_t l = 0; l < L; ++l) detail::lane_frame(frames + 96 * l, f, fk.X_BL[l]);
    out[f] = min_distance(fk, below);
  }
}

double SelfCollision::min_distance(const FkData<double>& fk, double below) const {
#if H3D_COLLISION_AVX512
  if (capsules_.size() <= 32 && have_avx512()) return min_distance_avx512(fk, below);
#endif
  // Link pairs closest-at-the-default-pose first; a link pair is skipped when the spheres around
  // its links' capsules cannot beat the best distance so far, a capsule pair likewise; the end
  // points of a link's capsules are transformed when first needed.
  constexpr std::size_t kStack = 64;
  Eigen::Vector3d ea[kStack], eb[kStack];
  std::vector<Eigen::Vector3d> va, vb;
  Eigen::Vector3d* a = ea;
  Eigen::Vector3d* b = eb;
  if (capsules_.size() > kStack) {
    va.resize(capsules_.size()), vb.resize(capsules_.size());
    a = va.data(), b = vb.data();
  }
  std::vector<char> done_heap;
  char done_stack[kStack] = {};
  char* done = done_stack;
  if (link_sphere_.size() > kStack) {
    done_heap.assign(link_sphere_.size(), 0);
    done = done_heap.data();
  }
  Eigen::Vector3d cs[kStack];
  std::vector<Eigen::Vector3d> vc;
  Eigen::Vector3d* centre = cs;
  if (link_sphere_.size() > kStack) {
    vc.resize(link_sphere_.size());
    centre = vc.data();
  }
  for (int l : collision_links_) {
    const Frame<double>& X = fk.X_BL[static_cast<std::size_t>(l)];
    centre[l] = X.R * link_sphere_[static_cast<std::size_t>(l)].centre + X.p;
  }
  auto ends = [&](int link) {
    if (done[link]) return;
    done[link] = 1;
    const Frame<double>& X = fk.X_BL[static_cast<std::size_t>(link)];
    for (int c : by_link_[static_cast<std::size_t>(link)]) {
      const auto i = static_cast<std::size_t>(c);
      a[i] = X.R * capsules_[i].a + X.p;
      b[i] = X.R * capsules_[i].b + X.p;
    }
  };
  // Is |x - y| - r >= best, i.e. can nothing within these spheres beat it?
  auto beyond = [](const Eigen::Vector3d& x, const Eigen::Vector3d& y, double r, double best) {
    const double reach = r + best;
    return reach < 0 || (std::isfinite(reach) && (x - y).squaredNorm() > reach * reach);
  };
  double best = below;
  for (int pi : pair_order_) {
    const Pair& p = pairs_[static_cast<std::size_t>(pi)];
    if (beyond(centre[p.link_a], centre[p.link_b],
               link_sphere_[static_cast<std::size_t>(p.link_a)].radius +
                   link_sphere_[static_cast<std::size_t>(p.link_b)].radius,
               best))
      continue;
    ends(p.link_a);
    ends(p.link_b);
    for (int k : pair_capsules_[static_cast<std::size_t>(pi)]) {
      const CapsulePair& cp = capsule_pairs_[static_cast<std::size_t>(k)];
      const auto ia = static_cast<std::size_t>(cp.a), ib = static_cast<std::size_t>(cp.b);
      // Midpoints (the sums are twice them) and bounding radii.
      if (beyond(0.5 * (a[ia] + b[ia]), 0.5 * (a[ib] + b[ib]), bound_[ia] + bound_[ib], best))
        continue;
      best = std::min(best, capsule_distance(a[ia], b[ia], capsules_[ia].radius, a[ib], b[ib],
                                             capsules_[ib].radius));
    }
  }
  return best;
}

double SelfCollision::pair_distance(const FkData<double>& fk, int a, int b) const {
  const Frame<double>& Xa = fk.X_BL[static_cast<std::size_t>(a)];
  const Frame<double>& Xb = fk.X_BL[static_cast<std::size_t>(b)];
  double best = std::numeric_limits<double>::infinity();
  for (int ia : by_link_[static_cast<std::size_t>(a)]) {
    const Capsule& ca = capsules_[static_cast<std::size_t>(ia)];
    const Eigen::Vector3d a0 = Xa.R * ca.a + Xa.p, a1 = Xa.R * ca.b + Xa.p;
    for (int ib : by_link_[static_cast<std::size_t>(b)]) {
      const Capsule& cb = capsules_[static_cast<std::size_t>(ib)];
      const Eigen::Vector3d b0 = Xb.R * cb.a + Xb.p, b1 = Xb.R * cb.b + Xb.p;
      best = std::min(best, capsule_distance(a0, a1, ca.radius, b0, b1, cb.radius));
    }
  }
  return best;
}

void SelfCollision::distances(const FkData<double>& fk, double* d, double exact_below) const {
  const Ends e(capsules_, fk);
  const bool all = !std::isfinite(exact_below);
  for (std::size_t pi = 0; pi < pairs_.size(); ++pi) {
    double& v = d[pi];
    v = std::numeric_limits<double>::infinity();
    if (!all) {
      const Pair& p = pairs_[pi];
      const LinkSphere& sa = link_sphere_[static_cast<std::size_t>(p.link_a)];
      const LinkSphere& sb = link_sphere_[static_cast<std::size_t>(p.link_b)];
      const Frame<double>& Xa = fk.X_BL[static_cast<std::size_t>(p.link_a)];
      const Frame<double>& Xb = fk.X_BL[static_cast<std::size_t>(p.link_b)];
      const double reach = sa.radius + sb.radius + exact_below;
      if (reach < 0 ||
          ((Xa.R * sa.centre + Xa.p) - (Xb.R * sb.centre + Xb.p)).squaredNorm() > reach * reach)
        continue;
    }
    for (int k : pair_capsules_[pi]) {
      const CapsulePair& cp = capsule_pairs_[static_cast<std::size_t>(k)];
      const auto ia = static_cast<std::size_t>(cp.a), ib = static_cast<std::size_t>(cp.b);
      v = std::min(v, capsule_distance(e.a[ia], e.b[ia], capsules_[ia].radius, e.a[ib], e.b[ib],
                                       capsules_[ib].radius));
    }
  }
}

double SelfCollision::pair_penalty(double d, const CollisionPenalty& p, double* slope) {
  if (!(d < p.margin_m) || p.weight == 0) {
    if (slope) *slope = 0;
    return 0;
  }
  const double x = (p.margin_m - d) / p.margin_m;
  if (x > 1) {  // in contact: linear, with the slope it has at contact
    if (slope) *slope = -3 * p.weight / p.margin_m;
    return p.weight * (3 * x - 2);
  }
  if (slope) *slope = -3 * p.weight * x * x / p.margin_m;
  return p.weight * x * x * x;
}

double SelfCollision::penalty(const FkData<double>& fk, const CollisionPenalty& p,
                              double* grad) const {
  const RobotModel& m = *model_;
  if (grad) std::fill(grad, grad + m.dof(), 0.0);
  double total = 0;
  Eigen::Vector3d pa, pb;
  for (const CapsulePair& cp : capsule_pairs_) {
    const Capsule& A = capsules_[static_cast<std::size_t>(cp.a)];
    const Capsule& B = capsules_[static_cast<std::size_t>(cp.b)];
    const Frame<double>& Xa = fk.X_RL[static_cast<std::size_t>(A.link)];
    const Frame<double>& Xb = fk.X_RL[static_cast<std::size_t>(B.link)];
    const double d = capsule_closest(Xa.R * A.a + Xa.p, Xa.R * A.b + Xa.p, A.radius,
                                     Xb.R * B.a + Xb.p, Xb.R * B.b + Xb.p, B.radius, pa, pb);
    double slope = 0;
    const double e = pair_penalty(d, p, grad ? &slope : nullptr);
    if (e == 0) continue;
    total += e;
    if (!grad) continue;
    const Eigen::Vector3d diff = pa - pb;
    const double len = diff.norm();
    if (!(len > 1e-12)) continue;  // axes crossing: no direction to push along
    const Eigen::Vector3d n = diff / len;
    // d(distance)/dq = n . (dp_a/dq - dp_b/dq); joints above both links cancel.
    auto add = [&](int link, const Eigen::Vector3d& point, double sign) {
      for (const ChainDof& c : chains_[static_cast<std::size_t>(link)]) {
        const Joint& j = m.joints()[static_cast<std::size_t>(c.joint)];
        const Frame<double>& C = fk.X_RL[static_cast<std::size_t>(j.child)];
        const Eigen::Vector3d axis = C.R * j.axis;
        const double v = c.prismatic ? n.dot(axis) : n.dot(axis.cross(point - C.p));
        grad[c.dof] += sign * slope * c.coeff * v;
      }
    };
    add(A.link, pa, 1);
    add(B.link, pb, -1);
  }
  return total;
}

namespace detail {
int limit_collision_vectors(int level) {
  return vector_limit.exchange(level);
}
}  // namespace detail

}  // namespace h3d::mapper
