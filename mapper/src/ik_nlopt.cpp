// The NLopt back end of the IK: one nlopt::opt per group, built once per solver (thread) and reused
// for every frame; gradients analytic (IkProblem::cost_gradient) or by Jets (AutoDiffJacobian).

#include <nlopt.hpp>

#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>

#include "formats/error.hpp"
#include "mapper/src/ik_problem.hpp"

namespace h3d::mapper::detail {
namespace {

nlopt::algorithm nlopt_algorithm(const std::string& name) {
  if (name.empty() || name == "LD_LBFGS") return nlopt::LD_LBFGS;
  if (name == "LD_SLSQP") return nlopt::LD_SLSQP;
  if (name == "LD_TNEWTON_PRECOND_RESTART") return nlopt::LD_TNEWTON_PRECOND_RESTART;
  if (name == "LD_VAR2") return nlopt::LD_VAR2;
  if (name == "LN_BOBYQA") return nlopt::LN_BOBYQA;
  if (name == "LN_COBYLA") return nlopt::LN_COBYLA;
  if (name == "LN_NELDERMEAD") return nlopt::LN_NELDERMEAD;
  if (name == "LN_SBPLX") return nlopt::LN_SBPLX;
  throw Error("unknown NLopt algorithm '" + name + "'");
}

struct Context {
  IkProblem* problem = nullptr;
  AutoDiffJacobian* autodiff = nullptr;
  int group = 0;
};

double objective(unsigned, const double* x, double* grad, void* data) {
  Context& c = *static_cast<Context*>(data);
  if (!grad) return c.problem->cost(c.group, x);
  if (c.autodiff) return c.autodiff->cost_gradient(c.group, x, grad);
  return c.problem->cost_gradient(c.group, x, grad);
}

const char* result_message(nlopt::result r) {
  switch (r) {
    case nlopt::SUCCESS:
      return "success";
    case nlopt::STOPVAL_REACHED:
      return "target cost";
    case nlopt::FTOL_REACHED:
      return "ftol reached";
    case nlopt::XTOL_REACHED:
      return "xtol reached";
    case nlopt::MAXEVAL_REACHED:
      return "maxeval reached";
    case nlopt::MAXTIME_REACHED:
      return "maxtime reached";
    default:
      return "failure";
  }
}

class NloptBackend final : public IkBackend {
 public:
  explicit NloptBackend(IkProblem& p) : problem_(p) {
    const IkOptions& o = p.options();
    const nlopt::algorithm alg = nlopt_algorithm(o.algorithm);
    if (o.derivatives == IkDerivatives::kAutoDiff)
      autodiff_ = std::make_unique<AutoDiffJacobian>(p);
    const auto& groups = p.groups();
    contexts_.resize(groups.size());
    xs_.resize(groups.size());
    opts_.reserve(groups.size());
    for (std::size_t g = 0; g < groups.size(); ++g) {
      const auto& dofs = groups[g].dofs;
      const unsigned n = static_cast<unsigned>(dofs.size());
      opts_.emplace_back(alg, n);
      nlopt::opt& opt = opts_.back();
      contexts_[g] = {&p, autodiff_.get(), static_cast<int>(g)};
      opt.set_min_objective(objective, &contexts_[g]);
      std::vector<double> lo(n), hi(n);
      for (unsigned c = 0; c < n; ++c) {
        lo[c] = p.model().lower()[dofs[c]];
        hi[c] = p.model().upper()[dofs[c]];
      }
      opt.set_lower_bounds(lo);
      opt.set_upper_bounds(hi);
      opt.set_ftol_rel(o.function_tolerance);
      opt.set_xtol_rel(o.parameter_tolerance);
      opt.set_maxeval(o.max_iterations);
      opt.set_stopval(o.target_cost);
      xs_[g].resize(n);
    }
  }

  GroupResult solve(int g, double* x) override {
    const std::size_t gi = static_cast<std::size_t>(g);
    std::vector<double>& xv = xs_[gi];
    std::copy(x, x + xv.size(), xv.begin());
    GroupResult r;
    const int evals0 = problem_.evaluations;
    double f = 0;
    try {
      const nlopt::result res = opts_[gi].optimize(xv, f);
      r.converged = res > 0 && res != nlopt::MAXEVAL_REACHED && res != nlopt::MAXTIME_REACHED;
      r.message = result_message(res);
    } catch (const nlopt::roundoff_limited&) {
      // NLopt's own note: the result is usually still useful; x holds it.
      r.converged = true;
      r.message = "roundoff limited";
    } catch (const std::exception&) {
      r.converged = false;
      r.message = "failure";
    }
    const auto& dofs = problem_.groups()[gi].dofs;
    for (std::size_t c = 0; c < xv.size(); ++c) {
      const double lo = problem_.model().lower()[dofs[c]], hi = problem_.model().upper()[dofs[c]];
      x[c] = std::isfinite(xv[c]) ? std::min(std::max(xv[c], lo), hi) : lo;
    }
    r.cost = problem_.cost(g, x);
    r.evaluations = problem_.evaluations - evals0;
    r.iterations = opts_[gi].get_numevals();
    return r;
  }

 private:
  IkProblem& problem_;
  std::unique_ptr<AutoDiffJacobian> autodiff_;
  std::vector<Context> contexts_;
  std::vector<nlopt::opt> opts_;
  std::vector<std::vector<double>> xs_;
};

}  // namespace

std::unique_ptr<IkBackend> make_nlopt_backend(IkProblem& problem) {
  return std::make_unique<NloptBackend>(problem);
}

}  // namespace h3d::mapper::detail
