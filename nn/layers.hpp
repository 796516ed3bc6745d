#pragma once
/// @file
/// @brief Sequence layers on top of the network core (nn.hpp) for the text-to-motion denoiser:
/// Linear, Conv1d over time, LayerNorm, SiLU, GELU, a masked mean-pooled Embedding, the sinusoidal
/// timestep embedding, FiLM conditioning with its broadcast over time, and multi-head self-attention
/// over time with a key padding mask. Each layer follows one pattern:
///
/// - `init(Rng&)` (layers with parameters) draws PyTorch's default initialisation, reproducibly;
/// - `forward(X, ...)` returns the output and caches what `backward` needs (one pending pass);
/// - `backward(dY)` returns dL/dX and ACCUMULATES (+=) the parameter gradients;
/// - `predict(X, ..., out) const` computes what `forward` returns without touching the caches, so
///   several threads may call it at once on one layer;
/// - `params()` lists the parameters in a fixed order; `state(prefix)` names them as PyTorch's
///   state_dict does (prefix prepended verbatim, e.g. "blocks.0.conv." + "weight");
///   `load_state(tensors, prefix, source)` reads them back (shapes must match exactly) and throws
///   h3d::Error naming the missing or mismatched tensor.
///
/// ## Sequence layout
/// Samples are COLUMNS, as in nn.hpp. A batch of B sequences of T frames each (padded to a common T)
/// is a Mat<S> of (channels x B*T): frame t of sequence b is column b*T + t, so each sequence is a
/// contiguous block of T columns. Per-sequence quantities (a timestep or text embedding, FiLM's scale
/// and shift) are (channels x B), column b. Layers that mix frames (Conv1d, attention) take T as an
/// argument of forward() and never mix frames of different sequences; Conv1d treats every one of
/// the T frames as real (its 'same' zero padding lies outside [0, T)), so frames past a sequence's
/// length are the caller's to zero or mask in the loss; the attention ignores them as keys.
/// Column-wise layers (Linear, LayerNorm, activations) accept any number of columns.

#include <Eigen/Core>
#include <string>
#include <vector>

#include "nn/nn.hpp"

namespace h3d::nn {

/// @brief Fully connected layer Y = W X + b on any number of columns. W is (out x in), b (out x 1).
template <class S>
class Linear {
 public:
  Linear() = default;
  /// @brief zero_init: init() sets W and b to zero (an output layer that starts as the identity of
  /// a residual branch, ADM's zero_module); otherwise PyTorch's default U(-1/sqrt(in), 1/sqrt(in)).
  Linear(int in, int out, bool zero_init = false);

  int in() const { return static_cast<int>(W.value.cols()); }
  int out() const { return static_cast<int>(W.value.rows()); }
  void init(Rng& rng);

  /// @brief X (in x N) -> Y (out x N).
  const Mat<S>& forward(const Mat<S>& X);
  Mat<S> backward(const Mat<S>& dY);
  void predict(const Eigen::Ref<const Mat<S>>& X, Mat<S>& out) const;

  std::vector<Param<S>*> params() { return {&W, &b}; }
  /// @brief prefix + "weight" {out, in}, prefix + "bias" {out}.
  std::vector<Tensor> state(const std::string& prefix) const;
  void load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                  const std::string& source);

  Param<S> W, b;

 private:
  bool zero_init_ = false;
  Mat<S> X_, Y_;
};

/// @brief 1-D convolution over time within each sequence: in_channels -> out_channels, odd kernel
/// k, dilation d, stride 1, 'same' zero padding (d * (k - 1) / 2 frames each side), PyTorch's
/// Conv1d(in, out, k, padding = d * (k - 1) / 2, dilation = d) applied to each sequence alone:
/// Y[:, bT + t] = b + sum_j W_j X[:, bT + t + (j - (k - 1) / 2) d], terms outside [0, T) zero.
///
/// Parameters: W is (out x k*in) in TAP-MAJOR order, W(o, j*in + i) = PyTorch's weight[o, i, j]
/// (so that the im2col blocks are contiguous); state() and load_state() convert to and from
/// PyTorch's {out, in, k} row-major layout. Computed as one im2col GEMM forward and two backward;
/// the im2col buffer is per-thread scratch rebuilt from the cached input, so a layer caches only X.
template <class S>
class Conv1d {
 public:
  Conv1d() = default;
  /// @throws h3d::Error unless in, out >= 1, kernel odd >= 1 and dilation >= 1.
  Conv1d(int in_channels, int out_channels, int kernel, int dilation = 1, bool zero_init = false);

  int in_channels() const { return in_; }
  int out_channels() const { return out_; }
  int kernel() const { return k_; }
  int dilation() const { return d_; }
  /// @brief PyTorch's default U(-1/sqrt(in*k), 1/sqrt(in*k)) for W and b, or zeros (zero_init).
  void init(Rng& rng);

  /// @brief X (in x B*T) -> Y (out x B*T), T frames per sequence.
  /// @throws h3d::Error when X has the wrong number of rows or its columns are not a multiple of T.
  const Mat<S>& forward(const Mat<S>& X, int T);
  Mat<S> backward(const Mat<S>& dY);
  void predict(const Eigen::Ref<const Mat<S>>& X, int T, Mat<S>& out) const;

  std::vector<Param<S>*> params() { return {&W, &b}; }
  /// @brief prefix + "weight" {out, in, k} (PyTorch's layout), prefix + "bias" {out}.
  std::vector<Tensor> state(const std::string& prefix) const;
  void load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                  const std::string& source);

  Param<S> W, b;

 private:
  void im2col(const Eigen::Ref<const Mat<S>>& X, int T, Mat<S>& cols) const;
  int in_ = 0, out_ = 0, k_ = 1, d_ = 1;
  bool zero_init_ = false;
  int T_ = 0;
  Mat<S> X_, Y_;
};

/// @brief Layer normalisation over the channels of each column, PyTorch's LayerNorm(C): biased
/// variance, y = (x - mean) / sqrt(var + eps) * gamma + beta; gamma, beta (C x 1).
template <class S>
class LayerNorm {
 public:
  LayerNorm() = default;
  explicit LayerNorm(int channels, double eps = 1e-5);

  int channels() const { return static_cast<int>(gamma.value.rows()); }
  /// @brief gamma = 1, beta = 0 (PyTorch's default).
  void init(Rng& rng);

  const Mat<S>& forward(const Mat<S>& X);
  Mat<S> backward(const Mat<S>& dY);
  void predict(const Eigen::Ref<const Mat<S>>& X, Mat<S>& out) const;

  std::vector<Param<S>*> params() { return {&gamma, &beta}; }
  /// @brief prefix + "weight" {C} (gamma), prefix + "bias" {C} (beta).
  std::vector<Tensor> state(const std::string& prefix) const;
  void load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                  const std::string& source);

  Param<S> gamma, beta;

 private:
  double eps_ = 1e-5;
  Mat<S> Xhat_, Y_;
  Vec<S> inv_std_;
};

/// @brief SiLU (swish) y = x * sigmoid(x), elementwise; no parameters.
template <class S>
class Silu {
 public:
  const Mat<S>& forward(const Mat<S>& X);
  Mat<S> backward(const Mat<S>& dY) const;
  void predict(const Eigen::Ref<const Mat<S>>& X, Mat<S>& out) const;
  std::vector<Param<S>*> params() { return {}; }

 private:
  Mat<S> X_, Y_;
};

/// @brief GELU, exact erf form (PyTorch's default approximate = 'none'):
/// y = x * Phi(x) = x / 2 * (1 + erf(x / sqrt(2))), elementwise; no parameters.
template <class S>
class Gelu {
 public:
  const Mat<S>& forward(const Mat<S>& X);
  Mat<S> backward(const Mat<S>& dY) const;
  void predict(const Eigen::Ref<const Mat<S>>& X, Mat<S>& out) const;
  std::vector<Param<S>*> params() { return {}; }

 private:
  Mat<S> X_, Y_;
};

/// @brief Token embedding table W (vocab x dim), PyTorch's Embedding(vocab, dim) (weight row r is
/// token r), used in a masked mean-pooling form: sample b's output column is the mean of the rows of
/// its known tokens (ids in [0, vocab); others are unknown words and ignored), the zero vector when
/// it has none.
template <class S>
class Embedding {
 public:
  Embedding() = default;
  Embedding(int vocab, int dim);

  int vocab() const { return static_cast<int>(W.value.rows()); }
  int dim() const { return static_cast<int>(W.value.cols()); }
  /// @brief N(0, 1) (PyTorch's default).
  void init(Rng& rng);

  /// @brief Fixed (not learned) token weights, one per vocabulary entry (e.g. inverse document
  /// frequencies): the pooling becomes the weighted mean sum_k w_k E_k / sum_k w_k. Empty: all 1.
  /// @throws h3d::Error for a wrong count or a weight that is not finite and > 0.
  void set_token_weights(const std::vector<double>& w);
  const std::vector<double>& token_weights() const { return weights_; }
  /// @brief ids[b]: the token ids of sample b -> (dim x B) mean of the known tokens' rows.
  const Mat<S>& forward(const std::vector<std::vector<int>>& ids);
  /// @brief Scatters dY (dim x B) into the rows used: W.grad.row(r) += (count of r in sample b) /
  /// (known tokens of sample b) * dY.col(b)^T. There is no input gradient (the ids are integers).
  void backward(const Mat<S>& dY);
  void predict(const std::vector<std::vector<int>>& ids, Mat<S>& out) const;

  std::vector<Param<S>*> params() { return {&W}; }
  /// @brief prefix + "weight" {vocab, dim}.
  std::vector<Tensor> state(const std::string& prefix) const;
  void load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                  const std::string& source);

  Param<S> W;

 private:
  std::vector<std::vector<int>> ids_;
  std::vector<double> weights_;
  Mat<S> Y_;
};

/// @brief Token embeddings pooled by attention: for sample b with known tokens i (ids in [0,
/// vocab)), scores s_i = q . E_i + log(w_i) (w the fixed token weights, 1 when none), a =
/// softmax(s), output sum_i a_i E_i (the zero vector when no token is known). The learned query q
/// lets a text encoder weight the words that tell captions apart ("right", "squat") over the
/// others. Parameters: E (vocab x dim, N(0, 1)) and q (dim x 1, zero: the first pass is the
/// weighted mean).
template <class S>
class AttentionPool {
 public:
  AttentionPool() = default;
  AttentionPool(int vocab, int dim);
  int vocab() const { return static_cast<int>(E.value.rows()); }
  int dim() const { return static_cast<int>(E.value.cols()); }
  void init(Rng& rng);
  /// @brief As Embedding::set_token_weights (here a log prior on the scores).
  void set_token_weights(const std::vector<double>& w);
  const Mat<S>& forward(const std::vector<std::vector<int>>& ids);
  /// @brief Accumulates the gradients of E and q (the ids have none).
  void backward(const Mat<S>& dY);
  void predict(const std::vector<std::vector<int>>& ids, Mat<S>& out) const;
  std::vector<Param<S>*> params() { return {&E, &q}; }
  /// @brief prefix + "weight" {vocab, dim}, prefix + "query" {dim}.
  std::vector<Tensor> state(const std::string& prefix) const;
  void load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                  const std::string& source);
  Param<S> E, q;

 private:
  // The attention of sample s over its known tokens (ids and weights a).
  void attend(const std::vector<int>& ids, std::vector<int>& known, std::vector<double>& a) const;
  std::vector<std::vector<int>> ids_;
  std::vector<double> weights_;
  Mat<S> Y_;
};

/// @brief The transformer/diffusion timestep embedding (DDPM/ADM's timestep_embedding): for
/// half = dim / 2 and f_k = exp(-ln(max_period) * k / half), rows 0..half-1 are cos(t f_k) and
/// rows half..2*half-1 sin(t f_k); an odd dim gets a last row of zeros. Computed in double.
/// @return (dim x B), column b for t[b].
template <class S>
Mat<S> sinusoidal_embedding(const std::vector<double>& t, int dim, double max_period = 10000);

/// @brief Per-sequence (C x B) -> per-frame (C x B*T): column b*T + t is A's column b.
template <class S>
Mat<S> broadcast_time(const Mat<S>& A, int T);
/// @brief The adjoint of broadcast_time: (C x B*T) -> (C x B), column b the sum of sequence b's
/// T columns.
template <class S>
Mat<S> sum_time(const Mat<S>& Y, int T);

/// @brief FiLM conditioning within sequences: Y = X * (1 + scale) + shift, scale and shift per
/// sequence (C x B) broadcast over its T frames (no broadcast matrix is formed); no parameters.
template <class S>
class Film {
 public:
  /// @brief X (C x B*T), scale and shift (C x B).
  /// @throws h3d::Error when the shapes disagree.
  const Mat<S>& forward(const Mat<S>& X, const Mat<S>& scale, const Mat<S>& shift, int T);
  /// @brief Gradients of the last forward: dX (C x B*T), dscale and dshift (C x B).
  struct Grads {
    Mat<S> dX, dscale, dshift;
  };
  Grads backward(const Mat<S>& dY) const;
  void predict(const Eigen::Ref<const Mat<S>>& X, const Mat<S>& scale, const Mat<S>& shift, int T,
               Mat<S>& out) const;

 private:
  Mat<S> X_, scale_, Y_;
  int T_ = 0;
};

/// @brief Multi-head self-attention over time within each sequence, PyTorch's
/// MultiheadAttention(C, heads, batch_first) called as attn(x, x, x, key_padding_mask): Q, K, V =
/// in-projections of X, per head softmax(Q_h^T K_h / sqrt(C / heads)) over the sequence's frames
/// t' < lengths[b] (the others are padding, masked as keys), then the out-projection. Queries at
/// padded frames are computed like the others (their outputs are the caller's to ignore).
template <class S>
class SelfAttention {
 public:
  SelfAttention() = default;
  /// @throws h3d::Error unless heads >= 1 divides channels.
  SelfAttention(int channels, int heads);

  int channels() const { return static_cast<int>(out_w.value.rows()); }
  int heads() const { return heads_; }
  /// @brief PyTorch's initialisation: in_proj_weight Xavier-uniform, in_proj_bias and
  /// out_proj.bias zero, out_proj.weight U(-1/sqrt(C), 1/sqrt(C)) (or zeros with zero_out).
  void init(Rng& rng, bool zero_out = false);

  /// @brief X (C x B*T) -> Y (C x B*T); lengths: B valid lengths in [1, T].
  /// @throws h3d::Error on mismatched shapes or lengths.
  const Mat<S>& forward(const Mat<S>& X, int T, const std::vector<int>& lengths);
  Mat<S> backward(const Mat<S>& dY);
  void predict(const Eigen::Ref<const Mat<S>>& X, int T, const std::vector<int>& lengths,
               Mat<S>& out) const;

  std::vector<Param<S>*> params() { return {&in_w, &in_b, &out_w, &out_b}; }
  /// @brief prefix + "in_proj_weight" {3C, C}, "in_proj_bias" {3C}, "out_proj.weight" {C, C},
  /// "out_proj.bias" {C} (rows of the in-projection: q, then k, then v).
  std::vector<Tensor> state(const std::string& prefix) const;
  void load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                  const std::string& source);

  Param<S> in_w, in_b, out_w, out_b;

 private:
  void check(const Eigen::Ref<const Mat<S>>& X, int T, const std::vector<int>& lengths) const;
  // ctx (C x B*T) from qkv (3C x B*T); P, when given, receives every head's attention matrix.
  void attend(const Mat<S>& qkv, int T, const std::vector<int>& lengths, Mat<S>& ctx,
              std::vector<Mat<S>>* P) const;
  int heads_ = 1;
  int T_ = 0;
  std::vector<int> lengths_;
  Mat<S> X_, qkv_, ctx_, Y_;
  std::vector<Mat<S>> P_;  // per (b, h): (L_b x T) attention weights, column = query
};

extern template class Linear<float>;
extern template class Linear<double>;
extern template class Conv1d<float>;
extern template class Conv1d<double>;
extern template class LayerNorm<float>;
extern template class LayerNorm<double>;
extern template class Silu<float>;
extern template class Silu<double>;
extern template class Gelu<float>;
extern template class Gelu<double>;
extern template class Embedding<float>;
extern template class Embedding<double>;
extern template class AttentionPool<float>;
extern template class AttentionPool<double>;
extern template class Film<float>;
extern template class Film<double>;
extern template class SelfAttention<float>;
extern template class SelfAttention<double>;

}  // namespace h3d::nn
