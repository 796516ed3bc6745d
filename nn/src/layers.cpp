#include "nn/layers.hpp"

#include <algorithm>
#include <cmath>

#include "formats/error.hpp"
#include "nn/src/flat.hpp"

namespace h3d::nn {

// --- Tensors
// -------------------------------------------------------------------------------------------

namespace {

std::string shape_text(const std::vector<std::size_t>& shape) {
  std::string s = "[";
  for (std::size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

using detail::flat;

std::size_t sz(Eigen::Index n) { return static_cast<std::size_t>(n); }

const Tensor& find_tensor(const std::vector<Tensor>& tensors, const std::string& name,
                          const std::vector<std::size_t>& shape, const std::string& source) {
  for (const Tensor& t : tensors)
    if (t.name == name) {
      std::size_t n = 1;
      for (std::size_t s : shape) n *= s;
      if (t.shape != shape || t.data.size() != n)
        throw Error(source, "tensor '" + name + "' has shape " + shape_text(t.shape) + " (" +
                                std::to_string(t.data.size()) + " values), the layer needs " +
                                shape_text(shape));
      return t;
    }
  throw Error(source, "has no tensor '" + name + "' for this layer");
}

// Reads a tensor of the given shape, row-major, into m (whose size is the shape's product).
template <class S>
void fill(const std::vector<Tensor>& tensors, const std::string& name,
          const std::vector<std::size_t>& shape, Mat<S>& m, const std::string& source) {
  const Tensor& t = find_tensor(tensors, name, shape, source);
  std::size_t k = 0;
  for (Eigen::Index r = 0; r < m.rows(); ++r)
    for (Eigen::Index c = 0; c < m.cols(); ++c) m(r, c) = static_cast<S>(t.data[k++]);
}

template <class S>
void uniform_fill(Mat<S>& m, Rng& rng, double bound) {
  for (Eigen::Index k = 0; k < m.size(); ++k)
    m.data()[k] = static_cast<S>(bound * (2 * rng.uniform() - 1));
}

void check_rows(Eigen::Index rows, Eigen::Index expected, const char* what) {
  if (rows != expected)
    throw Error(std::string(what) + " input has " + std::to_string(rows) + " channels, expected " +
                std::to_string(expected));
}

void check_frames(Eigen::Index cols, int T, const char* what) {
  if (T < 1 || cols % T != 0)
    throw Error(std::string(what) + " input has " + std::to_string(cols) +
                " columns, not a whole number of sequences of " + std::to_string(T) + " frames");
}

}  // namespace

// --- Linear
// --------------------------------------------------------------------------------------------

template <class S>
Linear<S>::Linear(int in, int out, bool zero_init) : zero_init_(zero_init) {
  if (in < 1 || out < 1) throw Error("Linear needs in, out >= 1");
  W.resize(out, in);
  b.resize(out, 1);
}

template <class S>
void Linear<S>::init(Rng& rng) {
  if (zero_init_) {
    W.value.setZero();
    b.value.setZero();
    return;
  }
  const double bound = 1 / std::sqrt(static_cast<double>(in()));
  uniform_fill(W.value, rng, bound);
  uniform_fill(b.value, rng, bound);
}

template <class S>
const Mat<S>& Linear<S>::forward(const Mat<S>& X) {
  check_rows(X.rows(), in(), "Linear");
  X_ = X;
  Y_.noalias() = W.value * X;
  Y_.colwise() += b.value.col(0);
  return Y_;
}

template <class S>
Mat<S> Linear<S>::backward(const Mat<S>& dY) {
  W.grad.noalias() += dY * X_.transpose();
  b.grad.col(0) += dY.rowwise().sum();
  return W.value.transpose() * dY;
}

template <class S>
void Linear<S>::predict(const Eigen::Ref<const Mat<S>>& X, Mat<S>& out) const {
  check_rows(X.rows(), in(), "Linear");
  out.noalias() = W.value * X;
  out.colwise() += b.value.col(0);
}

template <class S>
std::vector<Tensor> Linear<S>::state(const std::string& prefix) const {
  return {{prefix + "weight", {sz(W.value.rows()), sz(W.value.cols())}, flat(W.value)},
          {prefix + "bias", {sz(b.value.rows())}, flat(b.value)}};
}

template <class S>
void Linear<S>::load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                           const std::string& source) {
  fill(tensors, prefix + "weight", {sz(W.value.rows()), sz(W.value.cols())}, W.value, source);
  fill(tensors, prefix + "bias", {sz(b.value.rows())}, b.value, source);
}

// --- Conv1d
// --------------------------------------------------------------------------------------------

namespace {
// Per-thread scratch for the im2col matrices (one per scalar type and role), so that layers cache
// only their input and predict() allocates once per thread.
template <class S>
Mat<S>& scratch(int which) {
  thread_local Mat<S> buffers[2];
  return buffers[which];
}
}  // namespace

template <class S>
Conv1d<S>::Conv1d(int in_channels, int out_channels, int kernel, int dilation, bool zero_init)
    : in_(in_channels), out_(out_channels), k_(kernel), d_(dilation), zero_init_(zero_init) {
  if (in_ < 1 || out_ < 1) throw Error("Conv1d needs in_channels, out_channels >= 1");
  if (k_ < 1 || k_ % 2 == 0) throw Error("Conv1d needs an odd kernel size");
  if (d_ < 1) throw Error("Conv1d needs dilation >= 1");
  W.resize(out_, static_cast<Eigen::Index>(in_) * k_);
  b.resize(out_, 1);
}

template <class S>
void Conv1d<S>::init(Rng& rng) {
  if (zero_init_) {
    W.value.setZero();
    b.value.setZero();
    return;
  }
  const double bound = 1 / std::sqrt(static_cast<double>(in_) * k_);
  // Drawn in PyTorch's weight order (o, i, j) so that the same seed gives the same weights
  // whatever the internal layout.
  for (int o = 0; o < out_; ++o)
    for (int i = 0; i < in_; ++i)
      for (int j = 0; j < k_; ++j)
        W.value(o, static_cast<Eigen::Index>(j) * in_ + i) =
            static_cast<S>(bound * (2 * rng.uniform() - 1));
  uniform_fill(b.value, rng, bound);
}

// cols (k*in x B*T): block j (rows j*in .. j*in + in - 1), column b*T + t holds X[:, b*T + t + o_j]
// with o_j = (j - (k - 1) / 2) * d when 0 <= t + o_j < T, zero otherwise.
template <class S>
void Conv1d<S>::im2col(const Eigen::Ref<const Mat<S>>& X, int T, Mat<S>& cols) const {
  const Eigen::Index N = X.cols(), B = N / T, in = in_;
  cols.resize(in * k_, N);
  const int half = (k_ - 1) / 2;
  for (int j = 0; j < k_; ++j) {
    const int o = (j - half) * d_;
    const int t0 = std::max(0, -o), t1 = std::min(T, T - o);  // valid t: [t0, t1)
    for (Eigen::Index s = 0; s < B; ++s) {
      const Eigen::Index c = s * T;
      if (t1 > t0) {
        cols.block(j * in, c + t0, in, t1 - t0) = X.block(0, c + t0 + o, in, t1 - t0);
        cols.block(j * in, c, in, t0).setZero();
        cols.block(j * in, c + t1, in, T - t1).setZero();
      } else {
        cols.block(j * in, c, in, T).setZero();
      }
    }
  }
}

template <class S>
const Mat<S>& Conv1d<S>::forward(const Mat<S>& X, int T) {
  check_rows(X.rows(), in_, "Conv1d");
  check_frames(X.cols(), T, "Conv1d");
  X_ = X;
  T_ = T;
  predict(X, T, Y_);
  return Y_;
}

template <class S>
void Conv1d<S>::predict(const Eigen::Ref<const Mat<S>>& X, int T, Mat<S>& out) const {
  check_rows(X.rows(), in_, "Conv1d");
  check_frames(X.cols(), T, "Conv1d");
  if (k_ == 1) {
    out.noalias() = W.value * X;
  } else {
    Mat<S>& cols = scratch<S>(0);
    im2col(X, T, cols);
    out.noalias() = W.value * cols;
  }
  out.colwise() += b.value.col(0);
}

template <class S>
Mat<S> Conv1d<S>::backward(const Mat<S>& dY) {
  const int T = T_;
  const Eigen::Index N = X_.cols(), B = N / T, in = in_;
  if (dY.rows() != out_ || dY.cols() != N) throw Error("Conv1d backward: dY has the wrong shape");
  b.grad.col(0) += dY.rowwise().sum();
  if (k_ == 1) {
    W.grad.noalias() += dY * X_.transpose();
    return W.value.transpose() * dY;
  }
  Mat<S>& cols = scratch<S>(0);
  im2col(X_, T, cols);
  W.grad.noalias() += dY * cols.transpose();
  Mat<S>& dcols = scratch<S>(1);
  dcols.noalias() = W.value.transpose() * dY;
  // col2im: the adjoint of im2col.
  Mat<S> dX = Mat<S>::Zero(in, N);
  const int half = (k_ - 1) / 2;
  for (int j = 0; j < k_; ++j) {
    const int o = (j - half) * d_;
    const int t0 = std::max(0, -o), t1 = std::min(T, T - o);
    if (t1 <= t0) continue;
    for (Eigen::Index s = 0; s < B; ++s) {
      const Eigen::Index c = s * T;
      dX.block(0, c + t0 + o, in, t1 - t0) += dcols.block(j * in, c + t0, in, t1 - t0);
    }
  }
  return dX;
}

template <class S>
std::vector<Tensor> Conv1d<S>::state(const std::string& prefix) const {
  Tensor w{prefix + "weight", {sz(out_), sz(in_), sz(k_)}, {}};
  w.data.reserve(sz(W.value.size()));
  for (int o = 0; o < out_; ++o)
    for (int i = 0; i < in_; ++i)
      for (int j = 0; j < k_; ++j)
        w.data.push_back(static_cast<double>(W.value(o, static_cast<Eigen::Index>(j) * in_ + i)));
  return {w, {prefix + "bias", {sz(out_)}, flat(b.value)}};
}

template <class S>
void Conv1d<S>::load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                           const std::string& source) {
  const Tensor& w = find_tensor(tensors, prefix + "weight", {sz(out_), sz(in_), sz(k_)}, source);
  fill(tensors, prefix + "bias", {sz(out_)}, b.value, source);
  std::size_t n = 0;
  for (int o = 0; o < out_; ++o)
    for (int i = 0; i < in_; ++i)
      for (int j = 0; j < k_; ++j)
        W.value(o, static_cast<Eigen::Index>(j) * in_ + i) = static_cast<S>(w.data[n++]);
}

// --- LayerNorm
// -----------------------------------------------------------------------------------------

template <class S>
LayerNorm<S>::LayerNorm(int channels, double eps) : eps_(eps) {
  if (channels < 1) throw Error("LayerNorm needs channels >= 1");
  if (!(eps > 0)) throw Error("LayerNorm needs eps > 0");
  gamma.resize(channels, 1);
  gamma.value.setOnes();
  beta.resize(channels, 1);
}

template <class S>
void LayerNorm<S>::init(Rng&) {
  gamma.value.setOnes();
  beta.value.setZero();
}

template <class S>
const Mat<S>& LayerNorm<S>::forward(const Mat<S>& X) {
  check_rows(X.rows(), channels(), "LayerNorm");
  const S eps = static_cast<S>(eps_);
  const Eigen::Index C = X.rows();
  const Eigen::Matrix<S, 1, Eigen::Dynamic> mean = X.colwise().mean();
  Xhat_ = X.rowwise() - mean;
  const Eigen::Matrix<S, 1, Eigen::Dynamic> var =
      Xhat_.colwise().squaredNorm() / static_cast<S>(C);
  inv_std_ = (var.array() + eps).rsqrt().transpose();
  Xhat_ = Xhat_.array().rowwise() * inv_std_.transpose().array();
  Y_ = (Xhat_.array().colwise() * gamma.value.col(0).array()).colwise() +
       beta.value.col(0).array();
  return Y_;
}

template <class S>
void LayerNorm<S>::predict(const Eigen::Ref<const Mat<S>>& X, Mat<S>& out) const {
  check_rows(X.rows(), channels(), "LayerNorm");
  const S eps = static_cast<S>(eps_);
  const Eigen::Index C = X.rows();
  const Eigen::Matrix<S, 1, Eigen::Dynamic> mean = X.colwise().mean();
  out = X.rowwise() - mean;
  const Eigen::Array<S, 1, Eigen::Dynamic> inv_std =
      (out.colwise().squaredNorm() / static_cast<S>(C)).array() + eps;
  out = ((out.array().rowwise() * inv_std.rsqrt()).colwise() * gamma.value.col(0).array())
            .colwise() +
        beta.value.col(0).array();
}

template <class S>
Mat<S> LayerNorm<S>::backward(const Mat<S>& dY) {
  const S C = static_cast<S>(Xhat_.rows());
  gamma.grad.col(0) += (dY.array() * Xhat_.array()).rowwise().sum().matrix();
  beta.grad.col(0) += dY.rowwise().sum();
  const Mat<S> dXhat = dY.array().colwise() * gamma.value.col(0).array();
  const Eigen::Array<S, 1, Eigen::Dynamic> s1 = dXhat.colwise().sum().array();
  const Eigen::Array<S, 1, Eigen::Dynamic> s2 = (dXhat.array() * Xhat_.array()).colwise().sum();
  // dX = inv_std / C * (C dXhat - sum(dXhat) - Xhat sum(dXhat Xhat)), per column.
  Mat<S> dX = (C * dXhat.array() - Xhat_.array().rowwise() * s2).rowwise() - s1;
  dX.array().rowwise() *= inv_std_.transpose().array() / C;
  return dX;
}

template <class S>
std::vector<Tensor> LayerNorm<S>::state(const std::string& prefix) const {
  return {{prefix + "weight", {sz(gamma.value.rows())}, flat(gamma.value)},
          {prefix + "bias", {sz(beta.value.rows())}, flat(beta.value)}};
}

template <class S>
void LayerNorm<S>::load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                              const std::string& source) {
  fill(tensors, prefix + "weight", {sz(gamma.value.rows())}, gamma.value, source);
  fill(tensors, prefix + "bias", {sz(beta.value.rows())}, beta.value, source);
}

// --- Activations
// ---------------------------------------------------------------------------------------

namespace {
template <class S>
S gelu(S x) {
  return static_cast<S>(0.5) * x * (S(1) + std::erf(x * static_cast<S>(M_SQRT1_2)));
}
template <class S>
S gelu_grad(S x) {  // Phi(x) + x phi(x)
  const S Phi = static_cast<S>(0.5) * (S(1) + std::erf(x * static_cast<S>(M_SQRT1_2)));
  const S phi = static_cast<S>(0.5 * M_2_SQRTPI * M_SQRT1_2) * std::exp(-x * x / S(2));
  return Phi + x * phi;
}
}  // namespace

template <class S>
const Mat<S>& Silu<S>::forward(const Mat<S>& X) {
  X_ = X;
  predict(X, Y_);
  return Y_;
}

// x sigmoid(x) = x / (1 + exp(-x)), with Eigen's vectorised exp (a whole packet of values per
// instruction; libm's exp, one value a call, was a quarter of a generator's sampling time).
// (Aliasing is safe: each value is read before it is written.)
template <class S>
void Silu<S>::predict(const Eigen::Ref<const Mat<S>>& X, Mat<S>& out) const {
  out = X;  // contiguous: Eigen vectorises over the whole array (a strided Ref it would not)
  out.array() = out.array() / (S(1) + (-out.array()).exp());
}

template <class S>
Mat<S> Silu<S>::backward(const Mat<S>& dY) const {
  const Eigen::Array<S, Eigen::Dynamic, Eigen::Dynamic> s = (S(1) + (-X_.array()).exp()).inverse();
  return (dY.array() * s * (S(1) + X_.array() * (S(1) - s))).matrix();
}

template <class S>
const Mat<S>& Gelu<S>::forward(const Mat<S>& X) {
  X_ = X;
  predict(X, Y_);
  return Y_;
}

template <class S>
void Gelu<S>::predict(const Eigen::Ref<const Mat<S>>& X, Mat<S>& out) const {
  out = X.unaryExpr([](S x) { return gelu(x); });
}

template <class S>
Mat<S> Gelu<S>::backward(const Mat<S>& dY) const {
  return dY.binaryExpr(X_, [](S d, S x) { return d * gelu_grad(x); });
}

// --- Embedding
// -----------------------------------------------------------------------------------------

template <class S>
Embedding<S>::Embedding(int vocab, int dim) {
  if (vocab < 1 || dim < 1) throw Error("Embedding needs vocab, dim >= 1");
  W.resize(vocab, dim);
}

template <class S>
void Embedding<S>::init(Rng& rng) {
  for (Eigen::Index k = 0; k < W.value.size(); ++k)
    W.value.data()[k] = static_cast<S>(rng.normal());
}

template <class S>
const Mat<S>& Embedding<S>::forward(const std::vector<std::vector<int>>& ids) {
  ids_ = ids;
  predict(ids, Y_);
  return Y_;
}

template <class S>
void Embedding<S>::set_token_weights(const std::vector<double>& w) {
  if (!w.empty() && w.size() != static_cast<std::size_t>(vocab()))
    throw Error("Embedding: " + std::to_string(w.size()) + " token weights for a vocabulary of " +
                std::to_string(vocab()));
  for (double x : w)
    if (!(x > 0) || !std::isfinite(x)) throw Error("Embedding: token weights must be finite and > 0");
  weights_ = w;
}

template <class S>
void Embedding<S>::predict(const std::vector<std::vector<int>>& ids, Mat<S>& out) const {
  const int V = vocab();
  out = Mat<S>::Zero(dim(), static_cast<Eigen::Index>(ids.size()));
  for (std::size_t s = 0; s < ids.size(); ++s) {
    double n = 0;
    for (int id : ids[s])
      if (id >= 0 && id < V) {
        const double w = weights_.empty() ? 1.0 : weights_[static_cast<std::size_t>(id)];
        out.col(static_cast<Eigen::Index>(s)) += static_cast<S>(w) * W.value.row(id).transpose();
        n += w;
      }
    if (n > 0) out.col(static_cast<Eigen::Index>(s)) /= static_cast<S>(n);
  }
}

template <class S>
void Embedding<S>::backward(const Mat<S>& dY) {
  const int V = vocab();
  if (dY.rows() != dim() || dY.cols() != static_cast<Eigen::Index>(ids_.size()))
    throw Error("Embedding backward: dY has the wrong shape");
  auto weight = [&](int id) {
    return weights_.empty() ? 1.0 : weights_[static_cast<std::size_t>(id)];
  };
  for (std::size_t s = 0; s < ids_.size(); ++s) {
    double n = 0;
    for (int id : ids_[s])
      if (id >= 0 && id < V) n += weight(id);
    if (n == 0) continue;
    for (int id : ids_[s])
      if (id >= 0 && id < V)
        W.grad.row(id) +=
            static_cast<S>(weight(id) / n) * dY.col(static_cast<Eigen::Index>(s)).transpose();
  }
}

template <class S>
std::vector<Tensor> Embedding<S>::state(const std::string& prefix) const {
  return {{prefix + "weight", {sz(W.value.rows()), sz(W.value.cols())}, flat(W.value)}};
}

template <class S>
void Embedding<S>::load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                              const std::string& source) {
  fill(tensors, prefix + "weight", {sz(W.value.rows()), sz(W.value.cols())}, W.value, source);
}

// --- AttentionPool
// ---------------------------------------------------------------------------------------

template <class S>
AttentionPool<S>::AttentionPool(int vocab, int dim) {
  if (vocab < 1 || dim < 1) throw Error("AttentionPool needs vocab, dim >= 1");
  E.resize(vocab, dim);
  q.resize(dim, 1);
}

template <class S>
void AttentionPool<S>::init(Rng& rng) {
  for (Eigen::Index k = 0; k < E.value.size(); ++k) E.value.data()[k] = static_cast<S>(rng.normal());
  q.value.setZero();
}

template <class S>
void AttentionPool<S>::set_token_weights(const std::vector<double>& w) {
  if (!w.empty() && w.size() != static_cast<std::size_t>(vocab()))
    throw Error("AttentionPool: " + std::to_string(w.size()) + " token weights for a vocabulary of " +
                std::to_string(vocab()));
  for (double x : w)
    if (!(x > 0) || !std::isfinite(x)) throw Error("AttentionPool: token weights must be finite and > 0");
  weights_ = w;
}

template <class S>
void AttentionPool<S>::attend(const std::vector<int>& ids, std::vector<int>& known,
                              std::vector<double>& a) const {
  known.clear();
  a.clear();
  const int V = vocab();
  for (int id : ids)
    if (id >= 0 && id < V) known.push_back(id);
  if (known.empty()) return;
  double smax = -1e300;
  for (int id : known) {
    double sc = static_cast<double>(E.value.row(id).dot(q.value.col(0).transpose()));
    if (!weights_.empty()) sc += std::log(weights_[static_cast<std::size_t>(id)]);
    a.push_back(sc);
    smax = std::max(smax, sc);
  }
  double z = 0;
  for (double& x : a) z += (x = std::exp(x - smax));
  for (double& x : a) x /= z;
}

template <class S>
void AttentionPool<S>::predict(const std::vector<std::vector<int>>& ids, Mat<S>& out) const {
  out = Mat<S>::Zero(dim(), static_cast<Eigen::Index>(ids.size()));
  std::vector<int> known;
  std::vector<double> a;
  for (std::size_t s = 0; s < ids.size(); ++s) {
    attend(ids[s], known, a);
    for (std::size_t i = 0; i < known.size(); ++i)
      out.col(static_cast<Eigen::Index>(s)) += static_cast<S>(a[i]) * E.value.row(known[i]).transpose();
  }
}

template <class S>
const Mat<S>& AttentionPool<S>::forward(const std::vector<std::vector<int>>& ids) {
  ids_ = ids;
  predict(ids, Y_);
  return Y_;
}

template <class S>
void AttentionPool<S>::backward(const Mat<S>& dY) {
  if (dY.rows() != dim() || dY.cols() != static_cast<Eigen::Index>(ids_.size()))
    throw Error("AttentionPool backward: dY has the wrong shape");
  std::vector<int> known;
  std::vector<double> a;
  for (std::size_t s = 0; s < ids_.size(); ++s) {
    attend(ids_[s], known, a);
    if (known.empty()) continue;
    const auto dy = dY.col(static_cast<Eigen::Index>(s));
    const auto y = Y_.col(static_cast<Eigen::Index>(s));
    for (std::size_t i = 0; i < known.size(); ++i) {
      const auto e = E.value.row(known[i]).transpose();
      // dL/ds_i = a_i (E_i - y) . dy; s_i = q . E_i.
      const S ds = static_cast<S>(a[i]) * (e - y).dot(dy);
      E.grad.row(known[i]) += (static_cast<S>(a[i]) * dy + ds * q.value.col(0)).transpose();
      q.grad.col(0) += ds * e;
    }
  }
}

template <class S>
std::vector<Tensor> AttentionPool<S>::state(const std::string& prefix) const {
  return {{prefix + "weight", {sz(E.value.rows()), sz(E.value.cols())}, flat(E.value)},
          {prefix + "query", {sz(q.value.rows())}, flat(q.value)}};
}

template <class S>
void AttentionPool<S>::load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                                  const std::string& source) {
  fill(tensors, prefix + "weight", {sz(E.value.rows()), sz(E.value.cols())}, E.value, source);
  fill(tensors, prefix + "query", {sz(q.value.rows())}, q.value, source);
}

// --- Timestep embedding, broadcast, FiLM
// ---------------------------------------------------------------

template <class S>
Mat<S> sinusoidal_embedding(const std::vector<double>& t, int dim, double max_period) {
  if (dim < 1) throw Error("sinusoidal_embedding needs dim >= 1");
  const int half = dim / 2;
  Mat<S> out = Mat<S>::Zero(dim, static_cast<Eigen::Index>(t.size()));
  for (int k = 0; k < half; ++k) {
    const double f = std::exp(-std::log(max_period) * k / half);
    for (std::size_t s = 0; s < t.size(); ++s) {
      const double a = t[s] * f;
      out(k, static_cast<Eigen::Index>(s)) = static_cast<S>(std::cos(a));
      out(half + k, static_cast<Eigen::Index>(s)) = static_cast<S>(std::sin(a));
    }
  }
  return out;
}

template <class S>
Mat<S> broadcast_time(const Mat<S>& A, int T) {
  if (T < 1) throw Error("broadcast_time needs T >= 1");
  Mat<S> out(A.rows(), A.cols() * T);
  for (Eigen::Index s = 0; s < A.cols(); ++s) out.middleCols(s * T, T).colwise() = A.col(s);
  return out;
}

template <class S>
Mat<S> sum_time(const Mat<S>& Y, int T) {
  check_frames(Y.cols(), T, "sum_time");
  const Eigen::Index B = Y.cols() / T;
  Mat<S> out(Y.rows(), B);
  for (Eigen::Index s = 0; s < B; ++s) out.col(s) = Y.middleCols(s * T, T).rowwise().sum();
  return out;
}

template <class S>
const Mat<S>& Film<S>::forward(const Mat<S>& X, const Mat<S>& scale, const Mat<S>& shift, int T) {
  predict(X, scale, shift, T, Y_);
  X_ = X;
  scale_ = scale;
  T_ = T;
  return Y_;
}

template <class S>
void Film<S>::predict(const Eigen::Ref<const Mat<S>>& X, const Mat<S>& scale, const Mat<S>& shift,
                      int T, Mat<S>& out) const {
  check_frames(X.cols(), T, "FiLM");
  const Eigen::Index B = X.cols() / T;
  if (scale.rows() != X.rows() || shift.rows() != X.rows() || scale.cols() != B ||
      shift.cols() != B)
    throw Error("FiLM: scale and shift must be " + std::to_string(X.rows()) + " x " +
                std::to_string(B));
  out.resize(X.rows(), X.cols());
  for (Eigen::Index s = 0; s < B; ++s)
    out.middleCols(s * T, T) =
        (X.middleCols(s * T, T).array().colwise() * (scale.col(s).array() + S(1))).colwise() +
        shift.col(s).array();
}

template <class S>
typename Film<S>::Grads Film<S>::backward(const Mat<S>& dY) const {
  const int T = T_;
  const Eigen::Index B = X_.cols() / T;
  Grads g;
  g.dX.resize(X_.rows(), X_.cols());
  g.dscale.resize(X_.rows(), B);
  g.dshift.resize(X_.rows(), B);
  for (Eigen::Index s = 0; s < B; ++s) {
    const auto d = dY.middleCols(s * T, T);
    g.dX.middleCols(s * T, T) = d.array().colwise() * (scale_.col(s).array() + S(1));
    g.dscale.col(s) = (d.array() * X_.middleCols(s * T, T).array()).rowwise().sum().matrix();
    g.dshift.col(s) = d.rowwise().sum();
  }
  return g;
}

// --- Self-attention
// ------------------------------------------------------------------------------------

template <class S>
SelfAttention<S>::SelfAttention(int channels, int heads) : heads_(heads) {
  if (channels < 1 || heads < 1 || channels % heads != 0)
    throw Error("SelfAttention needs heads >= 1 dividing channels >= 1");
  in_w.resize(3 * channels, channels);
  in_b.resize(3 * channels, 1);
  out_w.resize(channels, channels);
  out_b.resize(channels, 1);
}

template <class S>
void SelfAttention<S>::init(Rng& rng, bool zero_out) {
  const double C = channels();
  uniform_fill(in_w.value, rng, std::sqrt(6.0 / (C + 3 * C)));  // Xavier-uniform of (3C x C)
  in_b.value.setZero();
  if (zero_out)
    out_w.value.setZero();
  else
    uniform_fill(out_w.value, rng, 1 / std::sqrt(C));
  out_b.value.setZero();
}

template <class S>
void SelfAttention<S>::check(const Eigen::Ref<const Mat<S>>& X, int T,
                             const std::vector<int>& lengths) const {
  check_rows(X.rows(), channels(), "SelfAttention");
  check_frames(X.cols(), T, "SelfAttention");
  if (static_cast<Eigen::Index>(lengths.size()) != X.cols() / T)
    throw Error("SelfAttention: " + std::to_string(lengths.size()) + " lengths for " +
                std::to_string(X.cols() / T) + " sequences");
  for (int L : lengths)
    if (L < 1 || L > T)
      throw Error("SelfAttention: a sequence length " + std::to_string(L) + " is not in [1, " +
                  std::to_string(T) + "]");
}

template <class S>
void SelfAttention<S>::attend(const Mat<S>& qkv, int T, const std::vector<int>& lengths,
                              Mat<S>& ctx, std::vector<Mat<S>>* P) const {
  const Eigen::Index C = channels(), dh = C / heads_, B = qkv.cols() / T;
  const S scale = static_cast<S>(1 / std::sqrt(static_cast<double>(dh)));
  ctx.resize(C, qkv.cols());
  if (P) P->resize(static_cast<std::size_t>(B * heads_));
  Mat<S> local;
  for (Eigen::Index s = 0; s < B; ++s) {
    const Eigen::Index c = s * T, L = lengths[static_cast<std::size_t>(s)];
    for (Eigen::Index h = 0; h < heads_; ++h) {
      Mat<S>& A = P ? (*P)[static_cast<std::size_t>(s * heads_ + h)] : local;
      // Scores (L x T): row = key, column = query; softmax down each column.
      A.noalias() = qkv.block(C + h * dh, c, dh, L).transpose() * qkv.block(h * dh, c, dh, T);
      A *= scale;
      const Eigen::Matrix<S, 1, Eigen::Dynamic> mx = A.colwise().maxCoeff();
      A.rowwise() -= mx;
      A.array() = A.array().exp();  // (in place: vectorised; a row-wise expression was not)
      const Eigen::Array<S, 1, Eigen::Dynamic> sum = A.colwise().sum().array();
      A.array().rowwise() /= sum;
      ctx.block(h * dh, c, dh, T).noalias() = qkv.block(2 * C + h * dh, c, dh, L) * A;
    }
  }
}

template <class S>
const Mat<S>& SelfAttention<S>::forward(const Mat<S>& X, int T, const std::vector<int>& lengths) {
  check(X, T, lengths);
  X_ = X;
  T_ = T;
  lengths_ = lengths;
  qkv_.noalias() = in_w.value * X;
  qkv_.colwise() += in_b.value.col(0);
  attend(qkv_, T, lengths, ctx_, &P_);
  Y_.noalias() = out_w.value * ctx_;
  Y_.colwise() += out_b.value.col(0);
  return Y_;
}

template <class S>
void SelfAttention<S>::predict(const Eigen::Ref<const Mat<S>>& X, int T,
                               const std::vector<int>& lengths, Mat<S>& out) const {
  check(X, T, lengths);
  Mat<S> qkv, ctx;
  qkv.noalias() = in_w.value * X;
  qkv.colwise() += in_b.value.col(0);
  attend(qkv, T, lengths, ctx, nullptr);
  out.noalias() = out_w.value * ctx;
  out.colwise() += out_b.value.col(0);
}

template <class S>
Mat<S> SelfAttention<S>::backward(const Mat<S>& dY) {
  const int T = T_;
  const Eigen::Index C = channels(), dh = C / heads_, B = X_.cols() / T;
  const S scale = static_cast<S>(1 / std::sqrt(static_cast<double>(dh)));
  out_w.grad.noalias() += dY * ctx_.transpose();
  out_b.grad.col(0) += dY.rowwise().sum();
  const Mat<S> dctx = out_w.value.transpose() * dY;
  Mat<S> dqkv = Mat<S>::Zero(3 * C, X_.cols());
  Mat<S> dA;
  for (Eigen::Index s = 0; s < B; ++s) {
    const Eigen::Index c = s * T, L = lengths_[static_cast<std::size_t>(s)];
    for (Eigen::Index h = 0; h < heads_; ++h) {
      const Mat<S>& A = P_[static_cast<std::size_t>(s * heads_ + h)];
      const auto dc = dctx.block(h * dh, c, dh, T);
      const auto q = qkv_.block(h * dh, c, dh, T);
      const auto k = qkv_.block(C + h * dh, c, dh, L);
      const auto v = qkv_.block(2 * C + h * dh, c, dh, L);
      dqkv.block(2 * C + h * dh, c, dh, L).noalias() = dc * A.transpose();  // dV
      dA.noalias() = v.transpose() * dc;                                    // (L x T)
      // Softmax backward per column, times the score scale.
      const Eigen::Array<S, 1, Eigen::Dynamic> dot = (dA.array() * A.array()).colwise().sum();
      dA = (A.array() * (dA.array().rowwise() - dot)) * scale;
      dqkv.block(h * dh, c, dh, T).noalias() = k * dA;                  // dQ
      dqkv.block(C + h * dh, c, dh, L).noalias() = q * dA.transpose();  // dK
    }
  }
  in_w.grad.noalias() += dqkv * X_.transpose();
  in_b.grad.col(0) += dqkv.rowwise().sum();
  return in_w.value.transpose() * dqkv;
}

template <class S>
std::vector<Tensor> SelfAttention<S>::state(const std::string& prefix) const {
  const std::size_t C = sz(channels());
  return {{prefix + "in_proj_weight", {3 * C, C}, flat(in_w.value)},
          {prefix + "in_proj_bias", {3 * C}, flat(in_b.value)},
          {prefix + "out_proj.weight", {C, C}, flat(out_w.value)},
          {prefix + "out_proj.bias", {C}, flat(out_b.value)}};
}

template <class S>
void SelfAttention<S>::load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                                  const std::string& source) {
  const std::size_t C = sz(channels());
  fill(tensors, prefix + "in_proj_weight", {3 * C, C}, in_w.value, source);
  fill(tensors, prefix + "in_proj_bias", {3 * C}, in_b.value, source);
  fill(tensors, prefix + "out_proj.weight", {C, C}, out_w.value, source);
  fill(tensors, prefix + "out_proj.bias", {C}, out_b.value, source);
}

template class Linear<float>;
template class Linear<double>;
template class Conv1d<float>;
template class Conv1d<double>;
template class LayerNorm<float>;
template class LayerNorm<double>;
template class Silu<float>;
template class Silu<double>;
template class Gelu<float>;
template class Gelu<double>;
template class Embedding<float>;
template class Embedding<double>;
template class AttentionPool<float>;
template class AttentionPool<double>;
template class Film<float>;
template class Film<double>;
template class SelfAttention<float>;
template class SelfAttention<double>;
template Mat<float> sinusoidal_embedding<float>(const std::vector<double>&, int, double);
template Mat<double> sinusoidal_embedding<double>(const std::vector<double>&, int, double);
template Mat<float> broadcast_time<float>(const Mat<float>&, int);
template Mat<double> broadcast_time<double>(const Mat<double>&, int);
template Mat<float> sum_time<float>(const Mat<float>&, int);
template Mat<double> sum_time<double>(const Mat<double>&, int);

}  // namespace h3d::nn
