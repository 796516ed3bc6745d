#pragma once
// Shared helpers of the GoogleTest suites: where the reference data and scratch folders are.

#include <string>

namespace h3d::test {

/// ../shared/reference (from $H3D_REFERENCE_DIR), or "" when absent: tests then GTEST_SKIP() with a
/// message.
std::string reference_dir();

/// A fresh, empty scratch folder unique to the running test.
std::string scratch_dir();

/// Path of the h3d program ($H3D_BIN).
std::string h3d_bin();

/// Runs a shell command, returns its exit status (0..255), capturing stdout+stderr into *output.
int run(const std::string& command, std::string* output = nullptr);

}  // namespace h3d::test

#define H3D_REQUIRE_REFERENCE()                                                               \
  do {                                                                                        \
    if (::h3d::test::reference_dir().empty())                                                 \
      GTEST_SKIP()                                                                            \
          << "../shared/reference is absent (set H3D_REFERENCE_DIR): reference test skipped"; \
  } while (0)
