// plugin::load: finding, loading once, and refusing modules, with the test modules of
// tests/support/test_module.cpp (in H3D_TEST_MODULE_DIR) and damaged files made here.

#include <dlfcn.h>
#include <gtest/gtest.h>
#include <stdlib.h>

#include <filesystem>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "formats/error.hpp"
#include "formats/plugin.hpp"
#include "tests/support/test_module_api.hpp"
#include "tests/support/test_support.hpp"
#include "tests/unit/formats/npy_builder.hpp"

namespace fs = std::filesystem;

namespace h3d {
namespace {

using test::ModuleApi;

// Points $H3D_PLUGIN_DIR at a folder for one test.
class PluginDir {
 public:
  explicit PluginDir(const std::string& dir) {
    if (const char* old = getenv("H3D_PLUGIN_DIR")) old_ = old, had_ = true;
    setenv("H3D_PLUGIN_DIR", dir.c_str(), 1);
  }
  ~PluginDir() {
    if (had_)
      setenv("H3D_PLUGIN_DIR", old_.c_str(), 1);
    else
      unsetenv("H3D_PLUGIN_DIR");
  }

 private:
  std::string old_;
  bool had_ = false;
};

std::string error_of(const std::string& name, const std::string& stamp) {
  try {
    plugin::load(name, stamp);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

bool has(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

TEST(Plugin, LoadsAModuleOnceAndCallsItsTable) {
  PluginDir d(H3D_TEST_MODULE_DIR);
  const ModuleApi& a = plugin::load_api<ModuleApi>("test_good", H3D_TEST_GOOD_STAMP);
  EXPECT_EQ(a.add(2, 3), 5);
  EXPECT_STREQ(a.name, "test_good");
  EXPECT_EQ(&plugin::load_api<ModuleApi>("test_good", H3D_TEST_GOOD_STAMP), &a);
  // The same table from every thread.
  std::vector<const void*> got(8);
  std::vector<std::thread> ts;
  for (std::size_t i = 0; i < got.size(); ++i)
    ts.emplace_back([&, i] { got[i] = plugin::load("test_good", H3D_TEST_GOOD_STAMP); });
  for (auto& t : ts) t.join();
  EXPECT_EQ(std::set<const void*>(got.begin(), got.end()), std::set<const void*>{&a});
}

TEST(Plugin, ConcurrentFirstLoadsGiveOneTable) {
  PluginDir d(H3D_TEST_MODULE_DIR);
  std::vector<const void*> got(8);
  std::vector<std::thread> ts;
  for (std::size_t i = 0; i < got.size(); ++i)
    ts.emplace_back([&, i] { got[i] = plugin::load("test_good2", H3D_TEST_GOOD_STAMP); });
  for (auto& t : ts) t.join();
  EXPECT_EQ(std::set<const void*>(got.begin(), got.end()).size(), 1u);
  EXPECT_EQ(static_cast<const ModuleApi*>(got[0])->add(40, 2), 42);
}

TEST(Plugin, SearchOrderIsEnvironmentProgramInstallBuild) {
  PluginDir d("/some/where");
  const auto dirs = plugin::search_path();
  ASSERT_GE(dirs.size(), 4u);
  EXPECT_EQ(dirs[0].first, "/some/where");
  const std::string exe = fs::read_symlink("/proc/self/exe").parent_path().string();
  EXPECT_EQ(dirs[1].first, exe);
  EXPECT_EQ(dirs[2].first, (fs::path(exe) / ".." / "lib" / "h3dkit").lexically_normal().string());
  EXPECT_EQ(dirs[3].first, H3D_BUILD_MODULE_DIR);
  EXPECT_EQ(plugin::file_name("ceres"), "libh3d_ceres.so");
}

TEST(Plugin, AMissingModuleNamesItselfAndEveryFolderSearched) {
  PluginDir d(test::scratch_dir());
  const std::string e = error_of("test_no_such_module", "x");
  EXPECT_TRUE(
      has(e, "the module 'test_no_such_module' (libh3d_test_no_such_module.so) was not found"))
      << e;
  for (const auto& [dir, why] : plugin::search_path()) {
    EXPECT_TRUE(has(e, dir)) << e;
    EXPECT_TRUE(has(e, why)) << e;
  }
  // A failed search is not remembered as a success.
  EXPECT_THROW(plugin::load("test_no_such_module", "x"), Error);
}

TEST(Plugin, AStaleModuleIsRefusedWithBothStamps) {
  PluginDir d(H3D_TEST_MODULE_DIR);
  const std::string e = error_of("test_stale", H3D_TEST_GOOD_STAMP);
  EXPECT_TRUE(has(e, std::string(H3D_TEST_MODULE_DIR) + "/libh3d_test_stale.so: ")) << e;
  EXPECT_TRUE(has(e, "the module 'test_stale' is stale")) << e;
  EXPECT_TRUE(has(e, "stamp old-stamp, this program expects " H3D_TEST_GOOD_STAMP)) << e;
}

TEST(Plugin, AModuleUnderAnotherNameIsRefused) {
  PluginDir d(H3D_TEST_MODULE_DIR);
  const std::string e = error_of("test_renamed", H3D_TEST_GOOD_STAMP);
  EXPECT_TRUE(has(e, "it calls itself 'test_other'")) << e;
}

TEST(Plugin, ALibraryWithoutTheEntryIsRefused) {
  PluginDir d(H3D_TEST_MODULE_DIR);
  const std::string e = error_of("test_noentry", H3D_TEST_GOOD_STAMP);
  EXPECT_TRUE(has(e,
                  "libh3d_test_noentry.so: is not an h3d module of this version (no "
                  "h3d_module_entry_v1)"))
      << e;
}

TEST(Plugin, AFileThatIsNoLibraryGivesDlerror) {
  const std::string dir = test::scratch_dir();
  const std::string path = dir + "/libh3d_test_garbage.so";
  test::write_file(path, "this is not an ELF file, but long enough to have a header......\n");
  PluginDir d(dir);
  const std::string e = error_of("test_garbage", "x");
  EXPECT_TRUE(has(e, path + ": the module 'test_garbage' cannot be loaded: ")) << e;
  // dlerror()'s own words for the file.
  ASSERT_EQ(dlopen(path.c_str(), RTLD_NOW), nullptr);
  const std::string why = dlerror();
  EXPECT_TRUE(has(e, why)) << e << "\nexpected: " << why;
}

}  // namespace
}  // namespace h3d
