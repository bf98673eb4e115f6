// `mpirun -n N flawforge generate` against one process: the same bytes,
// kill -9 then --resume under another rank count or none, and failures
// that end every rank with one clear error (cluster/mpi_generate.h).
#include "flawforge/cluster/mpi_generate.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "flawforge/dataset/manifest.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/file.h"

namespace flawforge::cluster {
namespace {

using testing::CliResult;
using testing::RunCli;
using testing::ScratchDir;
using testing::TreeHashes;

// No mpirun in these tests may run longer (a hang fails, it does not wait).
constexpr double kMpirunTimeoutS = 180;

// Surface samples on the builtin brushed texture: `side`² pixels, 64²
// patches.
std::string WriteRecipe(const ScratchDir& dir, int side, int count) {
  const auto path = dir / ("r" + std::to_string(side) + ".yaml");
  std::ofstream(path) << "version: 1\n"
                         "seed: 3\n"
                         "count: "
                      << count
                      << "\n"
                         "input:\n"
                         "  builtin: {finish: brushed, width: "
                      << side << ", height: " << side
                      << "}\n"
                         "  pixel_size_um: 40\n"
                         "generator: surface\n"
                         "surface:\n"
                         "  lights: [{azimuth_deg: 30, elevation_deg: 20}]\n"
                         "  defects:\n"
                         "    - {type: pit, count: {choice: [0, 1, 2]}, depth_um: 90,\n"
                         "       radius_mm: 0.5}\n"
                         "patches: {size: 64, stride: 64, keep_ok: 1.0}\n";
  return path.string();
}

// Starts `mpirun --oversubscribe -n ranks flawforge args...` (as root too)
// leading a process group of its own; output to stdout.txt and stderr.txt
// in `dir`.
pid_t SpawnMpi(int ranks, const std::vector<std::string>& args, const fs::path& dir,
               const std::vector<std::string>& env = {}) {
  std::vector<std::string> argv = {"--oversubscribe", "-n", std::to_string(ranks),
                                   testing::CliPath()};
  argv.insert(argv.end(), args.begin(), args.end());
  std::vector<std::string> all_env = {"OMPI_ALLOW_RUN_AS_ROOT=1",
                                      "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1"};
  all_env.insert(all_env.end(), env.begin(), env.end());
  return testing::SpawnProgram("mpirun", argv, dir / "stdout.txt", dir / "stderr.txt", all_env,
                               /*own_process_group=*/true);
}

CliResult RunMpi(int ranks, const std::vector<std::string>& args, const fs::path& dir,
                 const std::vector<std::string>& env = {}) {
  CliResult r;
  r.exit_code = testing::WaitForExitWithin(SpawnMpi(ranks, args, dir, env), kMpirunTimeoutS);
  r.out = ReadFile(dir / "stdout.txt");
  r.err = ReadFile(dir / "stderr.txt");
  EXPECT_NE(r.exit_code, -1) << "mpirun ran past " << kMpirunTimeoutS << " s and was killed";
  return r;
}

int Occurrences(const std::string& text, const std::string& word) {
  int n = 0;
  for (size_t at = text.find(word); at != std::string::npos; at = text.find(word, at + 1)) ++n;
  return n;
}

std::vector<std::string> Generate(const std::string& recipe, const fs::path& out,
                                  const std::string& threads) {
  return {"generate", recipe, "-o", out.string(), "--threads", threads};
}

// Samples committed in `out`'s journal once there are at least `n`, or what
// there are after 120 s.
size_t WaitForCommitted(const fs::path& out, size_t n) {
  size_t committed = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (committed < n && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    std::error_code ec;
    if (!fs::exists(dataset::JournalPath(out), ec)) continue;
    try {
      committed = dataset::Journal::Open(out)->Committed().size();
    } catch (const Error&) {
    }
  }
  return committed;
}

TEST(MpiGenerate, ThreeRanksWriteTheBytesOfOneProcess) {
  ScratchDir dir;
  const std::string recipe = WriteRecipe(dir, 128, 30);
  auto r = RunCli(Generate(recipe, dir / "one", "2"), dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;

  std::vector<std::string> args = Generate(recipe, dir / "three", "1");
  args.insert(args.begin(), "-v");
  r = RunMpi(3, args, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(Occurrences(r.out, "wrote 30 sample(s)"), 1) << r.out;
  EXPECT_NE(r.out.find("with 3 MPI ranks"), std::string::npos) << r.out;
  EXPECT_EQ(TreeHashes(dir / "one"), TreeHashes(dir / "three"));
  // The hand-out reached every rank.
  const auto at = r.err.find("samples made by ranks 0..2: ");
  ASSERT_NE(at, std::string::npos) << r.err;
  long long made[3] = {0, 0, 0};
  ASSERT_EQ(std::sscanf(r.err.c_str() + at, "samples made by ranks 0..2: %lld, %lld, %lld",
                        &made[0], &made[1], &made[2]),
            3)
      << r.err;
  EXPECT_EQ(made[0] + made[1] + made[2], 30);
  for (const long long n : made) EXPECT_GT(n, 0) << r.err.substr(at, 60);

  // With --shard, the ranks split the shard.
  r = RunCli({"generate", recipe, "-o", (dir / "s1").string(), "--shard", "1/2"}, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = RunMpi(2, {"generate", recipe, "-o", (dir / "s1_mpi").string(), "--shard", "1/2"},
             dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(TreeHashes(dir / "s1"), TreeHashes(dir / "s1_mpi"));
}

// kill -9 of the whole job (mpirun and its ranks, as a scheduler ends it)
// once a few samples are committed, then --resume with 2 ranks, or with
// no MPI: the bytes of an uninterrupted one-process run.
TEST(MpiGenerate, KilledJobResumesUnderAnyRankCount) {
  ScratchDir dir;
  const std::string recipe = WriteRecipe(dir, 384, 48);
  auto r = RunCli(Generate(recipe, dir / "clean", "2"), dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto clean = TreeHashes(dir / "clean");
  for (const int resume_ranks : {2, 0}) {
    const fs::path out = dir / ("out" + std::to_string(resume_ranks));
    const pid_t pid = SpawnMpi(3, Generate(recipe, out, "1"), dir.path());
    const size_t committed = WaitForCommitted(out, 4);
    kill(-pid, SIGKILL);
    ASSERT_EQ(testing::WaitForExitWithin(pid, 30), 128 + SIGKILL);
    // The ranks are in mpirun's group and were killed with it; give the
    // kernel a moment to take them all down before resuming.
    for (int i = 0; i < 100 && kill(-pid, 0) == 0; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ASSERT_GE(committed, 4U) << "no samples committed within 120 s";
    ASSERT_FALSE(fs::exists(dataset::ManifestPath(out))) << "the job finished before the kill";

    std::vector<std::string> resume = Generate(recipe, out, "1");
    resume.push_back("--resume");
    r = resume_ranks > 0 ? RunMpi(resume_ranks, resume, dir.path()) : RunCli(resume, dir.path());
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("already done"), std::string::npos) << r.out;
    EXPECT_EQ(TreeHashes(out), clean) << "resumed with " << resume_ranks << " ranks";
  }
}

// kill -9 of mpirun alone, as a user ends it from another terminal: it
// cannot pass SIGKILL on, yet its ranks stop with it (and write nothing
// more), and --resume completes the dataset.
TEST(MpiGenerate, RanksStopWhenMpirunIsKilled) {
  ScratchDir dir;
  const std::string recipe = WriteRecipe(dir, 384, 48);
  auto r = RunCli(Generate(recipe, dir / "clean", "2"), dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const fs::path out = dir / "out";
  const pid_t pid = SpawnMpi(3, Generate(recipe, out, "1"), dir.path());
  const size_t committed = WaitForCommitted(out, 2);
  kill(pid, SIGKILL);
  ASSERT_EQ(testing::WaitForExitWithin(pid, 30), 128 + SIGKILL);
  ASSERT_GE(committed, 2U) << "no samples committed within 120 s";
  // Every rank is gone within seconds (they are still in mpirun's process
  // group, so the group's existence is theirs).
  bool gone = false;
  for (int i = 0; i < 500 && !gone; ++i) {
    gone = kill(-pid, 0) != 0;
    if (!gone) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_TRUE(gone) << "ranks still run 10 s after mpirun was killed";
  ASSERT_FALSE(fs::exists(dataset::ManifestPath(out))) << "the ranks finished the dataset";
  std::vector<std::string> resume = Generate(recipe, out, "1");
  resume.push_back("--resume");
  r = RunMpi(2, resume, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(TreeHashes(out), TreeHashes(dir / "clean"));
}

// Every rank's disk fills mid-run: the job ends with status 2 and the error
// once, the samples made are kept, and --resume with 3 ranks completes them.
TEST(MpiGenerate, FailureOnTheRanksIsOneClearErrorAndResumes) {
  ScratchDir dir;
  const std::string recipe = WriteRecipe(dir, 128, 30);
  auto r = RunCli(Generate(recipe, dir / "clean", "2"), dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // Each rank's disk "fills" after a sixth of the dataset's bytes: the rank
  // that writes most writes at least a third of them, so the fault strikes,
  // however unevenly a loaded machine hands out the samples.
  uintmax_t bytes = 0;
  for (const auto& f : fs::recursive_directory_iterator(dir / "clean")) {
    if (f.is_regular_file()) bytes += f.file_size();
  }
  const fs::path out = dir / "out";
  r = RunMpi(3, Generate(recipe, out, "1"), dir.path(),
             {"FLAWFORGE_FAULT_ENOSPC_AFTER_BYTES=" + std::to_string(bytes / 6)});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(Occurrences(r.err, "error: "), 1) << r.err;
  EXPECT_NE(r.err.find("No space left on device"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("are kept, and --resume continues"), std::string::npos) << r.err;
  ASSERT_TRUE(fs::exists(dataset::JournalPath(out)));
  EXPECT_FALSE(fs::exists(dataset::ManifestPath(out)));

  std::vector<std::string> resume = Generate(recipe, out, "1");
  resume.push_back("--resume");
  r = RunMpi(3, resume, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(TreeHashes(out), TreeHashes(dir / "clean"));
}

// Rank 0 refuses the folder; every rank ends with status 2, the error shows
// once, and nothing is written.
TEST(MpiGenerate, RefusedFolderIsOneClearError) {
  ScratchDir dir;
  const std::string recipe = WriteRecipe(dir, 128, 6);
  fs::create_directories(dir / "out");
  std::ofstream(dir / "out" / "notes.txt") << "keep me\n";
  const auto r = RunMpi(3, Generate(recipe, dir / "out", "1"), dir.path());
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(Occurrences(r.err, "error: the output folder is not empty"), 1) << r.err;
  EXPECT_EQ(Occurrences(r.err, "error: "), 1) << r.err;
  EXPECT_NE(r.err.find("fix: choose a new or empty folder"), std::string::npos) << r.err;
  EXPECT_EQ(TreeHashes(dir / "out").size(), 1U);
}

// srun without an MPI plugin would start independent copies of the whole
// run: refused before anything is written.
TEST(MpiGenerate, UnconnectedSrunTasksAreRefused) {
  ScratchDir dir;
  const std::string recipe = WriteRecipe(dir, 128, 6);
  const auto r = RunCli(Generate(recipe, dir / "out", "1"), dir.path(), {"SLURM_STEP_NUM_TASKS=3"});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("srun started 3 tasks of this step without MPI"), std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("--mpi=pmix"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "out"));
}

}  // namespace
}  // namespace flawforge::cluster
