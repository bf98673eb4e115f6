#include "flawforge/util/log.h"

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <string_view>
#include <utility>
#include <vector>

namespace flawforge {
namespace {

LogLevel LevelFromEnv() {
  const char* env = std::getenv("FLAWFORGE_LOG");
  if (env == nullptr) return LogLevel::kInfo;
  std::string_view v(env);
  if (v == "debug") return LogLevel::kDebug;
  if (v == "warning") return LogLevel::kWarning;
  if (v == "error") return LogLevel::kError;
  if (v == "off") return LogLevel::kOff;
  return LogLevel::kInfo;
}

std::atomic<int>& Level() {
  static std::atomic<int> level{static_cast<int>(LevelFromEnv())};
  return level;
}

std::mutex& LogMutex() {
  static std::mutex mu;
  return mu;
}

struct Captured {
  std::atomic<bool> on{false};
  std::vector<std::pair<LogLevel, std::string>> lines;
};

Captured& Capture() {
  static Captured captured;
  return captured;
}

}  // namespace

void CaptureLogInThisProcess() { Capture().on.store(true); }

std::vector<std::pair<LogLevel, std::string>> TakeCapturedLog() {
  return std::move(Capture().lines);
}

void SetLogLevel(LogLevel level) { Level().store(static_cast<int>(level)); }
LogLevel GetLogLevel() { return static_cast<LogLevel>(Level().load()); }

void LogLine(LogLevel level, const std::string& message) {
  static const char* const kNames[] = {"debug", "info", "warning", "error", "off"};
  if (Capture().on.load()) {
    // One thread: the forked child that captures.
    Capture().lines.emplace_back(level, message);
    return;
  }
  std::lock_guard<std::mutex> lock(LogMutex());
  std::fprintf(stderr, "[%s] %s\n", kNames[static_cast<int>(level)], message.c_str());
  std::fflush(stderr);
}

}  // namespace flawforge
