#include "converters/scene_import.hpp"

#include "converters/mocap.hpp"
#include "converters/src/assimp_api.hpp"
#include "formats/plugin.hpp"
#include "h3d/stamp_assimp.hpp"

namespace h3d::converters::assimp {
namespace {
const Api& api() {
  return plugin::load_api<Api>("assimp", H3D_STAMP_ASSIMP);
}
}  // namespace

bool read_mesh(const std::string& path, Mesh& out, std::string& why) {
  return api().read_mesh(path, out, why);
}

SourceAnimation read_animation(const std::string& path) {
  SourceAnimation a;
  api().read_animation(path, a);
  return a;
}

}  // namespace h3d::converters::assimp
