// A progress reporter: on a terminal a bar with rate and ETA, redrawn in
// place; otherwise (a log file, CI) one plain line every few seconds.
#pragma once

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <mutex>
#include <string>

namespace flawforge {

class Progress {
 public:
  // `total` units of work, labelled `label` ("samples"). `out` defaults to stderr;
  // `tty` < 0 means detect with isatty(); `plain_interval_s` is the plain-line period.
  Progress(std::string label, int64_t total, std::FILE* out = nullptr, int tty = -1,
           double plain_interval_s = 5.0);
  ~Progress();

  // Adds `n` finished units; thread-safe.
  void Add(int64_t n = 1);
  // Prints the final line (idempotent; also called by the destructor).
  void Finish();
  // Formats seconds as "1h02m", "3m05s" or "12s".
  static std::string FormatDuration(double seconds);

 private:
  void Draw(bool final_line);

  std::string label_;
  int64_t total_;
  int64_t done_ = 0;
  std::FILE* out_;
  bool tty_;
  double plain_interval_s_;
  bool finished_ = false;
  std::chrono::steady_clock::time_point start_, last_draw_;
  std::mutex mu_;
};

}  // namespace flawforge
