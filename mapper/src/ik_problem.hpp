#pragma once
// Internal: the IK problem of one frame (targets, groups of limbs, residuals with analytic
// Jacobians) shared by the NLopt and Ceres back ends, and the back-end interface. Tests include it
// to check the derivatives.

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "mapper/collision.hpp"
#include "mapper/ik.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/npr.hpp"

namespace h3d::mapper::detail {

// A moving joint that moves a limb's frame relative to the base frame: d(value)/d(q[dof]) = coeff
// (the mimic scale, negated for joints above the base link).
struct ChainJoint {
  int joint = -1;
  int dof = -1;
  double coeff = 0;
  bool prismatic = false;
};

struct LimbChain {
  int link = -1;
  Eigen::Vector3d offset{0, 0, 0};  // end point in the link frame, m
  double length = 1;                // m
  std::vector<ChainJoint> joints;
};

// Limbs that share no joint with the limbs of another group, and the joints that move them.
struct IkGroup {
  std::vector<int> limbs;
  std::vector<int> dofs;
  std::vector<int> collision_pairs;  // capsule pairs (SelfCollision::capsule_pairs()) it owns
  std::vector<int> moving_capsules;  // capsules whose links its joints move
  int residuals = 0;      // 6 per limb (+ one per dof with the smoothness term, + one per pair)
  int collision_row = 0;  // first collision row
};

class IkProblem {
 public:
  IkProblem(const RobotModel& model, const IkOptions& options);

  const RobotModel& model() const { return model_; }
  const IkOptions& options() const { return options_; }
  const std::vector<IkGroup>& groups() const { return groups_; }
  const std::vector<LimbChain>& chains() const { return chains_; }
  const NprResidualWeights& weights() const { return weights_; }
  // The residual form of residuals() and residuals_jacobian() (and the Jet Jacobians): smooth by
  // default; linear for a solver that applies the pseudo-Huber as its robust loss (Ceres).
  // cost() and cost_gradient() are always the objective itself.
  void set_linear_rotation(bool linear);
  const NprResidualWeights& residual_weights() const { return residual_weights_; }
  int max_group_dofs() const { return max_dofs_; }
  // The joints group g's limbs depend on (the restricted forward kinematics' chain).
  const std::vector<int>& chain(int g) const { return group_chain_[static_cast<std::size_t>(g)]; }

  // The frame's target (normalised quaternions) and previous solution (nullptr = none).
  // @throws h3d::Error on a non-finite target or a zero quaternion.
  void set_target(const double* spec28);
  void set_previous(const double* q_prev);
  const double* target() const { return target_; }
  const double* previous() const { return has_prev_ ? prev_.data() : nullptr; }
  bool smoothing() const { return smooth_rows_; }
  double smooth_sqrt() const { return smooth_sqrt_; }

  // The full working angle vector: a group's evaluation writes its variables into it, the other
  // entries stay.
  Eigen::VectorXd& q() { return q_; }
  void set_group(int g, const double* x);  // x into q()
  void get_group(int g, double* x) const;  // q() into x

  // Evaluations of group g at its variables x (also written into q()). Return the cost sum r^2.
  double cost(int g, const double* x);
  double cost_gradient(int g, const double* x, double* grad);  // grad = d cost / d x
  double residuals(int g, const double* x, double* r);
  // J row-major, residuals x dofs.
  double residuals_jacobian(int g, const double* x, double* r, double* J);

  // Smoothness rows of group g (after the 6-per-limb rows), for back ends that compute the limb
  // rows themselves.
  void smooth_residuals(int g, const double* x, double* r, double* J) const;

  // Self-collision. The frames of the links that group g does not move are taken from q() at the
  // first evaluation of g after set_target() or begin_group(); call begin_group() after changing
  // q() entries of other groups otherwise.
  const SelfCollision* collision() const { return collision_.get(); }
  void begin_group(int g);
  // Collision rows of group g at x (for back ends that compute the limb rows themselves): its own
  // forward kinematics; r and J (rows x dofs, row-major) at the group's collision rows.
  void collision_residuals(int g, const double* x, double* r, double* J);
  // Smallest signed distance (m) over the checked pairs at the full angle vector q (+inf without
  // the collision term).
  double min_distance(const double* q);

  // Counters of evaluations since reset_counters().
  int evaluations = 0;

 private:
  void limb_rows(int g, const double* pred28, const NprResidualWeights& w, double* r) const;
  // The collision term of group g with fk_ computed at its variables: adds the penalty to *cost,
  // its gradient to grad (dofs), or writes rows r and their Jacobian J (rows x dofs). Each
  // pointer may be null.
  void collision_terms(int g, double* cost, double* grad, double* r, double* J);
  void prepare_collision(int g);

  const RobotModel& model_;
  IkOptions options_;
  NprResidualWeights weights_, residual_weights_;
  std::vector<LimbChain> chains_;
  std::vector<IkGroup> groups_;
  std::vector<std::vector<int>> col_of_dof_;  // per group: dof -> column or -1
  std::vector<std::vector<int>> group_chain_;
  int max_dofs_ = 0;
  bool smooth_rows_ = false;
  double smooth_sqrt_ = 0;

  double target_[28] = {};
  Eigen::VectorXd prev_;
  bool has_prev_ = false;

  Eigen::VectorXd q_;
  FkData<double> fk_;
  double pred_[28] = {};

  std::unique_ptr<SelfCollision> collision_;
  std::unique_ptr<SelfCollision> checker_;      // measures contacts when collision_ is off
  double collision_sqrt_ = 0;                   // sqrt(weight)
  int prepared_group_ = -1;                     // the group whose fixed capsules are cached
  std::vector<Eigen::Vector3d> cap_a_, cap_b_;  // capsule end points, root frame
  std::vector<double> bound_;                   // bounding sphere radii about the midpoints
  FkData<double> fk_all_;
};

// Jacobians by ceres::Jet through the templated kinematics (defined in ik_ceres.cpp).
class AutoDiffJacobian {
 public:
  explicit AutoDiffJacobian(IkProblem& problem);
  ~AutoDiffJacobian();
  double residuals_jacobian(int g, const double* x, double* r, double* J);
  double cost_gradient(int g, const double* x, double* grad);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// One solve of group g from x (in: start, out: result within the limits).
struct GroupResult {
  bool converged = false;
  int iterations = 0;
  int evaluations = 0;
  double cost = 0;
  const char* message = "";
};

class IkBackend {
 public:
  virtual ~IkBackend() = default;
  virtual GroupResult solve(int g, double* x) = 0;
};

std::unique_ptr<IkBackend> make_nlopt_backend(IkProblem& problem);
std::unique_ptr<IkBackend> make_ceres_backend(IkProblem& problem);

}  // namespace h3d::mapper::detail
