#include "mapper/robot_model.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <deque>
#include <filesystem>
#include <map>

#include <console_bridge/console.h>
#include <urdf_parser/urdf_parser.h>
#include <nlohmann/json.hpp>

#include "converters/scene_import.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"


namespace fs = std::filesystem;

namespace h3d::mapper {
namespace {

std::string data_dir() {
  return files::data_dir();
}

Eigen::Vector3d vec3(const nlohmann::json& j, const std::string& file, const std::string& what) {
  if (!j.is_array() || j.size() != 3) throw Error(file, what + " must be a list of 3 numbers");
  return {j[0].get<double>(), j[1].get<double>(), j[2].get<double>()};
}

Eigen::Vector3d v(const urdf::Vector3& u) {
  return {u.x, u.y, u.z};
}

Eigen::Matrix3d rot(const urdf::Rotation& r) {
  return Eigen::Quaterniond(r.w, r.x, r.y, r.z).normalized().toRotationMatrix();
}

// Resolves a URDF mesh reference: file://, package://NAME/..., absolute or relative to the URDF.
std::string resolve_mesh(const std::string& ref, const std::string& urdf_dir,
                         const LoadOptions& opt) {
  std::vector<fs::path> candidates;
  std::string rest = ref;
  if (rest.rfind("file://", 0) == 0) {
    candidates.emplace_back(rest.substr(7));
  } else if (rest.rfind("package://", 0) == 0) {
    rest = rest.substr(10);  // NAME/sub/path
    const auto slash = rest.find('/');
    const std::string pkg = rest.substr(0, slash),
                      sub = slash == std::string::npos ? "" : rest.substr(slash + 1);
    for (const auto& base : opt.package_paths) {
      candidates.push_back(fs::path(base) / pkg / sub);
      candidates.push_back(fs::path(base) / sub);
    }
    if (!urdf_dir.empty()) {
      candidates.push_back(fs::path(urdf_dir) / ".." / pkg / sub);
      candidates.push_back(fs::path(urdf_dir) / sub);
    }
  } else {
    candidates.push_back(fs::path(rest).is_absolute() ? fs::path(rest) : fs::path(urdf_dir) / rest);
  }
  std::error_code ec;
  for (const auto& c : candidates)
    if (fs::is_regular_file(c, ec)) return c.string();
  return "";
}

bool load_mesh(const std::string& path, const Eigen::Vector3d& scale, Shape& s, std::string& why) {
  converters::assimp::Mesh mesh;
  if (!converters::assimp::read_mesh(path, mesh, why)) return false;
  for (std::size_t k = 0; k + 2 < mesh.xyz.size(); k += 3)
    s.vertices.emplace_back(mesh.xyz[k] * scale.x(), mesh.xyz[k + 1] * scale.y(),
                            mesh.xyz[k + 2] * scale.z());
  for (std::size_t k = 0; k + 2 < mesh.triangles.size(); k += 3)
    s.triangles.emplace_back(mesh.triangles[k], mesh.triangles[k + 1], mesh.triangles[k + 2]);
  return true;
}

}  // namespace

// --- JointMap
// -------------------------------------------------------------------------------------------

JointMap JointMap::load(const std::string& path) {
  JointMap m;
  try {
    const auto j = nlohmann::json::parse(files::read_text(path));
    m.robot = j.value("robot", "");
    m.base_link = j.at("base_link").get<std::string>();
    if (j.contains("spec_origin")) m.spec_origin = vec3(j["spec_origin"], path, "spec_origin");
    m.joints = j.at("joints").get<std::vector<std::string>>();
    if (m.joints.empty()) throw Error(path, "lists no joints");
    for (const auto& l : j.at("limbs")) {
      LimbFrame f;
      f.name = l.at("name").get<std::string>();
      f.link = l.at("link").get<std::string>();
      if (l.contains("offset")) f.offset = vec3(l["offset"], path, "offset of " + f.name);
      f.urdf_link = l.value("urdf_link", "");
      f.base = vec3(l.at("base"), path, "base of " + f.name);
      f.length = l.at("length").get<double>();
      if (!(f.length > 0)) throw Error(path, "length of " + f.name + " must be > 0");
      m.limbs.push_back(f);
    }
    if (m.limbs.size() != 4)
      throw Error(path, "needs 4 limbs (left arm, right arm, left leg, right leg), has " +
                            std::to_string(m.limbs.size()));
    m.default_pose.assign(m.joints.size(), 0.0);
    if (j.contains("default_pose")) {
      for (const auto& [name, val] : j["default_pose"].items()) {
        const auto it = std::find(m.joints.begin(), m.joints.end(), name);
        if (it == m.joints.end())
          throw Error(path, "default_pose names '" + name + "', not a controlled joint");
        m.default_pose[static_cast<std::size_t>(it - m.joints.begin())] = val.get<double>();
      }
    }
    m.controller_joints = j.value("controller_joints", m.joints);
    m.controller_defaults.assign(m.controller_joints.size(), 0.0);
    if (j.contains("controller_defaults")) {
      for (const auto& [name, val] : j["controller_defaults"].items()) {
        const auto it = std::find(m.controller_joints.begin(), m.controller_joints.end(), name);
        if (it == m.controller_joints.end())
          throw Error(path, "controller_defaults names '" + name + "', not a controller joint");
        m.controller_defaults[static_cast<std::size_t>(it - m.controller_joints.begin())] =
            val.get<double>();
      }
    }
  } catch (const nlohmann::json::exception& e) {
    throw Error(path, std::string("not a joint map: ") + e.what());
  }
  return m;
}

const JointMap& JointMap::nao() {
  static const JointMap m = load((fs::path(data_dir()) / "nao" / "joint_map.json").string());
  return m;
}

JointMap JointMap::with_urdf_hands() const {
  JointMap m = *this;
  for (auto& l : m.limbs) {
    if (l.urdf_link.empty()) continue;
    l.link = l.urdf_link;
    l.offset.setZero();
  }
  return m;
}

// --- RobotModel
// -----------------------------------------------------------------------------------------

int RobotModel::find_link(const std::string& name) const {
  for (std::size_t i = 0; i < links_.size(); ++i)
    if (links_[i].name == name) return static_cast<int>(i);
  return -1;
}

int RobotModel::find_joint(const std::string& name) const {
  for (std::size_t i = 0; i < joints_.size(); ++i)
    if (joints_[i].name == name) return static_cast<int>(i);
  return -1;
}

void RobotModel::clamp(double* q) const {
  for (std::size_t i = 0; i < dof(); ++i)
    q[i] = std::clamp(q[i], lower_[static_cast<long>(i)], upper_[static_cast<long>(i)]);
}

void RobotModel::to_controller(const double* q, double* out) const {
  for (std::size_t i = 0; i < controller_.size(); ++i) {
    const ControllerJoint& c = controller_[i];
    out[i] = c.dof >= 0 ? c.scale * q[c.dof] + c.shift : c.shift;
  }
}

std::pair<double, double> RobotModel::controller_limits(std::size_t i) const {
  return {controller_.at(i).lower, controller_.at(i).upper};
}

double RobotModel::controller_velocity(std::size_t i) const {
  return controller_.at(i).velocity;
}

RobotModel RobotModel::from_urdf_file(const std::string& path, const JointMap& map,
                                      const LoadOptions& opt) {
  RobotModel m = from_urdf_string(files::read_text(path), path, map, opt);
  return m;
}

RobotModel RobotModel::from_urdf_string(const std::string& xml, const std::string& name,
                                        const JointMap& map, const LoadOptions& opt) {
  console_bridge::setLogLevel(
      console_bridge::CONSOLE_BRIDGE_LOG_NONE);  // we word the errors ourselves
  const urdf::ModelInterfaceSharedPtr u = urdf::parseURDF(xml);
  if (!u || !u->getRoot())
    throw Error(name,
                "is not a URDF that can be read (malformed XML, a joint naming a missing link, or "
                "several roots)");
  RobotModel m;
  m.source_ = name;
  m.map_ = map;
  const std::string urdf_dir =
      fs::path(name).has_parent_path() ? fs::path(name).parent_path().string() : ".";

  // Links in breadth-first order from the root; children sorted by joint name for a stable order.
  std::map<std::string, int> link_index;
  std::deque<urdf::LinkConstSharedPtr> queue{u->getRoot()};
  std::vector<urdf::JointConstSharedPtr> ujoints;
  while (!queue.empty()) {
    const auto l = queue.front();
    queue.pop_front();
    Link link;
    link.name = l->name;
    if (l->inertial) {
      link.mass = l->inertial->mass;
      const Eigen::Matrix3d R = rot(l->inertial->origin.rotation);
      link.com = v(l->inertial->origin.position);
      Eigen::Matrix3d I;
      const auto& in = *l->inertial;
      I << in.ixx, in.ixy, in.ixz, in.ixy, in.iyy, in.iyz, in.ixz, in.iyz, in.izz;
      link.inertia = R * I * R.transpose();  // about the centre of mass, in link axes
    }
    for (const auto& c : l->collision_array) {
      if (!c || !c->geometry) continue;
      Shape s;
      s.pose.linear() = rot(c->origin.rotation);
      s.pose.translation() = v(c->origin.position);
      switch (c->geometry->type) {
        case urdf::Geometry::SPHERE:
          s.kind = Shape::Kind::kSphere;
          s.size = {static_cast<const urdf::Sphere&>(*c->geometry).radius, 0, 0};
          break;
        case urdf::Geometry::CYLINDER: {
          const auto& cy = static_cast<const urdf::Cylinder&>(*c->geometry);
          s.kind = Shape::Kind::kCylinder;
          s.size = {cy.radius, cy.length, 0};
          break;
        }
        case urdf::Geometry::BOX:
          s.kind = Shape::Kind::kBox;
          s.size = v(static_cast<const urdf::Box&>(*c->geometry).dim);
          break;
        case urdf::Geometry::MESH: {
          const auto& me = static_cast<const urdf::Mesh&>(*c->geometry);
          s.kind = Shape::Kind::kMesh;
          if (!opt.load_meshes) continue;
          s.mesh = resolve_mesh(me.filename, urdf_dir, opt);
          std::string why = "the file does not resolve";
          if (s.mesh.empty() || !load_mesh(s.mesh, v(me.scale), s, why)) {
            m.warnings_.push_back("link " + l->name + ": collision mesh " + me.filename +
                                  " skipped: " + why);
            continue;
          }
          break;
        }
      }
      link.collision.push_back(std::move(s));
    }
    link_index[l->name] = static_cast<int>(m.links_.size());
    m.links_.push_back(std::move(link));
    std::vector<urdf::JointSharedPtr> kids(l->child_joints.begin(), l->child_joints.end());
    std::sort(kids.begin(), kids.end(),
              [](const auto& a, const auto& b) { return a->name < b->name; });
    for (const auto& j : kids) {
      ujoints.push_back(j);
      queue.push_back(u->getLink(j->child_link_name));
    }
  }
  m.root_ = 0;

  std::map<std::string, int> joint_index;
  for (const auto& uj : ujoints) {
    Joint j;
    j.name = uj->name;
    switch (uj->type) {
      case urdf::Joint::REVOLUTE:
        j.type = Joint::Type::kRevolute;
        break;
      case urdf::Joint::CONTINUOUS:
        j.type = Joint::Type::kContinuous;
        break;
      case urdf::Joint::PRISMATIC:
        j.type = Joint::Type::kPrismatic;
        break;
      case urdf::Joint::FIXED:
        j.type = Joint::Type::kFixed;
        break;
      default:
        throw Error(name, "joint " + uj->name +
                              " is floating or planar; only fixed, revolute, continuous "
                              "and prismatic joints are supported");
    }
    j.parent = link_index.at(uj->parent_link_name);
    j.child = link_index.at(uj->child_link_name);
    j.R_PJ = rot(uj->parent_to_joint_origin_transform.rotation);
    j.p_PJ = v(uj->parent_to_joint_origin_transform.position);
    if (j.moves()) {
      const Eigen::Vector3d a = v(uj->axis);
      if (!(a.norm() > 1e-12)) throw Error(name, "joint " + uj->name + " has a zero axis");
      j.axis = a.normalized();  // NAO's hip axes are written (0, 0.707106, -+0.707106)
    }
    if (uj->limits) {
      j.lower = uj->limits->lower;
      j.upper = uj->limits->upper;
      j.velocity = uj->limits->velocity;
      j.effort = uj->limits->effort;
    }
    if (j.type == Joint::Type::kContinuous) {
      j.lower = -M_PI;
      j.upper = M_PI;
    }
    joint_index[j.name] = static_cast<int>(m.joints_.size());
    m.links_[static_cast<std::size_t>(j.child)].parent_joint = static_cast<int>(m.joints_.size());
    m.joints_.push_back(j);
  }
  for (std::size_t k = 0; k < ujoints.size(); ++k) {
    const auto& mim = ujoints[k]->mimic;
    if (!mim) continue;
    const auto it = joint_index.find(mim->joint_name);
    if (it == joint_index.end())
      throw Error(name, "joint " + ujoints[k]->name + " mimics a missing joint " + mim->joint_name);
    m.joints_[k].mimic = it->second;
    m.joints_[k].multiplier = mim->multiplier;
    m.joints_[k].offset = mim->offset;
  }
  for (std::size_t k = 0; k < m.joints_.size(); ++k)
    m.order_.push_back(static_cast<int>(k));  // BFS order

  // The controlled joints.
  const std::size_t n = map.joints.size();
  m.lower_.resize(static_cast<long>(n));
  m.upper_.resize(static_cast<long>(n));
  m.velocity_.resize(static_cast<long>(n));
  m.default_.resize(static_cast<long>(n));
  for (std::size_t i = 0; i < n; ++i) {
    const auto it = joint_index.find(map.joints[i]);
    if (it == joint_index.end())
      throw Error(name, "has no joint " + map.joints[i] + " (named by the joint map)");
    Joint& j = m.joints_[static_cast<std::size_t>(it->second)];
    if (!j.moves()) throw Error(name, "joint " + j.name + " of the joint map is fixed");
    if (j.mimic >= 0) throw Error(name, "joint " + j.name + " of the joint map is a mimic joint");
    if (j.dof >= 0) throw Error(name, "the joint map names " + j.name + " twice");
    if (!(j.lower <= j.upper))
      throw Error(name, "joint " + j.name + " has lower limit above upper limit");
    j.dof = static_cast<int>(i);
    m.dof_joint_.push_back(it->second);
    m.lower_[static_cast<long>(i)] = j.lower;
    m.upper_[static_cast<long>(i)] = j.upper;
    m.velocity_[static_cast<long>(i)] = j.velocity;
    m.default_[static_cast<long>(i)] = i < map.default_pose.size() ? map.default_pose[i] : 0.0;
  }
  // Each joint's value as scale * q[dof] + shift, following mimic chains (cycles are an error).
  for (std::size_t k = 0; k < m.joints_.size(); ++k) {
    double scale = 1, shift = 0;
    std::size_t cur = k, steps = 0;
    while (m.joints_[cur].mimic >= 0) {
      shift += scale * m.joints_[cur].offset;
      scale *= m.joints_[cur].multiplier;
      cur = static_cast<std::size_t>(m.joints_[cur].mimic);
      if (++steps > m.joints_.size())
        throw Error(name, "joint " + m.joints_[k].name + " is in a mimic cycle");
    }
    Joint& j = m.joints_[k];
    j.value_dof = m.joints_[cur].dof;
    j.scale = j.value_dof >= 0 ? scale : 0.0;
    j.shift = shift;
  }
  // The controller's joints.
  const std::vector<std::string> cj =
      map.controller_joints.empty() ? map.joints : map.controller_joints;
  for (std::size_t i = 0; i < cj.size(); ++i) {
    ControllerJoint c;
    const double dflt = i < map.controller_defaults.size() ? map.controller_defaults[i] : 0.0;
    const int ji = m.find_joint(cj[i]);
    if (ji >= 0) {
      const Joint& j = m.joints_[static_cast<std::size_t>(ji)];
      c.dof = j.value_dof;
      c.scale = j.scale;
      c.shift = j.value_dof >= 0 ? j.shift : dflt;
      c.lower = j.lower, c.upper = j.upper, c.velocity = j.velocity;
    } else {
      c.shift = dflt, c.lower = dflt, c.upper = dflt;
    }
    m.controller_.push_back(c);
  }
  m.base_ = m.find_link(map.base_link);
  if (m.base_ < 0)
    throw Error(name, "has no link " + map.base_link + " (the joint map's base link)");
  for (const auto& l : map.limbs) {
    const int li = m.find_link(l.link);
    if (li < 0)
      throw Error(name, "has no link " + l.link + " (frame of " + l.name + " in the joint map)");
    m.limb_links_.push_back(li);
  }
  return m;
}

const RobotModel& RobotModel::nao() {
  static const RobotModel m =
      from_urdf_file((fs::path(data_dir()) / "nao" / "nao.urdf").string(), JointMap::nao());
  return m;
}

const RobotModel* robot_for(const std::string& urdf, const std::string& hand,
                            std::unique_ptr<RobotModel>& owned, bool load_meshes) {
  if (hand != "seed" && hand != "urdf")
    throw Error("hand offset '" + hand + "': expected seed or urdf");
  const JointMap& nao = JointMap::nao();
  const bool urdf_hands = hand == "urdf";
  if (urdf.empty() && !urdf_hands) return &RobotModel::nao();
  const std::string path = urdf.empty() ? RobotModel::nao().source() : urdf;
  LoadOptions lo;
  lo.load_meshes = load_meshes;
  owned = std::make_unique<RobotModel>(
      RobotModel::from_urdf_file(path, urdf_hands ? nao.with_urdf_hands() : nao, lo));
  return owned.get();
}

}  // namespace h3d::mapper
