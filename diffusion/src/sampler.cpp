#include "diffusion/sampler.hpp"

#include <cmath>
#include <type_traits>

#include "formats/error.hpp"

namespace h3d::diffusion {

Solver solver_by_name(const std::string& name) {
  if (name == "ddim") return Solver::kDdim;
  if (name == "euler") return Solver::kEuler;
  if (name == "heun") return Solver::kHeun;
  if (name == "dpm++2m" || name == "dpmpp2m") return Solver::kDpmSolver2M;
  throw Error("unknown solver '" + name + "' (ddim, euler, heun or dpm++2m)");
}

std::string solver_name(Solver s) {
  switch (s) {
    case Solver::kDdim: return "ddim";
    case Solver::kEuler: return "euler";
    case Solver::kHeun: return "heun";
    case Solver::kDpmSolver2M: return "dpm++2m";
  }
  return "?";
}

namespace {

// The ODE's right-hand side dx/dt = f x - g^2/2 score, score = -(x - alpha x0) / sigma^2.
template <class S>
void drift(const Schedule& sch, const Mat<S>& x, const Mat<S>& x0, double t, Mat<S>& out) {
  const double a = sch.alpha(t), s = sch.sigma(t);
  const S c_x = static_cast<S>(sch.f(t) + 0.5 * sch.g2(t) / (s * s));
  const S c_0 = static_cast<S>(-0.5 * sch.g2(t) * a / (s * s));
  out = c_x * x + c_0 * x0;
}

template <class S>
void check_shape(const Mat<S>& x, const Mat<S>& x0) {
  if (x0.rows() != x.rows() || x0.cols() != x.cols())
    throw Error("denoiser returned " + std::to_string(x0.rows()) + " x " +
                std::to_string(x0.cols()) + " for a batch of " + std::to_string(x.rows()) +
                " x " + std::to_string(x.cols()));
}

}  // namespace

template <class S>
int solve_ode(const Schedule& sch, const Predictor<S>& model, Mat<S>& x, const OdeOptions& opt) {
  if (opt.steps < 1) throw Error("an ODE solver needs at least 1 step");
  const std::vector<double> ts = sch.time_grid(opt.steps, opt.spacing);
  int evals = 0;
  Mat<S> x0, x0_prev, d1, d2, xp;
  auto eval = [&](const Mat<S>& xin, double t, Mat<S>& out) {
    model(xin, t, out);
    check_shape(xin, out);
    ++evals;
  };
  for (int i = 0; i < opt.steps; ++i) {
    const double t = ts[i], s = ts[i + 1];
    switch (opt.solver) {
      case Solver::kDdim: {
        eval(x, t, x0);
        const S cx = static_cast<S>(sch.sigma(s) / sch.sigma(t));
        const S c0 = static_cast<S>(sch.alpha(s) - sch.alpha(t) * sch.sigma(s) / sch.sigma(t));
        x = cx * x + c0 * x0;
        break;
      }
      case Solver::kEuler: {
        eval(x, t, x0);
        drift(sch, x, x0, t, d1);
        x += static_cast<S>(s - t) * d1;
        break;
      }
      case Solver::kHeun: {
        eval(x, t, x0);
        drift(sch, x, x0, t, d1);
        xp = x + static_cast<S>(s - t) * d1;
        eval(xp, s, x0);
        drift(sch, xp, x0, s, d2);
        x += static_cast<S>(0.5 * (s - t)) * (d1 + d2);
        break;
      }
      case Solver::kDpmSolver2M: {
        eval(x, t, x0);
        const double h = sch.lambda(s) - sch.lambda(t);
        const S cx = static_cast<S>(sch.sigma(s) / sch.sigma(t));
        const S c0 = static_cast<S>(-sch.alpha(s) * std::expm1(-h));
        if (i == 0) {
          x = cx * x + c0 * x0;
        } else {
          const double h_prev = sch.lambda(t) - sch.lambda(ts[i - 1]);
          const double r = h_prev / h;
          const S w0 = static_cast<S>(1 + 0.5 / r), w1 = static_cast<S>(-0.5 / r);
          x = cx * x + c0 * (w0 * x0 + w1 * x0_prev);
        }
        x0_prev.swap(x0);
        break;
      }
    }
  }
  return evals;
}

std::vector<double> consistency_times(const Schedule& sch, int steps) {
  if (steps < 1) throw Error("consistency sampling needs at least 1 step");
  std::vector<double> ts(static_cast<std::size_t>(steps));
  for (int i = 0; i < steps; ++i)
    ts[i] = sch.t_max() + (sch.t_min() - sch.t_max()) * i / steps;
  return ts;
}

template <class S>
void fill_normal(Mat<S>& m, nn::Rng& rng) {
  if constexpr (std::is_same_v<S, float>) {
    rng.fill_normal(m.data(), static_cast<std::size_t>(m.size()));  // (vectorised)
  } else {
    for (Eigen::Index j = 0; j < m.cols(); ++j)
      for (Eigen::Index i = 0; i < m.rows(); ++i) m(i, j) = static_cast<S>(rng.normal());
  }
}

template <class S>
void consistency_sample(const Schedule& sch, const Predictor<S>& consistency_fn, Mat<S>& x,
                        const std::vector<double>& times, nn::Rng& rng) {
  if (times.empty()) throw Error("consistency sampling needs at least 1 time");
  Mat<S> x0, z(x.rows(), x.cols());
  consistency_fn(x, times[0], x0);
  check_shape(x, x0);
  for (std::size_t k = 1; k < times.size(); ++k) {
    const double t = times[k];
    fill_normal(z, rng);
    x = static_cast<S>(sch.alpha(t)) * x0 + static_cast<S>(sch.sigma(t)) * z;
    consistency_fn(x, t, x0);
    check_shape(x, x0);
  }
  x = x0;
}

template <class S>
Predictor<S> guided(Predictor<S> conditional, Predictor<S> unconditional, double w) {
  return [c = std::move(conditional), u = std::move(unconditional), w](const Mat<S>& x, double t,
                                                                       Mat<S>& x0) {
    if (w == 1.0) {
      c(x, t, x0);
      return;
    }
    Mat<S> xu;
    c(x, t, x0);
    check_shape(x, x0);
    u(x, t, xu);
    check_shape(x, xu);
    x0 = xu + static_cast<S>(w) * (x0 - xu);
  };
}

template <class S>
Mat<S> eps_from_x0(const Mat<S>& x, const Mat<S>& x0, double alpha, double sigma) {
  return (x - static_cast<S>(alpha) * x0) / static_cast<S>(sigma);
}

template <class S>
Mat<S> x0_from_eps(const Mat<S>& x, const Mat<S>& eps, double alpha, double sigma) {
  return (x - static_cast<S>(sigma) * eps) / static_cast<S>(alpha);
}

#define H3D_INSTANTIATE(S)                                                                        \
  template int solve_ode<S>(const Schedule&, const Predictor<S>&, Mat<S>&, const OdeOptions&);   \
  template void consistency_sample<S>(const Schedule&, const Predictor<S>&, Mat<S>&,             \
                                      const std::vector<double>&, nn::Rng&);                    \
  template Predictor<S> guided<S>(Predictor<S>, Predictor<S>, double);                             \
  template Mat<S> eps_from_x0<S>(const Mat<S>&, const Mat<S>&, double, double);                 \
  template Mat<S> x0_from_eps<S>(const Mat<S>&, const Mat<S>&, double, double);                 \
  template void fill_normal<S>(Mat<S>&, nn::Rng&);
H3D_INSTANTIATE(float)
H3D_INSTANTIATE(double)
#undef H3D_INSTANTIATE

}  // namespace h3d::diffusion
