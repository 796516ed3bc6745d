#pragma once
// The function table of the test modules (test_module.cpp).

namespace h3d::test {

struct ModuleApi {
  int (*add)(int a, int b);
  const char* name;
};

// The stamp the good test module is built with.
#define H3D_TEST_GOOD_STAMP "test-stamp-1"

}  // namespace h3d::test
