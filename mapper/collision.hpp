#pragma once
/// @file
/// @brief Self-collision of a robot's collision primitives, approximated by capsules: the signed
/// distances the reports measure (validate/metrics.hpp) and the smooth penalty, with its analytic
/// gradient, that the IK (ik.hpp) and the angle network's training (train.hpp) minimise, so that
/// what is avoided is exactly what is measured.
///
/// The penalty of one capsule pair at signed distance d (m), m the margin and x = (m - d) / m, is
/// 0 for d >= m, w x^3 up to contact (x = 1), and w (3 x - 2) in contact: zero with its first and
/// second derivatives at the margin (no kink in the curvature there for L-BFGS to trip over: with
/// x^2 it needed 4x the unconverged frames), w at contact, C1 everywhere, and a slope of 3 w / m
/// per metre from contact on, far above the NPR's pull on a limb, so that minimisers settle inside
/// the margin but outside contact. Linear in contact rather than quadratic, so that a target deep
/// inside the body (a hand through the torso) pushes the angles out as hard as a graze, and does
/// not swamp the rest of an objective (the network's loss over a batch). Each capsule pair of a
/// checked link pair counts.

#include <Eigen/Core>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "mapper/kinematics.hpp"
#include "mapper/robot_model.hpp"

namespace h3d::mapper {

/// @brief A capsule (segment a-b swept by a sphere of radius r) in its link's frame.
struct Capsule {
  int link = -1;
  Eigen::Vector3d a{0, 0, 0}, b{0, 0, 0};  ///< m, link frame
  double radius = 0;                       ///< m
};

/// @brief Signed distance (m) between two capsules in a common frame: < 0 when they overlap
/// (then minus the penetration depth).
double capsule_distance(const Eigen::Vector3d& a0, const Eigen::Vector3d& a1, double r0,
                        const Eigen::Vector3d& b0, const Eigen::Vector3d& b1, double r1);

/// @brief capsule_distance() and the closest points of the two segments (pa on a0-a1, pb on
/// b0-b1): distance = |pa - pb| - r0 - r1.
double capsule_closest(const Eigen::Vector3d& a0, const Eigen::Vector3d& a1, double r0,
                       const Eigen::Vector3d& b0, const Eigen::Vector3d& b1, double r1,
                       Eigen::Vector3d& pa, Eigen::Vector3d& pb);

/// @brief Weight and margin of the self-collision penalty (see the file comment).
struct CollisionPenalty {
  double weight = 10;       ///< penalty at contact, in NPR units (0 = off)
  double margin_m = 0.005;  ///< m: pairs closer than this are pushed apart
  /// @brief On false, *why (when given) says what is wrong.
  bool IsValid(std::string* why) const;
};

/// @brief Self-collision of a robot's collision primitives, approximated by capsules: a sphere is
/// a capsule of zero length; a cylinder (radius r, length L) the capsule of radius r whose
/// rounded ends stay within its length (segment L - 2r); a box rows of capsules along its
/// longest side, of radius half its thinnest side, spread over its middle side (the foot's 160 x
/// 90 x 35 mm: 3 capsules of radius 17.5 mm); meshes are skipped. Checked: every pair of links
/// with primitives, except links joined by one joint and pairs closer than `exclude_m` at the
/// default pose or at the zero pose. Immutable; thread-safe.
class SelfCollision {
 public:
  /// @brief One pair of links.
  struct Pair {
    int link_a = -1, link_b = -1;
    std::string name;    ///< "LForeArm-torso"
    std::string reason;  ///< for excluded pairs: "adjacent", "in contact at the default pose", ...
  };
  /// @brief Two capsules of a checked pair of links.
  struct CapsulePair {
    int a = -1, b = -1;  ///< capsule indices (capsules()), a on pairs()[pair].link_a
    int pair = -1;       ///< index into pairs()
  };
  /// @brief A joint that moves a link relative to the root: d(joint value)/d(q[dof]) = coeff.
  struct ChainDof {
    int joint = -1, dof = -1;
    double coeff = 0;
    bool prismatic = false;
  };

  /// @brief Builds the capsules and the pairs. @param exclude_m see MetricsOptions.
  explicit SelfCollision(const RobotModel& model, double exclude_m = 0.001);

  const RobotModel& model() const { return *model_; }
  const std::vector<Capsule>& capsules() const { return capsules_; }
  /// @brief The pairs that are checked.
  const std::vector<Pair>& pairs() const { return pairs_; }
  /// @brief The pairs that are not, with the reason.
  const std::vector<Pair>& excluded() const { return excluded_; }
  /// @brief Every capsule pair of the checked pairs.
  const std::vector<CapsulePair>& capsule_pairs() const { return capsule_pairs_; }
  /// @brief The controlled joints that move a link relative to the root link.
  const std::vector<ChainDof>& chain(int link) const {
    return chains_[static_cast<std::size_t>(link)];
  }

  /// @brief Signed distance (m) of each checked pair (the minimum over their capsules) for
  /// computed link frames (FkData::X_BL). @param d out: pairs().size() values.
  /// @param exact_below only distances below this are needed exactly: a pair whose bounding
  /// spheres show it cannot come closer is written as +inf without its capsules' distances (the
  /// reports ask for contacts only; the default computes every pair).
  void distances(const FkData<double>& fk, double* d,
                 double exact_below = std::numeric_limits<double>::infinity()) const;

  /// @brief The smallest signed distance (m) over the checked pairs, exactly as the minimum of
  /// distances(), at a fraction of its cost: link pairs, and their capsule pairs, are visited
  /// closest-at-the-default-pose first and skipped when spheres around them are farther apart than
  /// the smallest distance found so far. +inf without pairs.
  /// @param below only a minimum below this is needed exactly: pairs that cannot come closer are
  /// skipped from the start, and `below` is returned when none does (the true minimum is then at
  /// least that). With the larger of a clip's running minimum and 0, the clip's minimum and its
  /// frames in contact stay exact.
  double min_distance(const FkData<double>& fk,
                      double below = std::numeric_limits<double>::infinity()) const;

  /// @brief min_distance(fk, below) of n <= 8 frames at once (out[0..n)), their link frames in
  /// lanes: link l's X_BL at frames + 96 l, its 9 rotation entries (row-major) and 3 position
  /// entries each as 8 doubles, one per frame (the layout of the network mapper's block forward
  /// kinematics). Faster than frame by frame where the processor has AVX-512; the same values
  /// within 1e-16 m.
  /// @throws h3d::Error for n > 8.
  void min_distance8(const double* frames, std::size_t n, double below, double* out) const;
  /// @brief The penalty summed over every capsule pair, for frames computed by the full
  /// forward_kinematics() (X_RL), and optionally its gradient with respect to the controlled
  /// angles (grad: model.dof() values, overwritten). Analytic: d(distance)/dq = n . (dp_a/dq -
  /// dp_b/dq) at the closest points (n the unit vector from p_b to p_a), through each link's
  /// chain.
  double penalty(const FkData<double>& fk, const CollisionPenalty& p, double* grad) const;

  /// @brief The penalty of one capsule pair at signed distance d, and d(penalty)/dd.
  static double pair_penalty(double d, const CollisionPenalty& p, double* slope);

 private:
  double pair_distance(const FkData<double>& fk, int a, int b) const;
  const RobotModel* model_;
  std::vector<Capsule> capsules_;
  std::vector<std::vector<int>> by_link_;  // capsule indices per link
  std::vector<Pair> pairs_, excluded_;
  std::vector<CapsulePair> capsule_pairs_;
  struct LinkSphere {
    Eigen::Vector3d centre{0, 0, 0};  // link frame
    double radius = 0;
  };
  std::vector<double> bound_;                    // per capsule: bounding radius about its midpoint
  std::vector<LinkSphere> link_sphere_;          // per link: a sphere around its capsules
  std::vector<int> collision_links_;             // the links that have capsules
  std::vector<int> pair_order_;                  // pairs(), closest at the default pose first
  std::vector<std::vector<int>> pair_capsules_;  // per pair: its capsule pairs, closest first
  double min_distance_avx512(const FkData<double>& fk, double below) const;
  void min_distance8_avx512(const double* frames, std::size_t n, double below, double* out) const;
  std::vector<std::vector<ChainDof>> chains_;
};

namespace detail {
/// @brief Caps the vector path of SelfCollision::min_distance(), process-wide: 0 the scalar
/// search, 2 AVX-512 (the default, where the processor has it); for tests that both give the
/// same distances to the bit. @return the cap before.
int limit_collision_vectors(int level);
}  // namespace detail

}  // namespace h3d::mapper
