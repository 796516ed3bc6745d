#include "diffusion/schedule.hpp"

#include <cmath>

#include "formats/error.hpp"

namespace h3d::diffusion {
namespace {
constexpr double kPi = 3.14159265358979323846;
}

Schedule Schedule::linear(double beta_min, double beta_max) {
  if (!(beta_min > 0) || !(beta_max > beta_min))
    throw Error("linear schedule: need 0 < beta_min < beta_max");
  Schedule s;
  s.kind_ = ScheduleKind::kLinear;
  s.beta_min_ = beta_min;
  s.beta_max_ = beta_max;
  s.t_min_ = 1e-3;
  s.t_max_ = 1.0;
  return s;
}

Schedule Schedule::cosine(double cs) {
  if (!(cs > 0) || !(cs < 1)) throw Error("cosine schedule: need 0 < s < 1");
  Schedule s;
  s.kind_ = ScheduleKind::kCosine;
  s.s_ = cs;
  s.t_min_ = 1e-3;
  s.t_max_ = 0.9946;
  return s;
}

Schedule Schedule::by_name(const std::string& name) {
  if (name == "linear") return linear();
  if (name == "cosine") return cosine();
  throw Error("unknown noise schedule '" + name + "' (linear or cosine)");
}

std::string Schedule::name() const { return kind_ == ScheduleKind::kLinear ? "linear" : "cosine"; }

double Schedule::log_alpha(double t) const {
  if (kind_ == ScheduleKind::kLinear)
    return -0.25 * t * t * (beta_max_ - beta_min_) - 0.5 * t * beta_min_;
  const double a0 = std::log(std::cos(0.5 * kPi * s_ / (1 + s_)));
  return std::log(std::cos(0.5 * kPi * (t + s_) / (1 + s_))) - a0;
}

double Schedule::alpha(double t) const { return std::exp(log_alpha(t)); }

double Schedule::sigma(double t) const {
  // sqrt(1 - alpha^2) without cancellation near t = 0.
  return std::sqrt(-std::expm1(2 * log_alpha(t)));
}

double Schedule::lambda(double t) const {
  const double la = log_alpha(t);
  return la - 0.5 * std::log(-std::expm1(2 * la));
}

double Schedule::t_of_lambda(double l) const {
  // alpha^2 = 1 / (1 + exp(-2 l)): log alpha = -softplus(-2 l) / 2.
  const double x = -2 * l;
  const double softplus = x > 30 ? x + std::log1p(std::exp(-x)) : std::log1p(std::exp(x));
  const double la = -0.5 * softplus;
  if (kind_ == ScheduleKind::kLinear) {
    // (b1 - b0)/4 t^2 + b0/2 t + la = 0, the positive root, written stably.
    const double a = 0.25 * (beta_max_ - beta_min_), b = 0.5 * beta_min_;
    return -2 * la / (b + std::sqrt(b * b - 4 * a * la));
  }
  const double c0 = std::cos(0.5 * kPi * s_ / (1 + s_));
  return 2 * (1 + s_) / kPi * std::acos(std::exp(la) * c0) - s_;
}

double Schedule::f(double t) const {
  if (kind_ == ScheduleKind::kLinear) return -0.5 * (beta_min_ + t * (beta_max_ - beta_min_));
  const double k = 0.5 * kPi / (1 + s_);
  return -k * std::tan(k * (t + s_));
}

double Schedule::g2(double t) const {
  // d sigma^2/dt = d(1 - alpha^2)/dt = -2 f alpha^2, so g^2 = -2 f alpha^2 - 2 f sigma^2 = -2 f.
  return -2 * f(t);
}

std::vector<double> Schedule::time_grid(int steps, Spacing spacing) const {
  if (steps < 1) throw Error("a time grid needs at least 1 step");
  std::vector<double> ts(static_cast<std::size_t>(steps) + 1);
  if (spacing == Spacing::kTime) {
    for (int i = 0; i <= steps; ++i) ts[i] = t_max_ + (t_min_ - t_max_) * i / steps;
  } else {
    const double l0 = lambda(t_max_), l1 = lambda(t_min_);
    for (int i = 0; i <= steps; ++i) ts[i] = t_of_lambda(l0 + (l1 - l0) * i / steps);
  }
  ts.front() = t_max_;
  ts.back() = t_min_;
  return ts;
}

}  // namespace h3d::diffusion
