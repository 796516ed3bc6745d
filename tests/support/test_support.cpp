#include "tests/support/test_support.hpp"

#include <sys/wait.h>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include <gtest/gtest.h>

namespace fs = std::filesystem;

namespace h3d::test {

#ifndef H3D_DEFAULT_REFERENCE_DIR
#define H3D_DEFAULT_REFERENCE_DIR ""
#endif
#ifndef H3D_DEFAULT_BIN
#define H3D_DEFAULT_BIN "h3d"
#endif
#ifndef H3D_DEFAULT_TEST_TMP
#define H3D_DEFAULT_TEST_TMP ""
#endif

std::string reference_dir() {
  const char* env = std::getenv("H3D_REFERENCE_DIR");
  const std::string dir = env ? env : H3D_DEFAULT_REFERENCE_DIR;
  if (dir.empty() || !fs::is_directory(dir)) return "";
  return dir;
}

std::string scratch_dir() {
  const char* env = std::getenv("H3D_TEST_TMP");
  const std::string dflt = H3D_DEFAULT_TEST_TMP;
  const fs::path base = env             ? fs::path(env)
                        : !dflt.empty() ? fs::path(dflt)
                                        : fs::temp_directory_path() / "h3d-tests";
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = info ? std::string(info->test_suite_name()) + "." + info->name() : "anon";
  for (char& c : name)
    if (c == '/') c = '_';
  const fs::path dir = base / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

std::string h3d_bin() {
  const char* env = std::getenv("H3D_BIN");
  return env ? env : H3D_DEFAULT_BIN;
}

int run(const std::string& command, std::string* output) {
  FILE* p = ::popen((command + " 2>&1").c_str(), "r");
  if (!p) return -1;
  std::array<char, 4096> buf{};
  std::string out;
  std::size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  const int status = ::pclose(p);
  if (output) *output = out;
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

}  // namespace h3d::test
