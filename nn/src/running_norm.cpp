#include "nn/running_norm.hpp"

#include <algorithm>
#include <cmath>

#include "formats/error.hpp"

namespace h3d::nn {

RunningNorm::RunningNorm(int features, double eps, double clip)
    : eps_(eps),
      clip_(clip),
      mean_(static_cast<std::size_t>(std::max(features, 0)), 0.0),
      var_(mean_.size(), 1.0) {
  if (features < 1) throw Error("RunningNorm needs at least one feature");
  if (!(eps > 0)) throw Error("RunningNorm eps must be > 0");
  refresh();
}

void RunningNorm::refresh() {
  inv_.resize(var_.size());
  for (std::size_t j = 0; j < var_.size(); ++j) inv_[j] = 1.0 / (std::sqrt(var_[j]) + eps_);
}

std::vector<double> RunningNorm::batch_moments(const float* X, int n_samples) const {
  const std::size_t F = mean_.size();
  std::vector<double> m(1 + 2 * F, 0.0);
  m[0] = n_samples;
  double* s1 = m.data() + 1;
  double* s2 = s1 + F;
  for (int i = 0; i < n_samples; ++i) {
    const float* x = X + static_cast<std::size_t>(i) * F;
    for (std::size_t j = 0; j < F; ++j) {
      const double d = static_cast<double>(x[j]) - mean_[j];
      s1[j] += d;
      s2[j] += d * d;
    }
  }
  return m;
}

void RunningNorm::apply_moments(const std::vector<double>& m) {
  const std::size_t F = mean_.size();
  if (m.size() != 1 + 2 * F) throw Error("RunningNorm: moments of the wrong size");
  const double nb = m[0];
  if (!(nb > 0)) return;
  const double n = count_ + nb;
  for (std::size_t j = 0; j < F; ++j) {
    const double delta = m[1 + j] / nb;                              // batch mean - mean
    const double m2b = std::max(m[1 + F + j] - m[1 + j] * delta, 0.0);  // batch M2
    const double m2a = count_ > 0 ? var_[j] * count_ : 0.0;
    mean_[j] += delta * (nb / n);
    var_[j] = (m2a + m2b + delta * delta * (count_ * nb / n)) / n;
  }
  count_ = n;
  refresh();
}

void RunningNorm::update(const float* X, int n_samples,
                         const std::function<void(double*, std::size_t)>* allreduce) {
  std::vector<double> m = batch_moments(X, n_samples);
  if (allreduce && *allreduce) (*allreduce)(m.data(), m.size());
  apply_moments(m);
}

void RunningNorm::merge(const RunningNorm& o) {
  if (o.mean_.size() != mean_.size()) throw Error("RunningNorm: merging different feature counts");
  if (!(o.count_ > 0)) return;
  const double n = count_ + o.count_;
  for (std::size_t j = 0; j < mean_.size(); ++j) {
    const double delta = o.mean_[j] - mean_[j];
    const double m2a = count_ > 0 ? var_[j] * count_ : 0.0;
    mean_[j] += delta * (o.count_ / n);
    var_[j] = (m2a + o.var_[j] * o.count_ + delta * delta * (count_ * o.count_ / n)) / n;
  }
  count_ = n;
  refresh();
}

void RunningNorm::normalize(const float* X, int n_samples, float* out) const {
  const std::size_t F = mean_.size();
  for (int i = 0; i < n_samples; ++i) {
    const float* x = X + static_cast<std::size_t>(i) * F;
    float* y = out + static_cast<std::size_t>(i) * F;
    for (std::size_t j = 0; j < F; ++j) {
      double v = (static_cast<double>(x[j]) - mean_[j]) * inv_[j];
      if (clip_ > 0) v = std::clamp(v, -clip_, clip_);
      y[j] = static_cast<float>(v);
    }
  }
}

std::vector<double> RunningNorm::stats() const {
  std::vector<double> s{count_};
  s.insert(s.end(), mean_.begin(), mean_.end());
  s.insert(s.end(), var_.begin(), var_.end());
  return s;
}

void RunningNorm::set_stats(const std::vector<double>& s) {
  const std::size_t F = mean_.size();
  if (s.size() != 1 + 2 * F) throw Error("RunningNorm: statistics of the wrong size");
  count_ = s[0];
  std::copy(s.begin() + 1, s.begin() + 1 + static_cast<std::ptrdiff_t>(F), mean_.begin());
  std::copy(s.begin() + 1 + static_cast<std::ptrdiff_t>(F), s.end(), var_.begin());
  refresh();
}

std::vector<Tensor> RunningNorm::state(const std::string& prefix) const {
  const std::size_t F = mean_.size();
  return {{prefix + "count", {}, {count_}},
          {prefix + "mean", {F}, mean_},
          {prefix + "var", {F}, var_},
          {prefix + "eps", {}, {eps_}},
          {prefix + "clip", {}, {clip_}}};
}

void RunningNorm::load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                             const std::string& source) {
  auto find = [&](const std::string& name, bool required) -> const Tensor* {
    for (const Tensor& t : tensors)
      if (t.name == prefix + name) return &t;
    if (required) throw Error(source, "has no tensor '" + prefix + name + "'");
    return nullptr;
  };
  const std::size_t F = mean_.size();
  const Tensor* c = find("count", true);
  const Tensor* m = find("mean", true);
  const Tensor* v = find("var", true);
  if (c->data.size() != 1 || m->data.size() != F || v->data.size() != F)
    throw Error(source, "tensors '" + prefix + "*' do not fit " + std::to_string(F) + " features");
  count_ = c->data[0];
  mean_ = m->data;
  var_ = v->data;
  if (const Tensor* e = find("eps", false); e && e->data.size() == 1) eps_ = e->data[0];
  if (const Tensor* k = find("clip", false); k && k->data.size() == 1) clip_ = k->data[0];
  refresh();
}

}  // namespace h3d::nn
