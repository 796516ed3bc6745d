#include "converters/features.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "converters/motion_ops.hpp"
#include "converters/src/quat.hpp"
#include "formats/error.hpp"

namespace h3d::converters {

using detail::between;
using detail::load3;
using detail::norm;
using detail::Q;
using detail::qinv;
using detail::qmul;
using detail::store3;
using detail::V3;

// --- Encoding (humanml3d.md, "Encoding: 22 joint positions -> features")
// -------------------------------

bool EncodeOptions::IsValid(std::string* why) const {
  auto no = [why](const char* w) {
    if (why) *why = w;
    return false;
  };
  if (!(feet_threshold >= 0) || !std::isfinite(feet_threshold))
    return no("feet_threshold must be >= 0");
  if (!(forward_sigma >= 0) || !std::isfinite(forward_sigma))
    return no("forward_sigma must be >= 0");
  return true;
}

namespace {

[[noreturn]] void degenerate(const std::string& what) {
  throw Error(what);
}

V3 unit(V3 v, const char* what, std::size_t t) {
  const double n = norm(v);
  if (!(n > 0) || !std::isfinite(n))
    degenerate(std::string(what) + " is undefined in frame " + std::to_string(t));
  return (1.0 / n) * v;
}

// forward = normalise(Y x across) with across the normalised sum of the hip and shoulder vectors.
V3 facing(V3 across, std::size_t t) {
  const V3 a = unit(across, "the facing direction (hips and shoulders coincide)", t);
  return {a.z, 0.0, -a.x};  // (0,1,0) x a
}

// A rotation about +Y, as the quaternion (w, 0, y, 0) the facing steps produce: rotating with it is
// bit-identical to the reference's full matrix (whose other entries are exactly 0 and 1), but
// cheaper.
struct YRot {
  double c = 1, s = 0;  // x' = c x + s z, z' = -s x + c z
  explicit YRot(Q q) {
    const double k = 2.0 / (q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
    c = 1 - k * (q.y * q.y);
    s = k * (q.y * q.w);
  }
  V3 operator()(V3 v) const { return {c * v.x + s * v.z, v.y, -s * v.x + c * v.z}; }
};

// One bone of a chain, with its rest direction as an axis and a sign when it is axis-aligned (all
// of HumanML3D's are), so that between(rest, v) skips the multiplications by zero (same result).
struct Bone {
  std::size_t child, parent;
  int axis;  // 0..2, or -1: general direction
  double sign;
  V3 rest;
  bool chain_start;
};

std::vector<Bone> bones_of(const Skeleton& skel) {
  std::vector<Bone> out;
  for (const auto& chain : skel.chains) {
    for (std::size_t b = 1; b < chain.size(); ++b) {
      Bone bn{};
      bn.child = static_cast<std::size_t>(chain[b]);
      bn.parent = static_cast<std::size_t>(chain[b - 1]);
      const auto& u = skel.raw_offsets[bn.child];
      bn.rest = V3{u[0], u[1], u[2]};
      bn.axis = -1;
      for (int a = 0; a < 3; ++a) {
        const bool unit_axis = std::fabs(u[static_cast<std::size_t>(a)]) == 1.0 &&
                               u[static_cast<std::size_t>((a + 1) % 3)] == 0.0 &&
                               u[static_cast<std::size_t>((a + 2) % 3)] == 0.0;
        if (unit_axis) {
          bn.axis = a;
          bn.sign = u[static_cast<std::size_t>(a)];
        }
      }
      bn.chain_start = b == 1;
      out.push_back(bn);
    }
  }
  return out;
}

// between(rest, d) for a bone vector d of length n > 0 (between is invariant to the length of d).
Q rest_to(const Bone& b, V3 d, double n) {
  V3 c;
  double along;
  switch (b.axis) {
    case 0:
      c = {0.0, -d.z, d.y}, along = d.x;
      break;
    case 1:
      c = {d.z, 0.0, -d.x}, along = d.y;
      break;
    case 2:
      c = {-d.y, d.x, 0.0}, along = d.z;
      break;
    default:
      return between(b.rest, d);
  }
  c = b.sign * c;
  const double w = n + b.sign * along;
  const double len =
      std::sqrt(w * w + detail::dot(c, c));  // 0 only when d points exactly against rest
  const double inv = 1.0 / len;
  return {w * inv, c.x * inv, c.y * inv, c.z * inv};
}

// The first two columns of the rotation matrix of a unit quaternion q: [R00, R10, R20, R01, R11,
// R21].
void cont6d_of(Q q, double* out) {
  const double r = q.w, i = q.x, j = q.y, k = q.z;
  out[0] = 1 - 2 * (j * j + k * k);
  out[1] = 2 * (i * j + k * r);
  out[2] = 2 * (i * k - j * r);
  out[3] = 2 * (i * j - k * r);
  out[4] = 1 - 2 * (i * i + k * k);
  out[5] = 2 * (j * k + i * r);
}

}  // namespace

void encode(const double* joints, std::size_t frames, const Skeleton& skel,
            const EncodeOptions& opt, EncodeWorkspace& ws, double* out) {
  std::string why;
  if (!opt.IsValid(&why)) throw Error("invalid encoder options: " + why);
  const std::size_t J = skel.joints();
  const std::size_t T = frames;
  if (T < 2) throw Error("encoding needs at least 2 frames, the clip has " + std::to_string(T));
  const FeatureLayout L{J};
  const std::size_t D = L.dim();
  for (std::size_t k = 0; k < T * J * 3; ++k)
    if (!std::isfinite(joints[k]))
      throw Error("non-finite joint position in frame " + std::to_string(k / (J * 3)));

  ws.pos.resize(T * J * 3);
  ws.glob.resize(T * J * 3);
  double* P = ws.pos.data();
  auto at = [J](double* base, std::size_t t, std::size_t j) { return base + (t * J + j) * 3; };
  auto cat = [J](const double* base, std::size_t t, std::size_t j) {
    return base + (t * J + j) * 3;
  };

  // 1. Uniform skeleton: every bone keeps its direction and takes the target length; the root
  //    trajectory is scaled by the ratio of the leg lengths (target / source, frame 0).
  if (opt.uniform_skeleton) {
    auto bone_len = [&](int j) {
      const int p = skel.parents[static_cast<std::size_t>(j)];
      return norm(load3(cat(joints, 0, static_cast<std::size_t>(j))) -
                  load3(cat(joints, 0, static_cast<std::size_t>(p))));
    };
    const double src_leg = bone_len(skel.leg_joints[0]) + bone_len(skel.leg_joints[1]);
    const double tgt_leg = skel.target_lengths[static_cast<std::size_t>(skel.leg_joints[0])] +
                           skel.target_lengths[static_cast<std::size_t>(skel.leg_joints[1])];
    if (!(src_leg > 0))
      degenerate("the leg has zero length in frame 0 (cannot scale the skeleton)");
    const double scale = tgt_leg / src_leg;
    for (std::size_t t = 0; t < T; ++t) {
      store3(at(P, t, 0), scale * load3(cat(joints, t, 0)));
      for (const auto& chain : skel.chains) {
        for (std::size_t b = 1; b < chain.size(); ++b) {
          const std::size_t c = static_cast<std::size_t>(chain[b]),
                            p = static_cast<std::size_t>(chain[b - 1]);
          const V3 d = load3(cat(joints, t, c)) - load3(cat(joints, t, p));
          const double n = norm(d);
          if (!(n > 0))
            degenerate("zero-length bone " + skel.names[p] + " -> " + skel.names[c] + " in frame " +
                       std::to_string(t));
          store3(at(P, t, c), load3(at(P, t, p)) + (skel.target_lengths[c] / n) * d);
        }
      }
    }
  } else {
    std::copy(joints, joints + T * J * 3, P);
  }

  // 2. Floor; 3. XZ origin at frame 0's root.
  double floor_y = std::numeric_limits<double>::infinity();
  for (std::size_t k = 0; k < T * J; ++k) floor_y = std::min(floor_y, P[3 * k + 1]);
  const double ox = P[0], oz = P[2];
  for (std::size_t k = 0; k < T * J; ++k) {
    P[3 * k] -= ox;
    P[3 * k + 1] -= floor_y;
    P[3 * k + 2] -= oz;
  }

  // 4. Face +Z: across from frame 0 with the right - left order.
  const auto [rh, lh, rs, ls] = skel.face_joints;
  auto across_of = [&](const double* base, std::size_t t, bool swapped_hips) {
    const V3 hips = load3(cat(base, t, static_cast<std::size_t>(rh))) -
                    load3(cat(base, t, static_cast<std::size_t>(lh)));
    const V3 sh = load3(cat(base, t, static_cast<std::size_t>(rs))) -
                  load3(cat(base, t, static_cast<std::size_t>(ls)));
    return swapped_hips ? (sh - hips) : (hips + sh);
  };
  {
    const V3 fwd = unit(facing(across_of(P, 0, false), 0), "the facing direction", 0);
    const Q q0 = between(fwd, V3{0, 0, 1});
    if (!std::isfinite(q0.w)) degenerate("the facing direction of frame 0 is undefined");
    const YRot rot0(q0);
    double* G = ws.glob.data();
    for (std::size_t k = 0; k < T * J; ++k) store3(G + 3 * k, rot0(load3(P + 3 * k)));
  }
  const double* G = ws.glob.data();

  // 6a. Root rotation per frame: facing direction (quirk: hips swapped), smoothed along time.
  ws.fwd.resize(T * 2);  // (x, z): the facing direction is horizontal
  for (std::size_t t = 0; t < T; ++t) {
    const V3 f = facing(across_of(G, t, opt.swapped_ik_hips), t);
    ws.fwd[2 * t] = f.x;
    ws.fwd[2 * t + 1] = f.z;
  }
  gaussian_filter_time(ws.fwd.data(), T, 2, opt.forward_sigma, ws.fwd_s);
  ws.root_rot.resize(T * 4);
  auto rroot = [&](std::size_t t) {
    const double* r = ws.root_rot.data() + 4 * t;
    return Q{r[0], r[1], r[2], r[3]};
  };
  for (std::size_t t = 0; t < T; ++t) {
    const V3 f =
        unit(V3{ws.fwd[2 * t], 0.0, ws.fwd[2 * t + 1]}, "the smoothed facing direction", t);
    Q r = between(f, V3{0, 0, 1});
    if (t == 0 && opt.identity_first_root) r = Q{1, 0, 0, 0};
    if (!std::isfinite(r.w))
      degenerate("the root rotation is undefined in frame " + std::to_string(t));
    double* dst = ws.root_rot.data() + 4 * t;
    dst[0] = r.w, dst[1] = r.x, dst[2] = r.y, dst[3] = r.z;
  }

  const std::size_t rows = T - 1;
  const auto fl = skel.feet_left, fr = skel.feet_right;
  const std::vector<Bone> bones = bones_of(skel);
  for (std::size_t t = 0; t < rows; ++t) {
    double* o = out + t * D;
    const Q r = rroot(t), r1 = rroot(t + 1);
    const YRot M(r), M1(r1);

    // 7. Root: angular velocity (arcsin of y of r[t+1] r[t]^-1), linear velocity in r[t+1]'s frame,
    // height.
    const Q dr = qmul(r1, qinv(r));
    o[L.root_rot_vel()] = std::asin(std::clamp(dr.y, -1.0, 1.0));
    const V3 v = M1(load3(cat(G, t + 1, 0)) - load3(cat(G, t, 0)));
    o[L.root_lin_vel()] = v.x;
    o[L.root_lin_vel() + 1] = v.z;
    o[L.root_height()] = G[(t * J) * 3 + 1];

    // 8. ric: positions relative to the root's x,z, rotated into the root's facing frame.
    const V3 root = load3(cat(G, t, 0));
    for (std::size_t j = 1; j < J; ++j) {
      const V3 p = load3(cat(G, t, j));
      store3(o + L.ric() + 3 * (j - 1), M(V3{p.x - root.x, p.y, p.z - root.z}));
    }

    // 6b. Local rotations by IK along each chain, as 6D. The chain's rotation R starts at the
    // root's; each bone's global rotation is between(rest, v), its local one R^-1 between(rest, v).
    Q R = r;
    for (const Bone& b : bones) {
      if (b.chain_start) R = r;
      const V3 d = load3(cat(G, t, b.child)) - load3(cat(G, t, b.parent));
      const double n = norm(d);
      if (!(n > 0))
        degenerate("zero-length bone " + skel.names[b.parent] + " -> " + skel.names[b.child] +
                   " in frame " + std::to_string(t));
      const Q rot = rest_to(b, d, n);
      if (!std::isfinite(rot.w))  // the reference gives NaN here too (0 / 0)
        degenerate("bone " + skel.names[b.parent] + " -> " + skel.names[b.child] +
                   " points exactly against its "
                   "rest direction in frame " +
                   std::to_string(t) + ": its rotation is undefined");
      cont6d_of(qmul(qinv(R), rot), o + L.rot() + 6 * (b.child - 1));
      R = rot;
    }

    // Local velocities of all joints, in frame t's facing frame.
    for (std::size_t j = 0; j < J; ++j)
      store3(o + L.local_vel() + 3 * j, M(load3(cat(G, t + 1, j)) - load3(cat(G, t, j))));

    // 5. Foot contacts: squared displacement below the threshold.
    auto contact = [&](int j) {
      const V3 d = load3(cat(G, t + 1, static_cast<std::size_t>(j))) -
                   load3(cat(G, t, static_cast<std::size_t>(j)));
      return detail::dot(d, d) < opt.feet_threshold ? 1.0 : 0.0;
    };
    o[L.contacts() + 0] = contact(fl[0]);
    o[L.contacts() + 1] = contact(fl[1]);
    o[L.contacts() + 2] = contact(fr[0]);
    o[L.contacts() + 3] = contact(fr[1]);
  }
}

std::vector<double> encode(const std::vector<double>& joints, std::size_t frames,
                           const Skeleton& skel, const EncodeOptions& opt) {
  if (joints.size() != frames * skel.joints() * 3)
    throw Error("encode: expected " + std::to_string(frames * skel.joints() * 3) + " values, got " +
                std::to_string(joints.size()));
  EncodeWorkspace ws;
  std::vector<double> out(frames >= 2 ? (frames - 1) * feature_dim(skel.joints()) : 0);
  encode(joints.data(), frames, skel, opt, ws, out.data());
  return out;
}

void apply_encode_fixes(const std::vector<std::string>& fixes, EncodeOptions& opt) {
  for (const std::string& f : fixes) {
    if (f == "ik-hips")
      opt.swapped_ik_hips = false;
    else if (f == "first-root")
      opt.identity_first_root = false;
    else
      throw Error("unknown encoder fix '" + f + "' (known: ik-hips, first-root)");
  }
}

}  // namespace h3d::converters
