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
#include <memory>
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
  /// @brief The model's metadata_props: h3dkit writes "h3d_action_base" and "h3d_action_scale"
  /// (how the actions become joint commands), which `h3d sim eval --policy FILE.onnx` reads.
  std::vector<std::pair<std::string, std::string>> metadata;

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

/// @brief The metadata_props of an ONNX file. @throws h3d::Error naming the file when it cannot
/// be read or parsed.
std::vector<std::pair<std::string, std::string>> onnx_metadata(const std::string& path);

/// @brief A policy.onnx run by OpenCV's dnn module (4.6), as a robot stack would run it: raw
/// observations in, actions out, row by row. Not thread-safe (one per thread).
class OnnxPolicy {
 public:
  /// @throws h3d::Error naming the file: unreadable, refused by OpenCV, or not [1, n_obs] ->
  /// [1, n_act] with the given sizes.
  OnnxPolicy(const std::string& path, int n_obs, int n_act);
  ~OnnxPolicy();
  OnnxPolicy(OnnxPolicy&&) noexcept;
  OnnxPolicy& operator=(OnnxPolicy&&) noexcept;
  /// @brief Actions (n rows of n_act) for n raw observations (rows of n_obs).
  void act(const float* obs, int n, float* actions);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace h3d::sim
