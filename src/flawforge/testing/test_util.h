// Helpers shared by tests: scratch folders and folder comparison.
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>

#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::testing {

namespace fs = std::filesystem;

// A fresh folder for one test, removed at the end.
class ScratchDir {
 public:
  ScratchDir() : ScratchDir(CurrentTestName()) {}
  // A folder named `name`: for a suite's shared files (SetUpTestSuite runs
  // outside any test), so that suites run in parallel do not share one.
  explicit ScratchDir(std::string name) {
    const char* base = std::getenv("FF_TEST_TMP");
    fs::path root = base != nullptr ? fs::path(base) : fs::temp_directory_path() / "flawforge_test";
    for (char& c : name) {
      if (c == '/') c = '_';
    }
    path_ = root / name;
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~ScratchDir() {
    if (std::getenv("FF_KEEP_TEST_FILES") == nullptr) {
      std::error_code ec;
      fs::remove_all(path_, ec);
    }
  }
  const fs::path& path() const { return path_; }
  fs::path operator/(const std::string& p) const { return path_ / p; }

 private:
  static std::string CurrentTestName() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    return info ? std::string(info->test_suite_name()) + "." + info->name() : "test";
  }
  fs::path path_;
};

// Relative path -> SHA-256 of every regular file under `root`.
inline std::map<std::string, std::string> TreeHashes(const fs::path& root) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    if (!e.is_regular_file()) continue;
    out[fs::relative(e.path(), root).string()] = Sha256Hex(ReadFile(e.path()));
  }
  return out;
}

// The source tree root (set by CTest), for example recipes.
inline fs::path SourceDir() {
  const char* s = std::getenv("FF_SOURCE_DIR");
  return s != nullptr ? fs::path(s) : fs::current_path();
}

// The full text of the flawforge::Error that `f()` throws; a test failure
// (and "") when it throws none.
template <typename F>
std::string ErrorOf(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.Format();
  }
  ADD_FAILURE() << "no flawforge::Error thrown";
  return {};
}

// The flawforge::Error that `f()` throws while the disk is "full": every
// write after `bytes` more fails with ENOSPC (util/file.h's hook, reset
// afterwards however `f` ends). A test failure, and an empty Error, when it
// throws none.
template <typename F>
Error ErrorOnFullDisk(int64_t bytes, F&& f) {
  struct Reset {
    ~Reset() { SetWriteFaultAfterBytes(-1); }
  } reset;
  SetWriteFaultAfterBytes(bytes);
  try {
    f();
  } catch (const Error& e) {
    return e;
  }
  ADD_FAILURE() << "no flawforge::Error thrown with a full disk";
  return Error("");
}

}  // namespace flawforge::testing
