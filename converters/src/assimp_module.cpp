// The module libh3d_assimp.so: the scene files read through assimp (converters/scene_import.hpp),
// copied out of assimp's structures so that nothing of assimp crosses the module's boundary.

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <string>
#include <vector>

#include <assimp/anim.h>
#include <assimp/config.h>
#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <assimp/Importer.hpp>

#include "converters/mocap.hpp"
#include "converters/src/assimp_api.hpp"
#include "formats/error.hpp"
#include "formats/plugin.hpp"
#include "h3d/stamp_assimp.hpp"

namespace h3d::converters::assimp {
namespace {

static_assert(kBehaviourDefault == aiAnimBehaviour_DEFAULT &&
              kBehaviourConstant == aiAnimBehaviour_CONSTANT &&
              kBehaviourLinear == aiAnimBehaviour_LINEAR &&
              kBehaviourRepeat == aiAnimBehaviour_REPEAT);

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

void animation_from_file(const std::string& path, SourceAnimation& a) {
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
}

bool mesh_from_file(const std::string& path, Mesh& out, std::string& why) {
  Assimp::Importer imp;
  const aiScene* scene =
      imp.ReadFile(path, aiProcess_Triangulate | aiProcess_JoinIdenticalVertices);
  if (!scene || !scene->mRootNode) {
    why = imp.GetErrorString();
    return false;
  }
  // Flatten the node hierarchy with its transforms.
  std::vector<std::pair<const aiNode*, aiMatrix4x4>> stack{
      {scene->mRootNode, scene->mRootNode->mTransformation}};
  while (!stack.empty()) {
    auto [node, X] = stack.back();
    stack.pop_back();
    for (unsigned m = 0; m < node->mNumMeshes; ++m) {
      const aiMesh* mesh = scene->mMeshes[node->mMeshes[m]];
      const int base = static_cast<int>(out.xyz.size() / 3);
      for (unsigned k = 0; k < mesh->mNumVertices; ++k) {
        const aiVector3D p = X * mesh->mVertices[k];
        out.xyz.insert(out.xyz.end(), {p.x, p.y, p.z});
      }
      for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
        const aiFace& face = mesh->mFaces[f];
        if (face.mNumIndices == 3)
          out.triangles.insert(out.triangles.end(), {base + static_cast<int>(face.mIndices[0]),
                                                     base + static_cast<int>(face.mIndices[1]),
                                                     base + static_cast<int>(face.mIndices[2])});
      }
    }
    for (unsigned c = 0; c < node->mNumChildren; ++c)
      stack.emplace_back(node->mChildren[c], X * node->mChildren[c]->mTransformation);
  }
  if (out.xyz.empty()) {
    why = "the mesh has no vertices";
    return false;
  }
  return true;
}
}  // namespace

const Api kApi{mesh_from_file, animation_from_file};

}  // namespace h3d::converters::assimp

H3D_DEFINE_MODULE("assimp", H3D_STAMP_ASSIMP, &h3d::converters::assimp::kApi)
