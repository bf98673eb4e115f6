// End-to-end tests of the flawforge executable: exit codes, messages, and the
// reliability promises (determinism, kill + resume, full disk) on real runs.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "flawforge/dataset/manifest.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"

namespace flawforge {
namespace {

using testing::ScratchDir;
using testing::SourceDir;
using testing::TreeHashes;

using testing::CliResult;
using testing::RunCli;

// Starts the CLI in the background.
pid_t Spawn(const std::vector<std::string>& args, const fs::path& dir) {
  return testing::SpawnCli(args, dir);
}

std::string Recipe() { return (SourceDir() / "examples" / "corrosion_pipe.yaml").string(); }

// A small variant of the default recipe (small images, fast).
std::string SmallRecipe(const ScratchDir& dir) {
  std::string text = ReadFile(Recipe());
  const auto pos = text.find("width: 512, height: 512");
  EXPECT_NE(pos, std::string::npos) << "examples/corrosion_pipe.yaml changed its builtin size line";
  text.replace(pos, std::string("width: 512, height: 512").size(), "width: 384, height: 384");
  const auto keep = text.find("keep_ok: 0.5");
  EXPECT_NE(keep, std::string::npos);
  text.replace(keep, std::string("keep_ok: 0.5").size(), "keep_ok: 1.0");
  const auto path = dir / "small.yaml";
  std::ofstream(path) << text;
  return path.string();
}

TEST(Cli, HelpAndExitCodes) {
  ScratchDir dir;
  auto r = RunCli({"--help"}, dir.path());
  EXPECT_EQ(r.exit_code, 0);
  for (const char* cmd : {"generate", "merge", "validate", "info"}) {
    EXPECT_NE(r.out.find(cmd), std::string::npos) << cmd;
    EXPECT_EQ(RunCli({cmd, "--help"}, dir.path()).exit_code, 0) << cmd;
  }
  EXPECT_EQ(RunCli({}, dir.path()).exit_code, 2);
  EXPECT_EQ(RunCli({"frobnicate"}, dir.path()).exit_code, 2);
  // A mistyped command is named, with the nearest one (after global flags too).
  r = RunCli({"-q", "genrate", "x.yaml"}, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("unknown command 'genrate'"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("did you mean 'generate'"), std::string::npos) << r.err;
  r = RunCli({"generate", Recipe(), "-o", (dir / "o").string(), "--shard", "3/2"}, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("shard"), std::string::npos) << r.err;
}

TEST(Cli, ValidateTheDefaultRecipe) {
  ScratchDir dir;
  const auto r = RunCli({"validate", Recipe()}, dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("is valid"), std::string::npos) << r.out;
}

TEST(Cli, ValidateReportsATypoWithLocationAndSuggestion) {
  ScratchDir dir;
  std::string text = ReadFile(Recipe());
  text += "\npatchs:\n  size: 100\n";
  const int line = static_cast<int>(std::count(text.begin(), text.end(), '\n')) - 1;
  std::ofstream(dir / "typo.yaml") << text;
  const auto r = RunCli({"validate", (dir / "typo.yaml").string()}, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("typo.yaml:" + std::to_string(line) + ":1"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("did you mean 'patches'"), std::string::npos) << r.err;
}

TEST(Cli, BadValueIsAUserError) {
  ScratchDir dir;
  std::string text = ReadFile(Recipe());
  const auto pos = text.find("size: 200");
  ASSERT_NE(pos, std::string::npos);
  text.replace(pos, 9, "size: -5");
  std::ofstream(dir / "bad.yaml") << text;
  const auto r =
      RunCli({"generate", (dir / "bad.yaml").string(), "-o", (dir / "out").string()}, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("bad.yaml:"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "out"));
}

TEST(Cli, GenerateInfoAndDeterminism) {
  ScratchDir dir;
  const auto recipe = SmallRecipe(dir);
  auto r =
      RunCli({"generate", recipe, "-o", (dir / "a").string(), "--count", "8", "--threads", "1"},
             dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = RunCli({"generate", recipe, "-o", (dir / "b").string(), "--count", "8", "--threads", "2"},
             dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(TreeHashes(dir / "a"), TreeHashes(dir / "b"));

  r = RunCli({"info", (dir / "a").string(), "--json"}, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["samples"], 8);
  EXPECT_TRUE(j["complete"].get<bool>());
  EXPECT_TRUE(j["patches_by_label"].contains("OK"));
  EXPECT_TRUE(j["patches_by_label"].contains("NG"));
  EXPECT_TRUE(j["defects_by_type"].contains("corrosion"));
  r = RunCli({"info", (dir / "a").string()}, dir.path());
  EXPECT_NE(r.out.find("NG patches by depth bin"), std::string::npos) << r.out;

  // Writing over an existing dataset is refused and changes nothing.
  const auto before = TreeHashes(dir / "a");
  r = RunCli({"generate", recipe, "-o", (dir / "a").string(), "--count", "8"}, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("already holds a dataset"), std::string::npos) << r.err;
  EXPECT_EQ(TreeHashes(dir / "a"), before);
}

TEST(Cli, ShardsAndMerge) {
  ScratchDir dir;
  const auto recipe = SmallRecipe(dir);
  ASSERT_EQ(RunCli({"generate", recipe, "-o", (dir / "full").string(), "--count", "6"}, dir.path())
                .exit_code,
            0);
  for (const char* k : {"0", "1"}) {
    const auto r = RunCli({"generate", recipe, "-o", (dir / (std::string("s") + k)).string(),
                           "--count", "6", "--shard", std::string(k) + "/2"},
                          dir.path());
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  const auto r =
      RunCli({"merge", (dir / "s0").string(), (dir / "s1").string(), "-o", (dir / "m").string()},
             dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(TreeHashes(dir / "full"), TreeHashes(dir / "m"));
}

TEST(Cli, KillNineThenResume) {
  ScratchDir dir;
  const auto recipe = SmallRecipe(dir);
  ASSERT_EQ(
      RunCli({"generate", recipe, "-o", (dir / "clean").string(), "--count", "30"}, dir.path())
          .exit_code,
      0);
  const pid_t pid =
      Spawn({"generate", recipe, "-o", (dir / "out").string(), "--count", "30", "--threads", "2"},
            dir.path());
  // Killed once four images are on disk: with two workers at least two
  // samples are committed then. (Counting files, not opening the journal:
  // an open waits out the writer's lock, up to SQLite's busy timeout, and
  // on a loaded machine the run could finish meanwhile.)
  const fs::path images = dir / "out" / "samples" / "00000";
  for (int i = 0; i < 4000; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    std::error_code ec;
    int written = 0;
    for (auto it = fs::directory_iterator(images, ec); !ec && it != fs::end(it); it.increment(ec)) {
      const std::string name = it->path().filename().string();
      if (name.size() > 10 && name.compare(name.size() - 10, 10, "_image.png") == 0) ++written;
    }
    if (written >= 4) break;
  }
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status)) << "the run finished before it could be killed";
  const auto r = RunCli(
      {"generate", recipe, "-o", (dir / "out").string(), "--count", "30", "--resume"}, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("already done"), std::string::npos) << r.out;
  EXPECT_EQ(TreeHashes(dir / "clean"), TreeHashes(dir / "out"));
}

TEST(Cli, FullDiskIsAClearErrorAndResumable) {
  ScratchDir dir;
  const auto recipe = SmallRecipe(dir);
  ASSERT_EQ(RunCli({"generate", recipe, "-o", (dir / "clean").string(), "--count", "6"}, dir.path())
                .exit_code,
            0);
  auto r =
      RunCli({"generate", recipe, "-o", (dir / "out").string(), "--count", "6", "--threads", "1"},
             dir.path(), {"FLAWFORGE_FAULT_ENOSPC_AFTER_BYTES=400000"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("No space left on device"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("--resume"), std::string::npos) << r.err;
  r = RunCli({"generate", recipe, "-o", (dir / "out").string(), "--count", "6", "--resume"},
             dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(TreeHashes(dir / "clean"), TreeHashes(dir / "out"));
}

}  // namespace
}  // namespace flawforge
