// Minimal thread-safe logging to stderr.
#pragma once

#include <sstream>
#include <string>

namespace flawforge {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3, kOff = 4 };

// Sets the lowest level that is printed (default kInfo; env
// FLAWFORGE_LOG=debug|info|warning|error).
void SetLogLevel(LogLevel level);
LogLevel GetLogLevel();
// Writes one line "[level] message" to stderr, atomically with respect to other log lines.
void LogLine(LogLevel level, const std::string& message);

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
