// Minimal thread-safe logging to stderr.
#pragma once

#include <sstream>
#include <string>
#include <utility>
#include <vector>

namespace flawforge {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3, kOff = 4 };

// Sets the lowest level that is printed (default kInfo; env
// FLAWFORGE_LOG=debug|info|warning|error).
void SetLogLevel(LogLevel level);
LogLevel GetLogLevel();
// Writes one line "[level] message" to stderr, atomically with respect to other log lines.
void LogLine(LogLevel level, const std::string& message);

// In a child process forked to run a third-party reader (geometry/
// child_read.h): from now on, lines are kept in memory instead of printed,
// without the log's mutex (another thread of the parent may have held it at
// the fork). TakeCapturedLog hands them over, to send to the parent.
void CaptureLogInThisProcess();
std::vector<std::pair<LogLevel, std::string>> TakeCapturedLog();

namespace internal {
class LogMessage {
 public:
  explicit LogMessage(LogLevel level) : level_(level) {}
  ~LogMessage() { LogLine(level_, os_.str()); }
  std::ostringstream& stream() { return os_; }

 private:
  LogLevel level_;
  std::ostringstream os_;
};
}  // namespace internal

}  // namespace flawforge

// Usage: FF_LOG(Info) << "text"; (safe inside an unbraced if).
#define FF_LOG(level)                                                                     \
  for (bool ff_log_once_ = ::flawforge::LogLevel::k##level >= ::flawforge::GetLogLevel(); \
       ff_log_once_; ff_log_once_ = false)                                                \
  ::flawforge::internal::LogMessage(::flawforge::LogLevel::k##level).stream()
