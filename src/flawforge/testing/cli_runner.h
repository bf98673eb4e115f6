// Runs the flawforge executable from tests (path in env FF_CLI, set by CTest).
#pragma once

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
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

// Starts the CLI with `args` and extra environment `env` ("NAME=value");
// stdout/stderr go to stdout.txt / stderr.txt in `dir`.
inline pid_t SpawnCli(const std::vector<std::string>& args, const std::filesystem::path& dir,
                      const std::vector<std::string>& env = {}) {
  std::fflush(stdout);  // else the child flushes our buffered output a second time
  std::fflush(stderr);
  const pid_t pid = fork();
  if (pid == 0) {
    const std::string out = (dir / "stdout.txt").string(), err = (dir / "stderr.txt").string();
    if (!freopen(out.c_str(), "w", stdout) || !freopen(err.c_str(), "w", stderr)) _exit(127);
    for (const auto& e : env) putenv(const_cast<char*>(e.c_str()));
    std::vector<char*> argv;
    const std::string cli = CliPath();
    argv.push_back(const_cast<char*>(cli.c_str()));
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(cli.c_str(), argv.data());
    _exit(127);
  }
  return pid;
}

// Runs the CLI to completion; exit code 128 + N for a death by signal N.
inline CliResult RunCli(const std::vector<std::string>& args, const std::filesystem::path& dir,
                        const std::vector<std::string>& env = {}) {
  const pid_t pid = SpawnCli(args, dir, env);
  int status = 0;
  waitpid(pid, &status, 0);
  CliResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  r.out = ReadFile(dir / "stdout.txt");
  r.err = ReadFile(dir / "stderr.txt");
  return r;
}

}  // namespace flawforge::testing
