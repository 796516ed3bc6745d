#pragma once
/// @file
/// @brief Running observation normalisation (rsl_rl's EmpiricalNormalization): per-feature running
/// mean and (population) variance over every sample seen, merged exactly by counts (Chan et al.'s
/// parallel update), normalising as (x - mean) / (std + eps), optionally clipped. The per-batch
/// sufficient statistics are a flat double vector, so that several processes can sum (or average)
/// them with one all-reduce and keep identical statistics.

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "nn/nn.hpp"

namespace h3d::nn {

/// @brief Running mean and variance of a feature vector, and the normalisation with them.
class RunningNorm {
 public:
  RunningNorm() = default;
  /// @brief `features` features; normalise as (x - mean) / (sqrt(var) + eps), then clip to
  /// [-clip, clip] when clip > 0.
  explicit RunningNorm(int features, double eps = 1e-2, double clip = 0);

  int features() const { return static_cast<int>(mean_.size()); }
  /// @brief Samples seen (in the units of the reduction used by update(): with an all-reduce that
  /// averages, per process).
  double count() const { return count_; }
  const std::vector<double>& mean() const { return mean_; }
  /// @brief Population variance (1 before any sample).
  const std::vector<double>& var() const { return var_; }
  double eps() const { return eps_; }
  double clip() const { return clip_; }

  /// @brief The batch's sufficient statistics relative to the current mean, a flat vector of
  /// 1 + 2 * features doubles: [n, sum(x - mean) per feature, sum((x - mean)^2) per feature]. X is
  /// n_samples rows of features() floats (row-major: a sample's features are contiguous). The sums
  /// of such vectors from several processes with the same current statistics (or their averages:
  /// a common scale of all entries leaves the result unchanged) describe the union of the batches.
  std::vector<double> batch_moments(const float* X, int n_samples) const;
  /// @brief Merges statistics from batch_moments() (possibly reduced across processes).
  void apply_moments(const std::vector<double>& moments);
  /// @brief batch_moments(), then the optional all-reduce (sum or mean across processes, in place),
  /// then apply_moments().
  void update(const float* X, int n_samples,
              const std::function<void(double*, std::size_t)>* allreduce = nullptr);
  /// @brief Chan's exact merge of another normaliser's statistics into these (counts add).
  void merge(const RunningNorm& other);

  /// @brief out = clip((X - mean) / (sqrt(var) + eps)) for n_samples row-major samples (out may be
  /// X).
  void normalize(const float* X, int n_samples, float* out) const;

  /// @brief The statistics as a flat vector [count, mean..., var...] (1 + 2 * features).
  std::vector<double> stats() const;
  /// @brief Restores stats() exactly.
  void set_stats(const std::vector<double>& s);

  /// @brief Named tensors prefix + "count" (scalar), "mean", "var", "eps", "clip".
  std::vector<Tensor> state(const std::string& prefix) const;
  /// @brief Loads state(prefix) (count, mean and var; eps and clip when present).
  /// @throws h3d::Error naming a missing or mismatched tensor.
  void load_state(const std::vector<Tensor>& tensors, const std::string& prefix,
                  const std::string& source);

 private:
  double count_ = 0, eps_ = 1e-2, clip_ = 0;
  std::vector<double> mean_, var_, inv_;  // inv_ = 1 / (sqrt(var) + eps), cached
  void refresh();
};

}  // namespace h3d::nn
