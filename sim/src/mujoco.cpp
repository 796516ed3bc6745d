#include "sim/mujoco.hpp"

#include <cstring>
#include <memory>

#include "formats/error.hpp"

namespace h3d::sim {

namespace {

// MuJoCo's warnings (an unstable simulation, contact buffers full) go to stdout and to
// MUJOCO_LOG.TXT in the working folder by default. The environment reads the same warnings from
// mjData::warning and ends such an episode as a fall; nothing is printed or written.
void quiet_warning(const char*) {}

void install_handlers() {
  static const bool once = [] {
    mju_user_warning = quiet_warning;
    return true;
  }();
  (void)once;
}

}  // namespace

MjModel MjModel::from_xml_string(const std::string& xml, const std::string& name) {
  install_handlers();
  // mjVFS is about 2 MB: on the heap. The file name must be a plain name (no folder).
  auto vfs = std::make_unique<mjVFS>();
  mj_defaultVFS(vfs.get());
  std::string file = name;
  if (const auto slash = file.find_last_of('/'); slash != std::string::npos)
    file = file.substr(slash + 1);
  if (file.empty()) file = "model.xml";
  if (mj_makeEmptyFileVFS(vfs.get(), file.c_str(), static_cast<int>(xml.size())) != 0)
    throw Error(name, "MuJoCo's virtual file system refused the file");
  const int i = mj_findFileVFS(vfs.get(), file.c_str());
  std::memcpy(vfs->filedata[i], xml.data(), xml.size());
  char err[1024] = "";
  mjModel* m = mj_loadXML(file.c_str(), vfs.get(), err, sizeof err);
  mj_deleteVFS(vfs.get());
  if (!m) throw Error(name, std::string("MuJoCo: ") + (err[0] ? err : "cannot load the model"));
  return MjModel(m);
}

MjModel MjModel::from_xml_file(const std::string& path) {
  install_handlers();
  char err[1024] = "";
  mjModel* m = mj_loadXML(path.c_str(), nullptr, err, sizeof err);
  if (!m) throw Error(path, std::string("MuJoCo: ") + (err[0] ? err : "cannot load the model"));
  return MjModel(m);
}

MjModel& MjModel::operator=(MjModel&& o) noexcept {
  if (this != &o) {
    if (m_) mj_deleteModel(m_);
    m_ = o.m_;
    o.m_ = nullptr;
  }
  return *this;
}

MjModel::~MjModel() {
  if (m_) mj_deleteModel(m_);
}

MjModel MjModel::copy() const {
  if (!m_) return MjModel();
  mjModel* c = mj_copyModel(nullptr, m_);
  if (!c) throw Error("MuJoCo: cannot copy the model");
  return MjModel(c);
}

int MjModel::id(mjtObj type, const std::string& name) const {
  return m_ ? mj_name2id(m_, type, name.c_str()) : -1;
}

MjData::MjData(const mjModel* m) {
  if (!m) throw Error("MuJoCo: no model to make data for");
  d_ = mj_makeData(m);
  if (!d_) throw Error("MuJoCo: cannot allocate the simulation data");
}

MjData& MjData::operator=(MjData&& o) noexcept {
  if (this != &o) {
    if (d_) mj_deleteData(d_);
    d_ = o.d_;
    o.d_ = nullptr;
  }
  return *this;
}

MjData::~MjData() {
  if (d_) mj_deleteData(d_);
}

void reset_to_key(const mjModel* m, mjData* d, const std::string& key) {
  const int k = mj_name2id(m, mjOBJ_KEY, key.c_str());
  if (k < 0) throw Error("MuJoCo model: no keyframe \"" + key + "\"");
  mj_resetDataKeyframe(m, d, k);
  mj_forward(m, d);
}

}  // namespace h3d::sim
