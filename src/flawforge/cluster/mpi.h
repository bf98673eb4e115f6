// The MPI boundary: whether this process was started by an MPI launcher,
// and one owner of MPI's lifetime with the few string messages the
// distributed generate sends. Nothing outside cluster/ includes <mpi.h>.
#pragma once

#include <string>

namespace flawforge::cluster {

// Whether an MPI launcher (mpirun, mpiexec, srun --mpi=pmix|pmi2) started
// this process: its environment names a rank (OMPI_COMM_WORLD_SIZE,
// PMIX_RANK, PMI_RANK or PMI_SIZE). A plain run never initialises MPI.
bool LaunchedByMpi();

// Throws flawforge::Error when srun started several tasks of a step
// without an MPI plugin (SLURM_STEP_NUM_TASKS > 1 and no rank in the
// environment): each task would run the whole job into the same folder.
void CheckNotUnconnectedTasks();

// MPI, initialised for the lifetime of the object with
// MPI_THREAD_FUNNELED: only the thread that made it calls MPI. Waits poll
// (MPI_Iprobe or MPI_Test, then a short sleep) rather than block, because
// OpenMPI's blocking calls spin at full speed on a core the samples need.
class Mpi {
 public:
  // Throws flawforge::Error when the MPI library lacks MPI_THREAD_FUNNELED.
  Mpi();
  ~Mpi();
  Mpi(const Mpi&) = delete;
  Mpi& operator=(const Mpi&) = delete;

  int rank() const { return rank_; }
  int size() const { return size_; }

  // Sends `bytes` to rank `dest` with `tag`; returns once the buffer may
  // be reused (the message sent or buffered).
  void Send(int dest, int tag, const std::string& bytes) const;
  // Receives a message with `tag` from `source` (-1: any rank) if one has
  // arrived; sets `from` to its sender.
  bool TryReceive(int source, int tag, std::string* bytes, int* from = nullptr) const;
  // Waits for a message with `tag` from `source`.
  std::string Receive(int source, int tag) const;
  // Prints `message` on stderr and ends every process of the job with
  // exit status 1 (for a broken invariant, where waiting could hang).
  [[noreturn]] void Abort(const std::string& message) const;

 private:
  int rank_ = 0;
  int size_ = 1;
};

}  // namespace flawforge::cluster
