#pragma once
/// @file
/// @brief Samplers of the paper's Eq. 3, over any batch of flattened samples (a matrix whose
/// columns are samples, as everywhere in nn/): probability-flow ODE solvers (DDIM, Euler, Heun,
/// DPM-Solver++ 2M), multistep consistency sampling in 1-4 steps, and classifier-free guidance.
///
/// Every sampler takes the model as a data predictor: given x_t and t it returns its estimate of
/// x_0 (a noise predictor eps converts with x0_from_eps; the score is -(x_t - alpha_t x_0) /
/// sigma_t^2). The ODE in t is dx/dt = f(t) x - g^2(t)/2 * score(x, t); DDIM and DPM-Solver++
/// integrate its linear part exactly (exponential integrators in lambda), Euler and Heun step it
/// as it stands.

#include <functional>
#include <string>
#include <vector>

#include "diffusion/schedule.hpp"
#include "nn/nn.hpp"

namespace h3d::diffusion {

template <class S>
using Mat = nn::Mat<S>;

/// @brief A data-prediction model: writes into x0 (resized by the callee to x's shape) the
/// estimate of the clean samples for the noisy batch x at time t (one t for every column).
template <class S>
using Predictor = std::function<void(const Mat<S>& x, double t, Mat<S>& x0)>;

enum class Solver {
  kDdim,         ///< first order, exact in the linear part (= DPM-Solver++ 1)
  kEuler,        ///< first order in t
  kHeun,         ///< second order in t (two model evaluations a step)
  kDpmSolver2M,  ///< DPM-Solver++ 2M: second-order multistep in lambda, one evaluation a step
};
/// @brief "ddim", "euler", "heun", "dpm++2m". @throws h3d::Error naming the value otherwise.
Solver solver_by_name(const std::string& name);
std::string solver_name(Solver s);

struct OdeOptions {
  Solver solver = Solver::kDpmSolver2M;
  int steps = 20;
  Spacing spacing = Spacing::kLambda;
};

/// @brief Integrates the probability-flow ODE from t_max down to t_min: x holds x_{t_max} on entry
/// and x_{t_min} on return. Returns the number of model evaluations.
/// @throws h3d::Error for steps < 1.
template <class S>
int solve_ode(const Schedule& sch, const Predictor<S>& model, Mat<S>& x, const OdeOptions& opt);

/// @brief The times of multistep consistency sampling: `steps` times from t_max down, evenly
/// spaced in t and ending one interval above t_min (1 step: {t_max}).
std::vector<double> consistency_times(const Schedule& sch, int steps);

/// @brief Multistep consistency sampling (the seed's few-step inference): x0 = F(x, times[0]);
/// then for every later time t: x = alpha_t x0 + sigma_t z (z ~ N(0, I) from rng), x0 = F(x, t).
/// x holds x_{t_max} on entry and the final x0 on return. F is a consistency function (maps any
/// point of a trajectory to its origin).
template <class S>
void consistency_sample(const Schedule& sch, const Predictor<S>& consistency_fn, Mat<S>& x,
                        const std::vector<double>& times, nn::Rng& rng);

/// @brief Classifier-free guidance on data predictions: x0 = x0_u + w (x0_c - x0_u) (w = 1 is the
/// conditional model alone, w = 0 the unconditional).
template <class S>
Predictor<S> guided(Predictor<S> conditional, Predictor<S> unconditional, double w);

/// @brief eps = (x - alpha x0) / sigma.
template <class S>
Mat<S> eps_from_x0(const Mat<S>& x, const Mat<S>& x0, double alpha, double sigma);
/// @brief x0 = (x - sigma eps) / alpha.
template <class S>
Mat<S> x0_from_eps(const Mat<S>& x, const Mat<S>& eps, double alpha, double sigma);

/// @brief Fills m with N(0, 1) numbers from rng, column by column (float: Rng::fill_normal over
/// the storage, vectorised; double: Rng::normal).
template <class S>
void fill_normal(Mat<S>& m, nn::Rng& rng);

}  // namespace h3d::diffusion
