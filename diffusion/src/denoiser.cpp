#include "diffusion/denoiser.hpp"

#include "formats/error.hpp"

namespace h3d::diffusion {

using nn::Mat;

bool DenoiserSpec::IsValid(std::string* why) const {
  auto fail = [&](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (features < 1) return fail("features must be >= 1");
  if (channels < 2 || channels % 2) return fail("channels must be an even number >= 2");
  if (blocks < 1) return fail("blocks must be >= 1");
  if (kernel < 1 || kernel % 2 == 0) return fail("kernel must be odd");
  if (attention_heads < 0 || (attention_heads > 0 && channels % attention_heads))
    return fail("attention heads must divide the channels");
  if (external_dim < 0) return fail("external_dim must be >= 0");
  if (external_dim == 0 && (vocab < 1 || word_dim < 1))
    return fail("word embeddings need vocab >= 1 and word_dim >= 1");
  return true;
}

template <class S>
Mat<S> frame_mask(const std::vector<int>& lengths, int T) {
  Mat<S> m = Mat<S>::Zero(1, static_cast<Eigen::Index>(lengths.size()) * T);
  for (std::size_t b = 0; b < lengths.size(); ++b)
    m.block(0, static_cast<Eigen::Index>(b) * T, 1, lengths[b]).setOnes();
  return m;
}

namespace {

int dilation_of(int block) { return 1 << (block % 6); }

template <class S>
void apply_mask(Mat<S>& h, const Mat<S>& mask) {
  h.array().rowwise() *= mask.row(0).array();
}

template <class S>
Mat<S> cast_external(const Mat<float>& e) {
  return e.template cast<S>();
}

std::vector<double> scaled(const std::vector<double>& t, double k) {
  std::vector<double> out(t.size());
  for (std::size_t i = 0; i < t.size(); ++i) out[i] = k * t[i];
  return out;
}

std::vector<double> as_double(const std::vector<int>& v) {
  return std::vector<double>(v.begin(), v.end());
}

}  // namespace

template <class S>
Denoiser<S>::Denoiser(const DenoiserSpec& spec) : spec_(spec) {
  std::string why;
  if (!spec.IsValid(&why)) throw Error("denoiser: " + why);
  const int C = spec.channels;
  if (spec.external_dim > 0) {
    text_proj_ = nn::Linear<S>(spec.external_dim, C);
  } else {
    if (spec.attention_pool) {
      pool_ = nn::AttentionPool<S>(spec.vocab, spec.word_dim);
    } else {
      words_ = nn::Embedding<S>(spec.vocab, spec.word_dim);
    }
    text_proj_ = nn::Linear<S>(spec.word_dim, C);
  }
  time1_ = nn::Linear<S>(C, C);
  time2_ = nn::Linear<S>(C, C);
  len_proj_ = nn::Linear<S>(C, C);
  in_proj_ = nn::Linear<S>(spec.features, C);
  blocks_.resize(static_cast<std::size_t>(spec.blocks));
  for (int i = 0; i < spec.blocks; ++i) {
    Block& b = blocks_[static_cast<std::size_t>(i)];
    b.norm = nn::LayerNorm<S>(C);
    b.film = nn::Linear<S>(C, 2 * C);
    b.conv = nn::Conv1d<S>(C, C, spec.kernel, dilation_of(i));
    b.proj = nn::Conv1d<S>(C, C, 1, 1, /*zero_init=*/true);
  }
  if (spec.attention_heads > 0) {
    attn_after_ = (spec.blocks - 1) / 2;
    attn_norm_ = nn::LayerNorm<S>(C);
    attn_ = nn::SelfAttention<S>(C, spec.attention_heads);
  }
  out_norm_ = nn::LayerNorm<S>(C);
  out_proj_ = nn::Linear<S>(C, spec.features, /*zero_init=*/true);
}

template <class S>
void Denoiser<S>::init(nn::Rng& rng) {
  if (meaned()) words_.init(rng);
  if (pooled()) pool_.init(rng);
  text_proj_.init(rng);
  time1_.init(rng);
  time2_.init(rng);
  len_proj_.init(rng);
  in_proj_.init(rng);
  for (Block& b : blocks_) {
    b.norm.init(rng);
    b.film.init(rng);
    b.conv.init(rng);
    b.proj.init(rng);
  }
  if (attn_after_ >= 0) {
    attn_norm_.init(rng);
    attn_.init(rng, /*zero_out=*/true);
  }
  out_norm_.init(rng);
  out_proj_.init(rng);
}

template <class S>
void Denoiser<S>::check(const Mat<S>& x, const DenoiserBatch& batch) const {
  const int B = batch.size();
  if (B < 1 || batch.T < 1) throw Error("denoiser: empty batch");
  if (x.rows() != spec_.features || x.cols() != static_cast<Eigen::Index>(B) * batch.T)
    throw Error("denoiser: input is " + std::to_string(x.rows()) + " x " +
                std::to_string(x.cols()) + ", expected " + std::to_string(spec_.features) +
                " x " + std::to_string(B * batch.T));
  if (batch.t.size() != static_cast<std::size_t>(B))
    throw Error("denoiser: " + std::to_string(batch.t.size()) + " times for " +
                std::to_string(B) + " sequences");
  for (int l : batch.lengths)
    if (l < 1 || l > batch.T) throw Error("denoiser: a length outside [1, T]");
  if (spec_.external_dim > 0) {
    if (batch.external.rows() != spec_.external_dim || batch.external.cols() != B)
      throw Error("denoiser: the external text embeddings must be " +
                  std::to_string(spec_.external_dim) + " x " + std::to_string(B));
  } else if (batch.words.size() != static_cast<std::size_t>(B)) {
    throw Error("denoiser: " + std::to_string(batch.words.size()) + " captions for " +
                std::to_string(B) + " sequences");
  }
}

template <class S>
Mat<S> Denoiser<S>::condition(const DenoiserBatch& batch, bool /*train*/) {
  const int C = spec_.channels;
  Mat<S> c = time2_.forward(time_act_.forward(
      time1_.forward(nn::sinusoidal_embedding<S>(scaled(batch.t, 1000.0), C))));
  if (spec_.external_dim > 0) {
    c += text_proj_.forward(cast_external<S>(batch.external));
  } else if (pooled()) {
    c += text_proj_.forward(pool_.forward(batch.words));
  } else {
    c += text_proj_.forward(words_.forward(batch.words));
  }
  c += len_proj_.forward(nn::sinusoidal_embedding<S>(as_double(batch.lengths), C));
  return cond_act_.forward(c);
}

template <class S>
Mat<S> Denoiser<S>::condition_const(const DenoiserBatch& batch) const {
  const int C = spec_.channels;
  Mat<S> a, b, c, tmp;
  time1_.predict(nn::sinusoidal_embedding<S>(scaled(batch.t, 1000.0), C), a);
  time_act_.predict(a, b);
  time2_.predict(b, c);
  if (spec_.external_dim > 0) {
    text_proj_.predict(cast_external<S>(batch.external), tmp);
  } else {
    if (pooled()) {
      pool_.predict(batch.words, a);
    } else {
      words_.predict(batch.words, a);
    }
    text_proj_.predict(a, tmp);
  }
  c += tmp;
  len_proj_.predict(nn::sinusoidal_embedding<S>(as_double(batch.lengths), C), tmp);
  c += tmp;
  cond_act_.predict(c, a);
  return a;
}

template <class S>
const Mat<S>& Denoiser<S>::forward(const Mat<S>& x, const DenoiserBatch& batch) {
  check(x, batch);
  const int T = batch.T, C = spec_.channels;
  mask_ = frame_mask<S>(batch.lengths, T);
  cond_ = condition(batch, true);
  Mat<S> h = in_proj_.forward(x);
  apply_mask(h, mask_);
  for (std::size_t i = 0; i < blocks_.size(); ++i) {
    Block& b = blocks_[i];
    const Mat<S>& ss = b.film.forward(cond_);
    const Mat<S> scale = ss.topRows(C), shift = ss.bottomRows(C);
    Mat<S> a = b.act1.forward(b.mod.forward(b.norm.forward(h), scale, shift, T));
    apply_mask(a, mask_);  // the convolution sees zeros past each length, as at its ends
    a = b.proj.forward(b.act2.forward(b.conv.forward(a, T)), T);
    h += a;
    apply_mask(h, mask_);
    if (static_cast<int>(i) == attn_after_) {
      h += attn_.forward(attn_norm_.forward(h), T, batch.lengths);
      apply_mask(h, mask_);
    }
  }
  x0_ = out_proj_.forward(out_act_.forward(out_norm_.forward(h)));
  apply_mask(x0_, mask_);
  return x0_;
}

template <class S>
void Denoiser<S>::backward(const Mat<S>& d_x0) {
  const int C = spec_.channels;
  Mat<S> d = d_x0;
  apply_mask(d, mask_);
  Mat<S> dh = out_norm_.backward(out_act_.backward(out_proj_.backward(d)));
  Mat<S> dcond = Mat<S>::Zero(C, cond_.cols());
  for (std::size_t k = blocks_.size(); k-- > 0;) {
    Block& b = blocks_[k];
    if (static_cast<int>(k) == attn_after_) {
      apply_mask(dh, mask_);
      dh += attn_norm_.backward(attn_.backward(dh));
    }
    apply_mask(dh, mask_);
    Mat<S> dconv = b.conv.backward(b.act2.backward(b.proj.backward(dh)));
    apply_mask(dconv, mask_);
    const Mat<S> da = b.act1.backward(dconv);
    typename nn::Film<S>::Grads g = b.mod.backward(da);
    Mat<S> dss(2 * C, g.dscale.cols());
    dss.topRows(C) = g.dscale;
    dss.bottomRows(C) = g.dshift;
    dcond += b.film.backward(dss);
    dh += b.norm.backward(g.dX);
  }
  apply_mask(dh, mask_);
  in_proj_.backward(dh);
  const Mat<S> dc = cond_act_.backward(dcond);
  time1_.backward(time_act_.backward(time2_.backward(dc)));
  if (spec_.external_dim > 0) {
    text_proj_.backward(dc);
  } else if (pooled()) {
    pool_.backward(text_proj_.backward(dc));
  } else {
    words_.backward(text_proj_.backward(dc));
  }
  len_proj_.backward(dc);
}

template <class S>
void Denoiser<S>::predict(const Mat<S>& x, const DenoiserBatch& batch, Mat<S>& x0) const {
  check(x, batch);
  const int T = batch.T, C = spec_.channels;
  const Mat<S> mask = frame_mask<S>(batch.lengths, T);
  const Mat<S> cond = condition_const(batch);
  Mat<S> h, a, u, v, ss;
  in_proj_.predict(x, h);
  apply_mask(h, mask);
  for (std::size_t i = 0; i < blocks_.size(); ++i) {
    const Block& b = blocks_[i];
    b.film.predict(cond, ss);
    const Mat<S> scale = ss.topRows(C), shift = ss.bottomRows(C);
    b.norm.predict(h, u);
    b.mod.predict(u, scale, shift, T, v);
    b.act1.predict(v, u);
    apply_mask(u, mask);
    b.conv.predict(u, T, v);
    b.act2.predict(v, u);
    b.proj.predict(u, T, a);
    h += a;
    apply_mask(h, mask);
    if (static_cast<int>(i) == attn_after_) {
      attn_norm_.predict(h, u);
      attn_.predict(u, T, batch.lengths, a);
      h += a;
      apply_mask(h, mask);
    }
  }
  out_norm_.predict(h, u);
  out_act_.predict(u, v);
  out_proj_.predict(v, x0);
  apply_mask(x0, mask);
}

template <class S>
std::vector<nn::Param<S>*> Denoiser<S>::params() {
  std::vector<nn::Param<S>*> p;
  auto add = [&p](std::vector<nn::Param<S>*> q) { p.insert(p.end(), q.begin(), q.end()); };
  if (meaned()) add(words_.params());
  if (pooled()) add(pool_.params());
  add(text_proj_.params());
  add(time1_.params());
  add(time2_.params());
  add(len_proj_.params());
  add(in_proj_.params());
  for (Block& b : blocks_) {
    add(b.norm.params());
    add(b.film.params());
    add(b.conv.params());
    add(b.proj.params());
  }
  if (attn_after_ >= 0) {
    add(attn_norm_.params());
    add(attn_.params());
  }
  add(out_norm_.params());
  add(out_proj_.params());
  return p;
}

template <class S>
void Denoiser<S>::zero_grad() {
  for (nn::Param<S>* p : params()) p->grad.setZero();
}

template <class S>
std::size_t Denoiser<S>::parameter_count() {
  std::size_t n = 0;
  for (nn::Param<S>* p : params()) n += static_cast<std::size_t>(p->value.size());
  return n;
}

template <class S>
std::vector<nn::Tensor> Denoiser<S>::state() const {
  std::vector<nn::Tensor> out;
  auto add = [&out](std::vector<nn::Tensor> q) {
    for (auto& t : q) out.push_back(std::move(t));
  };
  if (meaned()) add(words_.state("text.embedding."));
  if (pooled()) add(pool_.state("text.embedding."));
  add(text_proj_.state("text.proj."));
  add(time1_.state("time.0."));
  add(time2_.state("time.2."));
  add(len_proj_.state("length.proj."));
  add(in_proj_.state("input."));
  for (std::size_t i = 0; i < blocks_.size(); ++i) {
    const std::string p = "blocks." + std::to_string(i) + ".";
    add(blocks_[i].norm.state(p + "norm."));
    add(blocks_[i].film.state(p + "film."));
    add(blocks_[i].conv.state(p + "conv."));
    add(blocks_[i].proj.state(p + "proj."));
  }
  if (attn_after_ >= 0) {
    add(attn_norm_.state("attention.norm."));
    add(attn_.state("attention.attn."));
  }
  add(out_norm_.state("output.norm."));
  add(out_proj_.state("output.proj."));
  return out;
}

template <class S>
void Denoiser<S>::load_state(const std::vector<nn::Tensor>& t, const std::string& source) {
  if (meaned()) words_.load_state(t, "text.embedding.", source);
  if (pooled()) pool_.load_state(t, "text.embedding.", source);
  text_proj_.load_state(t, "text.proj.", source);
  time1_.load_state(t, "time.0.", source);
  time2_.load_state(t, "time.2.", source);
  len_proj_.load_state(t, "length.proj.", source);
  in_proj_.load_state(t, "input.", source);
  for (std::size_t i = 0; i < blocks_.size(); ++i) {
    const std::string p = "blocks." + std::to_string(i) + ".";
    blocks_[i].norm.load_state(t, p + "norm.", source);
    blocks_[i].film.load_state(t, p + "film.", source);
    blocks_[i].conv.load_state(t, p + "conv.", source);
    blocks_[i].proj.load_state(t, p + "proj.", source);
  }
  if (attn_after_ >= 0) {
    attn_norm_.load_state(t, "attention.norm.", source);
    attn_.load_state(t, "attention.attn.", source);
  }
  out_norm_.load_state(t, "output.norm.", source);
  out_proj_.load_state(t, "output.proj.", source);
}

template <class S>
void Denoiser<S>::copy_values_from(const Denoiser& other) {
  auto mine = params();
  auto theirs = const_cast<Denoiser&>(other).params();
  if (mine.size() != theirs.size()) throw Error("denoiser: copy between different architectures");
  for (std::size_t i = 0; i < mine.size(); ++i) mine[i]->value = theirs[i]->value;
}

template class Denoiser<float>;
template class Denoiser<double>;
template Mat<float> frame_mask<float>(const std::vector<int>&, int);
template Mat<double> frame_mask<double>(const std::vector<int>&, int);

}  // namespace h3d::diffusion
