// SourceAnimation: an assimp scene's node tree and first animation, copied into double precision
// and evaluated at any time.

#include <algorithm>
#include <cmath>
#include <map>

#include <assimp/anim.h>
#include <assimp/config.h>
#include <assimp/scene.h>
#include <assimp/Importer.hpp>

#include "converters/mocap.hpp"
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
    if (b == aiAnimBehaviour_REPEAT && t1 > t0) {
      t = t0 + std::fmod(std::fmod(t - t0, t1 - t0) + (t1 - t0), t1 - t0);
    } else if (b == aiAnimBehaviour_LINEAR) {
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

void copy_vector_keys(const aiVectorKey* keys, unsigned n, std::vector<double>& t,
                      std::vector<std::array<double, 3>>& v) {
  t.resize(n);
  v.resize(n);
  for (unsigned k = 0; k < n; ++k) {
    t[k] = keys[k].mTime;
    v[k] = {keys[k].mValue.x, keys[k].mValue.y, keys[k].mValue.z};
  }
}

bool sorted_strictly(const std::vector<double>& t) {
  for (std::size_t k = 1; k < t.size(); ++k)
    if (!(t[k] > t[k - 1])) return false;
  return true;
}

}  // namespace

SourceAnimation SourceAnimation::load(const std::string& path) {
  if (!files::exists(path)) throw Error(path, "no such file");
  if (files::is_directory(path)) throw Error(path, "is a folder");
  Assimp::Importer imp;
  imp.SetPropertyInteger(AI_CONFIG_IMPORT_NO_SKELETON_MESHES, 1);
  imp.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_MATERIALS, false);
  imp.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_TEXTURES, false);
  imp.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_CAMERAS, false);
  imp.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_LIGHTS, false);
  imp.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_ANIMATIONS, true);
  const aiScene* scene = imp.ReadFile(path, 0);
  if (!scene) throw Error(path, std::string("cannot import (assimp): ") + imp.GetErrorString());
  if (!scene->mRootNode) throw Error(path, "the scene has no nodes");
  if (scene->mNumAnimations == 0 || !scene->mAnimations)
    throw Error(path, "has no animation (a skeleton or model without motion)");

  SourceAnimation a;
  // Nodes, parents first (iterative depth-first walk).
  std::vector<std::pair<const aiNode*, int>> stack{{scene->mRootNode, -1}};
  std::map<std::string, int> by_name;
  while (!stack.empty()) {
    auto [node, parent] = stack.back();
    stack.pop_back();
    const int idx = static_cast<int>(a.nodes.size());
    SourceNode n;
    n.name = node->mName.C_Str();
    n.parent = parent;
    n.helper = n.name.find("$AssimpFbx$") != std::string::npos;
    a.nodes.push_back(n);
    by_name.emplace(n.name, idx);
    const aiMatrix4x4& m = node->mTransformation;
    a.rest.push_back({m.a1, m.a2, m.a3, m.a4, m.b1, m.b2, m.b3, m.b4, m.c1, m.c2, m.c3, m.c4});
    for (unsigned c = node->mNumChildren; c-- > 0;) stack.push_back({node->mChildren[c], idx});
    if (a.nodes.size() > 1000000) throw Error(path, "too many nodes");
  }
  a.channel.assign(a.nodes.size(), -1);

  const aiAnimation* anim = scene->mAnimations[0];
  if (scene->mNumAnimations > 1)
    a.warnings.push_back("the file holds " + std::to_string(scene->mNumAnimations) +
                         " animations; the first ('" + std::string(anim->mName.C_Str()) +
                         "') is imported");
  double tps = anim->mTicksPerSecond;
  if (!(tps > 0) || !std::isfinite(tps)) {
    tps = 25;
    a.warnings.push_back("the animation does not give its ticks per second; 25 assumed");
  }
  double t_min = INFINITY, t_max = -INFINITY;
  std::size_t most_keys = 0;
  std::vector<double> densest;
  for (unsigned c = 0; c < anim->mNumChannels; ++c) {
    const aiNodeAnim* na = anim->mChannels[c];
    if (!na) continue;
    const auto it = by_name.find(na->mNodeName.C_Str());
    if (it == by_name.end()) {
      a.warnings.push_back("animation channel for unknown node '" +
                           std::string(na->mNodeName.C_Str()) + "' ignored");
      continue;
    }
    SourceChannel ch;
    copy_vector_keys(na->mPositionKeys, na->mNumPositionKeys, ch.pos_t, ch.pos);
    copy_vector_keys(na->mScalingKeys, na->mNumScalingKeys, ch.scl_t, ch.scl);
    ch.rot_t.resize(na->mNumRotationKeys);
    ch.rot.resize(na->mNumRotationKeys);
    for (unsigned k = 0; k < na->mNumRotationKeys; ++k) {
      const aiQuatKey& key = na->mRotationKeys[k];
      ch.rot_t[k] = key.mTime;
      const double w = key.mValue.w, x = key.mValue.x, y = key.mValue.y, z = key.mValue.z;
      const double n = std::sqrt(w * w + x * x + y * y + z * z);
      if (!(n > 0) || !std::isfinite(n))
        throw Error(path, "node '" + std::string(na->mNodeName.C_Str()) +
                              "': a rotation key is not a valid rotation (" +
                              (std::isfinite(n) ? "zero" : "NaN or infinite") + ")");
      ch.rot[k] = {w / n, x / n, y / n, z / n};
    }
    ch.pre = static_cast<int>(na->mPreState);
    ch.post = static_cast<int>(na->mPostState);
    for (const auto* ts : {&ch.pos_t, &ch.rot_t, &ch.scl_t}) {
      if (!sorted_strictly(*ts))
        throw Error(path, "node '" + std::string(na->mNodeName.C_Str()) +
                              "': animation keys are not in increasing time order");
      for (double t : *ts)
        if (!std::isfinite(t)) throw Error(path, "an animation key time is not finite");
      if (!ts->empty()) {
        t_min = std::min(t_min, ts->front());
        t_max = std::max(t_max, ts->back());
      }
      if (ts->size() > most_keys) {
        most_keys = ts->size();
        densest = *ts;
      }
    }
    for (const auto* vs : {&ch.pos, &ch.scl})
      for (const auto& v : *vs)
        if (!std::isfinite(v[0]) || !std::isfinite(v[1]) || !std::isfinite(v[2]))
          throw Error(path, "node '" + std::string(na->mNodeName.C_Str()) +
                                "': an animation key is NaN or infinite");
    a.channel[static_cast<std::size_t>(it->second)] = static_cast<int>(a.channels.size());
    a.channels.push_back(std::move(ch));
  }
  if (a.channels.empty() || !(t_max >= t_min)) throw Error(path, "the animation has no keys");
  // Source frame rate: the median key interval of the most densely keyed series. A frame time
  // written rounded (BVH's 0.0083333 for 1/120 s) is read as the whole rate it stands for, and the
  // key times are scaled to it, so that 20 fps samples fall on source frames.
  if (densest.size() >= 2) {
    std::vector<double> d(densest.size() - 1);
    for (std::size_t k = 1; k < densest.size(); ++k) d[k - 1] = densest[k] - densest[k - 1];
    std::nth_element(d.begin(), d.begin() + static_cast<long>(d.size() / 2), d.end());
    const double fr = tps / d[d.size() / 2];
    const double whole = std::round(fr);
    if (whole >= 1 && std::fabs(fr - whole) <= 1e-4 * whole) {
      tps *= whole / fr;
      a.frame_rate = whole;
    } else {
      a.frame_rate = fr;
    }
  }
  for (SourceChannel& ch : a.channels)
    for (auto* ts : {&ch.pos_t, &ch.rot_t, &ch.scl_t})
      for (double& t : *ts) t /= tps;
  a.start = t_min / tps;
  a.end = t_max / tps;
  for (const auto& m : a.rest)
    for (double v : m)
      if (!std::isfinite(v)) throw Error(path, "a node transformation is NaN or infinite");
  return a;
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
