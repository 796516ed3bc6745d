// export_bvh: the HumanML3D skeleton as BVH, rotations by inverse kinematics on the positions.

#include "converters/bvh_export.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>

#include "converters/skeleton.hpp"
#include "converters/src/quat.hpp"
#include "formats/error.hpp"

namespace h3d::converters {

using detail::V3;

namespace {

constexpr std::size_t kJ = 22;
constexpr double kDeg = 180.0 / 3.14159265358979323846;

// Rest directions of the BVH's T-pose (the bone ending at each joint). Joints that are children of
// the branching joints (1, 2, 3 of the pelvis; 12, 13, 14 of spine3) take their rest offsets from
// the clip instead.
const std::array<V3, kJ> kRestDir = {{
    {0, 0, 0},  {1, 0, 0},  {-1, 0, 0}, {0, 1, 0},  {0, -1, 0}, {0, -1, 0}, {0, 1, 0},  {0, -1, 0},
    {0, -1, 0}, {0, 1, 0},  {0, 0, 1},  {0, 0, 1},  {0, 1, 0},  {1, 0, 0},  {-1, 0, 0}, {0, 1, 0},
    {1, 0, 0},  {-1, 0, 0}, {1, 0, 0},  {-1, 0, 0}, {1, 0, 0},  {-1, 0, 0},
}};
// End Site offsets of the leaf joints (m): toe tip, top of the head, hand.
V3 end_site(std::size_t j) {
  if (j == 10 || j == 11) return {0, 0, 0.05};
  if (j == 15) return {0, 0.10, 0};
  return {j == 20 ? 0.08 : -0.08, 0, 0};
}

struct M3 {
  double m[9];
};
M3 identity() {
  return {{1, 0, 0, 0, 1, 0, 0, 0, 1}};
}
M3 mul(const M3& a, const M3& b) {
  M3 c;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      c.m[3 * i + j] =
          a.m[3 * i] * b.m[j] + a.m[3 * i + 1] * b.m[3 + j] + a.m[3 * i + 2] * b.m[6 + j];
  return c;
}
M3 transpose(const M3& a) {
  M3 t;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) t.m[3 * i + j] = a.m[3 * j + i];
  return t;
}
V3 apply(const M3& a, V3 v) {
  return detail::mrot(a.m, v);
}
V3 unit(V3 v) {
  const double n = detail::norm(v);
  return n > 0 ? (1.0 / n) * v : v;
}

// Shortest-arc rotation taking direction a onto direction b (a half turn about an axis
// perpendicular to a when they are opposite).
M3 rotation_between(V3 a, V3 b) {
  a = unit(a);
  b = unit(b);
  const V3 c = detail::cross(a, b);
  const double d = detail::dot(a, b);
  detail::Q q;
  if (d < -1 + 1e-12) {
    const V3 e = std::fabs(a.x) < 0.9 ? V3{1, 0, 0} : V3{0, 1, 0};
    const V3 ax = unit(detail::cross(a, e));
    q = {0, ax.x, ax.y, ax.z};
  } else {
    const double w = 1 + d, n = std::sqrt(w * w + detail::dot(c, c));
    q = {w / n, c.x / n, c.y / n, c.z / n};
  }
  M3 r;
  detail::qmatrix(q, r.m);
  return r;
}

// The frame spanned by a joint's children: x along `across`, y along `up` made orthogonal to x,
// z = x cross y. false when degenerate.
bool frame_of(V3 across, V3 up, M3& F) {
  const double na = detail::norm(across);
  if (!(na > 1e-9)) return false;
  const V3 x = (1.0 / na) * across;
  const V3 yr = up - detail::dot(up, x) * x;
  const double ny = detail::norm(yr);
  if (!(ny > 1e-9 * std::max(1.0, detail::norm(up)))) return false;
  const V3 y = (1.0 / ny) * yr;
  const V3 z = detail::cross(x, y);
  F = {{x.x, y.x, z.x, x.y, y.y, z.y, x.z, y.z, z.z}};
  return true;
}

int axis_index(char c) {
  return c == 'X' ? 0 : c == 'Y' ? 1 : 2;
}

std::string upper(std::string s) {
  for (char& c : s)
    if (c >= 'a' && c <= 'z') c = static_cast<char>(c - 'a' + 'A');
  return s;
}

void axis_matrix(int axis, double rad, double R[9]) {
  const double c = std::cos(rad), s = std::sin(rad);
  for (int k = 0; k < 9; ++k) R[k] = 0;
  const int p = (axis + 1) % 3, q = (axis + 2) % 3;
  R[3 * axis + axis] = 1;
  R[3 * p + p] = c;
  R[3 * p + q] = -s;
  R[3 * q + p] = s;
  R[3 * q + q] = c;
}

}  // namespace

bool BvhExportOptions::IsValid(std::string* why) const {
  auto bad = [why](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (!(fps > 0) || !std::isfinite(fps) || fps > 100000) return bad("fps must be positive");
  if (!(units > 0) || !std::isfinite(units)) return bad("units must be positive");
  const std::string o = upper(order);
  if (o.size() != 3 || std::count(o.begin(), o.end(), 'X') != 1 ||
      std::count(o.begin(), o.end(), 'Y') != 1 || std::count(o.begin(), o.end(), 'Z') != 1)
    return bad("the rotation order must be a permutation of XYZ, got '" + order + "'");
  return true;
}

void euler_to_matrix(const std::string& order, const double deg[3], double R[9]) {
  const std::string o = upper(order);
  M3 acc = identity();
  for (int k = 0; k < 3; ++k) {
    M3 a;
    axis_matrix(axis_index(o[static_cast<std::size_t>(k)]), deg[k] / kDeg, a.m);
    acc = mul(acc, a);
  }
  for (int k = 0; k < 9; ++k) R[k] = acc.m[k];
}

void matrix_to_euler(const std::string& order, const double R[9], double deg[3]) {
  // R = R_i(a) R_j(b) R_k(c); s = +1 for the cyclic orders (XYZ, YZX, ZXY), -1 otherwise.
  const std::string o = upper(order);
  const int i = axis_index(o[0]), j = axis_index(o[1]), k = axis_index(o[2]);
  const double s = (j == (i + 1) % 3) ? 1.0 : -1.0;
  auto r = [R](int row, int col) { return R[3 * row + col]; };
  const double cb = std::sqrt(r(i, i) * r(i, i) + r(i, j) * r(i, j));
  const double b = std::atan2(s * r(i, k), cb);
  double a, c;
  if (cb > 1e-12) {
    a = std::atan2(-s * r(j, k), r(k, k));
    c = std::atan2(-s * r(i, j), r(i, i));
  } else {  // gimbal lock: c = 0, a from R R_j(b)^T, a rotation about axis i
    c = 0;
    double Rj[9];
    axis_matrix(j, b, Rj);
    M3 Rm, Rjm;
    for (int q = 0; q < 9; ++q) {
      Rm.m[q] = R[q];
      Rjm.m[q] = Rj[q];
    }
    const M3 Mi = mul(Rm, transpose(Rjm));
    const int p = (i + 1) % 3, q2 = (i + 2) % 3;
    a = std::atan2(Mi.m[3 * q2 + p], Mi.m[3 * p + p]);
  }
  deg[0] = a * kDeg;
  deg[1] = b * kDeg;
  deg[2] = c * kDeg;
}

std::string export_bvh(const double* joints, std::size_t frames, const BvhExportOptions& opt,
                       BvhExportReport* report) {
  std::string why;
  if (!opt.IsValid(&why)) throw Error("invalid BVH export options: " + why);
  if (frames == 0) throw Error("empty clip (0 frames)");
  const std::size_t n = frames * kJ * 3;
  for (std::size_t k = 0; k < n; ++k)
    if (!std::isfinite(joints[k]))
      throw Error(std::string(std::isnan(joints[k]) ? "contains NaN" : "contains infinity") +
                  " (first at frame " + std::to_string(k / (kJ * 3)) + ")");
  const Skeleton& sk = Skeleton::humanml3d();
  const std::string order = upper(opt.order);
  auto P = [&](std::size_t t, std::size_t j) { return detail::load3(joints + (t * kJ + j) * 3); };
  auto bone = [&](std::size_t t, std::size_t c) {
    return P(t, c) - P(t, static_cast<std::size_t>(sk.parents[c]));
  };
  std::vector<std::string> warnings;

  // Frames of the branching joints, per frame (a degenerate frame repeats the previous one).
  std::vector<M3> F0(frames), F9(frames);
  std::size_t degenerate = 0;
  for (std::size_t t = 0; t < frames; ++t) {
    if (!frame_of(P(t, 1) - P(t, 2), bone(t, 3), F0[t])) {
      F0[t] = t ? F0[t - 1] : identity();
      ++degenerate;
    }
    if (!frame_of(P(t, 13) - P(t, 14), bone(t, 12), F9[t])) {
      F9[t] = t ? F9[t - 1] : identity();
      ++degenerate;
    }
  }
  if (degenerate)
    warnings.push_back(std::to_string(degenerate) +
                       " pelvis or spine3 frames are undefined (coincident hips or collars, or a "
                       "spine along them): the previous frame's rotation is used");

  // Rest offsets (m).
  std::array<V3, kJ> off{};
  for (std::size_t c = 1; c < kJ; ++c) {
    const int p = sk.parents[c];
    if (p == 0 || p == 9) {
      V3 acc{0, 0, 0};
      for (std::size_t t = 0; t < frames; ++t)
        acc = acc + apply(transpose(p == 0 ? F0[t] : F9[t]), bone(t, c));
      off[c] = (1.0 / static_cast<double>(frames)) * acc;
    } else {
      double len = 0;
      for (std::size_t t = 0; t < frames; ++t) len += detail::norm(bone(t, c));
      off[c] = (len / static_cast<double>(frames)) * kRestDir[c];
    }
  }
  std::array<int, kJ> child{};
  child.fill(-1);
  std::array<int, kJ> nchild{};
  for (std::size_t c = 1; c < kJ; ++c) {
    child[static_cast<std::size_t>(sk.parents[c])] = static_cast<int>(c);
    ++nchild[static_cast<std::size_t>(sk.parents[c])];
  }
  // Depth-first order of the BVH hierarchy (children in index order).
  std::vector<std::size_t> dfs;
  {
    std::vector<std::size_t> stack{0};
    while (!stack.empty()) {
      const std::size_t j = stack.back();
      stack.pop_back();
      dfs.push_back(j);
      for (std::size_t c = kJ; c-- > 1;)
        if (static_cast<std::size_t>(sk.parents[c]) == j) stack.push_back(c);
    }
  }

  // Rotations: global B per joint and frame, local Euler angles per joint and frame.
  std::vector<double> angles(frames * kJ * 3);
  double max_err = 0;
  std::size_t worst_t = 0, worst_j = 0;
  std::array<M3, kJ> B;
  std::array<V3, kJ> fk;
  for (std::size_t t = 0; t < frames; ++t) {
    for (std::size_t j : dfs) {
      const M3 Bp = j == 0 ? identity() : B[static_cast<std::size_t>(sk.parents[j])];
      if (j == 0) {
        B[j] = F0[t];
      } else if (j == 9) {
        B[j] = F9[t];
      } else if (nchild[j] == 1) {
        const std::size_t c = static_cast<std::size_t>(child[j]);
        const V3 v = apply(transpose(Bp), bone(t, c));
        B[j] = detail::norm(v) > 0 ? mul(Bp, rotation_between(off[c], v)) : Bp;
      } else {
        B[j] = Bp;  // a leaf
      }
      const M3 local = mul(transpose(Bp), B[j]);
      double* a = &angles[(t * kJ + j) * 3];
      matrix_to_euler(order, local.m, a);
      if (t > 0)  // unwrap, so that the curves are continuous
        for (int k = 0; k < 3; ++k) {
          const double prev = angles[((t - 1) * kJ + j) * 3 + static_cast<std::size_t>(k)];
          a[k] += 360.0 * std::round((prev - a[k]) / 360.0);
        }
    }
    // Forward kinematics from the written angles (as the importer will see them).
    std::array<M3, kJ> G;
    for (std::size_t j : dfs) {
      M3 L;
      euler_to_matrix(order, &angles[(t * kJ + j) * 3], L.m);
      if (j == 0) {
        G[j] = L;
        fk[j] = P(t, 0);
      } else {
        const std::size_t p = static_cast<std::size_t>(sk.parents[j]);
        G[j] = mul(G[p], L);
        fk[j] = fk[p] + apply(G[p], off[j]);
      }
      const double e = detail::norm(fk[j] - P(t, j));
      if (e > max_err) {
        max_err = e;
        worst_t = t;
        worst_j = j;
      }
    }
  }
  if (max_err > 1e-4)
    warnings.push_back("the BVH reproduces the positions within " + std::to_string(max_err) +
                       " m only (worst: " + sk.names[worst_j] + " at frame " +
                       std::to_string(worst_t) +
                       "): the clip's bone lengths change or its hips and collars do not move "
                       "rigidly");

  // Text.
  const double k = 1.0 / opt.units;
  std::string s;
  s.reserve(4096 + frames * kJ * 3 * 12);
  char buf[256];
  auto line = [&](int depth, const std::string& text) {
    s.append(static_cast<std::size_t>(depth), '\t');
    s += text;
    s += '\n';
  };
  auto clean = [](double v) { return std::fabs(v) < 5e-7 ? 0.0 : v; };  // no "-0.000000"
  auto vec = [&](V3 v) {
    std::snprintf(buf, sizeof buf, "%.6f %.6f %.6f", clean(v.x * k), clean(v.y * k),
                  clean(v.z * k));
    return std::string(buf);
  };
  const std::string rot_channels =
      std::string(1, order[0]) + "rotation " + order[1] + "rotation " + order[2] + "rotation";
  s += "HIERARCHY\n";
  // Recursive writer without recursion: emit opening lines in DFS order, closing braces by depth.
  std::array<int, kJ> depth{};
  for (std::size_t c = 1; c < kJ; ++c)
    depth[c] = depth[static_cast<std::size_t>(sk.parents[c])] + 1;
  std::vector<std::size_t> open;
  for (std::size_t idx = 0; idx < dfs.size(); ++idx) {
    const std::size_t j = dfs[idx];
    while (!open.empty() && depth[open.back()] >= depth[j]) {
      line(depth[open.back()], "}");
      open.pop_back();
    }
    line(depth[j], (j == 0 ? "ROOT " : "JOINT ") + sk.names[j]);
    line(depth[j], "{");
    line(depth[j] + 1, "OFFSET " + (j == 0 ? vec({0, 0, 0}) : vec(off[j])));
    line(depth[j] + 1, j == 0 ? "CHANNELS 6 Xposition Yposition Zposition " + rot_channels
                              : "CHANNELS 3 " + rot_channels);
    if (nchild[j] == 0) {
      line(depth[j] + 1, "End Site");
      line(depth[j] + 1, "{");
      line(depth[j] + 2, "OFFSET " + vec(end_site(j)));
      line(depth[j] + 1, "}");
    }
    open.push_back(j);
  }
  while (!open.empty()) {
    line(depth[open.back()], "}");
    open.pop_back();
  }
  s += "MOTION\n";
  s += "Frames: " + std::to_string(frames) + "\n";
  std::snprintf(buf, sizeof buf, "Frame Time: %.9g\n", 1.0 / opt.fps);
  s += buf;
  for (std::size_t t = 0; t < frames; ++t) {
    for (std::size_t idx = 0; idx < dfs.size(); ++idx) {
      const std::size_t j = dfs[idx];
      if (j == 0) {
        s += vec(P(t, 0));
        s += ' ';
      }
      const double* a = &angles[(t * kJ + j) * 3];
      std::snprintf(buf, sizeof buf, "%.6f %.6f %.6f", clean(a[0]), clean(a[1]), clean(a[2]));
      s += buf;
      s += idx + 1 < dfs.size() ? ' ' : '\n';
    }
  }
  if (report) {
    report->max_error = max_err;
    report->worst_frame = worst_t;
    report->worst_joint = worst_j;
    report->warnings = warnings;
  }
  return s;
}

}  // namespace h3d::converters
