// Test modules of tests/unit/formats/plugin_test.cpp, one source built several ways by
// tests/CMakeLists.txt: a good one, one with an old stamp, one calling itself by another name, and
// one without the entry symbol.

#include "formats/plugin.hpp"
#include "tests/support/test_module_api.hpp"

namespace {
int add(int a, int b) {
  return a + b;
}
const h3d::test::ModuleApi kApi{add, H3D_TEST_MODULE_NAME};
}  // namespace

#ifndef H3D_TEST_MODULE_NO_ENTRY
H3D_DEFINE_MODULE(H3D_TEST_MODULE_NAME, H3D_TEST_MODULE_STAMP, &kApi)
#else
// Exported, so that the module has a symbol, but not the entry.
extern "C" __attribute__((visibility("default"))) const void* h3d_not_the_entry() {
  return &kApi;
}
#endif
