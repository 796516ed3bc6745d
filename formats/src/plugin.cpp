#include "formats/plugin.hpp"

#include <dlfcn.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>

#include "formats/error.hpp"
#include "formats/files.hpp"

namespace fs = std::filesystem;

namespace h3d::plugin {
namespace {

using Entry = const ModuleInfo* (*)();

const void* open_module(const std::string& name, const std::string& stamp) {
  const std::string file = file_name(name);
  std::string looked;
  for (const auto& [dir, why] : search_path()) {
    const fs::path path = fs::path(dir) / file;
    std::error_code ec;
    if (!fs::exists(path, ec)) {
      looked += "\n  " + dir + " (" + why + ")";
      continue;
    }
    void* h = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (!h) {
      const char* e = dlerror();
      throw Error(path.string(),
                  "the module '" + name + "' cannot be loaded: " + (e ? e : "dlopen failed"));
    }
    dlerror();
    auto entry = reinterpret_cast<Entry>(dlsym(h, H3D_MODULE_ENTRY_NAME));
    if (!entry) {
      const char* e = dlerror();
      throw Error(path.string(), "is not an h3d module of this version (no " +
                                     std::string(H3D_MODULE_ENTRY_NAME) +
                                     "): " + (e ? e : "dlsym failed"));
    }
    const ModuleInfo* info = entry();
    auto refuse = [&](const std::string& what) {
      throw Error(path.string(), "the module '" + name + "' is stale or foreign (" + what +
                                     "); rebuild or reinstall h3dkit, or remove the file");
    };
    if (!info || info->entry_version != kEntryVersion) refuse("another module entry version");
    if (!info->name || name != info->name)
      refuse(std::string("it calls itself '") + (info->name ? info->name : "") + "'");
    if (!info->stamp || stamp != info->stamp)
      refuse(std::string("built against other headers: stamp ") + (info->stamp ? info->stamp : "") +
             ", this program expects " + stamp);
    if (!info->compiler || std::strcmp(info->compiler, __VERSION__) != 0)
      refuse(std::string("built by compiler ") + (info->compiler ? info->compiler : "?") +
             ", this program by " + __VERSION__);
    if (!info->api) refuse("it has no function table");
    if (const char* v = std::getenv("H3D_PLUGIN_VERBOSE"); v && *v && *v != '0')
      std::fprintf(stderr, "h3d: module '%s' loaded from %s\n", name.c_str(), path.c_str());
    return info->api;
  }
  throw Error("the module '" + name + "' (" + file + ") was not found; looked in:" + looked);
}

}  // namespace

std::string file_name(const std::string& name) {
  return "libh3d_" + name + ".so";
}

std::vector<std::pair<std::string, std::string>> search_path() {
  std::vector<std::pair<std::string, std::string>> dirs;
  if (const char* env = std::getenv("H3D_PLUGIN_DIR"); env && *env)
    dirs.emplace_back(env, "$H3D_PLUGIN_DIR");
  const std::string exe = files::exe_dir(), code = files::code_dir();
  if (!code.empty() && code != exe) {  // the Python module, PREFIX/lib/h3dkit/python
    dirs.emplace_back(code, "the Python module's folder");
    dirs.emplace_back((fs::path(code) / "..").lexically_normal().string(),
                      "the install layout (Python module)");
  }
  if (!exe.empty()) {
    dirs.emplace_back(exe, "the program's folder");
    dirs.emplace_back((fs::path(exe) / ".." / "lib" / "h3dkit").lexically_normal().string(),
                      "the install layout");
  }
#ifdef H3D_BUILD_MODULE_DIR
  dirs.emplace_back(H3D_BUILD_MODULE_DIR, "the build tree");
#endif
  return dirs;
}

const void* load(const std::string& name, const std::string& stamp) {
  static std::mutex mutex;
  static std::map<std::string, const void*> loaded;
  const std::lock_guard<std::mutex> lock(mutex);
  const auto it = loaded.find(name);
  if (it != loaded.end()) return it->second;
  const void* api = open_module(name, stamp);
  loaded.emplace(name, api);
  return api;
}

}  // namespace h3d::plugin
