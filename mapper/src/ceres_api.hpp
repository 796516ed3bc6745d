#pragma once
// Internal: the function table of the module libh3d_ceres.so (ik_ceres.cpp): the Ceres back end
// and the Jacobians by ceres::Jet, so that the program links no Ceres, glog or SuiteSparse. The
// module calls the program's IkProblem (ik_solver.cpp); programs that link h3d_mapper export the
// h3d:: symbols for it (cmake/host_exports.list).

#include <memory>

#include "mapper/src/ik_problem.hpp"

namespace h3d::mapper::detail {

// What AutoDiffJacobian forwards to.
class JetJacobian {
 public:
  virtual ~JetJacobian() = default;
  virtual double residuals_jacobian(int g, const double* x, double* r, double* J) = 0;
  virtual double cost_gradient(int g, const double* x, double* grad) = 0;
};

struct CeresApi {
  std::unique_ptr<IkBackend> (*make_backend)(IkProblem& problem);
  std::unique_ptr<JetJacobian> (*make_jet_jacobian)(IkProblem& problem);
};

}  // namespace h3d::mapper::detail
