// files::: whole-file reads, atomic writes that never leave a temporary behind, and the sorted
// listing of .npy files below a folder.

#include <gtest/gtest.h>

#include <unistd.h>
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
