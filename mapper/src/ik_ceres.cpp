// The Ceres back end of the IK (Levenberg-Marquardt, the joint limits as a penalty or, optionally,
// Ceres's bounds), and the Jacobians by ceres::Jet through the templated forward kinematics (the
// only translation unit that instantiates the kinematics for Jets). It is the module
// libh3d_ceres.so (ceres_api.hpp; the program's side is ceres_plugin.cpp).

#include <ceres/cost_function.h>
#include <ceres/iteration_callback.h>
#include <ceres/jet.h>
#include <ceres/loss_function.h>
#include <ceres/problem.h>
#include <ceres/solver.h>

#include <algorithm>
#include <cmath>
#include <memory>

#include "formats/error.hpp"
#include "formats/plugin.hpp"
#include "h3d/stamp_ceres.hpp"
#include "mapper/src/ceres_api.hpp"
#include "mapper/src/ik_problem.hpp"
#include "mapper/src/kinematics_impl.hpp"

namespace h3d::mapper::detail {

// ---------------------------------------------------------------------------------------------
// Jacobians by Jets: the group's variables are seeded kStride at a time (several passes for larger
// groups); the other joints are constants.

namespace {
constexpr int kStride = 6;
using Jet = ceres::Jet<double, kStride>;
}  // namespace

namespace {
struct JetState {
  explicit JetState(IkProblem& p) : problem(p), q(p.model().dof()) {}
  IkProblem& problem;
  std::vector<Jet> q;
  FkData<Jet> fk;
  Jet pred[28];
  std::vector<double> r, J;
};

class JetJacobianImpl final : public JetJacobian {
 public:
  explicit JetJacobianImpl(IkProblem& problem);
  double residuals_jacobian(int g, const double* x, double* r, double* J) override;
  double cost_gradient(int g, const double* x, double* grad) override;

 private:
  std::unique_ptr<JetState> impl_;
};
}  // namespace

JetJacobianImpl::JetJacobianImpl(IkProblem& problem) : impl_(std::make_unique<JetState>(problem)) {
  const int n = problem.max_group_dofs();
  std::size_t rows = 0;
  for (const IkGroup& g : problem.groups())
    rows = std::max(rows, static_cast<std::size_t>(g.residuals));
  impl_->r.resize(rows);
  impl_->J.resize(impl_->r.size() * static_cast<std::size_t>(n));
}

double JetJacobianImpl::residuals_jacobian(int g, const double* x, double* r, double* J) {
  JetState& I = *impl_;
  IkProblem& P = I.problem;
  ++P.evaluations;
  P.set_group(g, x);
  const IkGroup& grp = P.groups()[static_cast<std::size_t>(g)];
  const std::size_t n = grp.dofs.size();
  const RobotModel& m = P.model();
  for (std::size_t pass = 0; pass * kStride < n; ++pass) {
    for (std::size_t i = 0; i < I.q.size(); ++i) I.q[i] = Jet(P.q()[static_cast<Eigen::Index>(i)]);
    const std::size_t c0 = pass * kStride, c1 = std::min(n, c0 + kStride);
    for (std::size_t c = c0; c < c1; ++c)
      I.q[static_cast<std::size_t>(grp.dofs[c])].v[static_cast<int>(c - c0)] = 1;
    forward_kinematics(m, I.q.data(), I.fk, P.chain(g));
    robot_spec(m, I.fk, I.pred);
    for (std::size_t li = 0; li < grp.limbs.size(); ++li) {
      const int k = grp.limbs[li];
      Jet r6[6];
      npr_limb_residuals(k, I.pred + 7 * k, P.target() + 7 * k, P.residual_weights(), r6);
      for (std::size_t row = 0; row < 6; ++row) {
        const std::size_t R = 6 * li + row;
        r[R] = r6[row].a;
        for (std::size_t c = c0; c < c1; ++c) J[R * n + c] = r6[row].v[static_cast<int>(c - c0)];
      }
    }
  }
  P.smooth_residuals(g, x, r + 6 * grp.limbs.size(), J + 6 * grp.limbs.size() * n);
  P.collision_residuals(g, x, r, J);  // analytic: the capsules have no templated form
  double c = 0;
  for (int i = 0; i < grp.residuals; ++i) c += r[i] * r[i];
  return c;
}

double JetJacobianImpl::cost_gradient(int g, const double* x, double* grad) {
  JetState& I = *impl_;
  const IkGroup& grp = I.problem.groups()[static_cast<std::size_t>(g)];
  const std::size_t n = grp.dofs.size();
  const double c = residuals_jacobian(g, x, I.r.data(), I.J.data());
  for (std::size_t k = 0; k < n; ++k) {
    double s = 0;
    for (int i = 0; i < grp.residuals; ++i)
      s += I.J[static_cast<std::size_t>(i) * n + k] * I.r[static_cast<std::size_t>(i)];
    grad[k] = 2 * s;
  }
  return c;
}

// ---------------------------------------------------------------------------------------------
// The Ceres back end: one ceres::Problem per group, built once and solved again for every frame
// (its parameter block is a buffer of the back end). Residual blocks per limb: the position (3)
// and the rotation (3, in the linear form of NprResidualWeights, under SoftLOneLoss so that the
// robustified cost is the pseudo-Huber objective), and the smoothness rows. The blocks share one
// evaluation of the group per point (GroupCache).

namespace {

struct GroupCache {
  IkProblem* problem = nullptr;
  JetJacobian* autodiff = nullptr;
  int group = 0;
  std::size_t n = 0, rows = 0;
  std::vector<double> x, r, J;
  bool valid = false, has_jacobian = false;

  void ensure(const double* xin, bool jacobian) {
    if (valid && (has_jacobian || !jacobian) && std::equal(xin, xin + n, x.begin())) return;
    std::copy(xin, xin + n, x.begin());
    if (jacobian) {
      if (autodiff)
        autodiff->residuals_jacobian(group, xin, r.data(), J.data());
      else
        problem->residuals_jacobian(group, xin, r.data(), J.data());
    } else {
      problem->residuals(group, xin, r.data());
    }
    has_jacobian = jacobian;
    valid = true;
  }
};

// The joint limits as a penalty: one residual per joint, kLimitWeight * (q - clamp(q, lo, hi)).
// Ceres's own bounds project each step onto the box, which stalls where several limits are active
// at once (the trust region shrinks to nothing and Ceres reports convergence far from a minimum);
// a quadratic penalty is a least-squares term Levenberg-Marquardt models exactly. The solution
// overshoots an active limit by about gradient / (2 kLimitWeight^2) (~1e-5 rad) and is clamped.
constexpr double kLimitWeight = 1e3;

class LimitCost final : public ceres::CostFunction {
 public:
  LimitCost(std::vector<double> lo, std::vector<double> hi)
      : lo_(std::move(lo)), hi_(std::move(hi)) {
    set_num_residuals(static_cast<int>(lo_.size()));
    mutable_parameter_block_sizes()->push_back(static_cast<int>(lo_.size()));
  }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const std::size_t n = lo_.size();
    const double* x = parameters[0];
    for (std::size_t k = 0; k < n; ++k) {
      const double over = x[k] > hi_[k] ? x[k] - hi_[k] : (x[k] < lo_[k] ? x[k] - lo_[k] : 0.0);
      residuals[k] = kLimitWeight * over;
      if (jacobians && jacobians[0]) {
        for (std::size_t c = 0; c < n; ++c) jacobians[0][k * n + c] = 0;
        jacobians[0][k * n + k] = over != 0 ? kLimitWeight : 0.0;
      }
    }
    return true;
  }

 private:
  std::vector<double> lo_, hi_;
};

// Rows [first, first + count) of a group's residuals.
class RowsCost final : public ceres::CostFunction {
 public:
  RowsCost(GroupCache& cache, int first, int count) : cache_(cache), first_(first) {
    set_num_residuals(count);
    mutable_parameter_block_sizes()->push_back(static_cast<int>(cache.n));
  }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const bool jac = jacobians && jacobians[0];
    cache_.ensure(parameters[0], jac);
    const std::size_t m = static_cast<std::size_t>(num_residuals()), n = cache_.n;
    const std::size_t f = static_cast<std::size_t>(first_);
    std::copy(cache_.r.begin() + static_cast<long>(f), cache_.r.begin() + static_cast<long>(f + m),
              residuals);
    if (jac)
      std::copy(cache_.J.begin() + static_cast<long>(f * n),
                cache_.J.begin() + static_cast<long>((f + m) * n), jacobians[0]);
    return true;
  }

 private:
  GroupCache& cache_;
  int first_;
};

// Stops once the cost (Ceres: half the sum of squares) reaches the target.
class StopAtCost final : public ceres::IterationCallback {
 public:
  explicit StopAtCost(double target) : target_(target) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    return 2 * s.cost <= target_ ? ceres::SOLVER_TERMINATE_SUCCESSFULLY : ceres::SOLVER_CONTINUE;
  }

 private:
  double target_;
};

class CeresBackend final : public IkBackend {
 public:
  explicit CeresBackend(IkProblem& p) : problem_(p), stop_(p.options().target_cost) {
    const IkOptions& o = p.options();
    if (o.derivatives == IkDerivatives::kAutoDiff) autodiff_ = std::make_unique<JetJacobianImpl>(p);
    options_.minimizer_type = ceres::TRUST_REGION;
    options_.trust_region_strategy_type =
        o.algorithm == "DOGLEG" ? ceres::DOGLEG : ceres::LEVENBERG_MARQUARDT;
    options_.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;  // small dense: 5-11 unknowns
    options_.max_num_iterations = o.max_iterations;
    options_.function_tolerance = o.function_tolerance;
    options_.parameter_tolerance = o.parameter_tolerance;
    options_.gradient_tolerance = o.gradient_tolerance;
    options_.logging_type = ceres::SILENT;
    options_.minimizer_progress_to_stdout = false;
    options_.num_threads = 1;
    options_.callbacks.push_back(&stop_);
    std::string why;
    if (!options_.IsValid(&why)) throw Error("invalid Ceres options: " + why);
    ceres::Problem::Options po;
    po.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    p.set_linear_rotation(true);
    const auto& groups = p.groups();
    xs_.resize(groups.size());
    caches_.resize(groups.size());
    for (std::size_t g = 0; g < groups.size(); ++g) {
      const IkGroup& grp = groups[g];
      const std::size_t n = grp.dofs.size();
      xs_[g].assign(n, 0.0);
      GroupCache& c = caches_[g];
      c.problem = &p;
      c.autodiff = autodiff_.get();
      c.group = static_cast<int>(g);
      c.n = n;
      c.rows = static_cast<std::size_t>(grp.residuals);
      c.x.assign(n, 0.0);
      c.r.assign(c.rows, 0.0);
      c.J.assign(c.rows * n, 0.0);
      problems_.push_back(std::make_unique<ceres::Problem>(po));
      ceres::Problem& pr = *problems_.back();
      double* x = xs_[g].data();
      pr.AddParameterBlock(x, static_cast<int>(n));
      for (std::size_t li = 0; li < grp.limbs.size(); ++li) {
        const int row = static_cast<int>(6 * li);
        costs_.push_back(std::make_unique<RowsCost>(c, row, 3));
        pr.AddResidualBlock(costs_.back().get(), nullptr, x);
        const double a = p.residual_weights().loss_scale[static_cast<std::size_t>(grp.limbs[li])];
        costs_.push_back(std::make_unique<RowsCost>(c, row + 3, 3));
        pr.AddResidualBlock(costs_.back().get(), a > 0 ? new ceres::SoftLOneLoss(a) : nullptr, x);
      }
      if (p.smoothing()) {
        costs_.push_back(std::make_unique<RowsCost>(c, static_cast<int>(6 * grp.limbs.size()),
                                                    static_cast<int>(n)));
        pr.AddResidualBlock(costs_.back().get(), nullptr, x);
      }
      if (!grp.collision_pairs.empty()) {
        costs_.push_back(std::make_unique<RowsCost>(c, grp.collision_row,
                                                    static_cast<int>(grp.collision_pairs.size())));
        pr.AddResidualBlock(costs_.back().get(), nullptr, x);
      }
      std::vector<double> lo, hi;
      for (int d : grp.dofs) {
        lo.push_back(p.model().lower()[d]);
        hi.push_back(p.model().upper()[d]);
      }
      if (o.ceres_box_bounds) {
        for (std::size_t k = 0; k < n; ++k) {
          pr.SetParameterLowerBound(x, static_cast<int>(k), lo[k]);
          pr.SetParameterUpperBound(x, static_cast<int>(k), hi[k]);
        }
      } else {
        limits_.push_back(std::make_unique<LimitCost>(lo, hi));
        pr.AddResidualBlock(limits_.back().get(), nullptr, x);
      }
    }
  }

  GroupResult solve(int g, double* x) override {
    const std::size_t gi = static_cast<std::size_t>(g);
    std::vector<double>& xv = xs_[gi];
    GroupCache& cache = caches_[gi];
    std::copy(x, x + xv.size(), xv.begin());
    cache.valid = false;  // a new target or previous frame
    const int evals0 = problem_.evaluations;
    ceres::Solve(options_, problems_[gi].get(), &summary_);
    GroupResult r;
    switch (summary_.termination_type) {
      case ceres::CONVERGENCE:
        r.converged = true, r.message = "convergence";
        break;
      case ceres::USER_SUCCESS:
        r.converged = true, r.message = "target cost";
        break;
      case ceres::NO_CONVERGENCE:
        r.message = "max iterations";
        break;
      default:
        r.message = "failure";
        break;
    }
    const auto& dofs = problem_.groups()[gi].dofs;
    for (std::size_t c = 0; c < xv.size(); ++c) {
      const double lo = problem_.model().lower()[dofs[c]], hi = problem_.model().upper()[dofs[c]];
      x[c] = std::isfinite(xv[c]) ? std::min(std::max(xv[c], lo), hi) : lo;
    }
    r.cost = problem_.cost(g, x);
    r.iterations = summary_.num_successful_steps + summary_.num_unsuccessful_steps;
    r.evaluations = problem_.evaluations - evals0;
    return r;
  }

 private:
  IkProblem& problem_;
  std::unique_ptr<JetJacobian> autodiff_;
  StopAtCost stop_;
  ceres::Solver::Options options_;
  ceres::Solver::Summary summary_;
  std::vector<std::vector<double>> xs_;
  std::vector<GroupCache> caches_;
  std::vector<std::unique_ptr<RowsCost>> costs_;
  std::vector<std::unique_ptr<LimitCost>> limits_;
  std::vector<std::unique_ptr<ceres::Problem>> problems_;
};

std::unique_ptr<IkBackend> make_backend(IkProblem& problem) {
  return std::make_unique<CeresBackend>(problem);
}

std::unique_ptr<JetJacobian> make_jet_jacobian(IkProblem& problem) {
  return std::make_unique<JetJacobianImpl>(problem);
}

const CeresApi kApi{make_backend, make_jet_jacobian};

}  // namespace
}  // namespace h3d::mapper::detail

H3D_DEFINE_MODULE("ceres", H3D_STAMP_CERES, &h3d::mapper::detail::kApi)
