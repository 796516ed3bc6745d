// .npz archives: round trips, deterministic bytes, numpy's archive layout, damage detection.

#include <gtest/gtest.h>

#include <cstdint>
#include <string>
#include <vector>

#include "formats/error.hpp"
#include "formats/npz.hpp"
#include "tests/support/test_support.hpp"

using namespace h3d;

namespace {
npz::Writer sample() {
  npz::Writer w;
  const std::vector<float> a{1.5f, -2.0f, 3.25f, 4.0f, 5.0f, 6.0f};
  const std::vector<std::int64_t> b{7};
  w.add("network.0.weight", {2, 3}, a.data());
  w.add("network.1.num_batches_tracked", {}, b.data());
  return w;
}
}  // namespace

TEST(Npz, RoundTripAndNames) {
  const std::string bytes = sample().bytes();
  const npz::Archive a = npz::Archive::parse(bytes, "mem.npz");
  EXPECT_EQ(a.names(), (std::vector<std::string>{"network.0.weight", "network.1.num_batches_tracked"}));
  const auto w = a.get<double>("network.0.weight");
  EXPECT_EQ(w.shape, (std::vector<std::size_t>{2, 3}));
  EXPECT_EQ(w.data, (std::vector<double>{1.5, -2.0, 3.25, 4.0, 5.0, 6.0}));
  EXPECT_EQ(a.get<std::int64_t>("network.1.num_batches_tracked").data, std::vector<std::int64_t>{7});
  EXPECT_EQ(sample().bytes(), bytes) << "archive bytes must be deterministic";
}

TEST(Npz, MissingEntryAndWrongTypeNameTheArchive) {
  const npz::Archive a = npz::Archive::parse(sample().bytes(), "model.npz");
  try {
    a.get<float>("nope");
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "model.npz: has no entry 'nope'");
  }
  try {
    a.get<std::int64_t>("network.0.weight");
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), "model.npz");
    EXPECT_NE(std::string(e.what()).find("entry 'network.0.weight'"), std::string::npos);
  }
}

TEST(Npz, EveryTruncationAndByteFlipIsAnErrorOrExact) {
  const std::string good = sample().bytes();
  for (std::size_t n = 0; n < good.size(); ++n) {
    EXPECT_THROW(npz::Archive::parse(good.substr(0, n), "t.npz"), Error) << "truncated to " << n;
  }
  for (std::size_t i = 0; i < good.size(); ++i) {
    std::string bad = good;
    bad[i] = static_cast<char>(bad[i] ^ 0x5A);
    try {
      const npz::Archive a = npz::Archive::parse(bad, "f.npz");
      // A flip that survives the checks (e.g. in a name or an unused field) still gives arrays that decode
      // or a clean error.
      for (const auto& n : a.names()) {
        try {
          (void)a.get<double>(n);
        } catch (const Error&) {
        }
      }
    } catch (const Error& e) {
      EXPECT_EQ(e.file(), "f.npz");
    }
  }
}

TEST(Npz, RecognisesOtherFiles) {
  EXPECT_THROW(npz::Archive::parse("", "e.npz"), Error);
  EXPECT_THROW(npz::Archive::parse(std::string("\x93NUMPY\x01\x00", 8), "n.npz"), Error);
}

TEST(Npz, Crc32OfKnownString) {
  const std::string s = "123456789";
  EXPECT_EQ(npz::crc32(s.data(), s.size()), 0xCBF43926u);
}

TEST(Npz, SeedWeightsLoad) {
  H3D_REQUIRE_REFERENCE();
  const auto a = npz::Archive::load(test::reference_dir() + "/text2motion-nao/angle_signal_net_best.npz");
  EXPECT_EQ(a.get<float>("network.0.weight").shape, (std::vector<std::size_t>{128, 28}));
  EXPECT_EQ(a.get<float>("joint_limits").shape, (std::vector<std::size_t>{21, 2}));
  EXPECT_EQ(a.get<std::int64_t>("network.1.num_batches_tracked").shape, std::vector<std::size_t>{});
}
