#include "flawforge/util/file.h"

#include <gtest/gtest.h>
#include <sys/mount.h>

#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"

namespace flawforge {
namespace {

using testing::ScratchDir;

TEST(File, AtomicWriteCreatesParentsAndLeavesNoTemp) {
  ScratchDir dir;
  const auto path = dir / "a/b/c.bin";
  WriteFileAtomic(path, "hello");
  EXPECT_EQ(ReadFile(path), "hello");
  WriteFileAtomic(path, "again");
  EXPECT_EQ(ReadFile(path), "again");
  int files = 0;
  for (const auto& e : fs::recursive_directory_iterator(dir.path())) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

TEST(File, Sha256KnownAnswers) {
  EXPECT_EQ(Sha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

TEST(File, TempNamesAreRecognised) {
  EXPECT_TRUE(IsTempFileName("x.png.ff-123-45.tmp"));
  EXPECT_FALSE(IsTempFileName("x.png"));
  EXPECT_FALSE(IsTempFileName("notes.tmp"));
}

TEST(File, ReadMissingFileIsAnError) {
  ScratchDir dir;
  try {
    ReadFile(dir / "missing");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(e.where().find("missing"), std::string::npos);
  }
}

// The fault hook fails writes with ENOSPC; the old file survives and no temp remains.
TEST(File, InjectedFullDiskKeepsTheOldFile) {
  ScratchDir dir;
  const auto path = dir / "f.bin";
  WriteFileAtomic(path, "old content");
  SetWriteFaultAfterBytes(3);
  try {
    WriteFileAtomic(path, "new content that does not fit");
    SetWriteFaultAfterBytes(-1);
    FAIL();
  } catch (const Error& e) {
    SetWriteFaultAfterBytes(-1);
    EXPECT_NE(e.what_text().find("No space left on device"), std::string::npos);
    EXPECT_NE(e.fix().find("free space"), std::string::npos);
  }
  EXPECT_EQ(ReadFile(path), "old content");
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir.path())) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

// A real full file system: a 64 KiB tmpfs, where mounting is allowed (root).
TEST(File, RealFullDiskOnTmpfs) {
  ScratchDir dir;
  const auto mnt = dir / "tiny";
  fs::create_directories(mnt);
  if (::mount("tmpfs", mnt.c_str(), "tmpfs", 0, "size=64k") != 0) {
    GTEST_SKIP() << "mounting a tmpfs is not permitted here (needs root); "
                    "InjectedFullDiskKeepsTheOldFile covers the same code path";
  }
  WriteFileAtomic(mnt / "small", "fits");
  const std::string big(256 * 1024, 'x');
  EXPECT_THROW(WriteFileAtomic(mnt / "big", big), Error);
  EXPECT_EQ(ReadFile(mnt / "small"), "fits");
  EXPECT_FALSE(fs::exists(mnt / "big"));
  ::umount(mnt.c_str());
}

}  // namespace
}  // namespace flawforge
