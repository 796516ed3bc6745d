#include "formats/files.hpp"

#include <dlfcn.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>

#include "formats/error.hpp"

namespace fs = std::filesystem;

#ifndef H3D_SOURCE_DATA_DIR
#define H3D_SOURCE_DATA_DIR "data"
#endif

namespace h3d::files {
namespace {

constexpr const char* kTempTag = ".h3dtmp.";

std::string errno_text(int e) {
  switch (e) {
    case ENOENT:
      return "no such file";
    case EACCES:
      return "permission denied";
    case EISDIR:
      return "is a folder, not a file";
    case ENOSPC:
      return "no space left on the device";
    case EDQUOT:
      return "disk quota exceeded";
    case EROFS:
      return "the file system is read-only";
    case ENOTDIR:
      return "a part of the path is not a folder";
    default:
      return std::strerror(e);
  }
}

struct Fd {
  int fd = -1;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

}  // namespace

void read_all(const std::string& path, std::vector<char>& out) {
  Fd f;
  f.fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (f.fd < 0) throw Error(path, "cannot be read: " + errno_text(errno));
  struct stat st {};
  if (::fstat(f.fd, &st) != 0) throw Error(path, "cannot be read: " + errno_text(errno));
  if (S_ISDIR(st.st_mode)) throw Error(path, "is a folder, not a file");
  if (!S_ISREG(st.st_mode)) throw Error(path, "is not a regular file");
  // One byte more than the file's size, so that reading it whole already meets the end of the file.
  std::size_t cap = st.st_size > 0 ? static_cast<std::size_t>(st.st_size) + 1 : 4096;
  out.resize(cap);
  std::size_t got = 0;
  for (;;) {
    if (got == out.size()) out.resize(out.size() * 2 + 4096);
    const ssize_t r = ::read(f.fd, out.data() + got, out.size() - got);
    if (r < 0) {
      if (errno == EINTR) continue;
      throw Error(path, "read failed: " + errno_text(errno));
    }
    if (r == 0) break;
    got += static_cast<std::size_t>(r);
  }
  out.resize(got);
}

std::string read_text(const std::string& path) {
  std::vector<char> buf;
  read_all(path, buf);
  return std::string(buf.begin(), buf.end());
}

void write_atomic(const std::string& path, std::string_view bytes, bool sync) {
  static std::atomic<unsigned long> counter{0};
  const fs::path target(path);
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw Error(path, "cannot create its folder: " + ec.message());
  const std::string tmp = (dir / ("." + target.filename().string() + kTempTag +
                                  std::to_string(::getpid()) + "." + std::to_string(counter++)))
                              .string();
  Fd f;
  f.fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (f.fd < 0) throw Error(path, "cannot be written: " + errno_text(errno));
  auto abandon = [&](const std::string& why) {
    ::close(f.fd);
    f.fd = -1;
    ::unlink(tmp.c_str());
    throw Error(path, why);
  };
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t w = ::write(f.fd, bytes.data() + done, bytes.size() - done);
    if (w < 0) {
      if (errno == EINTR) continue;
      abandon("write failed: " + errno_text(errno));
    }
    done += static_cast<std::size_t>(w);
  }
  if (sync && ::fsync(f.fd) != 0) abandon("flushing to disk failed: " + errno_text(errno));
  const int fd = f.fd;
  f.fd = -1;
  if (::close(fd) != 0) {
    ::unlink(tmp.c_str());
    throw Error(path, "write failed on close: " + errno_text(errno));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    throw Error(path, "cannot be put in place: " + errno_text(e));
  }
}

bool is_temporary_name(const std::string& name) {
  const std::string base = fs::path(name).filename().string();
  return !base.empty() && base[0] == '.' && base.find(kTempTag) != std::string::npos;
}

std::vector<std::string> find_below(const std::string& dir, const std::string& suffix) {
  std::vector<std::string> out;
  std::error_code ec;
  fs::recursive_directory_iterator it(dir, fs::directory_options::skip_permission_denied, ec);
  if (ec) throw Error(dir, "cannot list the folder: " + ec.message());
  for (const fs::recursive_directory_iterator end; it != end; it.increment(ec)) {
    if (ec) throw Error(dir, "cannot list the folder: " + ec.message());
    const std::string name = it->path().filename().string();
    if (!name.empty() && name[0] == '.') {  // hidden files and folders, our temporaries
      if (it->is_directory(ec)) it.disable_recursion_pending();
      continue;
    }
    if (name.size() < suffix.size() ||
        name.compare(name.size() - suffix.size(), suffix.size(), suffix))
      continue;
    if (it->is_regular_file(ec)) out.push_back(it->path().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::string relative_to(const std::string& path, const std::string& base) {
  const fs::path rel = fs::path(path).lexically_relative(fs::path(base));
  if (rel.empty() || *rel.begin() == "..") return fs::path(path).filename().string();
  return rel.string();
}

std::string stem(const std::string& path) {
  return fs::path(path).stem().string();
}

bool is_directory(const std::string& path) {
  std::error_code ec;
  return fs::is_directory(path, ec);
}

bool exists(const std::string& path) {
  std::error_code ec;
  return fs::exists(path, ec);
}

std::string exe_dir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string() : exe.parent_path().string();
}

std::string code_dir() {
  // A shared library's dli_fname is the path it was loaded from; the program's may be its argv[0].
  Dl_info info;
  if (dladdr(reinterpret_cast<void*>(&code_dir), &info) && info.dli_fname &&
      info.dli_fname[0] == '/') {
    std::error_code ec;
    const fs::path p = fs::canonical(info.dli_fname, ec);
    if (!ec) return p.parent_path().string();
  }
  return exe_dir();
}

std::string data_dir() {
  if (const char* env = std::getenv("H3D_DATA")) return env;
  const std::string code = code_dir();
  if (!code.empty()) {
    // PREFIX/bin/h3d, or PREFIX/lib/h3dkit/python/h3dkit*.so
    const char* up = code == exe_dir() ? ".." : "../../..";
    std::error_code ec;
    const fs::path installed = (fs::path(code) / up / "share" / "h3dkit").lexically_normal();
    if (fs::is_directory(installed, ec)) return installed.string();
  }
  return H3D_SOURCE_DATA_DIR;
}

}  // namespace h3d::files
