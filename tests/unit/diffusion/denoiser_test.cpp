#include <gtest/gtest.h>

#include <cmath>

#include "diffusion/denoiser.hpp"
#include "formats/error.hpp"

namespace h3d::diffusion {
namespace {

using M = nn::Mat<double>;

DenoiserSpec small_spec(bool external, bool attention_pool = true) {
  DenoiserSpec s;
  s.attention_pool = attention_pool;
  s.features = 5;
  s.channels = 8;
  s.blocks = 3;
  s.kernel = 3;
  s.attention_heads = 2;
  s.vocab = 7;
  s.word_dim = 4;
  s.external_dim = external ? 3 : 0;
  return s;
}

DenoiserBatch small_batch(bool external) {
  DenoiserBatch b;
  b.T = 6;
  b.t = {0.3, 0.8};
  b.lengths = {6, 4};
  b.words = {{1, 3, 3}, {}};
  if (external) {
    b.external.resize(3, 2);
    b.external << 0.5f, -1.f, 0.2f, 0.f, -0.3f, 0.f;
  }
  return b;
}

M random(Eigen::Index r, Eigen::Index c, std::uint64_t seed) {
  nn::Rng rng(seed);
  M m(r, c);
  for (Eigen::Index k = 0; k < m.size(); ++k) m.data()[k] = rng.normal();
  return m;
}

// Makes every parameter non-trivial (the zero-initialised output layers would hide gradients).
void perturb(Denoiser<double>& net, std::uint64_t seed) {
  nn::Rng rng(seed);
  for (nn::Param<double>* p : net.params())
    for (Eigen::Index k = 0; k < p->value.size(); ++k) p->value.data()[k] += 0.3 * rng.normal();
}

void gradient_check(bool external, bool attention_pool = true) {
  Denoiser<double> net(small_spec(external, attention_pool));
  nn::Rng rng(1);
  net.init(rng);
  perturb(net, 2);
  const DenoiserBatch batch = small_batch(external);
  const M x = random(5, 12, 3), W = random(5, 12, 4);
  auto loss = [&]() { return (net.forward(x, batch).array() * W.array()).sum(); };
  net.zero_grad();
  loss();
  net.backward(W);
  int checked = 0;
  for (nn::Param<double>* p : net.params()) {
    // A few entries of every tensor, spread over it.
    const Eigen::Index n = p->value.size();
    for (Eigen::Index k = 0; k < n; k += std::max<Eigen::Index>(1, n / 5)) {
      double& v = p->value.data()[k];
      const double old = v, h = 1e-6;
      v = old + h;
      const double lp = loss();
      v = old - h;
      const double lm = loss();
      v = old;
      const double fd = (lp - lm) / (2 * h), an = p->grad.data()[k];
      EXPECT_NEAR(an, fd, 1e-6 * (1 + std::abs(fd))) << "tensor " << checked << " entry " << k;
    }
    ++checked;
  }
  EXPECT_GT(checked, 20);
}

TEST(DiffusionDenoiser, GradientCheckWords) { gradient_check(false); }
TEST(DiffusionDenoiser, GradientCheckWordsMeanPooled) { gradient_check(false, false); }
TEST(DiffusionDenoiser, GradientCheckExternalEmbedding) { gradient_check(true); }

TEST(DiffusionDenoiser, PredictEqualsForwardAndPaddingIsInvisible) {
  Denoiser<double> net(small_spec(false));
  nn::Rng rng(5);
  net.init(rng);
  perturb(net, 6);
  const DenoiserBatch batch = small_batch(false);
  const M x = random(5, 12, 7);
  const M y = net.forward(x, batch);
  M p;
  net.predict(x, batch, p);
  EXPECT_LT((y - p).cwiseAbs().maxCoeff(), 1e-12);
  // Frames past a length are zero, and the padded sequence equals the sequence alone.
  EXPECT_EQ(y.block(0, 10, 5, 2).cwiseAbs().maxCoeff(), 0.0);
  DenoiserBatch alone;
  alone.T = 4;
  alone.t = {0.8};
  alone.lengths = {4};
  alone.words = {{}};
  M x1 = x.block(0, 6, 5, 4), y1;
  net.predict(x1, alone, y1);
  EXPECT_LT((y1 - y.block(0, 6, 5, 4)).cwiseAbs().maxCoeff(), 1e-12);
  // What lies in the padding does not matter.
  M x2 = x;
  x2.block(0, 10, 5, 2).setConstant(100.0);
  net.predict(x2, batch, p);
  EXPECT_LT((y - p).cwiseAbs().maxCoeff(), 1e-12);
  // The text matters (and so does t).
  DenoiserBatch other = batch;
  other.words[1] = {2};
  net.predict(x, other, p);
  EXPECT_GT((y.block(0, 6, 5, 4) - p.block(0, 6, 5, 4)).cwiseAbs().maxCoeff(), 1e-6);
}

TEST(DiffusionDenoiser, FreshNetworkPredictsTheMeanAndStateRoundTrips) {
  DenoiserSpec spec = small_spec(false);
  Denoiser<double> net(spec);
  nn::Rng rng(8);
  net.init(rng);
  M y;
  net.predict(random(5, 12, 9), small_batch(false), y);
  EXPECT_EQ(y.cwiseAbs().maxCoeff(), 0.0);  // zero-initialised output: x0 = 0, the data mean
  perturb(net, 10);
  Denoiser<double> copy(spec);
  copy.load_state(net.state(), "gen.npz");
  M a, b;
  net.predict(random(5, 12, 11), small_batch(false), a);
  copy.predict(random(5, 12, 11), small_batch(false), b);
  EXPECT_EQ((a - b).cwiseAbs().maxCoeff(), 0.0);
  // Another architecture's tensors are refused by name.
  spec.blocks = 4;
  Denoiser<double> bigger(spec);
  try {
    bigger.load_state(net.state(), "gen.npz");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("blocks.3"), std::string::npos) << e.what();
  }
}

TEST(DiffusionDenoiser, BadShapesThrow) {
  Denoiser<double> net(small_spec(false));
  nn::Rng rng(8);
  net.init(rng);
  DenoiserBatch b = small_batch(false);
  M y;
  EXPECT_THROW(net.predict(random(4, 12, 1), b, y), Error);
  EXPECT_THROW(net.predict(random(5, 11, 1), b, y), Error);
  b.lengths[1] = 7;
  EXPECT_THROW(net.predict(random(5, 12, 1), b, y), Error);
  DenoiserSpec bad = small_spec(false);
  bad.kernel = 2;
  EXPECT_THROW(Denoiser<double>{bad}, Error);
}

}  // namespace
}  // namespace h3d::diffusion
