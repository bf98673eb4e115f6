// Files: atomic writes (temp + rename), reads, hashing, paths.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace flawforge {

namespace fs = std::filesystem;

// What was written: the path and the content's identity.
struct FileRecord {
  std::string path;    // relative to the dataset root where one applies
  std::string sha256;  // lowercase hex
  int64_t bytes = 0;
};

// Writes `data` to `path` atomically: to a temporary file in the same folder,
// then rename. A reader (or a resumed run) never sees a partial file. Creates
// parent folders. Throws flawforge::Error (with errno text and a fix) on
// failure, removing the temporary file.
void WriteFileAtomic(const fs::path& path, std::string_view data);

// Reads a whole file; throws flawforge::Error if it cannot.
std::string ReadFile(const fs::path& path);

// SHA-256 of `data` as lowercase hex.
std::string Sha256Hex(std::string_view data);

// Whether `name` is one of our temporary files (removed by a resumed run).
bool IsTempFileName(const std::string& name);

// Test hook: after `bytes` more bytes are written by WriteFileAtomic, every
// write fails with ENOSPC (< 0 disables). Also read once from the environment
// variable FLAWFORGE_FAULT_ENOSPC_AFTER_BYTES, so CLI tests can simulate a full disk.
void SetWriteFaultAfterBytes(int64_t bytes);

}  // namespace flawforge
