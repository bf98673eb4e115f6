#include "flawforge/util/file.h"

#include <fcntl.h>
#include <openssl/evp.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>
#include <thread>

#include "flawforge/util/error.h"

namespace flawforge {
namespace {

std::atomic<int64_t>& FaultBudget() {
  static std::atomic<int64_t> budget = [] {
    const char* env = std::getenv("FLAWFORGE_FAULT_ENOSPC_AFTER_BYTES");
    return env != nullptr ? std::atoll(env) : int64_t{-1};
  }();
  return budget;
}

// write(2) with the fault hook; returns bytes written or -1 with errno set.
ssize_t WriteSome(int fd, const char* data, size_t n) {
  auto& budget = FaultBudget();
  int64_t left = budget.load();
  if (left >= 0) {
    if (left == 0) {
      errno = ENOSPC;
      return -1;
    }
    n = std::min<size_t>(n, static_cast<size_t>(left));
    budget.fetch_sub(static_cast<int64_t>(n));
  }
  return ::write(fd, data, n);
}

std::string TempName(const fs::path& path) {
  std::ostringstream os;
  os << path.filename().string() << ".ff-" << ::getpid() << "-"
     << std::hash<std::thread::id>{}(std::this_thread::get_id()) % 1000000 << ".tmp";
  return (path.parent_path() / os.str()).string();
}

Error WriteError(const fs::path& path, int err) {
  std::string fix = "check that the folder is writable";
  if (err == ENOSPC || err == EDQUOT) {
    fix = "free space on the disk (or write to another folder with -o), then rerun with --resume";
  } else if (err == EACCES || err == EPERM || err == EROFS) {
    fix = "choose an output folder you can write to (-o), or fix its permissions";
  }
  return Error("could not write file: " + std::string(std::strerror(err)), path.string(), fix);
}

}  // namespace

void SetWriteFaultAfterBytes(int64_t bytes) { FaultBudget().store(bytes); }

bool IsTempFileName(const std::string& name) {
  return name.size() > 4 && name.ends_with(".tmp") && name.find(".ff-") != std::string::npos;
}

void WriteFileAtomic(const fs::path& path, std::string_view data) {
  std::error_code ec;
  if (path.has_parent_path()) {
    fs::create_directories(path.parent_path(), ec);
    if (ec) throw WriteError(path.parent_path(), ec.value());
  }
  const std::string tmp = TempName(path);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw WriteError(path, errno);
  size_t off = 0;
  while (off < data.size()) {
    const ssize_t w = WriteSome(fd, data.data() + off, data.size() - off);
    if (w < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      throw WriteError(path, err);
    }
    off += static_cast<size_t>(w);
  }
  if (::close(fd) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw WriteError(path, err);
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw WriteError(path, err);
  }
}

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    throw Error("could not open file: " + std::string(std::strerror(errno)), path.string(),
                "check that the path exists and is readable");
  }
  std::ostringstream os;
  os << in.rdbuf();
  if (in.bad()) throw Error("could not read file", path.string(), "check the file");
  return os.str();
}

std::string Sha256Hex(std::string_view data) {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  FF_CHECK(EVP_Digest(data.data(), data.size(), digest, &len, EVP_sha256(), nullptr) == 1);
  static const char* const kHex = "0123456789abcdef";
  std::string out(2 * len, '0');
  for (unsigned i = 0; i < len; ++i) {
    out[2 * i] = kHex[digest[i] >> 4];
    out[2 * i + 1] = kHex[digest[i] & 15];
  }
  return out;
}

}  // namespace flawforge
