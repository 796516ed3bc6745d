// Schedules and samplers against closed forms: for Gaussian data x0 ~ N(mu, s^2) the exact data
// predictor E[x0 | x_t] and the exact probability-flow ODE flow are known, so each solver's error
// and its order of convergence can be measured.
#include <gtest/gtest.h>

#include <cmath>

#include "diffusion/sampler.hpp"
#include "diffusion/schedule.hpp"
#include "formats/error.hpp"

namespace h3d::diffusion {
namespace {

using M = Mat<double>;

// Gaussian data with per-row mean and standard deviation.
struct Gauss {
  std::vector<double> mu, s;
  double var_t(std::size_t i, const Schedule& sch, double t) const {
    const double a = sch.alpha(t), g = sch.sigma(t);
    return a * a * s[i] * s[i] + g * g;
  }
  // E[x0 | x_t = x].
  Predictor<double> denoiser(const Schedule& sch) const {
    return [this, &sch](const M& x, double t, M& x0) {
      x0.resize(x.rows(), x.cols());
      const double a = sch.alpha(t);
      for (Eigen::Index i = 0; i < x.rows(); ++i) {
        const double k = a * s[i] * s[i] / var_t(i, sch, t);
        for (Eigen::Index j = 0; j < x.cols(); ++j) x0(i, j) = mu[i] + k * (x(i, j) - a * mu[i]);
      }
    };
  }
  // The exact ODE flow from time t to time u: the standardised value is preserved.
  M flow(const Schedule& sch, const M& x, double t, double u) const {
    M y(x.rows(), x.cols());
    for (Eigen::Index i = 0; i < x.rows(); ++i) {
      const double z = 1 / std::sqrt(var_t(i, sch, t));
      for (Eigen::Index j = 0; j < x.cols(); ++j)
        y(i, j) = sch.alpha(u) * mu[i] +
                  std::sqrt(var_t(i, sch, u)) * (x(i, j) - sch.alpha(t) * mu[i]) * z;
    }
    return y;
  }
};

const Gauss kData{{0.5, -1.0, 2.0}, {0.3, 1.0, 0.05}};

M start(const Schedule& sch, int n, std::uint64_t seed) {
  M x(3, n);
  nn::Rng rng(seed);
  fill_normal(x, rng);
  (void)sch;
  return x;
}

double ode_error(const Schedule& sch, Solver solver, int steps, Spacing spacing) {
  const M x_T = start(sch, 64, 7);
  M x = x_T;
  solve_ode<double>(sch, kData.denoiser(sch), x, {solver, steps, spacing});
  const M exact = kData.flow(sch, x_T, sch.t_max(), sch.t_min());
  return (x - exact).cwiseAbs().maxCoeff();
}

TEST(DiffusionSchedule, AlphaSigmaAndEq2ByFiniteDifferences) {
  for (const Schedule& sch : {Schedule::linear(), Schedule::cosine()}) {
    for (double t : {0.01, 0.2, 0.5, 0.8, 0.95}) {
      const double a = sch.alpha(t), s = sch.sigma(t);
      EXPECT_NEAR(a * a + s * s, 1.0, 1e-14) << sch.name() << " t " << t;
      EXPECT_NEAR(sch.lambda(t), std::log(a / s), 1e-12);
      const double h = 1e-6;
      const double dlog_a = (sch.log_alpha(t + h) - sch.log_alpha(t - h)) / (2 * h);
      const double ds2 = (std::pow(sch.sigma(t + h), 2) - std::pow(sch.sigma(t - h), 2)) / (2 * h);
      EXPECT_NEAR(sch.f(t), dlog_a, 1e-6 * (1 + std::abs(dlog_a))) << sch.name() << " t " << t;
      // Eq. 2 as written: g^2 = d sigma^2/dt - 2 f sigma^2.
      EXPECT_NEAR(sch.g2(t), ds2 - 2 * dlog_a * s * s, 1e-6 * (1 + std::abs(ds2)))
          << sch.name() << " t " << t;
      EXPECT_NEAR(sch.t_of_lambda(sch.lambda(t)), t, 1e-10) << sch.name();
    }
  }
  // The linear schedule's g^2 is beta(t).
  const Schedule lin = Schedule::linear(0.1, 20);
  EXPECT_NEAR(lin.g2(0.5), 0.1 + 0.5 * 19.9, 1e-12);
  // Ends: nearly clean at t_min, nearly pure noise at t_max.
  EXPECT_GT(lin.alpha(lin.t_min()), 0.999);
  EXPECT_LT(lin.alpha(lin.t_max()), 0.01);
  const Schedule cos = Schedule::cosine();
  EXPECT_LT(cos.alpha(cos.t_max()), 0.01);
  EXPECT_GT(cos.alpha(cos.t_min()), 0.99);
}

TEST(DiffusionSchedule, TimeGrids) {
  const Schedule sch = Schedule::linear();
  for (Spacing sp : {Spacing::kTime, Spacing::kLambda}) {
    const auto ts = sch.time_grid(10, sp);
    ASSERT_EQ(ts.size(), 11u);
    EXPECT_EQ(ts.front(), sch.t_max());
    EXPECT_EQ(ts.back(), sch.t_min());
    for (std::size_t i = 1; i < ts.size(); ++i) EXPECT_LT(ts[i], ts[i - 1]);
  }
  const auto tl = sch.time_grid(8, Spacing::kLambda);
  const double h0 = sch.lambda(tl[1]) - sch.lambda(tl[0]);
  for (std::size_t i = 1; i + 1 < tl.size(); ++i)
    EXPECT_NEAR(sch.lambda(tl[i + 1]) - sch.lambda(tl[i]), h0, 1e-9);
  EXPECT_THROW(sch.time_grid(0, Spacing::kTime), Error);
  EXPECT_THROW(Schedule::by_name("quadratic"), Error);
  EXPECT_EQ(Schedule::by_name("cosine").name(), "cosine");
}

TEST(DiffusionSampler, SolversConvergeToTheExactFlow) {
  for (const Schedule& sch : {Schedule::linear(), Schedule::cosine()}) {
    for (Solver sv : {Solver::kDdim, Solver::kEuler, Solver::kHeun, Solver::kDpmSolver2M}) {
      const double e = ode_error(sch, sv, 200, Spacing::kLambda);
      const bool first_order = sv == Solver::kEuler || sv == Solver::kDdim;
      EXPECT_LT(e, first_order ? 6e-2 : 2e-3) << sch.name() << " " << solver_name(sv);
    }
  }
}

TEST(DiffusionSampler, OrdersOfConvergence) {
  // Halving the step: first-order solvers' error halves, second-order ones' quarters.
  const Schedule sch = Schedule::linear();
  auto order = [&](Solver sv, int n) {
    const double e1 = ode_error(sch, sv, n, Spacing::kLambda);
    const double e2 = ode_error(sch, sv, 2 * n, Spacing::kLambda);
    return std::log2(e1 / e2);
  };
  EXPECT_NEAR(order(Solver::kDdim, 40), 1.0, 0.2);
  EXPECT_NEAR(order(Solver::kDpmSolver2M, 40), 2.0, 0.3);
  EXPECT_NEAR(order(Solver::kHeun, 80), 2.0, 0.3);
  EXPECT_NEAR(order(Solver::kEuler, 400), 1.0, 0.25);
  // And at few steps the second-order multistep solver beats DDIM clearly.
  EXPECT_LT(ode_error(sch, Solver::kDpmSolver2M, 10, Spacing::kLambda),
            0.5 * ode_error(sch, Solver::kDdim, 10, Spacing::kLambda));
}

TEST(DiffusionSampler, EvaluationCounts) {
  const Schedule sch = Schedule::linear();
  M x = start(sch, 2, 1);
  EXPECT_EQ(solve_ode<double>(sch, kData.denoiser(sch), x, {Solver::kHeun, 5, Spacing::kTime}), 10);
  EXPECT_EQ(solve_ode<double>(sch, kData.denoiser(sch), x, {Solver::kDpmSolver2M, 5, Spacing::kTime}),
            5);
  EXPECT_THROW(solve_ode<double>(sch, kData.denoiser(sch), x, {Solver::kDdim, 0, Spacing::kTime}),
               Error);
  // A denoiser returning the wrong shape is an error, not memory corruption.
  Predictor<double> bad = [](const M& xin, double, M& x0) { x0 = M::Zero(xin.rows() + 1, 1); };
  EXPECT_THROW(solve_ode<double>(sch, bad, x, {}), Error);
  EXPECT_THROW(solver_by_name("rk45"), Error);
  EXPECT_EQ(solver_by_name("dpm++2m"), Solver::kDpmSolver2M);
}

TEST(DiffusionSampler, ConsistencySamplingWithTheExactConsistencyFunction) {
  // F(x, t) = the exact flow from t to t_min: one step lands on the ODE's end exactly; several
  // steps (noise injected between them) draw from the data distribution.
  for (const Schedule& sch : {Schedule::linear(), Schedule::cosine()}) {
    Predictor<double> F = [&sch](const M& x, double t, M& x0) {
      x0 = kData.flow(sch, x, t, sch.t_min());
    };
    const M x_T = start(sch, 16, 3);
    M x = x_T;
    nn::Rng rng(5);
    consistency_sample<double>(sch, F, x, consistency_times(sch, 1), rng);
    EXPECT_LT((x - kData.flow(sch, x_T, sch.t_max(), sch.t_min())).cwiseAbs().maxCoeff(), 1e-12);

    const int n = 20000;
    for (int steps : {2, 4}) {
      M xs = start(sch, n, 11 + steps);
      consistency_sample<double>(sch, F, xs, consistency_times(sch, steps), rng);
      for (int i = 0; i < 3; ++i) {
        const double mean = xs.row(i).mean();
        const double sd = std::sqrt((xs.row(i).array() - mean).square().mean());
        const double sd_true = std::sqrt(kData.var_t(i, sch, sch.t_min()));
        EXPECT_NEAR(mean, sch.alpha(sch.t_min()) * kData.mu[i], 4 * sd_true / std::sqrt(n))
            << sch.name() << " steps " << steps << " row " << i;
        EXPECT_NEAR(sd, sd_true, 0.03 * sd_true) << sch.name() << " steps " << steps;
      }
    }
  }
  const auto ts = consistency_times(Schedule::linear(), 4);
  ASSERT_EQ(ts.size(), 4u);
  EXPECT_EQ(ts[0], 1.0);
  EXPECT_GT(ts[3], Schedule::linear().t_min());
}

TEST(DiffusionSampler, ClassifierFreeGuidance) {
  Predictor<double> c = [](const M& x, double, M& x0) { x0 = x.array() + 1.0; };
  Predictor<double> u = [](const M& x, double, M& x0) { x0 = 2.0 * x; };
  M x(2, 3);
  x << 1, 2, 3, 4, 5, 6;
  M out;
  guided<double>(c, u, 0.0)(x, 0.5, out);
  EXPECT_TRUE(out.isApprox(2.0 * x));
  guided<double>(c, u, 1.0)(x, 0.5, out);
  EXPECT_TRUE(out.isApprox((x.array() + 1.0).matrix()));
  guided<double>(c, u, 3.0)(x, 0.5, out);
  const M expect = 2.0 * x + 3.0 * ((x.array() + 1.0).matrix() - 2.0 * x);
  EXPECT_LT((out - expect).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(DiffusionSampler, EpsAndX0Conversions) {
  M x0(2, 2), eps(2, 2);
  x0 << 0.3, -1, 2, 0.5;
  eps << 1, 0.2, -0.7, 0.1;
  const double a = 0.8, s = 0.6;
  const M x = a * x0 + s * eps;
  EXPECT_LT((eps_from_x0<double>(x, x0, a, s) - eps).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_LT((x0_from_eps<double>(x, eps, a, s) - x0).cwiseAbs().maxCoeff(), 1e-14);
}

}  // namespace
}  // namespace h3d::diffusion

namespace h3d::diffusion {
namespace {

// A 1-D Gaussian mixture (a bimodal, skewed data distribution) whose exact data predictor is
// known in closed form: E[x0 | x_t] = sum_k r_k(x_t) E[x0 | x_t, k], r_k the posterior of
// component k.
struct Mixture {
  std::vector<double> w{0.3, 0.5, 0.2}, m{-2.0, 0.5, 3.0}, s{0.3, 0.6, 0.2};
  double mean() const {
    double e = 0;
    for (std::size_t k = 0; k < w.size(); ++k) e += w[k] * m[k];
    return e;
  }
  double second() const {
    double e = 0;
    for (std::size_t k = 0; k < w.size(); ++k) e += w[k] * (s[k] * s[k] + m[k] * m[k]);
    return e;
  }
  Predictor<double> denoiser(const Schedule& sch) const {
    return [this, &sch](const M& x, double t, M& x0) {
      const double a = sch.alpha(t), g = sch.sigma(t);
      x0.resize(x.rows(), x.cols());
      for (Eigen::Index j = 0; j < x.cols(); ++j) {
        double num = 0, den = 0, lmax = -1e300;
        double logp[3];
        for (std::size_t k = 0; k < w.size(); ++k) {
          const double v = a * a * s[k] * s[k] + g * g, d = x(0, j) - a * m[k];
          logp[k] = std::log(w[k]) - 0.5 * std::log(v) - 0.5 * d * d / v;
          lmax = std::max(lmax, logp[k]);
        }
        for (std::size_t k = 0; k < w.size(); ++k) {
          const double v = a * a * s[k] * s[k] + g * g, r = std::exp(logp[k] - lmax);
          num += r * (m[k] + a * s[k] * s[k] / v * (x(0, j) - a * m[k]));
          den += r;
        }
        x0(0, j) = num / den;
      }
    };
  }
};

// Moments of samples against the mixture's own at t_min (alpha ~ 1, sigma ~ 0.045 there).
void expect_moments(const M& x, const Schedule& sch, const Mixture& mix, double tol_mean,
                    double tol_var, const std::string& what) {
  const double a = sch.alpha(sch.t_min()), g = sch.sigma(sch.t_min());
  const double mean = a * mix.mean();
  const double var = a * a * (mix.second() - mix.mean() * mix.mean()) + g * g;
  const double sm = x.row(0).mean();
  const double sv = (x.row(0).array() - sm).square().mean();
  EXPECT_NEAR(sm, mean, tol_mean) << what;
  EXPECT_NEAR(sv, var, tol_var * var) << what;
}

M noise(int n, std::uint64_t seed) {
  M x(1, n);
  nn::Rng rng(seed);
  fill_normal(x, rng);
  return x;
}

// Tolerances: 20000 samples give a standard error of the mean of sd / sqrt(n) = 0.015 (sd 2.1)
// and of the variance about 1%; the tolerances are 0.05 (mean) and 4% (variance) for the exact
// (numerically integrated) consistency function, 0.05 and 4% for 50-step DPM-Solver++ 2M and
// Heun, 0.1 and 10% for 50-step DDIM (first order).
TEST(DiffusionSampler, GaussianMixtureMomentsAt1_2_4And50Steps) {
  const Mixture mix;
  const int n = 20000;
  for (const Schedule& sch : {Schedule::linear(), Schedule::cosine()}) {
    const Predictor<double> exact = mix.denoiser(sch);
    // The consistency function: the ODE integrated from t to t_min by 300 DPM-Solver++ steps
    // on the exact data predictor.
    const Predictor<double> F = [&](const M& x, double t, M& x0) {
      x0 = x;
      if (t <= sch.t_min()) return;
      const Schedule* s = &sch;
      // A schedule restricted to [t_min, t]: integrate by hand with the same solver steps.
      const std::vector<double> grid = [&] {
        std::vector<double> g(301);
        const double l0 = s->lambda(t), l1 = s->lambda(s->t_min());
        for (int i = 0; i <= 300; ++i) g[i] = s->t_of_lambda(l0 + (l1 - l0) * i / 300);
        g.back() = s->t_min();
        return g;
      }();
      M d, d_prev;
      for (int i = 0; i < 300; ++i) {
        const double ta = grid[i], tb = grid[i + 1];
        exact(x0, ta, d);
        const double h = s->lambda(tb) - s->lambda(ta);
        const double cx = s->sigma(tb) / s->sigma(ta), c0 = -s->alpha(tb) * std::expm1(-h);
        if (i == 0) {
          x0 = cx * x0 + c0 * d;
        } else {
          const double r = (s->lambda(ta) - s->lambda(grid[i - 1])) / h;
          x0 = cx * x0 + c0 * ((1 + 0.5 / r) * d - 0.5 / r * d_prev);
        }
        d_prev = d;
      }
    };
    for (int steps : {1, 2, 4}) {
      M x = noise(n, 100 + steps);
      nn::Rng rng(7);
      consistency_sample<double>(sch, F, x, consistency_times(sch, steps), rng);
      expect_moments(x, sch, mix, 0.05, 0.04,
                     sch.name() + " consistency, " + std::to_string(steps) + " steps");
    }
    for (Solver sv : {Solver::kDpmSolver2M, Solver::kHeun, Solver::kDdim}) {
      M x = noise(n, 200);
      solve_ode<double>(sch, exact, x, {sv, 50, Spacing::kLambda});
      const bool first = sv == Solver::kDdim;
      expect_moments(x, sch, mix, first ? 0.1 : 0.05, first ? 0.1 : 0.04,
                     sch.name() + " " + solver_name(sv) + ", 50 steps");
    }
  }
}

TEST(DiffusionSampler, DeterministicForASeed) {
  const Mixture mix;
  const Schedule sch = Schedule::linear();
  const Predictor<double> F = mix.denoiser(sch);
  M a = noise(100, 3), b = noise(100, 3);
  nn::Rng r1(9), r2(9);
  consistency_sample<double>(sch, F, a, consistency_times(sch, 4), r1);
  consistency_sample<double>(sch, F, b, consistency_times(sch, 4), r2);
  EXPECT_EQ((a - b).cwiseAbs().maxCoeff(), 0.0);
  M c = noise(100, 4);
  nn::Rng r3(9);
  consistency_sample<double>(sch, F, c, consistency_times(sch, 4), r3);
  EXPECT_GT((a - c).cwiseAbs().maxCoeff(), 0.0);
}

}  // namespace
}  // namespace h3d::diffusion
