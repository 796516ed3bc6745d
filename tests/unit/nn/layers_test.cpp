// The sequence layers (nn/layers.hpp): every layer's input and parameter gradients against central
// finite differences (double), Conv1d against a direct convolution and its isolation of the
// sequences of a batch, PyTorch semantics of LayerNorm, GELU, SiLU, the timestep embedding and the
// pooled Embedding, float against double, state round trips and their errors, and a timing of a
// denoiser-sized Conv1d.

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include "formats/error.hpp"
#include "nn/layers.hpp"

using namespace h3d::nn;

namespace {

Mat<double> randn(Rng& rng, Eigen::Index r, Eigen::Index c, double scale = 1) {
  Mat<double> m(r, c);
  for (Eigen::Index k = 0; k < m.size(); ++k) m.data()[k] = scale * rng.normal();
  return m;
}

void perturb(const std::vector<Param<double>*>& params, Rng& rng, double scale = 0.3) {
  for (Param<double>* p : params)
    for (Eigen::Index k = 0; k < p->value.size(); ++k) p->value.data()[k] += scale * rng.normal();
}

void zero_grad(const std::vector<Param<double>*>& params) {
  for (Param<double>* p : params) p->grad.setZero();
}

// The gradient check: central differences of loss() with respect to every entry of x (perturbed in
// place and restored) against the analytic gradient g. Returns the larger of the norm-wise relative
// error ||fd - g|| / ||fd|| and the worst entry's |fd - g| / (1 + |fd|).
double gradient_error(const std::function<double()>& loss, Mat<double>& x, const Mat<double>& g) {
  EXPECT_EQ(x.rows(), g.rows());
  EXPECT_EQ(x.cols(), g.cols());
  const double h = 1e-5;
  double num = 0, den = 0, worst = 0;
  for (Eigen::Index k = 0; k < x.size(); ++k) {
    const double v = x.data()[k];
    x.data()[k] = v + h;
    const double lp = loss();
    x.data()[k] = v - h;
    const double lm = loss();
    x.data()[k] = v;
    const double fd = (lp - lm) / (2 * h), d = fd - g.data()[k];
    num += d * d;
    den += fd * fd;
    worst = std::max(worst, std::fabs(d) / (1 + std::fabs(fd)));
  }
  const double rel = den > 0 ? std::sqrt(num / den) : std::sqrt(num);
  return std::max(rel, worst);
}

constexpr double kTol = 1e-6;

// Checks a layer given as forward (input -> output) and backward (dY -> dX, accumulating parameter
// gradients) for L = sum(Y .* C), C random: dL/dX and dL/dp for every parameter p.
void check_layer(const std::string& what, const std::function<Mat<double>(const Mat<double>&)>& fwd,
                 const std::function<Mat<double>(const Mat<double>&)>& bwd,
                 const std::vector<Param<double>*>& params, Mat<double> X, Rng& rng) {
  const Mat<double> Y0 = fwd(X);
  const Mat<double> C = randn(rng, Y0.rows(), Y0.cols());
  zero_grad(params);
  fwd(X);
  const Mat<double> dX = bwd(C);
  auto loss = [&] { return (fwd(X).array() * C.array()).sum(); };
  EXPECT_LT(gradient_error(loss, X, dX), kTol) << what << ": input gradient";
  for (std::size_t i = 0; i < params.size(); ++i) {
    const Mat<double> g = params[i]->grad;
    EXPECT_GT(g.norm(), 0) << what << ": parameter " << i << " has no gradient";
    EXPECT_LT(gradient_error(loss, params[i]->value, g), kTol) << what << ": parameter " << i;
  }
}

// Direct convolution with PyTorch's weight layout {out, in, k} (from state()), per sequence.
Mat<double> reference_conv(const Conv1d<double>& conv, const Mat<double>& X, int T) {
  const auto st = conv.state("");
  const std::vector<double>& w = st[0].data;
  const std::vector<double>& bias = st[1].data;
  const int in = conv.in_channels(), out = conv.out_channels(), k = conv.kernel(),
            d = conv.dilation(), pad = d * (k - 1) / 2;
  const Eigen::Index B = X.cols() / T;
  Mat<double> Y(out, X.cols());
  for (Eigen::Index s = 0; s < B; ++s)
    for (int t = 0; t < T; ++t)
      for (int o = 0; o < out; ++o) {
        double acc = bias[static_cast<std::size_t>(o)];
        for (int i = 0; i < in; ++i)
          for (int j = 0; j < k; ++j) {
            const int u = t - pad + j * d;
            if (u < 0 || u >= T) continue;
            acc += w[static_cast<std::size_t>((o * in + i) * k + j)] * X(i, s * T + u);
          }
        Y(o, s * T + t) = acc;
      }
  return Y;
}

template <class A, class B>
double max_abs_diff(const A& a, const B& b) {
  return (a.template cast<double>() - b.template cast<double>()).cwiseAbs().maxCoeff();
}

}  // namespace

// --- Gradients
// ---------------------------------------------------------------------------------------

TEST(LayersGradients, Linear) {
  Rng rng(1);
  Linear<double> lin(5, 4);
  lin.init(rng);
  check_layer(
      "Linear", [&](const Mat<double>& X) { return Mat<double>(lin.forward(X)); },
      [&](const Mat<double>& d) { return lin.backward(d); }, lin.params(), randn(rng, 5, 7), rng);
}

TEST(LayersGradients, Conv1dDilation2ThreeSequences) {
  Rng rng(2);
  const int T = 9;
  Conv1d<double> conv(3, 4, 5, 2);
  conv.init(rng);
  check_layer(
      "Conv1d k5 d2", [&](const Mat<double>& X) { return Mat<double>(conv.forward(X, T)); },
      [&](const Mat<double>& d) { return conv.backward(d); }, conv.params(), randn(rng, 3, 3 * T),
      rng);
}

TEST(LayersGradients, Conv1dKernel3AndPointwise) {
  Rng rng(3);
  const int T = 4;
  for (int k : {1, 3}) {
    Conv1d<double> conv(2, 3, k, 1);
    conv.init(rng);
    check_layer(
        "Conv1d k" + std::to_string(k),
        [&](const Mat<double>& X) { return Mat<double>(conv.forward(X, T)); },
        [&](const Mat<double>& d) { return conv.backward(d); }, conv.params(),
        randn(rng, 2, 2 * T), rng);
  }
  // A dilated reach beyond the sequence (the outer taps only ever see padding): still exact.
  Conv1d<double> wide(2, 2, 3, 5);
  wide.init(rng);
  const Mat<double> X = randn(rng, 2, 2 * T);
  const Mat<double> C = randn(rng, 2, 2 * T);
  zero_grad(wide.params());
  wide.forward(X, T);
  const Mat<double> dX = wide.backward(C);
  Mat<double> Xv = X;
  auto loss = [&] { return (wide.forward(Xv, T).array() * C.array()).sum(); };
  EXPECT_LT(gradient_error(loss, Xv, dX), kTol);
}

TEST(LayersGradients, LayerNorm) {
  Rng rng(4);
  LayerNorm<double> ln(6);
  ln.init(rng);
  perturb(ln.params(), rng);
  check_layer(
      "LayerNorm", [&](const Mat<double>& X) { return Mat<double>(ln.forward(X)); },
      [&](const Mat<double>& d) { return ln.backward(d); }, ln.params(), randn(rng, 6, 8, 2),
      rng);
}

TEST(LayersGradients, GeluAndSilu) {
  Rng rng(5);
  Gelu<double> gelu;
  Silu<double> silu;
  check_layer(
      "GELU", [&](const Mat<double>& X) { return Mat<double>(gelu.forward(X)); },
      [&](const Mat<double>& d) { return gelu.backward(d); }, {}, randn(rng, 4, 9, 2), rng);
  check_layer(
      "SiLU", [&](const Mat<double>& X) { return Mat<double>(silu.forward(X)); },
      [&](const Mat<double>& d) { return silu.backward(d); }, {}, randn(rng, 4, 9, 2), rng);
}

TEST(LayersGradients, EmbeddingPoolingWithUnknownIds) {
  Rng rng(6);
  Embedding<double> emb(6, 3);
  emb.init(rng);
  // Repeats, unknown ids (-1, 6, 99), a sample of unknown words only and an empty one.
  const std::vector<std::vector<int>> ids{{1, 3, -1, 3}, {99, -5}, {}, {0, 6, 5, 2}};
  const Mat<double> C = randn(rng, 3, 4);
  zero_grad(emb.params());
  emb.forward(ids);
  emb.backward(C);
  const Mat<double> g = emb.W.grad;
  auto loss = [&] { return (emb.forward(ids).array() * C.array()).sum(); };
  EXPECT_LT(gradient_error(loss, emb.W.value, g), kTol);
  EXPECT_EQ(g.row(4).norm(), 0.0);  // never used
  EXPECT_NEAR((g.row(3).transpose() - 2.0 / 3 * C.col(0)).norm(), 0, 1e-14);
}

TEST(LayersGradients, EmbeddingWeightedPooling) {
  Rng rng(16);
  Embedding<double> emb(6, 3);
  emb.init(rng);
  emb.set_token_weights({0.5, 1, 2, 3, 0.25, 4});
  const std::vector<std::vector<int>> ids{{1, 3, -1, 3}, {99, -5}, {}, {0, 6, 5, 2}};
  const Mat<double> C = randn(rng, 3, 4);
  zero_grad(emb.params());
  emb.forward(ids);
  emb.backward(C);
  const Mat<double> g = emb.W.grad;
  auto loss = [&] { return (emb.forward(ids).array() * C.array()).sum(); };
  EXPECT_LT(gradient_error(loss, emb.W.value, g), kTol);
  // Sample 0: (1 * E1 + 3 * E3 + 3 * E3) / 7.
  const Mat<double> Y = emb.forward(ids);
  EXPECT_NEAR((Y.col(0) - (emb.W.value.row(1) + 6 * emb.W.value.row(3)).transpose() / 7).norm(), 0,
              1e-14);
  EXPECT_THROW(emb.set_token_weights({1, 2}), h3d::Error);
  EXPECT_THROW(emb.set_token_weights({1, 1, 1, 1, 1, 0}), h3d::Error);
}

TEST(LayersGradients, AttentionPoolWithWeightsRepeatsAndUnknownIds) {
  Rng rng(17);
  AttentionPool<double> pool(6, 3);
  pool.init(rng);
  for (Eigen::Index k = 0; k < 3; ++k) pool.q.value(k, 0) = 0.7 * rng.normal();  // not zero
  pool.set_token_weights({0.5, 1, 2, 3, 0.25, 4});
  const std::vector<std::vector<int>> ids{{1, 3, -1, 3}, {99, -5}, {}, {0, 6, 5, 2}, {4}};
  const Mat<double> C = randn(rng, 3, 5);
  zero_grad(pool.params());
  pool.forward(ids);
  pool.backward(C);
  const Mat<double> gE = pool.E.grad, gq = pool.q.grad;
  auto loss = [&] { return (pool.forward(ids).array() * C.array()).sum(); };
  EXPECT_LT(gradient_error(loss, pool.E.value, gE), kTol);
  EXPECT_LT(gradient_error(loss, pool.q.value, gq), kTol);
  const Mat<double> Y = pool.forward(ids);
  EXPECT_EQ(Y.col(1).norm(), 0.0);  // no known token
  EXPECT_EQ(Y.col(2).norm(), 0.0);
  EXPECT_NEAR((Y.col(4) - pool.E.value.row(4).transpose()).norm(), 0, 1e-14);  // one token: itself
  // With q = 0 the attention is the weighted mean.
  pool.q.value.setZero();
  const Mat<double> Z = pool.forward(ids);
  EXPECT_NEAR((Z.col(0) - (pool.E.value.row(1) + 6 * pool.E.value.row(3)).transpose() / 7).norm(), 0,
              1e-14);
  AttentionPool<double> copy(6, 3);
  copy.load_state(pool.state("text."), "text.", "gen.npz");
  EXPECT_EQ((copy.E.value - pool.E.value).norm(), 0.0);
  EXPECT_THROW(copy.load_state(pool.state("x."), "text.", "gen.npz"), h3d::Error);
}

TEST(LayersGradients, BroadcastAndFilm) {
  Rng rng(7);
  const int T = 5;
  // sum_time is broadcast_time's adjoint: <broadcast(A), Y> = <A, sum_time(Y)>.
  const Mat<double> A = randn(rng, 3, 2), Y = randn(rng, 3, 2 * T);
  EXPECT_NEAR((broadcast_time(A, T).array() * Y.array()).sum(),
              (A.array() * sum_time(Y, T).array()).sum(), 1e-12);
  Mat<double> Av = A;
  const Mat<double> g = sum_time(Y, T);
  auto bl = [&] { return (broadcast_time(Av, T).array() * Y.array()).sum(); };
  EXPECT_LT(gradient_error(bl, Av, g), kTol);
  EXPECT_EQ(broadcast_time(A, T).col(T + 2), A.col(1));

  Film<double> film;
  Mat<double> X = randn(rng, 3, 2 * T), scale = randn(rng, 3, 2, 0.5), shift = randn(rng, 3, 2);
  const Mat<double> C = randn(rng, 3, 2 * T);
  film.forward(X, scale, shift, T);
  const Film<double>::Grads fg = film.backward(C);
  // Against the explicit broadcast form.
  const Mat<double> explicit_y =
      (X.array() * (1 + broadcast_time(scale, T).array()) + broadcast_time(shift, T).array())
          .matrix();
  EXPECT_LT(max_abs_diff(film.forward(X, scale, shift, T), explicit_y), 1e-14);
  auto fl = [&] { return (film.forward(X, scale, shift, T).array() * C.array()).sum(); };
  EXPECT_LT(gradient_error(fl, X, fg.dX), kTol);
  EXPECT_LT(gradient_error(fl, scale, fg.dscale), kTol);
  EXPECT_LT(gradient_error(fl, shift, fg.dshift), kTol);
  EXPECT_THROW(film.forward(X, scale.leftCols(1), shift, T), h3d::Error);
}

// Conv1d -> LayerNorm -> SiLU -> FiLM (scale and shift from a Linear of a per-sequence
// conditioning vector) -> Linear, with L = 0.5 ||Y - target||^2.
TEST(LayersGradients, CompositeBlockScalarLoss) {
  Rng rng(8);
  const int T = 6, B = 3, C = 4, Cc = 5;
  Conv1d<double> conv(3, C, 3, 2);
  LayerNorm<double> ln(C);
  Silu<double> act;
  Linear<double> cond(Cc, 2 * C);
  Film<double> film;
  Linear<double> head(C, 2);
  conv.init(rng);
  ln.init(rng);
  cond.init(rng);
  head.init(rng);
  std::vector<Param<double>*> params;
  for (const auto& v : {conv.params(), ln.params(), cond.params(), head.params()})
    params.insert(params.end(), v.begin(), v.end());
  perturb(ln.params(), rng);
  Mat<double> X = randn(rng, 3, B * T), c = randn(rng, Cc, B);
  const Mat<double> target = randn(rng, 2, B * T);

  auto forward = [&]() -> const Mat<double>& {
    const Mat<double>& h = act.forward(ln.forward(conv.forward(X, T)));
    const Mat<double>& ss = cond.forward(c);
    return head.forward(film.forward(h, ss.topRows(C), ss.bottomRows(C), T));
  };
  auto loss = [&] { return 0.5 * (forward() - target).squaredNorm(); };
  zero_grad(params);
  const Mat<double> dY = forward() - target;
  const Film<double>::Grads fg = film.backward(head.backward(dY));
  Mat<double> dss(2 * C, B);
  dss << fg.dscale, fg.dshift;
  const Mat<double> dc = cond.backward(dss);
  const Mat<double> dX = conv.backward(ln.backward(act.backward(fg.dX)));

  EXPECT_LT(gradient_error(loss, X, dX), kTol);
  EXPECT_LT(gradient_error(loss, c, dc), kTol);
  for (std::size_t i = 0; i < params.size(); ++i) {
    const Mat<double> g = params[i]->grad;
    EXPECT_LT(gradient_error(loss, params[i]->value, g), kTol) << "parameter " << i;
  }
}

TEST(LayersGradients, SelfAttentionWithPadding) {
  Rng rng(9);
  const int T = 5;
  SelfAttention<double> att(4, 2);
  att.init(rng);
  perturb(att.params(), rng, 0.2);
  const std::vector<int> lengths{5, 3, 1};
  check_layer(
      "SelfAttention", [&](const Mat<double>& X) { return Mat<double>(att.forward(X, T, lengths)); },
      [&](const Mat<double>& d) { return att.backward(d); }, att.params(), randn(rng, 4, 3 * T),
      rng);
}

TEST(LayersGradients, BackwardAccumulates) {
  Rng rng(10);
  Conv1d<double> conv(2, 3, 3, 1);
  conv.init(rng);
  const Mat<double> X = randn(rng, 2, 8), C = randn(rng, 3, 8);
  zero_grad(conv.params());
  conv.forward(X, 4);
  conv.backward(C);
  const Mat<double> once = conv.W.grad;
  conv.forward(X, 4);
  conv.backward(C);
  EXPECT_LT(max_abs_diff(conv.W.grad, 2 * once), 1e-12);
  EXPECT_GT(once.norm(), 0);
}

// --- Conv1d semantics
// ---------------------------------------------------------------------------------

TEST(LayersConv1d, MatchesDirectConvolution) {
  Rng rng(11);
  for (int d : {1, 2, 3}) {
    Conv1d<double> conv(3, 4, 5, d);
    conv.init(rng);
    const int T = 7;
    const Mat<double> X = randn(rng, 3, 3 * T);
    EXPECT_LT(max_abs_diff(conv.forward(X, T), reference_conv(conv, X, T)), 1e-12) << d;
    Mat<double> P;
    conv.predict(X, T, P);
    EXPECT_EQ(P, conv.forward(X, T));
  }
}

TEST(LayersConv1d, NoLeakageAcrossSequences) {
  Rng rng(12);
  const int T = 8;
  Conv1d<double> conv(3, 4, 5, 2);
  conv.init(rng);
  const Mat<double> X = randn(rng, 3, 3 * T);
  const Mat<double> Y = conv.forward(X, T);
  Mat<double> X2 = X;
  X2.leftCols(T) = randn(rng, 3, T, 10);  // sequence 0 changed entirely
  const Mat<double> Y2 = conv.forward(X2, T);
  EXPECT_GT(max_abs_diff(Y2.leftCols(T), Y.leftCols(T)), 1e-3);
  EXPECT_EQ(max_abs_diff(Y2.rightCols(2 * T), Y.rightCols(2 * T)), 0.0);
  // And backward: a loss on sequence 1 alone gives sequences 0 and 2 no input gradient.
  Mat<double> dY = Mat<double>::Zero(4, 3 * T);
  dY.middleCols(T, T) = randn(rng, 4, T);
  const Mat<double> dX = conv.backward(dY);
  EXPECT_EQ(dX.leftCols(T).norm(), 0.0);
  EXPECT_EQ(dX.rightCols(T).norm(), 0.0);
  EXPECT_GT(dX.middleCols(T, T).norm(), 0.0);
}

TEST(LayersConv1d, RejectsBadShapes) {
  EXPECT_THROW(Conv1d<float>(2, 2, 4, 1), h3d::Error);
  EXPECT_THROW(Conv1d<float>(2, 2, 3, 0), h3d::Error);
  Conv1d<double> conv(2, 2, 3, 1);
  EXPECT_THROW(conv.forward(Mat<double>::Zero(3, 8), 4), h3d::Error);
  EXPECT_THROW(conv.forward(Mat<double>::Zero(2, 9), 4), h3d::Error);
}

TEST(LayersConv1d, InitIsPyTorchDefaultAndZeroInitIsZero) {
  Rng rng(13);
  Conv1d<double> conv(64, 32, 5, 1);
  conv.init(rng);
  const double bound = 1 / std::sqrt(64.0 * 5);
  EXPECT_LE(conv.W.value.cwiseAbs().maxCoeff(), bound);
  // U(-a, a) has variance a^2 / 3.
  const double var = conv.W.value.squaredNorm() / static_cast<double>(conv.W.value.size());
  EXPECT_NEAR(var, bound * bound / 3, 0.05 * bound * bound / 3);
  Conv1d<double> zero(64, 32, 5, 1, true);
  zero.init(rng);
  EXPECT_EQ(zero.W.value.norm() + zero.b.value.norm(), 0.0);
  Linear<double> lin(100, 10);
  lin.init(rng);
  EXPECT_LE(lin.W.value.cwiseAbs().maxCoeff(), 0.1);
  EXPECT_GT(lin.W.value.cwiseAbs().maxCoeff(), 0.09);
}

// --- PyTorch semantics of the others
// ------------------------------------------------------------------

TEST(LayersLayerNorm, NormalisesEachColumnLikePyTorch) {
  LayerNorm<double> ln(4);
  Mat<double> X(4, 2);
  X << 1, 0, 2, 0, 3, 0, 4, 2;
  const Mat<double> Y = ln.forward(X);
  // Column 0: mean 2.5, biased variance 1.25.
  const double s = 1 / std::sqrt(1.25 + 1e-5);
  EXPECT_NEAR(Y(0, 0), -1.5 * s, 1e-12);
  EXPECT_NEAR(Y(3, 0), 1.5 * s, 1e-12);
  // Column 1: mean 0.5, variance 0.75.
  EXPECT_NEAR(Y(3, 1), 1.5 / std::sqrt(0.75 + 1e-5), 1e-12);
  ln.gamma.value << 1, 2, 3, 4;
  ln.beta.value << 0, 0, 0, 1;
  EXPECT_NEAR(ln.forward(X)(3, 0), 4 * 1.5 * s + 1, 1e-12);
  Mat<double> P;
  ln.predict(X, P);
  EXPECT_LT(max_abs_diff(P, ln.forward(X)), 1e-15);
}

TEST(LayersActivations, GeluExactAndSiluValues) {
  Mat<double> X(1, 4);
  X << -1, 0, 1, 3;
  Gelu<double> gelu;
  const Mat<double> G = gelu.forward(X);
  EXPECT_NEAR(G(0, 0), -0.15865525393145707, 1e-15);  // torch.nn.functional.gelu
  EXPECT_NEAR(G(0, 2), 0.8413447460685429, 1e-15);
  EXPECT_NEAR(G(0, 3), 2.9959503059051098, 1e-14);
  Silu<double> silu;
  const Mat<double> Sv = silu.forward(X);
  EXPECT_NEAR(Sv(0, 0), -0.2689414213699951, 1e-15);
  EXPECT_NEAR(Sv(0, 1), 0.0, 0);
  EXPECT_NEAR(Sv(0, 3), 2.8577223804673, 1e-12);
}

TEST(LayersEmbedding, MeanOfKnownTokensZeroWhenNone) {
  Embedding<double> emb(4, 2);
  emb.W.value << 1, 2, 3, 4, 5, 6, 7, 8;
  const Mat<double> Y = emb.forward({{0, 2, 2, -1, 4}, {7}, {}, {3}});
  EXPECT_NEAR(Y(0, 0), (1 + 5 + 5) / 3.0, 1e-15);
  EXPECT_NEAR(Y(1, 0), (2 + 6 + 6) / 3.0, 1e-15);
  EXPECT_EQ(Y.col(1).norm(), 0.0);
  EXPECT_EQ(Y.col(2).norm(), 0.0);
  EXPECT_EQ(Y(1, 3), 8.0);
}

TEST(LayersTimestep, SinusoidalEmbeddingIsAdmTimestepEmbedding) {
  const Mat<double> E = sinusoidal_embedding<double>({0, 3, 999}, 6);
  ASSERT_EQ(E.rows(), 6);
  ASSERT_EQ(E.cols(), 3);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(E(k, 0), 1.0);
    EXPECT_EQ(E(3 + k, 0), 0.0);
  }
  EXPECT_NEAR(E(0, 1), -0.9899924966004454, 1e-15);  // cos(3)
  EXPECT_NEAR(E(3, 1), 0.1411200080598672, 1e-15);   // sin(3)
  const double f1 = std::pow(10000.0, -1.0 / 3);     // exp(-ln(10000) * 1 / 3)
  EXPECT_NEAR(E(1, 2), std::cos(999 * f1), 1e-12);
  EXPECT_NEAR(E(4, 2), std::sin(999 * f1), 1e-12);
  const Mat<float> odd = sinusoidal_embedding<float>({5}, 7, 100);
  EXPECT_EQ(odd.rows(), 7);
  EXPECT_EQ(odd(6, 0), 0.0f);
  EXPECT_NEAR(odd(2, 0), std::cos(5 * std::pow(100.0, -2.0 / 3)), 1e-6);
}

TEST(LayersAttention, MaskedKeysAreIgnoredAndSequencesIsolated) {
  Rng rng(14);
  const int T = 6;
  SelfAttention<double> att(4, 2);
  att.init(rng);
  const Mat<double> X = randn(rng, 4, 2 * T);
  const std::vector<int> lengths{4, 6};
  const Mat<double> Y = att.forward(X, T, lengths);
  Mat<double> X2 = X;
  X2.middleCols(4, 2) = randn(rng, 4, 2, 10);  // padding frames of sequence 0
  const Mat<double> Y2 = att.forward(X2, T, lengths);
  EXPECT_LT(max_abs_diff(Y2.leftCols(4), Y.leftCols(4)), 1e-14);
  EXPECT_EQ(max_abs_diff(Y2.rightCols(T), Y.rightCols(T)), 0.0);
  // A one-frame sequence attends to itself only: Y = out(v(x)).
  SelfAttention<double> one(4, 1);
  one.init(rng);
  const Mat<double> x = randn(rng, 4, 3);
  const Mat<double> v = (one.in_w.value.bottomRows(4) * x.col(0)).colwise() +
                        one.in_b.value.bottomRows(4).col(0);
  const Mat<double> expect = (one.out_w.value * v).colwise() + one.out_b.value.col(0);
  const Mat<double> y = one.forward(x, 3, {1});
  for (int t = 0; t < 3; ++t) EXPECT_LT((y.col(t) - expect).norm(), 1e-12);
  EXPECT_THROW(att.forward(X, T, {0, 6}), h3d::Error);
  EXPECT_THROW(att.forward(X, T, {6}), h3d::Error);
  Mat<double> P;
  att.predict(X, T, lengths, P);
  EXPECT_LT(max_abs_diff(P, Y), 1e-15);
}

// --- Float and double, states
// -------------------------------------------------------------------------

TEST(LayersState, FloatAgreesWithDouble) {
  Rng rng(15);
  const int T = 12, B = 3;
  Conv1d<double> cd(8, 16, 5, 2);
  LayerNorm<double> nd(16);
  Linear<double> ld(16, 8);
  SelfAttention<double> ad(16, 4);
  Embedding<double> ed(10, 16);
  cd.init(rng);
  nd.init(rng);
  ld.init(rng);
  ad.init(rng);
  ed.init(rng);
  perturb(nd.params(), rng, 0.2);
  Conv1d<float> cf(8, 16, 5, 2);
  LayerNorm<float> nf(16);
  Linear<float> lf(16, 8);
  SelfAttention<float> af(16, 4);
  Embedding<float> ef(10, 16);
  cf.load_state(cd.state("c."), "c.", "test");
  nf.load_state(nd.state("n."), "n.", "test");
  lf.load_state(ld.state("l."), "l.", "test");
  af.load_state(ad.state("a."), "a.", "test");
  ef.load_state(ed.state("e."), "e.", "test");
  const Mat<double> X = randn(rng, 8, B * T);
  const std::vector<int> lengths{12, 7, 3};
  const std::vector<std::vector<int>> ids{{1, 2}, {3, -1}, {9, 9, 0}};
  Gelu<double> gd;
  Silu<double> sd;
  Gelu<float> gf;
  Silu<float> sf;
  Film<double> fd;
  Film<float> ff;
  const Mat<double> pe = ed.forward(ids);
  const Mat<double>& hd =
      ld.forward(sd.forward(gd.forward(ad.forward(
          fd.forward(nd.forward(cd.forward(X, T)), pe, pe, T), T, lengths))));
  const Mat<float> pf = ef.forward(ids);
  const Mat<float>& hf = lf.forward(sf.forward(gf.forward(af.forward(
      ff.forward(nf.forward(cf.forward(X.cast<float>(), T)), pf, pf, T), T, lengths))));
  EXPECT_LT(max_abs_diff(hf, hd), 1e-4 * (1 + hd.cwiseAbs().maxCoeff()));
  EXPECT_GT(hd.norm(), 0.1);
  // Backward in both, through the whole chain.
  const Mat<double> dY = randn(rng, 8, B * T);
  const Mat<double> dXd = cd.backward(nd.backward(
      fd.backward(ad.backward(gd.backward(sd.backward(ld.backward(dY)))))
          .dX));
  const Mat<float> dXf = cf.backward(nf.backward(
      ff.backward(af.backward(gf.backward(sf.backward(lf.backward(dY.cast<float>())))))
          .dX));
  EXPECT_LT(max_abs_diff(dXf, dXd), 1e-4 * (1 + dXd.cwiseAbs().maxCoeff()));
  EXPECT_LT(max_abs_diff(cf.W.grad, cd.W.grad), 1e-4 * (1 + cd.W.grad.cwiseAbs().maxCoeff()));
}

TEST(LayersState, RoundTripsExactly) {
  Rng rng(16);
  Conv1d<double> c1(3, 5, 3, 2), c2(3, 5, 3, 2);
  Linear<float> l1(4, 6), l2(4, 6);
  LayerNorm<double> n1(5), n2(5);
  Embedding<float> e1(7, 3), e2(7, 3);
  SelfAttention<double> a1(4, 2), a2(4, 2);
  c1.init(rng);
  l1.init(rng);
  e1.init(rng);
  a1.init(rng);
  perturb(n1.params(), rng);
  c2.load_state(c1.state("blocks.0.conv."), "blocks.0.conv.", "test");
  l2.load_state(l1.state("out."), "out.", "test");
  n2.load_state(n1.state("norm."), "norm.", "test");
  e2.load_state(e1.state("text."), "text.", "test");
  a2.load_state(a1.state("attn."), "attn.", "test");
  EXPECT_EQ(c2.W.value, c1.W.value);
  EXPECT_EQ(c2.b.value, c1.b.value);
  EXPECT_EQ(l2.W.value, l1.W.value);
  EXPECT_EQ(l2.b.value, l1.b.value);
  EXPECT_EQ(n2.gamma.value, n1.gamma.value);
  EXPECT_EQ(n2.beta.value, n1.beta.value);
  EXPECT_EQ(e2.W.value, e1.W.value);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_EQ(a2.params()[i]->value, a1.params()[i]->value);
  // Names and PyTorch shapes.
  const auto st = c1.state("blocks.0.conv.");
  ASSERT_EQ(st.size(), 2u);
  EXPECT_EQ(st[0].name, "blocks.0.conv.weight");
  EXPECT_EQ(st[0].shape, (std::vector<std::size_t>{5, 3, 3}));
  EXPECT_EQ(st[1].name, "blocks.0.conv.bias");
  // weight[o, i, j] is W(o, j * in + i).
  EXPECT_EQ(st[0].data[(1 * 3 + 2) * 3 + 1], c1.W.value(1, 1 * 3 + 2));
  EXPECT_EQ(a1.state("attn.")[2].name, "attn.out_proj.weight");
}

TEST(LayersState, WrongOrMissingTensorThrowsNamingIt) {
  Conv1d<double> conv(3, 5, 3, 1);
  auto st = conv.state("enc.");
  st[0].shape = {5, 3, 5};
  st[0].data.resize(75);
  try {
    conv.load_state(st, "enc.", "model.npz");
    ADD_FAILURE() << "no exception";
  } catch (const h3d::Error& e) {
    EXPECT_NE(std::string(e.what()).find("enc.weight"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("model.npz"), std::string::npos) << e.what();
  }
  LayerNorm<float> ln(4);
  auto ls = ln.state("ln.");
  ls.pop_back();
  try {
    ln.load_state(ls, "ln.", "model.npz");
    ADD_FAILURE() << "no exception";
  } catch (const h3d::Error& e) {
    EXPECT_NE(std::string(e.what()).find("ln.bias"), std::string::npos) << e.what();
  }
  Linear<float> lin(2, 3);
  auto lt = lin.state("");
  lt[0].shape = {2, 3};  // transposed: same count, wrong shape
  EXPECT_THROW(lin.load_state(lt, "", "x"), h3d::Error);
  Embedding<double> emb(5, 2);
  EXPECT_THROW(emb.load_state({}, "text.", "x"), h3d::Error);
}

// --- Timing
// ----------------------------------------------------------------------------------------

template <class S>
double conv_ms(int reps) {
  const int C = 256, k = 5, B = 16, T = 196;
  Rng rng(17);
  Conv1d<S> conv(C, C, k, 1);
  conv.init(rng);
  const Mat<S> X = randn(rng, C, B * T).template cast<S>();
  const Mat<S> dY = randn(rng, C, B * T).template cast<S>();
  double best = 1e300;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    conv.forward(X, T);
    const Mat<S> dX = conv.backward(dY);
    const auto t1 = std::chrono::steady_clock::now();
    best = std::min(best, std::chrono::duration<double, std::milli>(t1 - t0).count());
    EXPECT_TRUE(dX.allFinite());
  }
  return best;
}

TEST(LayersConv1d, TimingForwardBackward256Channels) {
  const double f = conv_ms<float>(3), d = conv_ms<double>(2);
  std::printf("Conv1d 256->256, k=5, B=16, T=196, forward+backward: float %.1f ms, double %.1f ms\n",
              f, d);
  RecordProperty("float_ms", std::to_string(f));
  RecordProperty("double_ms", std::to_string(d));
  EXPECT_LT(f, 20000.0);  // a sanity bound only (shared machines); the figure is the report
}
