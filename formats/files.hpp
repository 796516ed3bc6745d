#pragma once
/// @file
/// @brief File-system helpers shared by every batch command: whole-file reads with clear errors,
/// atomic writes (an unnamed file linked in, or a temporary file renamed), files held for reading
/// (mapped when large), and finding the `.npy` files below a folder.

#include <cstddef>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace h3d::files {

/// @brief Reads a whole regular file into `out` (resized to the file's size).
/// @throws h3d::Error naming the file: missing, a folder, unreadable, or changed while being read.
void read_all(const std::string& path, std::vector<char>& out);

/// @brief The size from which HeldFile maps a file instead of reading it (default 64 MB: below
/// it, reading is faster; see files.cpp), process-wide; for tests of the mapped path.
/// @return the size before.
std::size_t map_threshold(std::size_t bytes);

/// @brief A whole regular file held for reading: mapped read-only (the page cache's pages, no
/// copy) when it is very large (map_threshold()), read into a buffer of its own otherwise. A file that shrinks while it
/// is mapped (another process truncates it) would kill the reader with SIGBUS where it reads past
/// the new end; reads inside guarded() get zeros there instead, and guarded() says so.
class HeldFile {
 public:
  HeldFile() = default;
  HeldFile(const HeldFile&) = delete;
  HeldFile& operator=(const HeldFile&) = delete;
  HeldFile(HeldFile&& o) noexcept { *this = std::move(o); }
  HeldFile& operator=(HeldFile&& o) noexcept;
  ~HeldFile();

  /// @brief Holds `path` (releasing the file held before). @throws h3d::Error naming the file:
  /// missing, a folder, not a regular file, unreadable.
  void open(const std::string& path);
  /// @brief Releases the file (unmaps it).
  void close();
  const char* data() const { return data_; }
  std::size_t size() const { return size_; }

  /// @brief Runs fn(), which reads data(). @return false if a page of the file was gone when fn()
  /// read it (it read zeros there: what it made is not the file's), true otherwise.
  template <class Fn>
  bool guarded(Fn&& fn) {
    arm();
    try {
      fn();
    } catch (...) {
      disarm();
      throw;
    }
    return disarm();
  }

 private:
  void arm();
  bool disarm();

  const char* data_ = nullptr;
  std::size_t size_ = 0;
  void* map_ = nullptr;  // the mapping (nullptr: data_ is buf_'s)
  std::size_t map_size_ = 0;
  std::vector<char> buf_;
};

/// @brief Reads a whole text file. @throws h3d::Error naming the file.
std::string read_text(const std::string& path);

/// @brief Writes `bytes` to `path` atomically: a file without a name in the same folder
/// (O_TMPFILE) is written, optionally flushed to disk (`sync`), then linked in under `path`; where
/// `path` exists it is linked under a hidden temporary name and renamed over it, and where the
/// file system has no unnamed files a hidden temporary file is written and renamed. Parent folders
/// are created where missing. On any failure nothing appears under `path` (an existing file stays
/// as it was) and no temporary file is left.
/// @throws h3d::Error naming `path`.
void write_atomic(const std::string& path, std::string_view bytes, bool sync = false);

/// @brief True when `name` is a temporary file left by write_atomic() (e.g. by a killed process).
bool is_temporary_name(const std::string& name);

/// @brief All regular files below `dir` whose names end in `suffix` (recursively, following the
/// sorted order of paths, hidden and temporary files skipped). @throws h3d::Error if `dir` is
/// unreadable.
std::vector<std::string> find_below(const std::string& dir, const std::string& suffix);

/// @brief `path` relative to `base` (both as given, lexically), e.g. ("a/b/c.npy", "a") ->
/// "b/c.npy".
std::string relative_to(const std::string& path, const std::string& base);

/// @brief File name without folder and without its last extension: "a/b/012314.npy" -> "012314".
std::string stem(const std::string& path);

bool is_directory(const std::string& path);
bool exists(const std::string& path);

/// @brief The folder of the running program (/proc/self/exe's), "" when it cannot be told.
std::string exe_dir();

/// @brief The folder of the file that holds h3dkit's code in this process: the h3d program's
/// (PREFIX/bin), or the Python module's (PREFIX/lib/h3dkit/python) when Python loaded it; "" when
/// it cannot be told.
std::string code_dir();

/// @brief The folder of h3dkit's bundled data (the NAO model, the bundled networks, motions, joint
/// maps): $H3D_DATA when set; else PREFIX/share/h3dkit of the install layout when it exists
/// (code_dir() PREFIX/bin or PREFIX/lib/h3dkit/python); else the source tree's data/ folder the
/// build was configured from.
std::string data_dir();

}  // namespace h3d::files
