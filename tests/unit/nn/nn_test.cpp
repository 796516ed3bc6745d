// The network core: gradients of every layer against central finite differences (double),
// BatchNorm's train/eval semantics, Adam, clipping, the plateau scheduler, reproducible
// initialisation.

#include <gtest/gtest.h>
#include <cmath>
#include <vector>

#include "nn/nn.hpp"

using namespace h3d::nn;

namespace {

// L = sum(Y .* C) for a fixed random C, so dL/dY = C.
double loss(Mlp<double>& net, const Mat<double>& X, const Mat<double>& C, bool train) {
  return (net.forward(X, train).array() * C.array()).sum();
}

Mat<double> randn(Rng& rng, Eigen::Index r, Eigen::Index c, double scale = 1) {
  Mat<double> m(r, c);
  for (Eigen::Index k = 0; k < m.size(); ++k) m.data()[k] = scale * rng.normal();
  return m;
}

void check_gradients(const MlpSpec& spec, bool train) {
  Rng rng(5);
  Mlp<double> net(spec);
  net.init(rng);
  for (auto* p : net.params())  // non-trivial affine parameters
    for (Eigen::Index k = 0; k < p->value.size(); ++k) p->value.data()[k] += 0.1 * rng.normal();
  const Mat<double> X = randn(rng, spec.inputs, 7), C = randn(rng, spec.outputs, 7);
  // Frozen running statistics for eval mode; in train mode each forward updates them, which does
  // not change the batch-statistics output.
  for (auto& l : net.layers)
    if (l.bn) {
      l.running_mean = randn(rng, l.running_mean.size(), 1, 0.2);
      l.running_var = (randn(rng, l.running_var.size(), 1, 0.2).array().abs() + 0.5).matrix();
    }
  net.zero_grad();
  loss(net, X, C, train);
  const Mat<double> dX = net.backward(C);
  const double h = 1e-6;
  double worst = 0;
  for (auto* p : net.params()) {
    for (Eigen::Index k = 0; k < p->value.size(); k += 3) {
      const double v = p->value.data()[k];
      p->value.data()[k] = v + h;
      const double lp = loss(net, X, C, train);
      p->value.data()[k] = v - h;
      const double lm = loss(net, X, C, train);
      p->value.data()[k] = v;
      const double fd = (lp - lm) / (2 * h);
      worst = std::max(worst, std::fabs(fd - p->grad.data()[k]) / (1 + std::fabs(fd)));
    }
  }
  Mat<double> Xp = X;
  for (Eigen::Index k = 0; k < X.size(); k += 2) {
    const double v = Xp.data()[k];
    Xp.data()[k] = v + h;
    const double lp = loss(net, Xp, C, train);
    Xp.data()[k] = v - h;
    const double lm = loss(net, Xp, C, train);
    Xp.data()[k] = v;
    worst = std::max(worst,
                     std::fabs((lp - lm) / (2 * h) - dX.data()[k]) / (1 + std::fabs(dX.data()[k])));
  }
  EXPECT_LT(worst, 1e-6);
}

}  // namespace

TEST(Nn, GradientsReluBatchNormTrain) {
  check_gradients(MlpSpec{5, {6, 4}, 3, true, Activation::kReLU}, true);
}
TEST(Nn, GradientsReluBatchNormEval) {
  check_gradients(MlpSpec{5, {6, 4}, 3, true, Activation::kReLU}, false);
}
TEST(Nn, GradientsEluNoBatchNorm) {
  check_gradients(MlpSpec{4, {5, 5, 3}, 2, false, Activation::kELU}, true);
}
TEST(Nn, GradientsLinearOnly) {
  check_gradients(MlpSpec{3, {}, 2, false, Activation::kNone}, true);
}

TEST(Nn, BatchNormMatchesPyTorchSemantics) {
  MlpSpec spec{2, {2}, 1, true, Activation::kNone};
  Mlp<double> net(spec);
  net.layers[0].W.value = Mat<double>::Identity(2, 2);
  Mat<double> X(2, 4);
  X << 1, 2, 3, 4, 0, 0, 0, 2;
  net.forward(X, true);
  const auto& l = net.layers[0];
  // Batch statistics normalise each feature to mean 0, variance 1 (biased variance).
  EXPECT_NEAR(l.Xhat.row(0).mean(), 0, 1e-12);
  EXPECT_NEAR(l.Xhat.row(0).squaredNorm() / 4, 1.25 / (1.25 + 1e-5), 1e-9);
  // Running statistics: momentum 0.1 towards the batch mean and the UNBIASED variance.
  EXPECT_NEAR(l.running_mean[0], 0.1 * 2.5, 1e-12);
  EXPECT_NEAR(l.running_var[0], 0.9 + 0.1 * (1.25 * 4 / 3), 1e-12);
  EXPECT_EQ(l.batches_tracked, 1);
  Mlp<double> copy = net;
  const Mat<double> y1 = net.forward(X.col(0), false);  // eval works on single samples
  EXPECT_EQ(net.layers[0].batches_tracked, 1);
  EXPECT_NEAR(y1(0, 0), copy.forward(X.col(0), false)(0, 0), 0);
}

TEST(Nn, XavierInitIsReproducibleAndScaled) {
  MlpSpec spec;
  Mlp<double> a(spec), b(spec);
  Rng r1(42), r2(42), r3(43);
  a.init(r1);
  b.init(r2);
  EXPECT_EQ(a.layers[1].W.value, b.layers[1].W.value);
  b.init(r3);
  EXPECT_NE(a.layers[1].W.value, b.layers[1].W.value);
  const auto& W = a.layers[1].W.value;  // 128 x 128: std sqrt(2 / 256)
  const double var = W.squaredNorm() / static_cast<double>(W.size());
  EXPECT_NEAR(var, 2.0 / 256, 0.1 * 2.0 / 256);
  EXPECT_EQ(a.layers[0].b.value.norm(), 0.0);
}

TEST(Nn, AdamStepMatchesTheFormula) {
  Param<double> p;
  p.resize(1, 1);
  p.value(0, 0) = 1.0;
  Adam<double> opt(AdamOptions{0.1, 0.9, 0.999, 1e-5, 0});
  p.grad(0, 0) = 2.0;
  opt.step({&p});
  // First step: m = 0.2, v = 0.004, mhat = 2, vhat = 4: p -= 0.1 * 2 / (2 + 1e-5).
  EXPECT_NEAR(p.value(0, 0), 1.0 - 0.1 * 2 / (2 + 1e-5), 1e-12);
}

TEST(Nn, ClipGradNormScalesToTheLimit) {
  Param<double> a, b;
  a.resize(1, 2);
  b.resize(1, 1);
  a.grad << 3, 0;
  b.grad << 4;
  EXPECT_NEAR(clip_grad_norm<double>({&a, &b}, 1.0), 5.0, 1e-12);
  EXPECT_NEAR(std::sqrt(a.grad.squaredNorm() + b.grad.squaredNorm()), 1.0, 1e-6);
  EXPECT_NEAR(clip_grad_norm<double>({&a, &b}, 10.0), 1.0, 1e-6);  // below the limit: unchanged
}

TEST(Nn, PlateauSchedulerReducesAfterPatience) {
  ReduceLROnPlateau s(0.1, 2);
  double lr = 1e-3;
  lr = s.step(1.0, lr);
  lr = s.step(1.0, lr);
  lr = s.step(1.0, lr);
  EXPECT_DOUBLE_EQ(lr, 1e-3);  // 2 bad checks: not yet (PyTorch reduces when bad > patience)
  lr = s.step(1.0, lr);
  EXPECT_DOUBLE_EQ(lr, 1e-4);
  lr = s.step(0.5, lr);
  EXPECT_DOUBLE_EQ(lr, 1e-4);
}

TEST(Nn, StateNamesFollowPyTorch) {
  Mlp<float> net(MlpSpec{});
  const auto st = net.state();
  std::vector<std::string> names;
  for (const auto& t : st) names.push_back(t.name);
  for (const char* n :
       {"network.0.weight", "network.1.running_var", "network.1.num_batches_tracked",
        "network.3.weight", "network.4.bias", "network.6.weight", "network.6.bias"})
    EXPECT_NE(std::find(names.begin(), names.end(), n), names.end()) << n;
  Mlp<float> other(MlpSpec{});
  other.load_state(st, "test");
  EXPECT_THROW(other.load_state({}, "empty"), std::exception);
}

// Rng::fill_normal: the moments of N(0, 1) (mean, variance, skew, kurtosis, tails) on a million
// values, the same values for a seed, other values for another seed, an odd count filled to the
// last value.
TEST(Rng, FillNormalIsStandardNormalAndDeterministic) {
  const std::size_t n = 1000001;
  std::vector<float> a(n), b(n, 7.0f);
  h3d::nn::Rng ra(5), rb(5);
  ra.fill_normal(a.data(), n);
  rb.fill_normal(b.data(), n);
  EXPECT_EQ(a, b);
  double m = 0, m2 = 0, m3 = 0, m4 = 0;
  std::size_t beyond2 = 0;
  for (float v : a) {
    ASSERT_TRUE(std::isfinite(v));
    m += v;
    m2 += double(v) * v;
    m3 += double(v) * v * v;
    m4 += double(v) * v * v * v;
    beyond2 += std::fabs(v) > 2;
  }
  m /= n, m2 /= n, m3 /= n, m4 /= n;
  EXPECT_NEAR(m, 0, 0.005);
  EXPECT_NEAR(m2, 1, 0.005);
  EXPECT_NEAR(m3, 0, 0.02);
  EXPECT_NEAR(m4, 3, 0.03);
  EXPECT_NEAR(double(beyond2) / n, 0.0455, 0.001);  // P(|z| > 2)
  EXPECT_NE(b[n - 1], 7.0f);                        // the odd last value is written
  std::vector<float> c(1000);
  h3d::nn::Rng rc(6);
  rc.fill_normal(c.data(), c.size());
  EXPECT_NE(std::vector<float>(a.begin(), a.begin() + 1000), c);
}

TEST(Nn, ANetworkMadeForEvaluationTrainsLikeATrainableOne) {
  // Mlp(spec, false) (what a loaded model's networks are) holds no gradients or moments until
  // training needs them; then backward(), zero_grad() and Adam give the trainable network's
  // values exactly.
  MlpSpec spec;
  spec.inputs = 5, spec.hidden = {7, 6}, spec.outputs = 3;
  Mlp<double> a(spec), b(spec, false);
  Rng r1(9), r2(9), rng(4);
  a.init(r1);
  b.init(r2);
  for (auto* p : b.params()) EXPECT_EQ(p->grad.size(), 0);
  const Mat<double> X0 = randn(rng, 5, 4);
  EXPECT_EQ(a.forward(X0, false), b.forward(X0, false));
  const AdamOptions ao{0.01, 0.9, 0.999, 1e-8, 0};
  Adam<double> oa(ao), ob(ao);
  for (int step = 0; step < 3; ++step) {
    Rng data(100 + static_cast<std::uint64_t>(step));
    const Mat<double> X = randn(data, 5, 8), C = randn(data, 3, 8);
    if (step > 0) a.zero_grad(), b.zero_grad();
    a.forward(X, true);
    b.forward(X, true);
    a.backward(C);
    b.backward(C);
    oa.step(a.params());
    ob.step(b.params());
  }
  const auto pa = a.params(), pb = b.params();
  ASSERT_EQ(pa.size(), pb.size());
  for (std::size_t i = 0; i < pa.size(); ++i) {
    EXPECT_EQ(pa[i]->value, pb[i]->value) << i;
    EXPECT_EQ(pa[i]->grad, pb[i]->grad) << i;
  }
}
