#include "flawforge/geometry/child_read.h"

#include <fcntl.h>
#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <utility>
#include <vector>

#include "flawforge/util/error.h"
#include "flawforge/util/log.h"

namespace flawforge::geometry {
namespace {

void PutBytes(std::string& out, const void* data, size_t n) {
  out.append(static_cast<const char*>(data), n);
}

void PutSize(std::string& out, uint64_t n) { PutBytes(out, &n, sizeof(n)); }

void PutString(std::string& out, const std::string& s) {
  PutSize(out, s.size());
  out += s;
}

template <typename T>
void PutVector(std::string& out, const std::vector<T>& v) {
  static_assert(std::is_trivially_copyable_v<T>);
  PutSize(out, v.size());
  PutBytes(out, v.data(), v.size() * sizeof(T));
}

// Eigen's fixed-size vectors, coordinate by coordinate.
template <int N>
void PutPoints(std::string& out, const std::vector<Eigen::Matrix<float, N, 1>>& v) {
  PutSize(out, v.size());
  for (const auto& p : v) PutBytes(out, p.data(), N * sizeof(float));
}

// Reads what the Put functions wrote.
class Reader {
 public:
  explicit Reader(const std::string& bytes) : bytes_(bytes) {}
  void Get(void* data, size_t n) {
    Need(n);
    std::memcpy(data, bytes_.data() + at_, n);
    at_ += n;
  }
  uint64_t Size() {
    uint64_t n = 0;
    Get(&n, sizeof(n));
    return n;
  }
  std::string String() {
    const uint64_t n = Size();
    Need(n);
    std::string s = bytes_.substr(at_, n);
    at_ += n;
    return s;
  }
  template <int N>
  std::vector<Eigen::Matrix<float, N, 1>> Points() {
    const uint64_t n = Size();
    Need(n * N * sizeof(float));
    std::vector<Eigen::Matrix<float, N, 1>> v(n);
    for (auto& p : v) Get(p.data(), N * sizeof(float));
    return v;
  }
  template <typename T>
  std::vector<T> Vector() {
    const uint64_t n = Size();
    Need(n * sizeof(T));
    std::vector<T> v(n);
    Get(v.data(), n * sizeof(T));
    return v;
  }

 private:
  void Need(uint64_t n) const {
    if (n > bytes_.size() - at_) throw InternalError("a child reader's reply is cut short");
  }
  const std::string& bytes_;
  size_t at_ = 0;
};

enum Kind : char { kMesh = 0, kUserError = 1, kOtherError = 2 };

}  // namespace
}  // namespace flawforge::geometry

// Present only in a sanitizer build (weak: null otherwise). The name is the
// sanitizer runtime's, so it is reserved by design.
// NOLINTNEXTLINE(bugprone-reserved-identifier)
extern "C" void __sanitizer_set_death_callback(void (*callback)()) __attribute__((weak));

namespace flawforge::geometry {
namespace {

// A crash in the child is the parent's to report: the handlers the child
// inherited (a fuzzer's crash handler, a sanitizer's death callback) would
// report it as the parent's own and write its input out as a finding.
void DieQuietlyOnCrash() {
  for (const int sig : {SIGSEGV, SIGBUS, SIGILL, SIGFPE, SIGABRT}) std::signal(sig, SIG_DFL);
  if (__sanitizer_set_death_callback != nullptr) __sanitizer_set_death_callback(nullptr);
}

[[noreturn]] void RunChild(int fd, const std::function<TriangleMesh()>& read) {
  DieQuietlyOnCrash();
  // The readers' own prints must not reach the command's output (which may
  // be JSON for a pipe): the child's stdout goes nowhere; its reply and log
  // lines go back through `fd`.
  const int devnull = ::open("/dev/null", O_WRONLY);
  if (devnull >= 0) {
    ::dup2(devnull, STDOUT_FILENO);
    ::close(devnull);
  }
  CaptureLogInThisProcess();
  std::string out;
  try {
    const TriangleMesh mesh = read();
    out += static_cast<char>(kMesh);
    PutPoints(out, mesh.positions);
    PutPoints(out, mesh.normals);
    PutPoints(out, mesh.uvs);
    PutVector(out, mesh.triangles);
    PutVector(out, mesh.region);
    PutSize(out, mesh.region_names.size());
    for (const std::string& name : mesh.region_names) PutString(out, name);
  } catch (const Error& e) {
    out.assign(1, static_cast<char>(kUserError));
    PutString(out, e.what_text());
    PutString(out, e.where());
    PutString(out, e.fix());
  } catch (const std::exception& e) {
    out.assign(1, static_cast<char>(kOtherError));
    PutString(out, e.what());
  } catch (...) {
    out.assign(1, static_cast<char>(kOtherError));
    PutString(out, "an unknown exception");
  }
  const auto lines = TakeCapturedLog();
  PutSize(out, lines.size());
  for (const auto& [level, text] : lines) {
    out += static_cast<char>(level);
    PutString(out, text);
  }
  for (size_t at = 0; at < out.size();) {
    const ssize_t n = ::write(fd, out.data() + at, out.size() - at);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) ::_exit(3);
    at += static_cast<size_t>(n);
  }
  ::_exit(0);
}

// How long a child may stay silent: a large assembly tessellates in
// minutes; one that sends nothing for this long is stuck, and is killed.
constexpr int kChildSilenceLimitS = 1800;

TriangleMesh ReadHere(const std::string& path, const std::string& reader, const std::string& fix,
                      const std::function<TriangleMesh()>& read) {
  int fds[2];
  if (::pipe(fds) != 0) {
    throw Error("cannot start " + reader + ": " + std::strerror(errno), path,
                "free system resources (open files, processes) and try again");
  }
  // What the parent has buffered must not be written twice (by the child's
  // copy of the buffer).
  std::fflush(nullptr);
  std::cout.flush();
  const pid_t pid = ::fork();
  if (pid < 0) {
    const int err = errno;
    ::close(fds[0]);
    ::close(fds[1]);
    throw Error("cannot start " + reader + ": " + std::strerror(err), path,
                "free memory or processes and try again");
  }
  if (pid == 0) {
    ::close(fds[0]);
    RunChild(fds[1], read);
  }
  ::close(fds[1]);
  std::string reply;
  bool stuck = false;
  std::vector<char> buf(1 << 16);
  for (;;) {
    pollfd p{fds[0], POLLIN, 0};
    const int ready = ::poll(&p, 1, kChildSilenceLimitS * 1000);
    if (ready < 0 && errno == EINTR) continue;
    if (ready <= 0) {
      stuck = true;
      break;
    }
    const ssize_t n = ::read(fds[0], buf.data(), buf.size());
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    reply.append(buf.data(), static_cast<size_t>(n));
  }
  ::close(fds[0]);
  if (stuck) ::kill(pid, SIGKILL);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (stuck) {
    throw Error(
        reader + " sent nothing for " + std::to_string(kChildSilenceLimitS) + " s and was stopped",
        path, fix);
  }
  if (WIFSIGNALED(status) || reply.empty()) {
    const std::string how = WIFSIGNALED(status)
                                ? std::string("crashed (") + strsignal(WTERMSIG(status)) + ")"
                                : "ended without a result";
    throw Error(reader + " " + how + " on this file", path, fix);
  }
  Reader in(reply);
  char kind = 0;
  in.Get(&kind, 1);
  TriangleMesh mesh;
  std::string what, where, error_fix;
  if (kind == kMesh) {
    mesh.positions = in.Points<3>();
    mesh.normals = in.Points<3>();
    mesh.uvs = in.Points<2>();
    mesh.triangles = in.Vector<Triangle>();
    mesh.region = in.Vector<int32_t>();
    const uint64_t regions = in.Size();
    for (uint64_t i = 0; i < regions; ++i) mesh.region_names.push_back(in.String());
  } else if (kind == kUserError) {
    what = in.String();
    where = in.String();
    error_fix = in.String();
  } else {
    what = in.String();
  }
  const uint64_t lines = in.Size();
  for (uint64_t i = 0; i < lines; ++i) {
    char level = 0;
    in.Get(&level, 1);
    const std::string text = in.String();
    if (static_cast<int>(level) >= static_cast<int>(GetLogLevel())) {
      LogLine(static_cast<LogLevel>(level), text);
    }
  }
  if (kind == kUserError) throw Error(what, where, error_fix);
  if (kind != kMesh) throw Error(reader + " failed on this file: " + what, path, fix);
  return mesh;
}

std::mutex& CacheMutex() {
  static std::mutex m;
  return m;
}

std::map<std::string, std::shared_ptr<const TriangleMesh>>& Cache() {
  static std::map<std::string, std::shared_ptr<const TriangleMesh>> cache;
  return cache;
}

// Files kept at once; a run reads one or a few.
constexpr size_t kCachedFiles = 8;

}  // namespace

std::string FileIdentity(const std::string& path) {
  std::error_code ec;
  const auto bytes = std::filesystem::file_size(path, ec);
  const auto time = std::filesystem::last_write_time(path, ec).time_since_epoch();
  return std::filesystem::absolute(path, ec).lexically_normal().string() + "|" +
         std::to_string(bytes) + "|" +
         std::to_string(std::chrono::duration_cast<std::chrono::nanoseconds>(time).count());
}

TriangleMesh ReadInChildProcess(const std::string& path, const std::string& reader,
                                const std::string& fix, const std::string& cache_key,
                                const std::function<TriangleMesh()>& read) {
  if (cache_key.empty()) return ReadHere(path, reader, fix, read);
  // One read at a time; the others then take its mesh.
  const std::lock_guard<std::mutex> lock(CacheMutex());
  auto& cache = Cache();
  if (const auto it = cache.find(cache_key); it != cache.end()) return *it->second;
  auto mesh = std::make_shared<const TriangleMesh>(ReadHere(path, reader, fix, read));
  if (cache.size() >= kCachedFiles) cache.clear();
  cache.emplace(cache_key, mesh);
  return *mesh;
}

}  // namespace flawforge::geometry
