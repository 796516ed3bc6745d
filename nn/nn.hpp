#pragma once
/// @file
/// @brief The project's one neural-network core (pipeline.md section 5: the mapper's angle network,
/// the simulator's policy and the diffusion generator are built from it), written with Eigen:
/// Linear, BatchNorm1d (train and eval modes, PyTorch semantics), ReLU, ELU, Sigmoid, a multilayer
/// perceptron built from them, Adam (with eps), gradient-norm clipping, ReduceLROnPlateau and
/// Xavier-normal initialisation. Samples are COLUMNS (features x batch). Templated on the scalar
/// (float for fast inference, double for training and gradient checks); seeded and reproducible.

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

namespace h3d::nn {

template <class S>
using Mat = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic>;
template <class S>
using Vec = Eigen::Matrix<S, Eigen::Dynamic, 1>;

/// @brief A reproducible random source (splitmix64 + Box-Muller): the same seed gives the same
/// numbers on every platform, unlike std::normal_distribution.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : state_(seed) {}
  std::uint64_t next();
  double uniform();  ///< [0, 1)
  double normal();   ///< N(0, 1)
  /// @brief n values N(0, 1) as float32, in bulk: Box-Muller on pairs of uniforms with vectorised
  /// log (double), sine and cosine (float). Not the values normal() gives (and normal()'s spare is
  /// left alone), but the same for a seed; several times faster for noise arrays.
  void fill_normal(float* out, std::size_t n);

  /// @brief The complete generator state (for checkpoints): the counter and Box-Muller's spare.
  struct State {
    std::uint64_t counter = 0;
    bool have_spare = false;
    double spare = 0;
  };
  State state() const { return {state_, have_spare_, spare_}; }
  /// @brief Restores a state() exactly: the numbers that follow are those that followed it.
  void set_state(const State& s) {
    state_ = s.counter;
    have_spare_ = s.have_spare;
    spare_ = s.spare;
  }

 private:
  std::uint64_t state_;
  bool have_spare_ = false;
  double spare_ = 0;
};

/// @brief A parameter tensor with its gradient and Adam moments.
template <class S>
struct Param {
  Mat<S> value, grad, m, v;
  /// @brief value, grad, m and v: zeros of rows x cols.
  void resize(Eigen::Index rows, Eigen::Index cols);
  /// @brief value only (zeros), for a network that is only evaluated: grad, m and v stay empty
  /// until ensure_grad() (a loaded model's network no longer touches 3x its size at start-up).
  void resize_value(Eigen::Index rows, Eigen::Index cols);
  /// @brief grad, m and v as zeros of value's shape where they do not have it.
  void ensure_grad();
};

enum class Activation { kReLU, kELU, kNone };

/// @brief Architecture of an MLP: in -> hidden... -> out; each hidden layer Linear + (BatchNorm) +
/// activation; the output layer Linear only.
struct MlpSpec {
  int inputs = 28;
  std::vector<int> hidden{128, 128};
  int outputs = 21;
  bool batch_norm = true;
  Activation activation = Activation::kReLU;
  double bn_eps = 1e-5;
  double bn_momentum = 0.1;
  bool IsValid(std::string* why) const;
};

/// @brief A named tensor of a model file (values in row-major order).
struct Tensor {
  std::string name;
  std::vector<std::size_t> shape;
  std::vector<double> data;
};

/// @brief The multilayer perceptron, its parameters, and the caches of one forward pass for
/// backward().
template <class S>
class Mlp {
 public:
  Mlp() = default;
  explicit Mlp(const MlpSpec& spec) : Mlp(spec, true) {}
  /// @brief trainable = false: the parameters' gradients and moments are made when first needed
  /// (backward(), zero_grad(), Adam::step()), not here.
  Mlp(const MlpSpec& spec, bool trainable);

  const MlpSpec& spec() const { return spec_; }
  /// @brief Xavier-normal weights (gain 1), zero biases, BatchNorm weight 1 and bias 0, fresh
  /// running statistics.
  void init(Rng& rng);

  /// @brief Forward pass of a batch X (inputs x batch). train: BatchNorm uses batch statistics and
  /// updates its running ones; eval: running statistics. Returns the raw outputs (outputs x batch).
  const Mat<S>& forward(const Mat<S>& X, bool train);
  /// @brief Backward pass of the last forward(train = true): given dL/dY, accumulates parameter
  /// gradients (grad +=) and returns dL/dX.
  Mat<S> backward(const Mat<S>& dY);
  /// @brief Inference of a batch X (inputs x batch) in eval mode (BatchNorm uses its running
  /// statistics) without touching the caches: const, so several threads may call it at once.
  /// Computes what forward(X, false) returns, with the same operations.
  void predict(const Eigen::Ref<const Mat<S>>& X, Mat<S>& out) const;

  /// @brief Every parameter (weights, biases, BatchNorm affine) in a fixed order.
  std::vector<Param<S>*> params();
  void zero_grad();

  /// @brief Named tensors as PyTorch's state_dict of nn.Sequential names them: "network.K.weight",
  /// ".bias", ".running_mean", ".running_var" (K the module index: Linear, BatchNorm, activation,
  /// ...).
  std::vector<Tensor> state() const;
  /// @brief The names of state()'s tensors, in its order, without copying their values.
  std::vector<std::string> state_names() const;
  /// @brief Loads tensors by name (all of state()'s names must be present, shapes equal).
  /// @throws h3d::Error naming the missing or mismatched tensor.
  void load_state(const std::vector<Tensor>& tensors, const std::string& source);

  // Layers, public for tests.
  struct Layer {
    Param<S> W, b;                     // Linear: out x in, out x 1
    Param<S> gamma, beta;              // BatchNorm affine: out x 1 (hidden layers with batch_norm)
    Vec<S> running_mean, running_var;  // BatchNorm statistics
    std::int64_t batches_tracked = 0;
    bool bn = false, act = false;
    // caches
    Mat<S> X, Z, Xhat, Y, A;  // input, linear output, normalised, pre-activation, output
    Vec<S> mean, inv_std;
    bool trained = false;
  };
  std::vector<Layer> layers;

 private:
  MlpSpec spec_;
  Mat<S> out_;
};

/// @brief Adam with PyTorch's update (bias-corrected moments, eps added to the square root).
struct AdamOptions {
  double lr = 1e-3, beta1 = 0.9, beta2 = 0.999, eps = 1e-8, weight_decay = 0;
};

template <class S>
class Adam {
 public:
  explicit Adam(const AdamOptions& o) : o_(o) {}
  void step(const std::vector<Param<S>*>& params);
  double lr() const { return o_.lr; }
  void set_lr(double lr) { o_.lr = lr; }
  long steps() const { return t_; }
  /// @brief Sets the step count (for resuming from a checkpoint: the bias corrections continue).
  void set_steps(long t) { t_ = t; }

 private:
  AdamOptions o_;
  long t_ = 0;
};

/// @brief Scales all gradients so that their global L2 norm is at most max_norm; returns the norm
/// before.
template <class S>
double clip_grad_norm(const std::vector<Param<S>*>& params, double max_norm);

/// @brief PyTorch's ReduceLROnPlateau (mode min, threshold relative, no cooldown): after `patience`
/// checks without a relative improvement of `threshold`, the learning rate is multiplied by
/// `factor`.
class ReduceLROnPlateau {
 public:
  ReduceLROnPlateau(double factor = 0.1, int patience = 10, double threshold = 1e-4,
                    double min_lr = 0)
      : factor_(factor), patience_(patience), threshold_(threshold), min_lr_(min_lr) {}
  /// @brief Reports a metric; returns the (possibly reduced) learning rate.
  double step(double metric, double lr);
  double best() const { return best_; }

 private:
  double factor_;
  int patience_;
  double threshold_, min_lr_;
  double best_ = 1e300;
  int bad_ = 0;
};

extern template class Mlp<float>;
extern template class Mlp<double>;
extern template class Adam<float>;
extern template class Adam<double>;

}  // namespace h3d::nn
