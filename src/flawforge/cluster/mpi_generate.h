// `flawforge generate` over the ranks of an MPI job (mpirun -n N, srun
// --mpi=pmix): the samples are handed out in blocks as ranks ask for them,
// every rank writes its samples' files into the output folder (a file
// system all ranks share), and rank 0 alone keeps the journal and writes
// the manifest. The dataset is byte-identical to a one-process run's, and
// an interrupted job continues with --resume under any rank count, or
// none.
#pragma once

#include "flawforge/cluster/mpi.h"
#include "flawforge/pipeline/generate.h"

namespace flawforge::cluster {

// Runs the generation of `options` over the ranks of `mpi`; every rank
// calls it with the same options. The ranks split `options`' shard, each
// with `options.threads` worker threads; progress shows on rank 0. Rank 0
// returns the result of the whole run (other ranks: the same totals).
// Every rank throws the same flawforge::Error (or InternalError) when the
// run fails: an output folder rank 0 refuses, or a sample failing on any
// rank, which stops the hand-out; the samples made until then are
// committed, and --resume continues from them.
pipeline::GenerateResult RunGenerateMpi(const pipeline::GenerateOptions& options, const Mpi& mpi);

}  // namespace flawforge::cluster
