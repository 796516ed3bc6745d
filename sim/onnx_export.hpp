#pragma once
/// @file
/// @brief The policy as an ONNX model for the robot (pipeline.md section 4, deployment): input
/// `obs` [1, n_obs] float32, output `actions` [1, n_act] float32, the observation normalisation
/// inside the graph, so that a runtime on the robot feeds the raw observation:
///
///   obs -> Sub(mean) -> Mul(1 / std) -> Clip(-c, c) -> (Gemm -> Elu) x hidden -> Gemm -> actions
///
/// Written with Debian's libonnx-dev (the protobuf classes of onnx.proto, opset 10: OpenCV 4.6's dnn reads Clip only in that form) and checked with
/// ONNX's own checker before the file is written (atomically). The actions are the policy's mean
/// (deterministic), in the policy's units (the environment scales them).

#include <Eigen/Core>
#include <string>
#include <vector>

namespace h3d::sim {

/// @brief A feed-forward policy in plain numbers: what the ONNX graph computes.
struct PolicyGraph {
  Eigen::VectorXf obs_mean, obs_std;  ///< n_obs each; std > 0
  float obs_clip = 0;                 ///< clip after normalising (0 = no clip)
  std::vector<Eigen::MatrixXf> W;     ///< layer k: out x in (the last layer's out = n_act)
  std::vector<Eigen::VectorXf> b;     ///< layer k: out
  float elu_alpha = 1;                ///< activation of every layer but the last
  std::string producer = "h3dkit";    ///< producer_name of the model
  std::string doc;                    ///< doc_string (e.g. where the policy comes from)

  int inputs() const { return static_cast<int>(obs_mean.size()); }
  int outputs() const { return W.empty() ? 0 : static_cast<int>(W.back().rows()); }
  /// @brief The graph evaluated in C++ for one observation (the reference for tests).
  Eigen::VectorXf forward(const Eigen::VectorXf& obs) const;
  /// @brief On false, *why (when given) says what is inconsistent.
  bool IsValid(std::string* why) const;
};

/// @brief The serialized ONNX model (bytes of a ModelProto), passed through onnx::checker.
/// @throws h3d::Error when the graph is invalid or the checker refuses it.
std::string policy_onnx_bytes(const PolicyGraph& g);

/// @brief policy_onnx_bytes() written to `path` atomically (no partial file on failure).
/// @throws h3d::Error naming the file.
void write_policy_onnx(const PolicyGraph& g, const std::string& path);

/// @brief Runs ONNX's checker on a file. @return "" when it passes, else the checker's message.
std::string check_onnx_file(const std::string& path);

}  // namespace h3d::sim
