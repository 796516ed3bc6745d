#include "sim/mjcf.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <set>
#include <sstream>

#include "formats/error.hpp"
#include "formats/files.hpp"
#include "mapper/kinematics.hpp"

namespace h3d::sim {
namespace {

using mapper::Joint;
using mapper::Link;
using mapper::RobotModel;
using mapper::Shape;

// The shortest of %.9g..%.17g that reads back as the same double.
std::string num(double x) {
  if (std::abs(x) < 1e-15) x = 0;  // no "-0" or "1e-17" in the file
  char buf[32];
  for (int digits = 9; digits <= 17; ++digits) {
    std::snprintf(buf, sizeof buf, "%.*g", digits, x);
    if (std::strtod(buf, nullptr) == x) break;
  }
  return buf;
}

std::string vec(const Eigen::Vector3d& v) {
  return num(v.x()) + " " + num(v.y()) + " " + num(v.z());
}

bool is_identity(const Eigen::Matrix3d& R) {
  return (R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-12;
}

// pos="..." quat="..." of a pose (quat only when it rotates).
std::string pose_attrs(const Eigen::Isometry3d& X) {
  std::string s = "pos=\"" + vec(X.translation()) + "\"";
  const Eigen::Matrix3d R = X.linear();
  if (!is_identity(R)) {
    Eigen::Quaterniond q(R);
    q.normalize();
    if (q.w() < 0) q.coeffs() *= -1;
    s += " quat=\"" + num(q.w()) + " " + num(q.x()) + " " + num(q.y()) + " " + num(q.z()) + "\"";
  }
  return s;
}

Eigen::Isometry3d joint_origin(const Joint& j) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = j.R_PJ;
  X.translation() = j.p_PJ;
  return X;
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// The links whose sphere shapes are capped: the children of the ankle-pitch joints.
bool is_ankle_pitch_link(const RobotModel& model, int link) {
  const int pj = model.links()[link].parent_joint;
  return pj >= 0 && ends_with(model.joints()[pj].name, "AnklePitch");
}

// A link's collision shapes as written (mesh shapes dropped, ankle spheres capped).
std::vector<Shape> shapes_of(const RobotModel& model, int link, const MjcfOptions& opt) {
  std::vector<Shape> out;
  for (const Shape& s : model.links()[link].collision) {
    if (s.kind == Shape::Kind::kMesh) continue;
    Shape c = s;
    if (c.kind == Shape::Kind::kSphere && is_ankle_pitch_link(model, link))
      c.size.x() = std::min(c.size.x(), opt.ankle_sphere_radius);
    out.push_back(c);
  }
  return out;
}

// Half extents and centre of a shape's bounding box in its link frame.
void shape_box(const Shape& s, Eigen::Vector3d& lo, Eigen::Vector3d& hi) {
  const Eigen::Matrix3d R = s.pose.linear();
  const Eigen::Vector3d c = s.pose.translation();
  Eigen::Vector3d half;
  switch (s.kind) {
    case Shape::Kind::kSphere:
      half.setConstant(s.size.x());
      break;
    case Shape::Kind::kCylinder:
      for (int i = 0; i < 3; ++i) {
        const double a = std::abs(R(i, 2));
        half[i] = a * s.size.y() / 2 + s.size.x() * std::sqrt(std::max(0.0, 1 - a * a));
      }
      break;
    default:
      half = R.cwiseAbs() * (s.size / 2);
  }
  lo = c - half;
  hi = c + half;
}

// Lowest z of a shape whose link frame is X (world frame).
double lowest_z(const Shape& s, const Eigen::Matrix3d& R_WL, const Eigen::Vector3d& p_WL) {
  const Eigen::Matrix3d R = R_WL * s.pose.linear();
  const double cz = (R_WL * s.pose.translation() + p_WL).z();
  switch (s.kind) {
    case Shape::Kind::kSphere:
      return cz - s.size.x();
    case Shape::Kind::kCylinder: {
      const double a = std::abs(R(2, 2));
      return cz - a * s.size.y() / 2 - s.size.x() * std::sqrt(std::max(0.0, 1 - a * a));
    }
    default:
      return cz - (R.row(2).cwiseAbs() * (s.size / 2))(0, 0);
  }
}

const char* kTouchBodies[] = {"torso", "LThigh", "RThigh", "l_wrist", "r_wrist", "LForeArm",
                              "RForeArm"};

class Writer {
 public:
  Writer(const RobotModel& model, const MjcfOptions& opt) : model_(model), opt_(opt) {
    children_.resize(model.links().size());
    for (std::size_t j = 0; j < model.joints().size(); ++j) {
      const Joint& jt = model.joints()[j];
      if (jt.parent >= 0 && jt.child >= 0) children_[jt.parent].push_back(static_cast<int>(j));
    }
  }

  std::string run();

 private:
  void line(const std::string& s) { out_ << std::string(static_cast<std::size_t>(indent_), ' ') << s << '\n'; }
  void body(int link, const Joint* via, bool root);
  void inertial(const Link& l);
  void geoms(int link, const Eigen::Isometry3d& X, const std::string& name);
  void touch_site(int link);
  void fixed_children(int link, const Eigen::Isometry3d& X);

  const RobotModel& model_;
  const MjcfOptions& opt_;
  std::vector<std::vector<int>> children_;
  std::ostringstream out_;
  int indent_ = 0;
  std::vector<int> hinge_order_;  // joints in document (qpos) order
  std::vector<std::string> touch_sites_;
  double height_ = 0;
};

void Writer::inertial(const Link& l) {
  const Eigen::Matrix3d& I = l.inertia;
  line("<inertial pos=\"" + vec(l.com) + "\" mass=\"" + num(l.mass) + "\" fullinertia=\"" +
       num(I(0, 0)) + " " + num(I(1, 1)) + " " + num(I(2, 2)) + " " + num(I(0, 1)) + " " +
       num(I(0, 2)) + " " + num(I(1, 2)) + "\"/>");
}

void Writer::geoms(int link, const Eigen::Isometry3d& X, const std::string& name) {
  const std::vector<Shape> shapes = shapes_of(model_, link, opt_);
  for (std::size_t k = 0; k < shapes.size(); ++k) {
    const Shape& s = shapes[k];
    std::string type, size;
    switch (s.kind) {
      case Shape::Kind::kSphere:
        type = "sphere";
        size = num(s.size.x());
        break;
      case Shape::Kind::kCylinder:
        type = "cylinder";
        size = num(s.size.x()) + " " + num(s.size.y() / 2);
        break;
      default:
        type = "box";
        size = vec(s.size / 2);
    }
    const Eigen::Isometry3d P = X * s.pose;
    line("<geom name=\"" + name + "_" + std::to_string(k) + "\" type=\"" + type + "\" size=\"" +
         size + "\" " + pose_attrs(P) + "/>");
  }
}

void Writer::touch_site(int link) {
  const std::string& name = model_.links()[link].name;
  if (std::find(std::begin(kTouchBodies), std::end(kTouchBodies), name) == std::end(kTouchBodies))
    return;
  const std::vector<Shape> shapes = shapes_of(model_, link, opt_);
  if (shapes.empty()) return;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e9), hi = -lo;
  for (const Shape& s : shapes) {
    Eigen::Vector3d a, b;
    shape_box(s, a, b);
    lo = lo.cwiseMin(a);
    hi = hi.cwiseMax(b);
  }
  const double margin = 0.005;
  const Eigen::Vector3d c = (lo + hi) / 2, half = (hi - lo) / 2 + Eigen::Vector3d::Constant(margin);
  line("<site name=\"touch_" + name + "\" type=\"box\" size=\"" + vec(half) + "\" pos=\"" + vec(c) +
       "\" rgba=\"1 0 0 0.1\" group=\"4\"/>");
  touch_sites_.push_back("touch_" + name);
}

// Fixed-joint children: massless shape-less links become sites, the others welded bodies.
void Writer::fixed_children(int link, const Eigen::Isometry3d& X) {
  for (int j : children_[link]) {
    const Joint& jt = model_.joints()[j];
    if (jt.moves()) continue;
    const Link& c = model_.links()[jt.child];
    const Eigen::Isometry3d Xc = X * joint_origin(jt);
    if (c.mass > 0 || !shapes_of(model_, jt.child, opt_).empty()) {
      body(jt.child, &jt, false);
      continue;
    }
    line("<site name=\"" + c.name + "\" " + pose_attrs(Xc) + " size=\"0.005\" group=\"4\"/>");
    fixed_children(jt.child, Xc);
  }
}

void Writer::body(int link, const Joint* via, bool root) {
  const Link& l = model_.links()[link];
  std::string attrs = "name=\"" + l.name + "\"";
  if (root) {
    attrs += " pos=\"0 0 " + num(height_) + "\"";
  } else {
    attrs += " " + pose_attrs(joint_origin(*via));
  }
  line("<body " + attrs + ">");
  indent_ += 2;
  if (root) {
    line("<freejoint name=\"root\"/>");
  } else if (via->moves()) {
    if (via->type == Joint::Type::kPrismatic)
      throw Error(model_.source(), "joint " + via->name + ": prismatic joints are not supported");
    std::string j = "<joint name=\"" + via->name + "\" axis=\"" + vec(via->axis) + "\"";
    if (via->type == Joint::Type::kRevolute)
      j += " range=\"" + num(via->lower) + " " + num(via->upper) + "\"";
    line(j + "/>");
    hinge_order_.push_back(static_cast<int>(via - model_.joints().data()));
    if (!(l.mass > 0))
      throw Error(model_.source(), "link " + l.name + " moves but has no mass");
  }
  if (l.mass > 0) inertial(l);
  geoms(link, Eigen::Isometry3d::Identity(), l.name);
  touch_site(link);
  if (root) line("<site name=\"imu\" pos=\"0 0 0\" size=\"0.01\" group=\"4\"/>");
  fixed_children(link, Eigen::Isometry3d::Identity());
  for (int j : children_[link])
    if (model_.joints()[j].moves()) body(model_.joints()[j].child, &model_.joints()[j], false);
  indent_ -= 2;
  line("</body>");
}

std::string Writer::run() {
  const RobotModel& m = model_;
  const Eigen::VectorXd& q0 = m.default_pose();
  height_ = base_height(m, q0.data(), opt_);
  line("<!-- Generated by h3dkit (sim/mjcf.hpp) from " + m.source() + " and its joint map. -->");
  line("<mujoco model=\"" + m.map().robot + "\">");
  indent_ += 2;
  line("<compiler angle=\"radian\" autolimits=\"true\" inertiafromgeom=\"false\"/>");
  line("<!-- Euler: it treats the joint damping (the Kd of the PD) implicitly; 2.2.2's <position> "
       "has no kv. -->");
  line("<option timestep=\"" + num(opt_.timestep) + "\" integrator=\"Euler\"/>");
  line("<size njmax=\"" + std::to_string(opt_.njmax) + "\" nconmax=\"" +
       std::to_string(opt_.nconmax) + "\"/>");
  line("<default>");
  line("  <!-- armature " + num(opt_.armature) +
       ": a choice (nao.md gives none); without it the flat feet buzz and the robot yaws "
       "(mujoco.md). damping = Kd. -->");
  line("  <joint damping=\"" + num(opt_.damping) + "\" armature=\"" + num(opt_.armature) + "\"/>");
  const char* collide = opt_.self_collision ? "contype=\"1\" conaffinity=\"1\""
                                            : "contype=\"2\" conaffinity=\"0\"";
  line("  <geom " + std::string(collide) + " condim=\"3\" friction=\"" + num(opt_.friction) +
       " 0.005 0.0001\" rgba=\"0.8 0.8 0.8 1\"/>");
  line("</default>");
  line("<worldbody>");
  indent_ += 2;
  if (opt_.floor) {
    line(std::string("<geom name=\"floor\" type=\"plane\" size=\"20 20 0.1\" ") +
         (opt_.self_collision ? "" : "contype=\"0\" conaffinity=\"2\" ") + "rgba=\"0.4 0.5 0.6 1\"/>");
  }
  line("<!-- Ankle-pitch spheres capped at radius " + num(opt_.ankle_sphere_radius) +
       " m so that the foot boxes carry the robot (mujoco.md). -->");
  body(m.root_link(), nullptr, true);
  indent_ -= 2;
  line("</worldbody>");

  if (opt_.self_collision && opt_.exclude_overlaps) {
    line("<contact>");
    line("  <!-- Excluded: the 8 pairs of mujoco.md that overlap at the crouch pose, and bodies two "
         "apart through a body without shapes (NAO: torso-Head via Neck, LPelvis-LThigh via LHip, "
         "RPelvis-RThigh via RHip). MuJoCo skips parent-child pairs itself. -->");
    for (const auto& [a, b] : contact_exclusions(m, opt_))
      line("  <exclude body1=\"" + a + "\" body2=\"" + b + "\"/>");
    line("</contact>");
  }

  // Mimic joints as equalities; only the master is driven.
  std::vector<const Joint*> mimics;
  for (const Joint& j : m.joints())
    if (j.moves() && j.mimic >= 0) mimics.push_back(&j);
  if (!mimics.empty()) {
    line("<equality>");
    for (const Joint* j : mimics)
      line("  <joint name=\"mimic_" + j->name + "\" joint1=\"" + j->name + "\" joint2=\"" +
           m.joints()[j->mimic].name + "\" solref=\"" + num(2 * opt_.timestep) + " 1\" polycoef=\"" + num(j->offset) + " " +
           num(j->multiplier) + " 0 0 0\"/>");
    line("</equality>");
  }

  // Actuators: the controlled joints in the map's order, then the held joints.
  std::vector<int> actuated;
  for (std::size_t i = 0; i < m.dof(); ++i) actuated.push_back(m.dof_joint(i));
  if (opt_.hold_uncontrolled)
    for (int j : hinge_order_)
      if (m.joints()[j].dof < 0 && m.joints()[j].mimic < 0) actuated.push_back(j);
  std::vector<double> ctrl;
  line("<actuator>");
  line("  <!-- position servos: ctrl = joint target (rad); kp and torque of nao.md; ctrlrange = the "
       "middle " + num(opt_.soft_limit * 100) + "% of the joint range. -->");
  for (int j : actuated) {
    const Joint& jt = m.joints()[j];
    const PdGains g = nao_pd_gains(jt.name);
    const double mid = (jt.lower + jt.upper) / 2, half = (jt.upper - jt.lower) / 2 * opt_.soft_limit;
    const double target = jt.dof >= 0 ? q0[jt.dof] : 0.0;
    ctrl.push_back(std::clamp(target, mid - half, mid + half));
    line("  <position name=\"" + jt.name + "\" joint=\"" + jt.name + "\" kp=\"" + num(g.kp) +
         "\" forcerange=\"" + num(-g.max_torque) + " " + num(g.max_torque) + "\" ctrlrange=\"" +
         num(mid - half) + " " + num(mid + half) + "\"/>");
  }
  line("</actuator>");

  line("<sensor>");
  line("  <accelerometer name=\"imu_acc\" site=\"imu\"/>");
  line("  <gyro name=\"imu_gyro\" site=\"imu\"/>");
  line("  <framequat name=\"imu_quat\" objtype=\"site\" objname=\"imu\"/>");
  for (const std::string& s : touch_sites_) line("  <touch name=\"" + s + "\" site=\"" + s + "\"/>");
  line("</sensor>");

  std::string qpos = "0 0 " + num(height_) + " 1 0 0 0";
  for (int j : hinge_order_) {
    const Joint& jt = m.joints()[j];
    const double v = jt.value_dof >= 0 ? jt.scale * q0[jt.value_dof] + jt.shift : jt.shift;
    qpos += " " + num(v);
  }
  std::string ctrls;
  for (double c : ctrl) ctrls += (ctrls.empty() ? "" : " ") + num(c);
  line("<keyframe>");
  line("  <key name=\"crouch\" qpos=\"" + qpos + "\" ctrl=\"" + ctrls + "\"/>");
  line("</keyframe>");
  indent_ -= 2;
  line("</mujoco>");
  return out_.str();
}

}  // namespace

PdGains nao_pd_gains(const std::string& joint) {
  auto has = [&](const char* s) { return joint.find(s) != std::string::npos; };
  if (has("HipYawPitch")) return {200, 30};
  if (has("HipPitch") || has("KneePitch") || has("AnklePitch")) return {200, 20};
  if (has("HipRoll") || has("AnkleRoll")) return {150, 20};
  return {150, 10};
}

std::vector<std::pair<std::string, std::string>> contact_exclusions(const RobotModel& model,
                                                                   const MjcfOptions& opt) {
  static const char* kPairs[][2] = {{"torso", "Head"},     {"torso", "LThigh"},
                                    {"torso", "RThigh"},   {"LPelvis", "LThigh"},
                                    {"RPelvis", "RThigh"}, {"LTibia", "l_ankle"},
                                    {"RTibia", "r_ankle"}, {"LThigh", "RThigh"}};
  std::vector<std::pair<std::string, std::string>> out;
  std::set<std::pair<std::string, std::string>> seen;
  auto add = [&](const std::string& a, const std::string& b) {
    if (seen.insert({std::min(a, b), std::max(a, b)}).second) out.emplace_back(a, b);
  };
  for (const auto& p : kPairs)
    if (model.find_link(p[0]) >= 0 && model.find_link(p[1]) >= 0) add(p[0], p[1]);
  // Two apart through a moving body without shapes (fixed children are merged or welded).
  const auto& links = model.links();
  for (std::size_t c = 0; c < links.size(); ++c) {
    const int pj = links[c].parent_joint;
    if (pj < 0 || !model.joints()[pj].moves() || shapes_of(model, static_cast<int>(c), opt).empty())
      continue;
    const int p = model.joints()[pj].parent;
    const int gj = links[p].parent_joint;
    if (gj < 0 || !shapes_of(model, p, opt).empty()) continue;
    const int g = model.joints()[gj].parent;
    if (!shapes_of(model, g, opt).empty()) add(links[g].name, links[c].name);
  }
  return out;
}

double base_height(const RobotModel& model, const double* q, const MjcfOptions& opt) {
  mapper::FkData<double> fk;
  mapper::forward_kinematics(model, q, fk);
  double lowest = 1e9;
  for (std::size_t l = 0; l < model.links().size(); ++l)
    for (const Shape& s : shapes_of(model, static_cast<int>(l), opt))
      lowest = std::min(lowest, lowest_z(s, fk.X_RL[l].R, fk.X_RL[l].p));
  if (lowest > 1e8) throw Error(model.source(), "the robot has no collision shapes");
  return opt.base_clearance - lowest;
}

std::string nao_mjcf(const RobotModel& model, const MjcfOptions& opt) {
  return Writer(model, opt).run();
}

void write_nao_mjcf(const std::string& path, const RobotModel& model, const MjcfOptions& opt) {
  files::write_atomic(path, nao_mjcf(model, opt));
}

}  // namespace h3d::sim
