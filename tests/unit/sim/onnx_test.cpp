// policy.onnx: ONNX's checker accepts the graph, and OpenCV's dnn module (4.6, the runtime many
// robot stacks use) computes the C++ policy's actions from it within 1e-5, the observation
// normalisation and its clip included.

#include <cmath>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/dnn.hpp>

#include "formats/error.hpp"
#include "nn/ppo.hpp"
#include "sim/env.hpp"
#include "sim/onnx_export.hpp"
#include "sim/train.hpp"
#include "tests/support/test_support.hpp"

namespace fs = std::filesystem;
using namespace h3d;

namespace {

// A policy with non-trivial parameters and statistics: random weights (the output layer at full
// scale, not the 0.01 of a fresh policy) and observation moments from a random batch.
nn::ActorCritic random_policy(std::uint64_t seed) {
  nn::PpoOptions o;
  o.actor_output_gain = 1;
  nn::ActorCritic ac(sim::kObsSize, sim::kActionSize, o);
  nn::Rng rng(seed);
  ac.init(rng, 0.3, 1.0);
  for (auto& l : ac.actor.layers) l.b.value.setRandom();
  std::vector<float> X(64 * sim::kObsSize);
  for (float& x : X) x = static_cast<float>(3 * rng.normal() + 0.5);
  ac.norm.update(X.data(), 64);
  ac.sync();
  return ac;
}

}  // namespace

TEST(SimOnnx, CheckerAcceptsAndOpenCvMatchesThePolicy) {
  const nn::ActorCritic ac = random_policy(7);
  const std::string dir = h3d::test::scratch_dir();
  const std::string path = (fs::path(dir) / "policy.onnx").string();
  sim::write_policy_onnx(sim::policy_graph(ac, "test policy"), path);
  EXPECT_EQ(sim::check_onnx_file(path), "");

  cv::dnn::Net net = cv::dnn::readNetFromONNX(path);
  nn::Rng rng(11);
  double worst = 0;
  for (int r = 0; r < 50; ++r) {
    std::vector<float> obs(sim::kObsSize);
    // Some observations far outside the statistics, so that the clip inside the graph acts.
    for (float& x : obs) x = static_cast<float>((r % 5 == 0 ? 40 : 4) * rng.normal());
    cv::Mat in(1, sim::kObsSize, CV_32F, obs.data());
    net.setInput(in, "obs");
    const cv::Mat out = net.forward("actions");
    ASSERT_EQ(out.total(), static_cast<std::size_t>(sim::kActionSize));
    std::vector<float> ref(sim::kActionSize);
    ac.mean_action(obs.data(), 1, ref.data());
    for (int i = 0; i < sim::kActionSize; ++i)
      worst = std::max(worst, static_cast<double>(std::abs(out.ptr<float>(0)[i] - ref[static_cast<std::size_t>(i)])));
  }
  EXPECT_LT(worst, 1e-5) << "largest |OpenCV - C++| over 50 observations";
}

TEST(SimOnnx, InvalidGraphsAreRefusedWithoutAFile) {
  sim::PolicyGraph g = sim::policy_graph(random_policy(3));
  g.obs_std[4] = 0;
  const std::string dir = h3d::test::scratch_dir();
  const std::string path = (fs::path(dir) / "bad.onnx").string();
  EXPECT_THROW(sim::write_policy_onnx(g, path), Error);
  EXPECT_FALSE(fs::exists(path));
  g = sim::policy_graph(random_policy(3));
  g.W[1].resize(5, 3);
  EXPECT_THROW(sim::write_policy_onnx(g, path), Error);
  EXPECT_FALSE(fs::exists(path));
}

TEST(SimOnnx, CheckerReportsDamagedFiles) {
  const std::string dir = h3d::test::scratch_dir();
  const std::string path = (fs::path(dir) / "damaged.onnx").string();
  sim::write_policy_onnx(sim::policy_graph(random_policy(5)), path);
  std::string bytes;
  {
    std::FILE* f = std::fopen(path.c_str(), "rb");
    char buf[4096];
    std::size_t n;
    while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) bytes.append(buf, n);
    std::fclose(f);
  }
  bytes.resize(bytes.size() / 3);
  std::FILE* f = std::fopen(path.c_str(), "wb");
  std::fwrite(bytes.data(), 1, bytes.size(), f);
  std::fclose(f);
  EXPECT_NE(sim::check_onnx_file(path), "");
  EXPECT_NE(sim::check_onnx_file(path + ".missing"), "");
}
