#include "formats/files.hpp"

#include <dlfcn.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <mutex>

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

namespace {

// Opens `path` for reading, a regular file (its stat in st). @throws Error naming it.
void open_regular(const std::string& path, Fd& f, struct stat& st) {
  f.fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (f.fd < 0) throw Error(path, "cannot be read: " + errno_text(errno));
  if (::fstat(f.fd, &st) != 0) throw Error(path, "cannot be read: " + errno_text(errno));
  if (S_ISDIR(st.st_mode)) throw Error(path, "is a folder, not a file");
  if (!S_ISREG(st.st_mode)) throw Error(path, "is not a regular file");
}

// Reads the open file to its end into `out`.
void read_open(const std::string& path, const Fd& f, const struct stat& st,
               std::vector<char>& out) {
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

}  // namespace

void read_all(const std::string& path, std::vector<char>& out) {
  Fd f;
  struct stat st {};
  open_regular(path, f, st);
  read_open(path, f, st, out);
}

namespace {

// Files below this size are read, larger ones mapped (map_threshold()). Reading wins by far at
// the sizes of motion clips: each 4 KB page of a mapping costs a page fault on first read and its
// share of a TLB flush when it is unmapped, on this kind of VM 3x the time of copying it (h3d
// convert of 2,000 clips of 210 KB, -j2: 0.30 s mapped from 64 KB, 0.09 s read); a mapping only
// saves holding a copy of a very large file.
std::atomic<std::size_t> map_min{std::size_t{64} << 20};

// The mapping a thread reads inside HeldFile::guarded(), for the SIGBUS handler (which reads it
// only on a thread that armed it, whose block of thread-local storage exists by then).
struct GuardedRange {
  const char* begin = nullptr;
  const char* end = nullptr;
  bool hit = false;
};
thread_local GuardedRange t_guarded;

struct sigaction g_previous_bus {};
std::uintptr_t g_page = 4096;

// SIGBUS on a page of the guarded mapping (its file shrank): a page of zeros is mapped in its place
// and the read goes on; the range records it. Any other SIGBUS goes to the handler there was
// before, or to the default action (the process ends as it would have).
void on_sigbus(int sig, siginfo_t* info, void* ctx) {
  GuardedRange& g = t_guarded;
  const char* at = static_cast<const char*>(info->si_addr);
  if (at >= g.begin && at < g.end) {
    void* p = reinterpret_cast<void*>(reinterpret_cast<std::uintptr_t>(at) & ~(g_page - 1));
    if (::mmap(p, g_page, PROT_READ, MAP_PRIVATE | MAP_ANONYMOUS | MAP_FIXED, -1, 0) !=
        MAP_FAILED) {
      g.hit = true;
      return;
    }
  }
  if (g_previous_bus.sa_flags & SA_SIGINFO) {
    if (g_previous_bus.sa_sigaction) return g_previous_bus.sa_sigaction(sig, info, ctx);
  } else if (g_previous_bus.sa_handler != SIG_DFL && g_previous_bus.sa_handler != SIG_IGN) {
    return g_previous_bus.sa_handler(sig);
  }
  // The default action: the fault happens again on return, without this handler.
  struct sigaction dfl {};
  dfl.sa_handler = SIG_DFL;
  ::sigaction(SIGBUS, &dfl, nullptr);
}

void install_sigbus_handler() {
  static std::once_flag once;
  std::call_once(once, [] {
    g_page = static_cast<std::uintptr_t>(::sysconf(_SC_PAGESIZE));
    struct sigaction sa {};
    sa.sa_sigaction = on_sigbus;
    sa.sa_flags = SA_SIGINFO | SA_NODEFER;
    sigemptyset(&sa.sa_mask);
    ::sigaction(SIGBUS, &sa, &g_previous_bus);
  });
}

}  // namespace

HeldFile::~HeldFile() {
  close();
}

HeldFile& HeldFile::operator=(HeldFile&& o) noexcept {
  if (this == &o) return *this;
  close();
  buf_ = std::move(o.buf_);
  map_ = std::exchange(o.map_, nullptr);
  map_size_ = std::exchange(o.map_size_, 0);
  size_ = std::exchange(o.size_, 0);
  data_ = map_ ? static_cast<const char*>(map_) : buf_.data();
  o.data_ = nullptr;
  return *this;
}

void HeldFile::close() {
  if (map_) ::munmap(map_, map_size_);
  map_ = nullptr;
  map_size_ = 0;
  data_ = nullptr;
  size_ = 0;
}

std::size_t map_threshold(std::size_t bytes) {
  return map_min.exchange(bytes);
}

void HeldFile::open(const std::string& path) {
  close();
  Fd f;
  struct stat st {};
  open_regular(path, f, st);
  const std::size_t n = static_cast<std::size_t>(st.st_size);
  if (n >= map_min.load(std::memory_order_relaxed)) {
    void* m = ::mmap(nullptr, n, PROT_READ, MAP_PRIVATE, f.fd, 0);
    if (m != MAP_FAILED) {
      install_sigbus_handler();
      map_ = m;
      map_size_ = n;
      data_ = static_cast<const char*>(m);
      size_ = n;
      return;
    }
  }
  read_open(path, f, st, buf_);
  data_ = buf_.data();
  size_ = buf_.size();
}

void HeldFile::arm() {
  t_guarded = {data_, data_ + (map_ ? map_size_ : 0), false};
}

bool HeldFile::disarm() {
  const bool hit = t_guarded.hit;
  t_guarded = {};
  return !hit;
}

std::string read_text(const std::string& path) {
  std::vector<char> buf;
  read_all(path, buf);
  return std::string(buf.begin(), buf.end());
}

namespace {

// Writes all of `bytes` to fd; false with errno set on failure.
bool write_whole(int fd, std::string_view bytes) {
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t w = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (w < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    done += static_cast<std::size_t>(w);
  }
  return true;
}

std::string temporary_name(const fs::path& dir, const fs::path& target) {
  static std::atomic<unsigned long> counter{0};
  return (dir / ("." + target.filename().string() + kTempTag + std::to_string(::getpid()) + "." +
                 std::to_string(counter++)))
      .string();
}

#ifdef O_TMPFILE
// The unnamed-file path of write_atomic(): the bytes go into a file without a name in the target's
// folder (O_TMPFILE), which is linked in under the target's name once complete: one change of the
// folder (the link) instead of two (creating the temporary name, renaming it), and nothing left
// behind by a process killed on the way. Where the target exists, the unnamed file is linked under
// a temporary name and renamed over it. Returns kUnnamedMissing, with nothing written, where the
// folder (or a part of its path) is missing, kUnnamedNone, with nothing in place, where the file
// system or the system has no unnamed files or refuses to link them (or /proc is missing): the
// caller takes the named path.
enum UnnamedResult { kUnnamedDone, kUnnamedMissing, kUnnamedNone };
UnnamedResult write_unnamed(const std::string& path, const fs::path& dir, const fs::path& target,
                            std::string_view bytes, bool sync) {
  Fd f;
  f.fd = ::open(dir.c_str(), O_TMPFILE | O_WRONLY | O_CLOEXEC, 0644);
  if (f.fd < 0) return errno == ENOENT || errno == ENOTDIR ? kUnnamedMissing : kUnnamedNone;
  if (!write_whole(f.fd, bytes)) throw Error(path, "write failed: " + errno_text(errno));
  if (sync && ::fsync(f.fd) != 0)
    throw Error(path, "flushing to disk failed: " + errno_text(errno));
  const std::string self = "/proc/self/fd/" + std::to_string(f.fd);
  auto close_file = [&](const std::string& linked) {
    const int fd = f.fd;
    f.fd = -1;
    if (::close(fd) != 0) {
      const int e = errno;
      ::unlink(linked.c_str());
      throw Error(path, "write failed on close: " + errno_text(e));
    }
  };
  if (::linkat(AT_FDCWD, self.c_str(), AT_FDCWD, path.c_str(), AT_SYMLINK_FOLLOW) == 0) {
    close_file(path);  // nothing was there: a failure unlinks what was linked
    return kUnnamedDone;
  }
  // No /proc, links refused: the named path (this file vanishes when closed).
  if (errno != EEXIST) return kUnnamedNone;
  // The target exists: linked under a temporary name and closed (its errors checked) before it is
  // renamed over the target, so that a failure leaves the old file as it was.
  const std::string tmp = temporary_name(dir, target);
  if (::linkat(AT_FDCWD, self.c_str(), AT_FDCWD, tmp.c_str(), AT_SYMLINK_FOLLOW) != 0)
    return kUnnamedNone;
  close_file(tmp);
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    throw Error(path, "cannot be put in place: " + errno_text(e));
  }
  return kUnnamedDone;
}
#endif

}  // namespace

void write_atomic(const std::string& path, std::string_view bytes, bool sync) {
  const fs::path target(path);
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  // The folder is made where it is missing, found so by the first attempt to write (a folder
  // that exists, the common case, costs no look-up of its path).
  auto make_folder = [&] {
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) throw Error(path, "cannot create its folder: " + ec.message());
  };
#ifdef O_TMPFILE
  UnnamedResult r = write_unnamed(path, dir, target, bytes, sync);
  if (r == kUnnamedMissing) {
    make_folder();
    r = write_unnamed(path, dir, target, bytes, sync);
  }
  if (r == kUnnamedDone) return;
#endif
  const std::string tmp = temporary_name(dir, target);
  Fd f;
  const int flags = O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC;
  f.fd = ::open(tmp.c_str(), flags, 0644);
  if (f.fd < 0 && (errno == ENOENT || errno == ENOTDIR)) {
    make_folder();
    f.fd = ::open(tmp.c_str(), flags, 0644);
  }
  if (f.fd < 0) throw Error(path, "cannot be written: " + errno_text(errno));
  auto abandon = [&](const std::string& why) {
    ::close(f.fd);
    f.fd = -1;
    ::unlink(tmp.c_str());
    throw Error(path, why);
  };
  if (!write_whole(f.fd, bytes)) abandon("write failed: " + errno_text(errno));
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
