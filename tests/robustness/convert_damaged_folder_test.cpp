// A folder with damaged files among good ones, converted by converters::run_convert: every good
// file converted, every bad one failed with its reason naming the file and no output, no temporary
// left in the output folder, and the summary's counts right.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "converters/convert_job.hpp"
#include "formats/batch.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"
#include "tests/support/test_support.hpp"
#include "tests/unit/formats/npy_builder.hpp"

namespace fs = std::filesystem;

namespace h3d {
namespace {

using batch::Result;

struct Planted {
  std::string rel;         // below the input folder
  std::string reason;      // "" for a good file; else a part of the expected error
  std::size_t frames = 0;  // frames of the output, for a good file
};

template <class T>
std::vector<T> smooth_values(std::size_t n, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-0.05, 0.05);
  std::vector<T> v(n);
  for (std::size_t i = 0; i < n; ++i)
    v[i] = static_cast<T>(0.3 * std::sin(0.01 * double(i)) + u(rng));
  return v;
}

template <class T>
std::string encoded(const std::vector<std::size_t>& shape, std::uint32_t seed) {
  std::size_t n = 1;
  for (std::size_t d : shape) n *= d;
  std::string bytes;
  npy::encode(shape, smooth_values<T>(n, seed).data(), bytes);
  return bytes;
}

// Writes the good and damaged files of the test folder; returns what each should give.
std::vector<Planted> plant(const std::string& in) {
  std::vector<Planted> p;
  auto put = [&](const std::string& rel, const std::string& bytes, const std::string& reason,
                 std::size_t frames) {
    fs::create_directories(fs::path(in + "/" + rel).parent_path());
    test::write_file(in + "/" + rel, bytes);
    p.push_back({rel, reason, frames});
  };
  // Good: features and joints, float32 and float64, big-endian, Fortran order, integers, nested.
  put("good_features_f32.npy", encoded<float>({30, 263}, 1), "", 30);
  put("good_features_f64.npy", encoded<double>({21, 263}, 2), "", 21);
  put("good_joints_f32.npy", encoded<float>({25, 22, 3}, 3), "", 25);
  put("good_joints_f64.npy", encoded<double>({12, 22, 3}, 4), "", 12);
  put("sub/deeper/good_nested.npy", encoded<float>({8, 263}, 5), "", 8);
  put("good_batch_dim.npy", encoded<float>({1, 9, 263}, 6), "", 9);
  put("good_bigendian.npy",
      test::npy_image(">f4", false, "(10, 263)",
                      test::raw_bytes(smooth_values<float>(2630, 7), true)),
      "", 10);
  put("good_fortran.npy",
      test::npy_image("<f8", true, "(6, 22, 3)",
                      test::raw_bytes(smooth_values<double>(396, 8), false)),
      "", 6);
  std::vector<std::int16_t> ints(4 * 66);
  for (std::size_t i = 0; i < ints.size(); ++i) ints[i] = static_cast<std::int16_t>(i % 7);
  put("good_int16_joints.npy",
      test::npy_image("<i2", false, "(4, 22, 3)", test::raw_bytes(ints, false)), "", 4);

  // Damaged.
  const std::string base = encoded<float>({20, 263}, 9);
  const std::string base_data =
      base.substr(npy::parse_header(base.data(), base.size(), "").data_offset);
  put("bad_truncated.npy", base.substr(0, base.size() - 100), "truncated data", 0);
  put("bad_truncated_header.npy", base.substr(0, 40), "truncated header", 0);
  put("bad_empty.npy", "", "empty file", 0);
  put("bad_magic.npy", "this is not a numpy file at all" + std::string(200, '\0'), "bad magic", 0);
  put("bad_zip.npy", std::string("PK\x03\x04", 4) + std::string(100, '\0'), "zip archive", 0);
  put("bad_pickle.npy", test::npy_image("|O", false, "(3,)", std::string(24, '\0')),
      "saved with allow_pickle", 0);
  put("bad_header.npy", test::npy_header("{'descr': '<f4', 'fortran_order': maybe}") + base_data,
      "header does not parse", 0);
  put("bad_extra_bytes.npy", base + "trailing", "8 bytes follow the array data", 0);
  put("bad_complex.npy", test::npy_image("<c8", false, "(2, 263)", std::string(2 * 263 * 8, '\0')),
      "complex numbers", 0);
  std::string huge = test::npy_image("<f4", false, "(20, 263)", base_data, 2);
  huge[8] = huge[9] = huge[10] = huge[11] = '\x7f';
  put("bad_header_length.npy", huge, "not plausible", 0);
  std::string overflow = base;
  const std::size_t at = overflow.find("(20, 263)");
  overflow.replace(at, 9, "(9999999999999999999, 9)");
  put("sub/bad_overflow.npy", overflow, "overflows", 0);
  std::vector<float> nan = smooth_values<float>(15 * 263, 10);
  nan[4 * 263 + 7] = std::nanf("");
  std::string nan_bytes;
  npy::encode<float>({15, 263}, nan.data(), nan_bytes);
  put("bad_nan.npy", nan_bytes, "contains NaN (first at frame 4)", 0);
  put("bad_shape.npy", encoded<float>({10, 100}, 11),
      "expected (T, 263) features or (T, 22, 3) joints, got shape (10, 100)", 0);
  put("bad_zero_frames.npy", encoded<float>({0, 263}, 12), "empty clip (0 frames)", 0);
  put("sub/bad_short_data.npy", test::npy_image("<f4", false, "(3,)", std::string(11, '\0')),
      "truncated data", 0);

  // Random mutants of a good file that the reader refuses, with the reader's message as reason.
  std::mt19937_64 rng(0x5eed0005);
  int made = 0;
  for (int iter = 0; made < 12 && iter < 10000; ++iter) {
    std::string m = base;
    std::uniform_int_distribution<std::size_t> pos(0, 127);
    for (int k = 0; k < 3; ++k) m[pos(rng)] = static_cast<char>(rng() & 0xFF);
    npy::Array<double> a;
    try {
      npy::decode(m.data(), m.size(), "x", a);
    } catch (const Error& e) {
      put("mutants/m" + std::to_string(made++) + ".npy", m, e.problem(), 0);
    }
  }
  EXPECT_EQ(made, 12);
  return p;
}

// Every entry below `dir` whose name starts with '.' (hidden, e.g. a temporary of write_atomic).
std::vector<std::string> hidden_below(const std::string& dir) {
  std::vector<std::string> out;
  if (!fs::exists(dir)) return out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (!n.empty() && n[0] == '.') out.push_back(e.path().string());
  }
  return out;
}

TEST(ConvertDamagedFolder, GoodFilesConvertedBadOnesNamedWithTheirReason) {
  const std::string scratch = test::scratch_dir();
  const std::string in = scratch + "/in", out = scratch + "/out";
  const std::vector<Planted> planted = plant(in);
  std::size_t good = 0, bad = 0, frames = 0;
  for (const Planted& p : planted) {
    (p.reason.empty() ? good : bad) += 1;
    frames += p.frames;
  }

  converters::ConvertJob job;
  job.clip.to = converters::Target::kJoints;
  job.inputs = {in};
  job.output = out;
  job.threads = 2;
  job.quiet = true;
  job.summary_path = scratch + "/summary.json";
  const batch::Summary s = converters::run_convert(job);

  EXPECT_EQ(s.results.size(), planted.size());
  EXPECT_EQ(s.count(Result::Status::kOk), good);
  EXPECT_EQ(s.count(Result::Status::kFailed), bad);
  EXPECT_EQ(s.count(Result::Status::kSkipped), 0u);
  EXPECT_EQ(s.count(Result::Status::kNotRun), 0u);
  EXPECT_EQ(s.frames(), frames);

  std::map<std::string, const Result*> by_input;
  for (const Result& r : s.results) by_input[r.input] = &r;
  for (const Planted& p : planted) {
    SCOPED_TRACE(p.rel);
    const std::string input = in + "/" + p.rel, output = out + "/" + p.rel;
    ASSERT_EQ(by_input.count(input), 1u);
    const Result& r = *by_input[input];
    if (p.reason.empty()) {
      EXPECT_EQ(r.status, Result::Status::kOk) << r.error;
      EXPECT_EQ(r.output, output);
      EXPECT_EQ(r.frames, p.frames);
      ASSERT_TRUE(fs::is_regular_file(output));
      const npy::Header h = npy::load_header(output);  // a standard header numpy loads
      EXPECT_EQ(h.major, 1);
      EXPECT_EQ(h.dtype.str(), "<f4");
      EXPECT_FALSE(h.fortran_order);
      EXPECT_EQ(h.shape, (std::vector<std::size_t>{p.frames, 22, 3}));
      const npy::Array<float> a = npy::load<float>(output);
      EXPECT_TRUE(
          std::all_of(a.data.begin(), a.data.end(), [](float x) { return std::isfinite(x); }));
    } else {
      EXPECT_EQ(r.status, Result::Status::kFailed);
      EXPECT_EQ(r.error.rfind(input + ": ", 0), 0u) << r.error;
      EXPECT_NE(r.error.find(p.reason), std::string::npos) << r.error;
      EXPECT_EQ(r.output, "");
      EXPECT_FALSE(fs::exists(output));
    }
  }
  EXPECT_EQ(hidden_below(out), std::vector<std::string>{});

  // The summary file says the same.
  const batch::Summary back = batch::Summary::from_json_file(job.summary_path);
  EXPECT_EQ(back.count(Result::Status::kOk), good);
  EXPECT_EQ(back.count(Result::Status::kFailed), bad);
  EXPECT_EQ(back.frames(), frames);

  // A second run with skip_existing skips the converted files and fails the damaged ones again.
  job.skip_existing = true;
  const batch::Summary again = converters::run_convert(job);
  EXPECT_EQ(again.count(Result::Status::kSkipped), good);
  EXPECT_EQ(again.count(Result::Status::kFailed), bad);
  EXPECT_EQ(hidden_below(out), std::vector<std::string>{});
}

TEST(ConvertDamagedFolder, OnlyGoodFilesAllConvert) {
  const std::string scratch = test::scratch_dir();
  const std::string in = scratch + "/in", out = scratch + "/out";
  fs::create_directories(in);
  test::write_file(in + "/a.npy", encoded<float>({5, 263}, 20));
  test::write_file(in + "/b.npy", encoded<double>({7, 22, 3}, 21));
  converters::ConvertJob job;
  job.inputs = {in};
  job.output = out;
  job.threads = 1;
  job.quiet = true;
  const batch::Summary s = converters::run_convert(job);
  EXPECT_EQ(s.count(Result::Status::kOk), 2u);
  EXPECT_EQ(s.count(Result::Status::kFailed), 0u);
  EXPECT_EQ(npy::load_header(out + "/a.npy").shape, (std::vector<std::size_t>{5, 22, 3}));
  EXPECT_EQ(npy::load_header(out + "/b.npy").shape, (std::vector<std::size_t>{7, 22, 3}));
}

}  // namespace
}  // namespace h3d
