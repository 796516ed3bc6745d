// files::: whole-file reads, atomic writes that never leave a temporary behind, and the sorted
// listing of .npy files below a folder.

#include <gtest/gtest.h>

#include <unistd.h>
#include <cstdlib>
#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include "formats/error.hpp"
#include "formats/files.hpp"
#include "tests/support/test_support.hpp"
#include "tests/unit/formats/npy_builder.hpp"

namespace fs = std::filesystem;

namespace h3d {
namespace {

// Every entry of `dir` (recursively), as paths relative to it, sorted.
std::vector<std::string> listing(const std::string& dir) {
  std::vector<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    out.push_back(fs::relative(e.path(), dir).string());
  std::sort(out.begin(), out.end());
  return out;
}

TEST(FilesReadAll, ReadsWholeFilesOfEverySize) {
  const std::string dir = test::scratch_dir();
  for (std::size_t n : {0u, 1u, 4095u, 4096u, 4097u, 100000u}) {
    SCOPED_TRACE(n);
    std::string bytes(n, '\0');
    for (std::size_t i = 0; i < n; ++i) bytes[i] = static_cast<char>(i * 7);
    const std::string path = dir + "/f" + std::to_string(n);
    test::write_file(path, bytes);
    std::vector<char> out{'x', 'y'};  // stale content is replaced
    files::read_all(path, out);
    EXPECT_EQ(std::string(out.begin(), out.end()), bytes);
    EXPECT_EQ(files::read_text(path), bytes);
  }
}

TEST(FilesReadAll, ErrorsNameTheFile) {
  const std::string dir = test::scratch_dir();
  std::vector<char> out;
  try {
    files::read_all(dir + "/none.npy", out);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), dir + "/none.npy");
    EXPECT_EQ(e.problem(), "cannot be read: no such file");
  }
  try {
    files::read_all(dir, out);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), dir);
    EXPECT_EQ(e.problem(), "is a folder, not a file");
  }
}

// Files from `bytes` on mapped (files::map_threshold()) while it lives.
struct MappedFrom {
  explicit MappedFrom(std::size_t bytes) : before(files::map_threshold(bytes)) {}
  ~MappedFrom() { files::map_threshold(before); }
  std::size_t before;
};

TEST(FilesHeldFile, HoldsFilesOfEverySizeWhole) {
  const std::string dir = test::scratch_dir();
  const MappedFrom mapped(65536);
  files::HeldFile h;
  for (std::size_t n : {0u, 1u, 4096u, 65535u, 65536u, 300001u}) {  // read, and mapped
    SCOPED_TRACE(n);
    std::string bytes(n, '\0');
    for (std::size_t i = 0; i < n; ++i) bytes[i] = static_cast<char>(i * 7 + 1);
    const std::string path = dir + "/f" + std::to_string(n);
    test::write_file(path, bytes);
    h.open(path);  // (releases the one before)
    ASSERT_EQ(h.size(), n);
    std::string got;
    EXPECT_TRUE(h.guarded([&] { got.assign(h.data(), h.size()); }));
    EXPECT_EQ(got, bytes);
  }
  files::HeldFile moved = std::move(h);
  EXPECT_EQ(moved.size(), 300001u);
  EXPECT_EQ(moved.data()[1], static_cast<char>(8));
  try {
    h.open(dir + "/none.npy");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), dir + "/none.npy");
    EXPECT_EQ(e.problem(), "cannot be read: no such file");
  }
  EXPECT_THROW(h.open(dir), Error);  // a folder
}

// Another process truncates a mapped file: reads past the new end inside guarded() see zeros and
// guarded() reports it, instead of SIGBUS ending the process; exceptions leave the guard too.
TEST(FilesHeldFile, AFileThatShrinksWhileHeldReadsZerosAndIsReported) {
  const std::string dir = test::scratch_dir();
  const MappedFrom mapped(65536);
  const std::string path = dir + "/big.npy";
  test::write_file(path, std::string(300000, 'a'));
  files::HeldFile h;
  h.open(path);
  ASSERT_EQ(::truncate(path.c_str(), 1000), 0);
  std::size_t a = 0, zero = 0;
  EXPECT_FALSE(h.guarded([&] {
    for (std::size_t i = 0; i < h.size(); ++i) (h.data()[i] == 'a' ? a : zero) += 1;
  }));
  EXPECT_EQ(a, 1000u);
  EXPECT_EQ(zero, 299000u);
  EXPECT_TRUE(h.guarded([] {}));  // the next read starts clean
  EXPECT_THROW(h.guarded([] { throw Error("x", "y"); }), Error);
  h.close();
  h.open(path);
  EXPECT_EQ(h.size(), 1000u);
}

// By default a clip-sized file is read, not mapped: truncating it after open() changes nothing.
TEST(FilesHeldFile, ClipSizedFilesAreReadByDefault) {
  const std::string dir = test::scratch_dir();
  const std::string path = dir + "/clip.npy";
  test::write_file(path, std::string(1 << 20, 'a'));
  files::HeldFile h;
  h.open(path);
  ASSERT_EQ(::truncate(path.c_str(), 10), 0);
  std::size_t a = 0;
  EXPECT_TRUE(h.guarded([&] {
    for (std::size_t i = 0; i < h.size(); ++i) a += h.data()[i] == 'a';
  }));
  EXPECT_EQ(a, std::size_t{1} << 20);
}

// A SIGBUS outside guarded() (or outside the file held) still ends the process.
TEST(FilesHeldFileDeathTest, ASigbusOutsideTheGuardStillEndsTheProcess) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const std::string dir = test::scratch_dir();
  const std::string path = dir + "/big.npy";
  test::write_file(path, std::string(300000, 'a'));
  EXPECT_DEATH(
      {
        files::map_threshold(65536);
        files::HeldFile h;
        h.open(path);
        (void)h.guarded([] {});  // the handler is installed
        if (::truncate(path.c_str(), 10) != 0) std::abort();
        volatile char c = h.data()[200000];
        (void)c;
        std::exit(0);
      },
      "");
}

TEST(FilesWriteAtomic, WritesCreatesParentsAndLeavesNoTemporary) {
  const std::string dir = test::scratch_dir();
  const std::string path = dir + "/x/y/z/out.bin";
  files::write_atomic(path, std::string("first\0version", 13));
  EXPECT_EQ(files::read_text(path), std::string("first\0version", 13));
  files::write_atomic(path, "second", true);  // replaces, with fsync
  EXPECT_EQ(files::read_text(path), "second");
  files::write_atomic(path, "");
  EXPECT_EQ(files::read_text(path), "");
  EXPECT_EQ(listing(dir), (std::vector<std::string>{"x", "x/y", "x/y/z", "x/y/z/out.bin"}));
}

TEST(FilesWriteAtomic, RelativePathWithoutFolder) {
  const std::string dir = test::scratch_dir();
  const fs::path old = fs::current_path();
  fs::current_path(dir);
  files::write_atomic("plain.txt", "abc");
  fs::current_path(old);
  EXPECT_EQ(listing(dir), std::vector<std::string>{"plain.txt"});
}

TEST(FilesWriteAtomic, FailureLeavesNothingBehind) {
  const std::string dir = test::scratch_dir();
  // The target is an existing folder: the rename fails after the temporary was written.
  fs::create_directories(dir + "/taken/inner");
  try {
    files::write_atomic(dir + "/taken", "data");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), dir + "/taken");
    EXPECT_NE(e.problem().find("cannot be put in place"), std::string::npos) << e.what();
  }
  // A parent that is a file: the folder cannot be created.
  test::write_file(dir + "/afile", "x");
  try {
    files::write_atomic(dir + "/afile/sub/out.npy", "data");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), dir + "/afile/sub/out.npy");
    EXPECT_NE(e.problem().find("cannot create its folder"), std::string::npos) << e.what();
  }
  EXPECT_EQ(listing(dir), (std::vector<std::string>{"afile", "taken", "taken/inner"}));
}

TEST(FilesWriteAtomic, ReadOnlyFolderLeavesNoTemporary) {
  if (::geteuid() == 0) GTEST_SKIP() << "running as root: permissions are not enforced";
  const std::string dir = test::scratch_dir();
  const std::string ro = dir + "/ro";
  fs::create_directories(ro);
  fs::permissions(ro, fs::perms::owner_read | fs::perms::owner_exec);
  EXPECT_THROW(files::write_atomic(ro + "/out.npy", "data"), Error);
  fs::permissions(ro, fs::perms::owner_all);
  EXPECT_TRUE(fs::is_empty(ro));
}

TEST(FilesTemporary, NamesOfWriteAtomicTemporaries) {
  EXPECT_TRUE(files::is_temporary_name(".a.npy.h3dtmp.123.0"));
  EXPECT_TRUE(files::is_temporary_name("dir/sub/.000001.npy.h3dtmp.77.12"));
  EXPECT_FALSE(files::is_temporary_name("a.npy"));
  EXPECT_FALSE(files::is_temporary_name(".hidden.npy"));
  EXPECT_FALSE(files::is_temporary_name("a.npy.h3dtmp.1.2"));  // temporaries are hidden
  EXPECT_FALSE(files::is_temporary_name(".h3dtmp.dir/file.npy"));
}

TEST(FilesFindBelow, SortedRecursiveSkippingHiddenAndTemporaryFiles) {
  const std::string dir = test::scratch_dir();
  for (const char* f :
       {"b.npy", "a.npy", "sub/c.npy", "sub/deeper/d.npy", "a-b/e.npy", "x.txt", "notnpy.npy.txt",
        ".hidden.npy", ".hiddendir/f.npy", "sub/.g.npy", "sub/.c.npy.h3dtmp.1.0", "Z.npy"}) {
    fs::create_directories(fs::path(dir + "/" + f).parent_path());
    test::write_file(dir + "/" + f, "x");
  }
  fs::create_directories(dir + "/folder.npy");  // a folder named like a file is not listed
  const auto found = files::find_below(dir, ".npy");
  const std::vector<std::string> expected = {dir + "/Z.npy",     dir + "/a-b/e.npy",
                                             dir + "/a.npy",     dir + "/b.npy",
                                             dir + "/sub/c.npy", dir + "/sub/deeper/d.npy"};
  EXPECT_EQ(found, expected);
  EXPECT_EQ(files::find_below(dir, ".txt"),
            (std::vector<std::string>{dir + "/notnpy.npy.txt", dir + "/x.txt"}));
}

TEST(FilesFindBelow, MissingFolderIsAnErrorNamingIt) {
  const std::string dir = test::scratch_dir() + "/absent";
  try {
    files::find_below(dir, ".npy");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), dir);
  }
}

TEST(FilesPaths, RelativeToAndStem) {
  EXPECT_EQ(files::relative_to("a/b/c.npy", "a"), "b/c.npy");
  EXPECT_EQ(files::relative_to("a/b/c.npy", "a/"), "b/c.npy");
  EXPECT_EQ(files::relative_to("/x/y/z.npy", "/x"), "y/z.npy");
  EXPECT_EQ(files::relative_to("other/c.npy", "a"), "c.npy");  // outside the base: the file name
  EXPECT_EQ(files::stem("a/b/012314.npy"), "012314");
  EXPECT_EQ(files::stem("M000001.npy"), "M000001");
  const std::string dir = test::scratch_dir();
  EXPECT_TRUE(files::is_directory(dir));
  EXPECT_TRUE(files::exists(dir));
  EXPECT_FALSE(files::exists(dir + "/nope"));
  test::write_file(dir + "/f", "");
  EXPECT_FALSE(files::is_directory(dir + "/f"));
  EXPECT_TRUE(files::exists(dir + "/f"));
}

}  // namespace
}  // namespace h3d
