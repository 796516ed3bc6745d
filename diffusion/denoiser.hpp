#pragma once
/// @file
/// @brief The generator's network: a conditional data predictor x0 = F(x_t, t, text, length) over
/// normalised 263-dim feature sequences, built from the network core's layers (nn/layers.hpp).
///
/// Why this shape, for a CPU: the seed's MLCT denoises in a VAE latent with a transformer. Here
/// the denoiser works on the normalised features themselves (no second model to train and no
/// reconstruction error), as a residual stack of dilated temporal convolutions (receptive field
/// 1 + 2 * (1 + 2 + 4 + 8 + 16 + 32) = 127 frames at the default 6 blocks) with one self-attention
/// block in the middle for the whole clip's context. Each block: h += Conv1x1(SiLU(Conv_k,d(SiLU(
/// FiLM(LayerNorm(h), c))))), the last convolution of every branch zero-initialised; frames past a
/// clip's length are zeroed after every block, so a padded training batch computes what the clip
/// alone computes. The condition c = SiLU(time MLP(sin emb(1000 t)) + text(ids or an external
/// embedding) + length(sin emb(frames))) sets each block's FiLM scale and shift.
///
/// Text: the mean of learned word embeddings of the caption's known lemmas (diffusion/text.hpp)
/// through a linear layer, or an external sentence embedding (e.g. CLIP's 512 numbers computed
/// elsewhere) through a linear layer. The empty caption (no known word, or a zero embedding) is the
/// unconditional model of classifier-free guidance.

#include <string>
#include <vector>

#include "nn/layers.hpp"
#include "nn/nn.hpp"

namespace h3d::diffusion {

struct DenoiserSpec {
  int features = 263;
  int channels = 128;
  int blocks = 6;
  int kernel = 3;
  int attention_heads = 4;  ///< one self-attention block after the middle block (0 = none)
  int vocab = 0;            ///< word embeddings (when external_dim == 0)
  int word_dim = 64;
  bool attention_pool = true;  ///< words pooled by a learned attention (else their weighted mean)
  int external_dim = 0;  ///< > 0: the text comes as an external embedding of this size
  bool IsValid(std::string* why) const;
};

/// @brief A batch: B sequences of T frames (columns b*T + t of x), their times, lengths and texts.
struct DenoiserBatch {
  int T = 0;
  std::vector<double> t;                ///< B diffusion times
  std::vector<int> lengths;             ///< B real lengths in [1, T]
  std::vector<std::vector<int>> words;  ///< B word-id lists (word embeddings)
  nn::Mat<float> external;              ///< external_dim x B (external embeddings)
  int size() const { return static_cast<int>(lengths.size()); }
};

template <class S>
class Denoiser {
 public:
  Denoiser() = default;
  explicit Denoiser(const DenoiserSpec& spec);
  const DenoiserSpec& spec() const { return spec_; }
  void init(nn::Rng& rng);
  /// @brief The text encoder's pooling weights, one per word (the vocabulary's idf); empty: a
  /// plain mean. Not a parameter (the model file keeps them with the vocabulary).
  void set_word_weights(const std::vector<double>& w) {
    if (spec_.external_dim == 0 && spec_.attention_pool) pool_.set_token_weights(w);
    if (spec_.external_dim == 0 && !spec_.attention_pool) words_.set_token_weights(w);
  }

  /// @brief x (features x B*T) -> x0 estimate (features x B*T), frames past each length zero;
  /// caches for backward(). @throws h3d::Error on inconsistent shapes.
  const nn::Mat<S>& forward(const nn::Mat<S>& x, const DenoiserBatch& batch);
  /// @brief Accumulates parameter gradients of the last forward for dL/dx0.
  void backward(const nn::Mat<S>& d_x0);
  /// @brief What forward() computes, without caches: const, for several threads at once.
  void predict(const nn::Mat<S>& x, const DenoiserBatch& batch, nn::Mat<S>& x0) const;

  std::vector<nn::Param<S>*> params();
  void zero_grad();
  std::size_t parameter_count();
  /// @brief Named tensors ("text.embedding.weight", "blocks.3.conv.weight", ...).
  std::vector<nn::Tensor> state() const;
  void load_state(const std::vector<nn::Tensor>& tensors, const std::string& source);
  /// @brief Copies another denoiser's parameter values (same spec), e.g. an EMA or a replica.
  void copy_values_from(const Denoiser& other);

 private:
  struct Block {
    nn::LayerNorm<S> norm;
    nn::Linear<S> film;  // c -> [scale; shift]
    nn::Film<S> mod;
    nn::Silu<S> act1, act2;
    nn::Conv1d<S> conv, proj;
  };
  void check(const nn::Mat<S>& x, const DenoiserBatch& batch) const;
  nn::Mat<S> condition(const DenoiserBatch& batch, bool train);
  nn::Mat<S> condition_const(const DenoiserBatch& batch) const;

  DenoiserSpec spec_;
  nn::Embedding<S> words_;
  nn::AttentionPool<S> pool_;
  bool pooled() const { return spec_.external_dim == 0 && spec_.attention_pool; }
  bool meaned() const { return spec_.external_dim == 0 && !spec_.attention_pool; }
  nn::Linear<S> text_proj_;
  nn::Linear<S> time1_, time2_, len_proj_;
  nn::Silu<S> time_act_, cond_act_;
  nn::Linear<S> in_proj_;
  std::vector<Block> blocks_;
  nn::LayerNorm<S> attn_norm_;
  nn::SelfAttention<S> attn_;
  nn::LayerNorm<S> out_norm_;
  nn::Silu<S> out_act_;
  nn::Linear<S> out_proj_;
  // caches of the last forward
  nn::Mat<S> mask_;  // 1 x B*T
  nn::Mat<S> cond_;  // C x B
  nn::Mat<S> x0_;
  int attn_after_ = -1;
};

/// @brief 1 x B*T: 1 on frames t < lengths[b], else 0.
template <class S>
nn::Mat<S> frame_mask(const std::vector<int>& lengths, int T);

extern template class Denoiser<float>;
extern template class Denoiser<double>;

}  // namespace h3d::diffusion
