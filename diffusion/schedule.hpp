#pragma once
/// @file
/// @brief Variance-preserving noise schedules in continuous time t in [t_min, t_max] (the paper's
/// Eq. 1-2): x_t = alpha_t x_0 + sigma_t eps with alpha_t^2 + sigma_t^2 = 1, the drift
/// f(t) = d log(alpha_t)/dt and the squared diffusion g^2(t) = d sigma_t^2/dt - 2 f(t) sigma_t^2
/// derived from them (for VP, g^2 = -2 f), the half log-SNR lambda_t = log(alpha_t / sigma_t) and
/// its inverse, and the time grids the samplers step on.
///
/// - linear: beta(t) = beta_min + t (beta_max - beta_min), log alpha_t = -t^2 (beta_max -
///   beta_min) / 4 - t beta_min / 2 (the continuous limit of DDPM's 1000 linear betas 1e-4..0.02
///   for beta_min 0.1, beta_max 20); t in [1e-3, 1].
/// - cosine: alpha_t = cos(pi/2 (t + s)/(1 + s)) / cos(pi/2 s/(1 + s)), s = 0.008 (Nichol and
///   Dhariwal); t in [1e-3, 0.9946] (alpha reaches 0 at t = 1, where lambda is -infinity).

#include <string>
#include <vector>

namespace h3d::diffusion {

enum class ScheduleKind { kLinear, kCosine };

/// @brief How a sampler's time grid is spaced between t_max and t_min.
enum class Spacing {
  kTime,    ///< uniform in t
  kLambda,  ///< uniform in the half log-SNR (DPM-Solver's choice for few steps)
};

class Schedule {
 public:
  /// @brief The linear VP schedule (beta_min 0.1, beta_max 20).
  static Schedule linear(double beta_min = 0.1, double beta_max = 20.0);
  /// @brief The cosine VP schedule (s = 0.008).
  static Schedule cosine(double s = 0.008);
  /// @brief "linear" or "cosine". @throws h3d::Error naming the value otherwise.
  static Schedule by_name(const std::string& name);

  ScheduleKind kind() const { return kind_; }
  std::string name() const;
  double t_min() const { return t_min_; }
  double t_max() const { return t_max_; }

  double log_alpha(double t) const;
  double alpha(double t) const;
  double sigma(double t) const;
  /// @brief lambda_t = log(alpha_t / sigma_t), decreasing in t.
  double lambda(double t) const;
  /// @brief The t with lambda(t) = l (exact inverse, both schedules).
  double t_of_lambda(double l) const;
  /// @brief f(t) = d log(alpha_t) / dt.
  double f(double t) const;
  /// @brief g^2(t) = d sigma_t^2 / dt - 2 f(t) sigma_t^2.
  double g2(double t) const;

  /// @brief steps + 1 times from t_max down to t_min (both included), spaced as asked.
  std::vector<double> time_grid(int steps, Spacing spacing) const;

 private:
  Schedule() = default;
  ScheduleKind kind_ = ScheduleKind::kLinear;
  double beta_min_ = 0.1, beta_max_ = 20.0, s_ = 0.008;
  double t_min_ = 1e-3, t_max_ = 1.0;
};

}  // namespace h3d::diffusion
