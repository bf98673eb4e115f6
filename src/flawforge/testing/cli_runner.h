// Runs the flawforge executable (path in env FF_CLI, set by CTest) and other
// programs from tests.
#pragma once

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "flawforge/util/file.h"

namespace flawforge::testing {

struct CliResult {
  int exit_code = -1;
  std::string out, err;
};

inline std::string CliPath() {
  const char* cli = std::getenv("FF_CLI");
  return cli != nullptr ? cli : "build/bin/flawforge";
}

// Starts `program` (looked up on PATH when it has no '/') with `args` and
// extra environment `env` ("NAME=value"); its stdout and stderr go to the
// files named. With `own_process_group`, the program leads a process group
// of its own (id: its pid), which kill(-pid, ...) signals whole with every
// process it starts (mpirun's ranks).
inline pid_t SpawnProgram(const std::string& program, const std::vector<std::string>& args,
                          const std::filesystem::path& stdout_path,
                          const std::filesystem::path& stderr_path,
                          const std::vector<std::string>& env = {},
                          bool own_process_group = false) {
  std::fflush(stdout);  // else the child flushes our buffered output a second time
  std::fflush(stderr);
  const pid_t pid = fork();
  if (pid == 0) {
    if (own_process_group) setpgid(0, 0);
    const std::string out = stdout_path.string(), err = stderr_path.string();
    if (!freopen(out.c_str(), "w", stdout) || !freopen(err.c_str(), "w", stderr)) _exit(127);
    for (const auto& e : env) putenv(const_cast<char*>(e.c_str()));
    std::vector<char*> argv;
    argv.push_back(const_cast<char*>(program.c_str()));
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execvp(program.c_str(), argv.data());
    _exit(127);
  }
  return pid;
}

// Waits for `pid` to end; its exit code, or 128 + N for a death by signal N.
inline int WaitForExit(pid_t pid) {
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

// Waits at most `timeout_s` seconds for `pid`, started with its own process
// group, to end: its exit code (128 + N for a death by signal N), or -1
// when it ran too long, after which the whole group has been killed.
inline int WaitForExitWithin(pid_t pid, double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  int status = 0;
  while (waitpid(pid, &status, WNOHANG) == 0) {
    if (std::chrono::steady_clock::now() > deadline) {
      kill(-pid, SIGKILL);
      waitpid(pid, &status, 0);
      return -1;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

// Starts the CLI with `args` and extra environment `env` ("NAME=value");
// stdout/stderr go to stdout.txt / stderr.txt in `dir`.
inline pid_t SpawnCli(const std::vector<std::string>& args, const std::filesystem::path& dir,
                      const std::vector<std::string>& env = {}) {
  return SpawnProgram(CliPath(), args, dir / "stdout.txt", dir / "stderr.txt", env);
}

// Runs the CLI to completion; exit code 128 + N for a death by signal N.
inline CliResult RunCli(const std::vector<std::string>& args, const std::filesystem::path& dir,
                        const std::vector<std::string>& env = {}) {
  CliResult r;
  r.exit_code = WaitForExit(SpawnCli(args, dir, env));
  r.out = ReadFile(dir / "stdout.txt");
  r.err = ReadFile(dir / "stderr.txt");
  return r;
}

}  // namespace flawforge::testing
