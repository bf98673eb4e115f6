#include "flawforge/cluster/mpi.h"

#include <mpi.h>
#include <sys/prctl.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include "flawforge/util/error.h"

namespace flawforge::cluster {
namespace {

// How long a poll sleeps between looks: short against a sample (tens of
// milliseconds at least), long enough that waiting costs no core.
constexpr std::chrono::microseconds kPollSleep{500};

}  // namespace

bool LaunchedByMpi() {
  for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"}) {
    if (std::getenv(name) != nullptr) return true;
  }
  return false;
}

void CheckNotUnconnectedTasks() {
  const char* tasks = std::getenv("SLURM_STEP_NUM_TASKS");
  if (tasks == nullptr || LaunchedByMpi() || std::atoi(tasks) <= 1) return;
  throw Error(std::string("srun started ") + tasks +
                  " tasks of this step without MPI: each would make the whole dataset",
              std::string("the Slurm step (SLURM_STEP_NUM_TASKS=") + tasks + ")",
              "connect the tasks with srun --mpi=pmix (see docs/cluster.md), or run one task "
              "per --shard k/n");
}

Mpi::Mpi() {
  // A rank outlives its launcher when the launcher is killed with SIGKILL
  // (it cannot pass the signal on), and would go on writing into the output
  // folder under a --resume started meanwhile. The kernel ends it with its
  // parent (mpirun, orted or slurmstepd) instead; a parent already gone
  // before this line is seen as a new parent process.
  const pid_t launcher = getppid();
  prctl(PR_SET_PDEATHSIG, SIGKILL);
  if (getppid() != launcher) std::_Exit(128 + SIGKILL);
  int provided = 0;
  MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided);
  MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
  MPI_Comm_size(MPI_COMM_WORLD, &size_);
  if (provided < MPI_THREAD_FUNNELED) {
    MPI_Finalize();
    throw Error("the MPI library does not support threads (MPI_THREAD_FUNNELED)", "MPI_Init_thread",
                "use an MPI built with thread support, such as Debian's OpenMPI");
  }
}

Mpi::~Mpi() { MPI_Finalize(); }

void Mpi::Send(int dest, int tag, const std::string& bytes) const {
  MPI_Request request = MPI_REQUEST_NULL;
  // MPI's C interface takes a non-const buffer it only reads.
  MPI_Isend(const_cast<char*>(bytes.data()), static_cast<int>(bytes.size()), MPI_BYTE, dest, tag,
            MPI_COMM_WORLD, &request);
  for (int done = 0;;) {
    MPI_Test(&request, &done, MPI_STATUS_IGNORE);
    if (done != 0) return;
    std::this_thread::sleep_for(kPollSleep);
  }
}

bool Mpi::TryReceive(int source, int tag, std::string* bytes, int* from) const {
  const int src = source < 0 ? MPI_ANY_SOURCE : source;
  int arrived = 0;
  MPI_Status status;
  MPI_Iprobe(src, tag, MPI_COMM_WORLD, &arrived, &status);
  if (arrived == 0) return false;
  int count = 0;
  MPI_Get_count(&status, MPI_BYTE, &count);
  bytes->assign(static_cast<size_t>(count), '\0');
  MPI_Recv(bytes->data(), count, MPI_BYTE, status.MPI_SOURCE, tag, MPI_COMM_WORLD,
           MPI_STATUS_IGNORE);
  if (from != nullptr) *from = status.MPI_SOURCE;
  return true;
}

std::string Mpi::Receive(int source, int tag) const {
  std::string bytes;
  while (!TryReceive(source, tag, &bytes)) std::this_thread::sleep_for(kPollSleep);
  return bytes;
}

void Mpi::Abort(const std::string& message) const {
  std::fprintf(stderr, "internal error on MPI rank %d (please report it): %s\n", rank_,
               message.c_str());
  std::fflush(stderr);
  MPI_Abort(MPI_COMM_WORLD, 1);
  std::abort();  // MPI_Abort does not return
}

}  // namespace flawforge::cluster
