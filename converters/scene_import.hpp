#pragma once
/// @file
/// @brief Scene files read through assimp. assimp lives in the module libh3d_assimp.so
/// (formats/plugin.hpp), loaded when the first file is read, so that commands which read none do
/// not load it.

#include <string>
#include <vector>

namespace h3d::converters {

struct SourceAnimation;

namespace assimp {

/// @brief Every mesh of a file as triangles, with its node transforms applied (float, as assimp
/// computes them), in the file's units.
struct Mesh {
  std::vector<float> xyz;      ///< vertices x 3
  std::vector<int> triangles;  ///< triangles x 3 vertex indices
};

/// @brief Reads a mesh file (triangulated, identical vertices joined). False with `why` set when
/// assimp cannot read it or it has no vertices.
/// @throws h3d::Error when the module cannot be loaded.
bool read_mesh(const std::string& path, Mesh& out, std::string& why);

/// @brief The node tree and first animation of a motion-capture file (SourceAnimation::load()).
/// @throws h3d::Error naming the file, or when the module cannot be loaded.
SourceAnimation read_animation(const std::string& path);

}  // namespace assimp
}  // namespace h3d::converters
