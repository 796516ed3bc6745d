#pragma once
/// @file
/// @brief The angle signal network of the seed paper: limb specification (28) -> joint angles (21),
/// q = sigmoid(raw) * (q_max - q_min) + q_min. Model files are .npz archives with the tensor names
/// of the seed's PyTorch state dict ("network.0.weight", ...), "joint_limits" (21, 2), and a small
/// metadata entry ("h3d_metadata", JSON bytes) with the spec mode, the architecture and the
/// training settings.

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "mapper/nn.hpp"

namespace h3d::mapper {

/// @brief What a model file says about itself.
struct AngleNetInfo {
  std::string spec_mode = "paper";   ///< the limb specification the model was trained on
  std::string hand_offset = "seed";  ///< the arm frames of the robot spec it was trained against
  std::string source;                ///< file it was loaded from
  std::string training;              ///< training settings and results, JSON text ("" = unknown)
};

class AngleNet {
 public:
  AngleNet() = default;
  /// @brief A fresh network with joint limits (one entry per output).
  AngleNet(const nn::MlpSpec& spec, Eigen::VectorXd lower, Eigen::VectorXd upper);

  /// @brief Loads a model file (the seed's weights or one written by save()); the architecture is
  /// read from the tensor shapes. @throws h3d::Error naming the file and the missing or bad tensor.
  static AngleNet load(const std::string& path);
  /// @brief Writes the model atomically. @throws h3d::Error naming the file.
  void save(const std::string& path) const;

  nn::Mlp<double>& mlp() { return mlp_; }
  const nn::Mlp<double>& mlp() const { return mlp_; }
  const Eigen::VectorXd& lower() const { return lower_; }
  const Eigen::VectorXd& upper() const { return upper_; }
  AngleNetInfo& info() { return info_; }
  const AngleNetInfo& info() const { return info_; }

  /// @brief Raw outputs -> angles (outputs x batch), in place; also returns dq/draw when `dq_draw`
  /// is set.
  void scale_outputs(nn::Mat<double>& raw_to_q, nn::Mat<double>* dq_draw = nullptr) const;

 private:
  nn::Mlp<double> mlp_;
  Eigen::VectorXd lower_, upper_;
  AngleNetInfo info_;
};

/// @brief The bundled default model: data/nao/angle_net.npz (or $H3D_DATA/nao/angle_net.npz).
std::string default_model_path();

/// @brief Fast inference (float, eval mode) for one thread; make one per worker.
/// BatchNorm is folded into the linear layers (eval mode) and blocks of frames go through
/// hand-written loops the compiler vectorises, with clones for AVX-512, AVX2 and plain x86-64
/// chosen at run time.
class AnglePredictor {
 public:
  explicit AnglePredictor(const AngleNet& net);
  /// @brief spec: row-major (frames, 28); q: row-major (frames, 21) written, rad, within the
  /// limits.
  void predict(const float* spec, std::size_t frames, float* q);

  /// @brief One folded layer: y = act(W x + b), W row-major (out x in).
  struct Layer {
    int in = 0, out = 0;
    bool relu = false, elu = false;
    std::vector<float> W, b;
  };

 private:
  std::vector<Layer> layers_;
  std::vector<float> lower_, range_;
  std::vector<float> a_, b_;  // block activations, (width x block) each
};

}  // namespace h3d::mapper
