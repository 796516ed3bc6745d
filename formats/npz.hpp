#pragma once
/// @file
/// @brief NumPy `.npz` archives (zip files of `.npy` arrays, as np.savez and np.savez_compressed write
/// them): reading with stored and deflated entries, zip64 fields and CRC checks; writing stored archives.

#include <cstddef>
#include <map>
#include <string>
#include <vector>

#include "formats/npy.hpp"

namespace h3d::npz {

/// @brief An archive read into memory. Entry names are given without their ".npy" suffix.
class Archive {
 public:
  /// @brief Reads and checks a whole archive (structure, sizes, CRC-32 of every entry).
  /// @throws h3d::Error naming the file and the problem (not a zip, truncated, bad CRC, unsupported
  /// compression, an entry that is not a .npy array, ...).
  static Archive load(const std::string& path);
  /// @brief Same, from bytes in memory; `name` is used in messages.
  static Archive parse(const std::string& bytes, const std::string& name);

  std::vector<std::string> names() const;
  bool contains(const std::string& name) const { return entries_.count(name) != 0; }
  /// @brief An entry decoded and converted to T. @throws h3d::Error ("FILE: entry 'x': ...") when it is
  /// missing or damaged.
  template <class T>
  npy::Array<T> get(const std::string& name) const;
  /// @brief The entry's .npy bytes.
  const std::string& raw(const std::string& name) const;

 private:
  std::string path_;
  std::map<std::string, std::string> entries_;
};

/// @brief Builds an archive and writes it atomically.
class Writer {
 public:
  template <class T>
  void add(const std::string& name, const std::vector<std::size_t>& shape, const T* data) {
    std::string bytes;
    npy::encode(shape, data, bytes);
    add_raw(name, std::move(bytes));
  }
  /// @brief Adds .npy bytes under `name` (".npy" is appended in the archive).
  void add_raw(const std::string& name, std::string npy_bytes);
  /// @brief The archive's bytes (stored entries, like np.savez).
  std::string bytes() const;
  /// @brief Writes the archive to `path` atomically. @throws h3d::Error naming the file.
  void save(const std::string& path) const;

 private:
  std::vector<std::pair<std::string, std::string>> entries_;
};

/// @brief CRC-32 (the zip/zlib polynomial) of a byte range.
std::uint32_t crc32(const void* data, std::size_t size, std::uint32_t crc = 0);

}  // namespace h3d::npz
