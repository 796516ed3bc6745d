// The program's side of the module libh3d_ceres.so: make_ceres_backend() and AutoDiffJacobian
// (ik_problem.hpp) load it on first use.

#include "formats/plugin.hpp"
#include "h3d/stamp_ceres.hpp"
#include "mapper/src/ceres_api.hpp"

namespace h3d::mapper::detail {
namespace {
const CeresApi& api() {
  return plugin::load_api<CeresApi>("ceres", H3D_STAMP_CERES);
}
}  // namespace

struct AutoDiffJacobian::Impl {
  std::unique_ptr<JetJacobian> jets;
};

AutoDiffJacobian::AutoDiffJacobian(IkProblem& problem)
    : impl_(std::make_unique<Impl>(Impl{api().make_jet_jacobian(problem)})) {}
AutoDiffJacobian::~AutoDiffJacobian() = default;

double AutoDiffJacobian::residuals_jacobian(int g, const double* x, double* r, double* J) {
  return impl_->jets->residuals_jacobian(g, x, r, J);
}

double AutoDiffJacobian::cost_gradient(int g, const double* x, double* grad) {
  return impl_->jets->cost_gradient(g, x, grad);
}

std::unique_ptr<IkBackend> make_ceres_backend(IkProblem& problem) {
  return api().make_backend(problem);
}

}  // namespace h3d::mapper::detail
