#pragma once
/// @file
/// @brief Owners of MuJoCo's model and data (MuJoCo 2.2.2's C API): move-only, freed on
/// destruction. The one public header of h3d::sim that includes mujoco.h; the others keep it out.

#include <mujoco/mujoco.h>

#include <string>

namespace h3d::sim {

/// @brief Owns an mjModel. Immutable while environments step on it (each thread gets its own
/// MjData; a thread that changes parameters works on its own copy()).
class MjModel {
 public:
  /// @brief Compiles MJCF text (through MuJoCo's in-memory file system, no temporary file).
  /// @param name the file name shown in errors
  /// @throws h3d::Error naming `name` with MuJoCo's error text.
  static MjModel from_xml_string(const std::string& xml, const std::string& name = "model.xml");
  /// @brief Compiles an MJCF (or URDF) file. @throws h3d::Error naming the file.
  static MjModel from_xml_file(const std::string& path);

  MjModel() = default;
  /// @brief Takes ownership of `m` (may be null).
  explicit MjModel(mjModel* m) : m_(m) {}
  MjModel(MjModel&& o) noexcept : m_(o.m_) { o.m_ = nullptr; }
  MjModel& operator=(MjModel&& o) noexcept;
  MjModel(const MjModel&) = delete;
  MjModel& operator=(const MjModel&) = delete;
  ~MjModel();

  /// @brief A deep copy (mj_copyModel). @throws h3d::Error when MuJoCo cannot allocate it.
  MjModel copy() const;
  mjModel* get() { return m_; }
  const mjModel* get() const { return m_; }
  mjModel* operator->() { return m_; }
  const mjModel* operator->() const { return m_; }
  explicit operator bool() const { return m_ != nullptr; }

  /// @brief Id of a named object, or -1 (mj_name2id).
  int id(mjtObj type, const std::string& name) const;

 private:
  mjModel* m_ = nullptr;
};

/// @brief Owns an mjData for one model; one per environment (never shared between threads).
class MjData {
 public:
  MjData() = default;
  /// @throws h3d::Error when MuJoCo cannot allocate it.
  explicit MjData(const mjModel* m);
  explicit MjData(const MjModel& m) : MjData(m.get()) {}
  MjData(MjData&& o) noexcept : d_(o.d_) { o.d_ = nullptr; }
  MjData& operator=(MjData&& o) noexcept;
  MjData(const MjData&) = delete;
  MjData& operator=(const MjData&) = delete;
  ~MjData();

  mjData* get() { return d_; }
  const mjData* get() const { return d_; }
  mjData* operator->() { return d_; }
  const mjData* operator->() const { return d_; }
  explicit operator bool() const { return d_ != nullptr; }

 private:
  mjData* d_ = nullptr;
};

/// @brief Sets `d` to keyframe `key` of `m` (qpos, qvel, act, ctrl, time) and runs mj_forward.
/// @throws h3d::Error when there is no such keyframe.
void reset_to_key(const mjModel* m, mjData* d, const std::string& key);

}  // namespace h3d::sim
