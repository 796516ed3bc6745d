// SourceAnimation: an assimp scene's node tree and first animation, copied into double precision
// (by the module libh3d_assimp.so, assimp_module.cpp) and evaluated at any time.

#include <algorithm>
#include <cmath>
#include <map>

#include "converters/mocap.hpp"
#include "converters/scene_import.hpp"
#include "converters/src/assimp_api.hpp"
#include "converters/src/quat.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"

namespace h3d::converters {

using detail::Q;

namespace {

std::string lower(std::string s) {
  for (char& c : s)
    if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
  return s;
}

// Index of the segment [k, k+1] of sorted times containing t (k = -1 before, n-1 after), and the
// interpolation weight.
void locate(const std::vector<double>& times, double t, int behaviour_pre, int behaviour_post,
            std::size_t& k0, std::size_t& k1, double& w) {
  const std::size_t n = times.size();
  k0 = k1 = 0;
  w = 0;
  if (n == 1) return;
  const double t0 = times.front(), t1 = times.back();
  if (t < t0 || t > t1) {
    const int b = t < t0 ? behaviour_pre : behaviour_post;
    if (b == assimp::kBehaviourRepeat && t1 > t0) {
      t = t0 + std::fmod(std::fmod(t - t0, t1 - t0) + (t1 - t0), t1 - t0);
    } else if (b == assimp::kBehaviourLinear) {
      k0 = t < t0 ? 0 : n - 2;
      k1 = k0 + 1;
      w = (t - times[k0]) / (times[k1] - times[k0]);
      return;
    } else {  // DEFAULT and CONSTANT: the nearest key
      k0 = k1 = t < t0 ? 0 : n - 1;
      return;
    }
  }
  const auto it = std::upper_bound(times.begin(), times.end(), t);
  std::size_t hi = static_cast<std::size_t>(it - times.begin());
  if (hi >= n) {
    k0 = k1 = n - 1;
    return;
  }
  if (hi == 0) hi = 1;
  k0 = hi - 1;
  k1 = hi;
  const double span = times[k1] - times[k0];
  w = span > 0 ? (t - times[k0]) / span : 0;
}

std::array<double, 3> lerp3(const std::vector<std::array<double, 3>>& v, std::size_t a,
                            std::size_t b, double w) {
  return {v[a][0] + w * (v[b][0] - v[a][0]), v[a][1] + w * (v[b][1] - v[a][1]),
          v[a][2] + w * (v[b][2] - v[a][2])};
}

Q slerp(const std::array<double, 4>& qa, const std::array<double, 4>& qb, double w) {
  Q a{qa[0], qa[1], qa[2], qa[3]}, b{qb[0], qb[1], qb[2], qb[3]};
  double d = a.w * b.w + a.x * b.x + a.y * b.y + a.z * b.z;
  if (d < 0) {  // the shorter way round
    b = {-b.w, -b.x, -b.y, -b.z};
    d = -d;
  }
  double wa = 1 - w, wb = w;
  if (d < 0.9999999) {
    const double th = std::acos(std::min(1.0, d));
    wa = std::sin((1 - w) * th) / std::sin(th);
    wb = std::sin(w * th) / std::sin(th);
  }
  Q q{wa * a.w + wb * b.w, wa * a.x + wb * b.x, wa * a.y + wb * b.y, wa * a.z + wb * b.z};
  const double n = std::sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
  return {q.w / n, q.x / n, q.y / n, q.z / n};
}

}  // namespace

SourceAnimation SourceAnimation::load(const std::string& path) {
  if (!files::exists(path)) throw Error(path, "no such file");
  if (files::is_directory(path)) throw Error(path, "is a folder");
  return assimp::read_animation(path);
}

void SourceAnimation::positions(double t, std::vector<double>& out) const {
  const std::size_t n = nodes.size();
  out.resize(3 * n);
  // Global 3x4 transforms, row-major.
  thread_local std::vector<std::array<double, 12>> glob;
  glob.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    std::array<double, 12> local;
    const int c = channel[i];
    if (c < 0) {
      local = rest[i];
    } else {
      const SourceChannel& ch = channels[static_cast<std::size_t>(c)];
      std::size_t a, b;
      double w;
      std::array<double, 3> p{rest[i][3], rest[i][7], rest[i][11]}, s{1, 1, 1};
      Q q{1, 0, 0, 0};
      if (!ch.pos.empty()) {
        locate(ch.pos_t, t, ch.pre, ch.post, a, b, w);
        p = lerp3(ch.pos, a, b, w);
      }
      if (!ch.scl.empty()) {
        locate(ch.scl_t, t, ch.pre, ch.post, a, b, w);
        s = lerp3(ch.scl, a, b, w);
      }
      if (!ch.rot.empty()) {
        locate(ch.rot_t, t, ch.pre, ch.post, a, b, w);
        q = slerp(ch.rot[a], ch.rot[b], w);
      }
      double r[9];
      detail::qmatrix(q, r);
      // local = T * R * S
      for (int row = 0; row < 3; ++row) {
        for (int col = 0; col < 3; ++col) local[4 * row + col] = r[3 * row + col] * s[col];
        local[4 * row + 3] = p[row];
      }
    }
    const int par = nodes[i].parent;
    if (par < 0) {
      glob[i] = local;
    } else {
      const auto& g = glob[static_cast<std::size_t>(par)];
      std::array<double, 12>& o = glob[i];
      for (int row = 0; row < 3; ++row) {
        for (int col = 0; col < 4; ++col) {
          double v = g[4 * row + 0] * local[col] + g[4 * row + 1] * local[4 + col] +
                     g[4 * row + 2] * local[8 + col];
          if (col == 3) v += g[4 * row + 3];
          o[4 * row + col] = v;
        }
      }
    }
    out[3 * i] = glob[i][3];
    out[3 * i + 1] = glob[i][7];
    out[3 * i + 2] = glob[i][11];
  }
}

int SourceAnimation::find(const std::string& name) const {
  int hit = -1;
  for (std::size_t i = 0; i < nodes.size(); ++i) {
    if (nodes[i].helper || nodes[i].name != name) continue;
    if (hit >= 0) return -2;
    hit = static_cast<int>(i);
  }
  if (hit >= 0) return hit;
  const std::string ln = lower(name);
  for (std::size_t i = 0; i < nodes.size(); ++i) {
    if (nodes[i].helper || lower(nodes[i].name) != ln) continue;
    if (hit >= 0) return -2;
    hit = static_cast<int>(i);
  }
  if (hit >= 0) return hit;
  for (std::size_t i = 0; i < nodes.size(); ++i) {
    if (nodes[i].helper) continue;
    const std::string nn = lower(nodes[i].name);
    if (nn.size() <= ln.size() || nn.compare(nn.size() - ln.size(), ln.size(), ln) != 0) continue;
    const char sep = nn[nn.size() - ln.size() - 1];
    if (sep != ':' && sep != '_' && sep != ' ' && sep != '.' && sep != '-' && sep != '/') continue;
    if (hit >= 0) return -2;
    hit = static_cast<int>(i);
  }
  return hit;
}

}  // namespace h3d::converters
