#include "flawforge/cluster/mpi.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <string>

#include "flawforge/util/error.h"

namespace flawforge::cluster {
namespace {

// Sets the variables named for the test's lifetime, clearing the launchers'.
class LaunchEnvironment {
 public:
  LaunchEnvironment() {
    for (const char* name : kNames) unsetenv(name);
  }
  ~LaunchEnvironment() {
    for (const char* name : kNames) unsetenv(name);
  }
  LaunchEnvironment(const LaunchEnvironment&) = delete;
  LaunchEnvironment& operator=(const LaunchEnvironment&) = delete;
  void Set(const char* name, const char* value) { setenv(name, value, 1); }

 private:
  static constexpr const char* kNames[] = {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK",
                                           "PMI_SIZE", "SLURM_STEP_NUM_TASKS"};
};

TEST(Mpi, LaunchedByMpiReadsEachLauncher) {
  LaunchEnvironment env;
  EXPECT_FALSE(LaunchedByMpi());
  for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"}) {
    LaunchEnvironment one;
    one.Set(name, "0");
    EXPECT_TRUE(LaunchedByMpi()) << name;
  }
  // srun alone (no MPI plugin) is no MPI launch.
  env.Set("SLURM_STEP_NUM_TASKS", "4");
  EXPECT_FALSE(LaunchedByMpi());
}

TEST(Mpi, SeveralSrunTasksNeedMpi) {
  LaunchEnvironment env;
  EXPECT_NO_THROW(CheckNotUnconnectedTasks());
  env.Set("SLURM_STEP_NUM_TASKS", "1");
  EXPECT_NO_THROW(CheckNotUnconnectedTasks());
  env.Set("SLURM_STEP_NUM_TASKS", "4");
  try {
    CheckNotUnconnectedTasks();
    ADD_FAILURE() << "4 tasks without MPI were accepted";
  } catch (const Error& e) {
    EXPECT_NE(e.what_text().find("srun started 4 tasks"), std::string::npos) << e.Format();
    EXPECT_NE(e.where().find("SLURM_STEP_NUM_TASKS=4"), std::string::npos) << e.Format();
    EXPECT_NE(e.fix().find("--mpi=pmix"), std::string::npos) << e.Format();
  }
  env.Set("PMIX_RANK", "0");
  EXPECT_NO_THROW(CheckNotUnconnectedTasks());
}

}  // namespace
}  // namespace flawforge::cluster
