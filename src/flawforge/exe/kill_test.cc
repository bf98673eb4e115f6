// kill -9 at points spread over a `train` and an `evaluate` run, then the
// documented way to continue (train: --resume when the folder holds a
// checkpoint, else the same command again; evaluate: the same command
// again) gives the result of an uninterrupted run. (generate and merge:
// cli_test.cc and pipeline/generate_test.cc; fit-material:
// fit/material_fit_test.cc.)
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/file.h"

namespace flawforge {
namespace {

using testing::RunCli;
using testing::ScratchDir;
using testing::SpawnCli;
using testing::WaitForExit;

// 16 samples of 128², cut into 64² patches: a dataset a tiny model trains
// on in seconds.
void WriteDataset(const ScratchDir& dir) {
  std::ofstream(dir / "r.yaml") << "version: 1\n"
                                   "seed: 3\n"
                                   "count: 16\n"
                                   "input:\n"
                                   "  builtin: {finish: brushed, width: 128, height: 128}\n"
                                   "  pixel_size_um: 40\n"
                                   "generator: surface\n"
                                   "surface:\n"
                                   "  lights: [{azimuth_deg: 30, elevation_deg: 20}]\n"
                                   "  defects:\n"
                                   "    - {type: pit, count: {choice: [0, 1, 2]}, depth_um: 90,\n"
                                   "       radius_mm: 0.5}\n"
                                   "patches: {size: 64, stride: 64, keep_ok: 1.0}\n";
  const auto r =
      RunCli({"generate", (dir / "r.yaml").string(), "-o", (dir / "data").string()}, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
}

std::vector<std::string> TrainArgs(const ScratchDir& dir, const std::string& out) {
  return {"train",        (dir / "data").string(),
          "-o",           (dir / out).string(),
          "--width",      "0.25",
          "--input-size", "32",
          "--epochs",     "4",
          "--batch",      "16",
          "--threads",    "1",
          "--seed",       "11",
          "--patience",   "0"};
}

// Runs `args` in the background and kills it with SIGKILL after `ms`;
// whether the kill ended it (rather than the run having ended first).
bool KilledAfter(const std::vector<std::string>& args, const ScratchDir& dir, int ms) {
  const pid_t pid = SpawnCli(args, dir.path());
  std::this_thread::sleep_for(std::chrono::milliseconds(ms));
  kill(pid, SIGKILL);  // a no-op on a run that has ended: its status then says so
  return WaitForExit(pid) == 128 + SIGKILL;
}

int MillisOf(const std::function<void()>& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return static_cast<int>(
      std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - t0)
          .count());
}

// The training's outcome: the weights' bytes and the history of losses
// (without each epoch's wall time).
std::string ModelOf(const fs::path& dir) {
  const auto meta = nlohmann::json::parse(ReadFile(dir / "model.json"));
  nlohmann::json history = meta.at("training").at("history");
  for (auto& epoch : history) epoch.erase("seconds");
  return Sha256Hex(ReadFile(dir / "weights.pt")) + " " + history.dump();
}

TEST(Kill, TrainKilledAnywhereContinuesToTheSameModel) {
  ScratchDir dir;
  WriteDataset(dir);
  int clean_ms = 0;
  clean_ms = MillisOf([&] {
    const auto r = RunCli(TrainArgs(dir, "clean"), dir.path());
    ASSERT_EQ(r.exit_code, 0) << r.err;
  });
  const std::string clean = ModelOf(dir / "clean");
  int killed = 0;
  for (const double at : {0.2, 0.45, 0.7, 0.9}) {
    const std::string name = "k" + std::to_string(static_cast<int>(at * 100));
    killed += KilledAfter(TrainArgs(dir, name), dir, static_cast<int>(at * clean_ms)) ? 1 : 0;
    // The documented way on: --resume from a checkpoint, else start again.
    std::vector<std::string> again = TrainArgs(dir, name);
    if (fs::exists(dir / name / "checkpoint.json")) again.push_back("--resume");
    if (!fs::exists(dir / name / "model.json") || again.back() == "--resume") {
      const auto r = RunCli(again, dir.path());
      ASSERT_EQ(r.exit_code, 0) << name << ": " << r.err;
    }
    EXPECT_EQ(ModelOf(dir / name), clean) << "killed at " << at << " of the run";
  }
  EXPECT_GE(killed, 2) << "the runs ended before the kills (clean run " << clean_ms << " ms)";
}

// A checkpoint damaged on disk (cut short, or its JSON edited) is a clear
// error on --resume, exit 2, naming the file; before, a cut checkpoint.pt
// was libtorch's "internal error" and exit 1.
TEST(Kill, DamagedCheckpointIsAClearError) {
  ScratchDir dir;
  WriteDataset(dir);
  std::vector<std::string> first = TrainArgs(dir, "m");
  first.insert(first.end(), {"--max-epochs-this-run", "1"});
  ASSERT_EQ(RunCli(first, dir.path()).exit_code, 0);
  const std::string pt = ReadFile(dir / "m" / "checkpoint.pt");
  const std::string js = ReadFile(dir / "m" / "checkpoint.json");
  std::vector<std::string> resume = TrainArgs(dir, "m");
  resume.push_back("--resume");
  const std::vector<std::pair<std::string, std::string>> damages = {
      {"checkpoint.pt", pt.substr(0, pt.size() / 2)},
      {"checkpoint.json", js.substr(0, js.find("\"history\""))},
  };
  std::string key = js;
  key.replace(key.find("\"best_epoch\""), std::string("\"best_epoch\"").size(), "\"best_epoc\"");
  for (const auto& [file, bytes] : damages) {
    WriteFileAtomic(dir / "m" / "checkpoint.pt", pt);
    WriteFileAtomic(dir / "m" / "checkpoint.json", js);
    WriteFileAtomic(dir / "m" / file, bytes);
    const auto r = RunCli(resume, dir.path());
    EXPECT_EQ(r.exit_code, 2) << file << ": " << r.err;
    EXPECT_NE(r.err.find(file), std::string::npos) << r.err;
  }
  WriteFileAtomic(dir / "m" / "checkpoint.pt", pt);
  WriteFileAtomic(dir / "m" / "checkpoint.json", key);
  const auto r = RunCli(resume, dir.path());
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("checkpoint is damaged"), std::string::npos) << r.err;
}

TEST(Kill, EvaluateKilledAnywhereRerunsToTheSameReport) {
  ScratchDir dir;
  WriteDataset(dir);
  ASSERT_EQ(RunCli(TrainArgs(dir, "model"), dir.path()).exit_code, 0);
  auto args = [&](const std::string& out) {
    return std::vector<std::string>{"evaluate", (dir / "model").string(), (dir / "data").string(),
                                    "-o",       (dir / out).string(),     "--threads",
                                    "1"};
  };
  int clean_ms = 0;
  clean_ms = MillisOf([&] {
    const auto r = RunCli(args("clean"), dir.path());
    ASSERT_EQ(r.exit_code, 0) << r.err;
  });
  const std::string clean_metrics = ReadFile(dir / "clean" / "metrics.json");
  const std::string clean_scores = ReadFile(dir / "clean" / "scores.csv");
  int killed = 0;
  for (const double at : {0.3, 0.6, 0.9}) {
    const std::string name = "k" + std::to_string(static_cast<int>(at * 100));
    killed += KilledAfter(args(name), dir, static_cast<int>(at * clean_ms)) ? 1 : 0;
    const auto r = RunCli(args(name), dir.path());
    ASSERT_EQ(r.exit_code, 0) << name << ": " << r.err;
    EXPECT_EQ(ReadFile(dir / name / "metrics.json"), clean_metrics) << at;
    EXPECT_EQ(ReadFile(dir / name / "scores.csv"), clean_scores) << at;
  }
  EXPECT_GE(killed, 1) << "the runs ended before the kills (clean run " << clean_ms << " ms)";
}

}  // namespace
}  // namespace flawforge
