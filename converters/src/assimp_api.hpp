#pragma once
// Internal: the function table of the module libh3d_assimp.so (assimp_module.cpp), used by
// scene_import.cpp.

#include <string>

#include "converters/mocap.hpp"
#include "converters/scene_import.hpp"

namespace h3d::converters::assimp {

// assimp's aiAnimBehaviour values, which SourceChannel::pre and post hold.
constexpr int kBehaviourDefault = 0, kBehaviourConstant = 1, kBehaviourLinear = 2,
              kBehaviourRepeat = 3;

struct Api {
  bool (*read_mesh)(const std::string& path, Mesh& out, std::string& why);
  // Throws h3d::Error naming the file.
  void (*read_animation)(const std::string& path, SourceAnimation& out);
};

}  // namespace h3d::converters::assimp
