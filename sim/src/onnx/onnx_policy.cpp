// A policy.onnx run by OpenCV's dnn module (sim/onnx_export.hpp: OnnxPolicy).

#include <opencv2/core/utils/logger.hpp>
#include <opencv2/dnn.hpp>

#include "formats/error.hpp"
#include "sim/onnx_export.hpp"

namespace h3d::sim {

struct OnnxPolicy::Impl {
  cv::dnn::Net net;
  int n_obs = 0, n_act = 0;
  std::string path;
};

OnnxPolicy::OnnxPolicy(const std::string& path, int n_obs, int n_act) : impl_(new Impl) {
  impl_->n_obs = n_obs;
  impl_->n_act = n_act;
  impl_->path = path;
  cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
  try {
    impl_->net = cv::dnn::readNetFromONNX(path);
  } catch (const cv::Exception& e) {
    throw Error(path, std::string("OpenCV's dnn cannot read it: ") + e.what());
  }
  if (impl_->net.empty()) throw Error(path, "OpenCV's dnn read no network from it");
  // One forward pass checks the sizes.
  std::vector<float> obs(static_cast<std::size_t>(n_obs), 0.0f), act(static_cast<std::size_t>(n_act));
  this->act(obs.data(), 1, act.data());
}

OnnxPolicy::~OnnxPolicy() = default;
OnnxPolicy::OnnxPolicy(OnnxPolicy&&) noexcept = default;
OnnxPolicy& OnnxPolicy::operator=(OnnxPolicy&&) noexcept = default;

void OnnxPolicy::act(const float* obs, int n, float* actions) {
  for (int r = 0; r < n; ++r) {
    cv::Mat in(1, impl_->n_obs, CV_32F, const_cast<float*>(obs + static_cast<std::size_t>(r) * impl_->n_obs));
    cv::Mat out;
    try {
      impl_->net.setInput(in, "obs");
      out = impl_->net.forward("actions");
    } catch (const cv::Exception& e) {
      throw Error(impl_->path, std::string("OpenCV's dnn cannot run it on a [1, ") +
                                   std::to_string(impl_->n_obs) + "] observation: " + e.what());
    }
    if (out.total() != static_cast<std::size_t>(impl_->n_act) || out.type() != CV_32F)
      throw Error(impl_->path, "gives " + std::to_string(out.total()) + " actions, not " +
                                   std::to_string(impl_->n_act));
    const float* o = out.ptr<float>(0);
    std::copy(o, o + impl_->n_act, actions + static_cast<std::size_t>(r) * impl_->n_act);
  }
}

}  // namespace h3d::sim
