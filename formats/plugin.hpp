#pragma once
/// @file
/// @brief Modules loaded on first use: the parts of h3dkit that need heavy libraries (OpenCV's
/// drawing, Ceres, assimp) are shared objects libh3d_NAME.so opened with dlopen() when a command
/// needs them, so that every other command starts without loading those libraries.
///
/// A module exports one symbol, H3D_MODULE_ENTRY (hidden visibility for everything else), which
/// returns its ModuleInfo. The stamp is a hash of the headers the module was compiled against
/// (cmake/h3d_module.cmake): a module built from other sources is refused rather than called.

#include <cstdint>
#include <string>
#include <vector>

namespace h3d::plugin {

/// @brief Layout version of ModuleInfo, part of the entry symbol's name.
constexpr std::uint32_t kEntryVersion = 1;

/// @brief What a module's entry returns.
struct ModuleInfo {
  std::uint32_t entry_version;  ///< kEntryVersion
  const char* name;             ///< "draw_opencv" for libh3d_draw_opencv.so
  const char* stamp;            ///< the interface stamp it was compiled with
  const char* compiler;         ///< __VERSION__ of its compiler (C++ ABI)
  const void* api;              ///< the module's table of functions (its type is per module)
};

/// @brief Loads libh3d_NAME.so once (thread-safe; later calls return the same table), checks its
/// name, entry version, stamp and compiler, and returns its table. Searches, in order:
/// $H3D_PLUGIN_DIR, the running program's folder, ../lib/h3dkit beside it (the install layout)
/// and the build tree's module folder; the first file found is the one loaded.
/// With $H3D_PLUGIN_VERBOSE set (not "0"), says on stderr which file each module came from.
/// @throws h3d::Error naming the module, the folders searched or the file found, and dlerror().
const void* load(const std::string& name, const std::string& stamp);

/// @brief load() cast to the module's table type.
template <class Api>
const Api& load_api(const std::string& name, const std::string& stamp) {
  return *static_cast<const Api*>(load(name, stamp));
}

/// @brief The folders load() searches, in order, each with why it is there.
std::vector<std::pair<std::string, std::string>> search_path();

/// @brief The file name of a module: "libh3d_" + name + ".so".
std::string file_name(const std::string& name);

}  // namespace h3d::plugin

#define H3D_MODULE_ENTRY h3d_module_entry_v1
#define H3D_MODULE_ENTRY_NAME "h3d_module_entry_v1"

/// @brief In a module's source: defines the entry returning {name, stamp, api}.
#define H3D_DEFINE_MODULE(NAME, STAMP, API_PTR)                                            \
  extern "C" __attribute__((visibility("default"))) const ::h3d::plugin::ModuleInfo*       \
  H3D_MODULE_ENTRY() {                                                                     \
    static const ::h3d::plugin::ModuleInfo info{::h3d::plugin::kEntryVersion, NAME, STAMP, \
                                                __VERSION__, API_PTR};                     \
    return &info;                                                                          \
  }
