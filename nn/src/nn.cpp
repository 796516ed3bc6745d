#include "nn/nn.hpp"

#include <algorithm>
#include <cmath>

#include "formats/error.hpp"
#include "nn/src/flat.hpp"

namespace h3d::nn {

// --- Rng
// ------------------------------------------------------------------------------------------------

std::uint64_t Rng::next() {
  std::uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

double Rng::uniform() {
  return static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0);
}

double Rng::normal() {
  if (have_spare_) {
    have_spare_ = false;
    return spare_;
  }
  double u1 = uniform();
  while (u1 <= 0) u1 = uniform();
  const double u2 = uniform();
  const double r = std::sqrt(-2.0 * std::log(u1)), t = 2.0 * M_PI * u2;
  spare_ = r * std::sin(t);
  have_spare_ = true;
  return r * std::cos(t);
}

void Rng::fill_normal(float* out, std::size_t n) {
  constexpr std::size_t kPairs = 512;
  Eigen::ArrayXd u1(kPairs);
  Eigen::ArrayXf u2(kPairs), r(kPairs), t(kPairs), c(kPairs), s(kPairs);
  for (std::size_t i0 = 0; i0 < n; i0 += 2 * kPairs) {
    const std::size_t m = std::min(2 * kPairs, n - i0), h = (m + 1) / 2;
    const Eigen::Index H = static_cast<Eigen::Index>(h);
    for (Eigen::Index k = 0; k < H; ++k) {
      u1[k] = static_cast<double>((next() >> 11) + 1) * (1.0 / 9007199254740992.0);  // (0, 1]
      u2[k] = static_cast<float>(next() >> 40) * (1.0f / 16777216.0f);               // [0, 1)
    }
    r.head(H) = (-2.0 * u1.head(H).log()).sqrt().cast<float>();
    t.head(H) = static_cast<float>(2 * M_PI) * u2.head(H);
    c.head(H) = r.head(H) * t.head(H).cos();
    s.head(H) = r.head(H) * t.head(H).sin();
    for (std::size_t k = 0; k < h; ++k) {
      out[i0 + 2 * k] = c[static_cast<Eigen::Index>(k)];
      if (2 * k + 1 < m) out[i0 + 2 * k + 1] = s[static_cast<Eigen::Index>(k)];
    }
  }
}

// --- Param, spec
// ----------------------------------------------------------------------------------------

template <class S>
void Param<S>::resize(Eigen::Index rows, Eigen::Index cols) {
  value = Mat<S>::Zero(rows, cols);
  grad = Mat<S>::Zero(rows, cols);
  m = Mat<S>::Zero(rows, cols);
  v = Mat<S>::Zero(rows, cols);
}

template <class S>
void Param<S>::resize_value(Eigen::Index rows, Eigen::Index cols) {
  value = Mat<S>::Zero(rows, cols);
  grad.resize(0, 0), m.resize(0, 0), v.resize(0, 0);
}

template <class S>
void Param<S>::ensure_grad() {
  const Eigen::Index r = value.rows(), c = value.cols();
  if (grad.rows() != r || grad.cols() != c) grad = Mat<S>::Zero(r, c);
  if (m.rows() != r || m.cols() != c) m = Mat<S>::Zero(r, c);
  if (v.rows() != r || v.cols() != c) v = Mat<S>::Zero(r, c);
}

bool MlpSpec::IsValid(std::string* why) const {
  auto no = [why](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (inputs < 1 || outputs < 1) return no("inputs and outputs must be >= 1");
  for (int h : hidden)
    if (h < 1) return no("hidden widths must be >= 1");
  if (!(bn_eps > 0)) return no("bn_eps must be > 0");
  if (!(bn_momentum > 0 && bn_momentum <= 1)) return no("bn_momentum must be in (0, 1]");
  return true;
}

// --- Mlp
// ------------------------------------------------------------------------------------------------

template <class S>
Mlp<S>::Mlp(const MlpSpec& spec, bool trainable) : spec_(spec) {
  std::string why;
  if (!spec.IsValid(&why)) throw Error("invalid network: " + why);
  int in = spec.inputs;
  for (std::size_t i = 0; i <= spec.hidden.size(); ++i) {
    const bool hidden = i < spec.hidden.size();
    const int out = hidden ? spec.hidden[i] : spec.outputs;
    Layer l;
    auto make = [trainable](Param<S>& p, Eigen::Index r, Eigen::Index c) {
      if (trainable)
        p.resize(r, c);
      else
        p.resize_value(r, c);
    };
    make(l.W, out, in);
    make(l.b, out, 1);
    l.bn = hidden && spec.batch_norm;
    l.act = hidden && spec.activation != Activation::kNone;
    if (l.bn) {
      make(l.gamma, out, 1);
      l.gamma.value.setOnes();
      make(l.beta, out, 1);
      l.running_mean = Vec<S>::Zero(out);
      l.running_var = Vec<S>::Ones(out);
    }
    layers.push_back(std::move(l));
    in = out;
  }
}

template <class S>
void Mlp<S>::init(Rng& rng) {
  for (Layer& l : layers) {
    const double stddev = std::sqrt(2.0 / static_cast<double>(l.W.value.rows() + l.W.value.cols()));
    for (Eigen::Index k = 0; k < l.W.value.size(); ++k)
      l.W.value.data()[k] = static_cast<S>(stddev * rng.normal());
    l.b.value.setZero();
    if (l.bn) {
      l.gamma.value.setOnes();
      l.beta.value.setZero();
      l.running_mean.setZero();
      l.running_var.setOnes();
      l.batches_tracked = 0;
    }
  }
}

template <class S>
const Mat<S>& Mlp<S>::forward(const Mat<S>& X, bool train) {
  if (X.rows() != spec_.inputs)
    throw Error("network input has " + std::to_string(X.rows()) + " features, expected " +
                std::to_string(spec_.inputs));
  const Mat<S>* in = &X;
  const S eps = static_cast<S>(spec_.bn_eps), mom = static_cast<S>(spec_.bn_momentum);
  for (std::size_t i = 0; i < layers.size(); ++i) {
    Layer& l = layers[i];
    l.trained = train;
    l.X = *in;
    l.Z.noalias() = l.W.value * l.X;
    l.Z.colwise() += l.b.value.col(0);
    if (!l.bn && !l.act) {
      out_ = l.Z;
      return out_;
    }
    if (l.bn) {
      const Eigen::Index B = l.Z.cols();
      if (train) {
        if (B < 2) throw Error("BatchNorm in training needs batches of at least 2 samples");
        l.mean = l.Z.rowwise().mean();
        const Mat<S> centred = l.Z.colwise() - l.mean;
        const Vec<S> var = centred.array().square().rowwise().mean();
        l.inv_std = (var.array() + eps).rsqrt();
        l.Xhat = centred.array().colwise() * l.inv_std.array();
        const S unbias = static_cast<S>(B) / static_cast<S>(B - 1);
        l.running_mean = (S(1) - mom) * l.running_mean + mom * l.mean;
        l.running_var = (S(1) - mom) * l.running_var + mom * (var * unbias);
        ++l.batches_tracked;
      } else {
        l.mean = l.running_mean;
        l.inv_std = (l.running_var.array() + eps).rsqrt();
        l.Xhat = (l.Z.colwise() - l.mean).array().colwise() * l.inv_std.array();
      }
      l.Y = (l.Xhat.array().colwise() * l.gamma.value.col(0).array()).colwise() +
            l.beta.value.col(0).array();
    } else {
      l.Y = l.Z;
    }
    if (!l.act) {
      l.A = l.Y;
    } else if (spec_.activation == Activation::kReLU) {
      l.A = l.Y.cwiseMax(S(0));
    } else {
      l.A = l.Y.unaryExpr([](S y) { return y > S(0) ? y : static_cast<S>(std::expm1(y)); });
    }
    in = &l.A;
  }
  out_ = *in;
  return out_;
}

template <class S>
void Mlp<S>::predict(const Eigen::Ref<const Mat<S>>& X, Mat<S>& out) const {
  if (X.rows() != spec_.inputs)
    throw Error("network input has " + std::to_string(X.rows()) + " features, expected " +
                std::to_string(spec_.inputs));
  const S eps = static_cast<S>(spec_.bn_eps);
  Mat<S> a, z;
  for (std::size_t i = 0; i < layers.size(); ++i) {
    const Layer& l = layers[i];
    if (i == 0)
      z.noalias() = l.W.value * X;
    else
      z.noalias() = l.W.value * a;
    z.colwise() += l.b.value.col(0);
    if (l.bn) {
      const Vec<S> inv_std = (l.running_var.array() + eps).rsqrt();
      z = (((z.colwise() - l.running_mean).array().colwise() * inv_std.array()).colwise() *
           l.gamma.value.col(0).array())
              .colwise() +
          l.beta.value.col(0).array();
    }
    if (!l.act) {
      a.swap(z);
    } else if (spec_.activation == Activation::kReLU) {
      a = z.cwiseMax(S(0));
    } else {
      a = z.unaryExpr([](S y) { return y > S(0) ? y : static_cast<S>(std::expm1(y)); });
    }
  }
  if (layers.empty())
    out = X;
  else
    out.swap(a);
}

template <class S>
Mat<S> Mlp<S>::backward(const Mat<S>& dY_out) {
  for (Param<S>* p : params()) p->ensure_grad();  // a network made with trainable = false
  Mat<S> d = dY_out;                              // gradient w.r.t. the current layer's output
  for (std::size_t i = layers.size(); i-- > 0;) {
    Layer& l = layers[i];
    Mat<S> dZ;
    if (!l.bn && !l.act) {
      dZ = d;
    } else {
      Mat<S> dYpre = d;
      if (l.act) {
        if (spec_.activation == Activation::kReLU)
          dYpre = (l.Y.array() > S(0)).select(d, S(0));
        else
          dYpre = (l.Y.array() > S(0)).select(d, d.array() * (l.A.array() + S(1)));
      }
      if (l.bn) {
        l.gamma.grad.col(0) += (dYpre.array() * l.Xhat.array()).rowwise().sum().matrix();
        l.beta.grad.col(0) += dYpre.rowwise().sum();
        const Mat<S> dXhat = dYpre.array().colwise() * l.gamma.value.col(0).array();
        if (l.trained) {
          const S B = static_cast<S>(l.Z.cols());
          const Vec<S> s1 = dXhat.rowwise().sum();
          const Vec<S> s2 = (dXhat.array() * l.Xhat.array()).rowwise().sum();
          dZ = ((B * dXhat.array() - l.Xhat.array().colwise() * s2.array()).colwise() - s1.array())
                   .colwise() *
               (l.inv_std.array() / B);
        } else {
          dZ = dXhat.array().colwise() * l.inv_std.array();
        }
      } else {
        dZ = dYpre;
      }
    }
    l.W.grad.noalias() += dZ * l.X.transpose();
    l.b.grad.col(0) += dZ.rowwise().sum();
    d = l.W.value.transpose() * dZ;
  }
  return d;
}

template <class S>
std::vector<Param<S>*> Mlp<S>::params() {
  std::vector<Param<S>*> p;
  for (Layer& l : layers) {
    p.push_back(&l.W);
    p.push_back(&l.b);
    if (l.bn) {
      p.push_back(&l.gamma);
      p.push_back(&l.beta);
    }
  }
  return p;
}

template <class S>
void Mlp<S>::zero_grad() {
  for (Param<S>* p : params()) {
    p->ensure_grad();
    p->grad.setZero();
  }
}

using detail::flat;

// state(), state_names() and load_state() walk the layers in the same order: per layer its
// weight and bias, then with BatchNorm its weight, bias, running_mean, running_var and
// num_batches_tracked; the names are state_names()'s.
template <class S>
std::vector<Tensor> Mlp<S>::state() const {
  const std::vector<std::string> names = state_names();
  std::vector<Tensor> t;
  auto add = [&](std::vector<std::size_t> shape, std::vector<double> data) {
    t.push_back({names[t.size()], std::move(shape), std::move(data)});
  };
  for (const Layer& l : layers) {
    const auto out = static_cast<std::size_t>(l.W.value.rows()),
               in = static_cast<std::size_t>(l.W.value.cols());
    add({out, in}, flat(l.W.value));
    add({out}, flat(l.b.value));
    if (l.bn) {
      add({out}, flat(l.gamma.value));
      add({out}, flat(l.beta.value));
      add({out}, flat(l.running_mean));
      add({out}, flat(l.running_var));
      add({}, {static_cast<double>(l.batches_tracked)});
    }
  }
  return t;
}

template <class S>
std::vector<std::string> Mlp<S>::state_names() const {
  std::vector<std::string> names;
  int k = 0;
  for (const Layer& l : layers) {
    const std::string p = "network." + std::to_string(k) + ".";
    names.push_back(p + "weight");
    names.push_back(p + "bias");
    ++k;
    if (l.bn) {
      const std::string q = "network." + std::to_string(k) + ".";
      for (const char* n : {"weight", "bias", "running_mean", "running_var", "num_batches_tracked"})
        names.push_back(q + n);
      ++k;
    }
    if (l.act) ++k;
  }
  return names;
}

template <class S>
void Mlp<S>::load_state(const std::vector<Tensor>& tensors, const std::string& source) {
  auto find = [&](const std::string& name) -> const Tensor& {
    for (const Tensor& t : tensors)
      if (t.name == name) return t;
    throw Error(source, "has no tensor '" + name + "' for this network");
  };
  auto fill = [&](const std::string& name, auto& m) {
    const Tensor& t = find(name);
    if (t.data.size() != static_cast<std::size_t>(m.size()))
      throw Error(source, "tensor '" + name + "' has " + std::to_string(t.data.size()) +
                              " values, the network needs " + std::to_string(m.size()));
    std::size_t k = 0;
    for (Eigen::Index r = 0; r < m.rows(); ++r)
      for (Eigen::Index c = 0; c < m.cols(); ++c) m(r, c) = static_cast<S>(t.data[k++]);
  };
  const std::vector<std::string> names = state_names();
  std::size_t n = 0;
  for (Layer& l : layers) {
    const std::string& weight = names[n];
    const Tensor& w = find(weight);
    if (w.shape.size() != 2 || w.shape[0] != static_cast<std::size_t>(l.W.value.rows()) ||
        w.shape[1] != static_cast<std::size_t>(l.W.value.cols()))
      throw Error(source, "tensor '" + weight + "' has the wrong shape for this network");
    fill(names[n++], l.W.value);
    fill(names[n++], l.b.value);
    if (l.bn) {
      fill(names[n++], l.gamma.value);
      fill(names[n++], l.beta.value);
      fill(names[n++], l.running_mean);
      fill(names[n++], l.running_var);
      const std::string& tracked = names[n++];
      bool have = false;
      for (const Tensor& t : tensors) have |= t.name == tracked;
      l.batches_tracked = have ? static_cast<std::int64_t>(find(tracked).data.at(0)) : 0;
    }
  }
}

// --- Optimisation
// ---------------------------------------------------------------------------------------

template <class S>
void Adam<S>::step(const std::vector<Param<S>*>& params) {
  ++t_;
  const double bc1 = 1 - std::pow(o_.beta1, static_cast<double>(t_));
  const double bc2 = 1 - std::pow(o_.beta2, static_cast<double>(t_));
  const S b1 = static_cast<S>(o_.beta1), b2 = static_cast<S>(o_.beta2);
  const S step = static_cast<S>(o_.lr / bc1), sbc2 = static_cast<S>(std::sqrt(bc2)),
          eps = static_cast<S>(o_.eps);
  for (Param<S>* p : params) {
    p->ensure_grad();
    Mat<S> g = p->grad;
    if (o_.weight_decay != 0) g += static_cast<S>(o_.weight_decay) * p->value;
    p->m = b1 * p->m + (S(1) - b1) * g;
    p->v = b2 * p->v + (S(1) - b2) * g.cwiseProduct(g);
    p->value.array() -= step * p->m.array() / (p->v.array().sqrt() / sbc2 + eps);
  }
}

template <class S>
double clip_grad_norm(const std::vector<Param<S>*>& params, double max_norm) {
  double sq = 0;
  for (const Param<S>* p : params) sq += static_cast<double>(p->grad.squaredNorm());
  const double norm = std::sqrt(sq);
  const double coef = max_norm / (norm + 1e-6);
  if (coef < 1)
    for (Param<S>* p : params) p->grad *= static_cast<S>(coef);
  return norm;
}

double ReduceLROnPlateau::step(double metric, double lr) {
  if (metric < best_ * (1 - threshold_)) {
    best_ = metric;
    bad_ = 0;
  } else {
    ++bad_;
  }
  if (bad_ > patience_) {
    const double reduced = std::max(lr * factor_, min_lr_);
    bad_ = 0;
    if (lr - reduced > 1e-8) return reduced;
  }
  return lr;
}

template struct Param<float>;
template struct Param<double>;
template class Mlp<float>;
template class Mlp<double>;
template class Adam<float>;
template class Adam<double>;
template double clip_grad_norm<float>(const std::vector<Param<float>*>&, double);
template double clip_grad_norm<double>(const std::vector<Param<double>*>&, double);

}  // namespace h3d::nn
