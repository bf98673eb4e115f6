#!/usr/bin/env bash
# A one-node Slurm cluster in a temporary folder (munged, slurmctld and slurmd
# on this machine, on ports of their own; all stopped at the end, also on
# failure), and the two ways docs/cluster.md runs flawforge on it:
#   1. a job array, one `generate --shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`
#      per task, then a `merge` job that depends on the array;
#   2. one MPI job: `srun --mpi=pmix -n 3 flawforge generate`;
#   3. the same with mpirun inside an `sbatch -n 3` allocation.
# Both must give the bytes of a one-process run. Needs Debian's slurm-wlm and
# munge (scripts/setup), and runs as root or as any user.
#   tests/cluster/slurm_test.sh [path/to/flawforge]    (default: build/bin/flawforge)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
FF=$(realpath "${1:-$ROOT/build/bin/flawforge}")
for tool in munged slurmctld slurmd sbatch srun scontrol sinfo; do
  command -v "$tool" >/dev/null || PATH="$PATH:/usr/sbin"
  command -v "$tool" >/dev/null || { echo "slurm_test: $tool is missing (scripts/setup)" >&2; exit 1; }
done
[ -x "$FF" ] || { echo "slurm_test: no flawforge at $FF (scripts/build)" >&2; exit 1; }

T=$(mktemp -d "${TMPDIR:-/tmp}/flawforge-slurm.XXXXXX")
chmod 755 "$T"
pids=()
cleanup() {
  local status=$?
  # Only the daemons this script started, by their ids.
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$pid" 2>/dev/null || true
  done
  if [ "$status" -ne 0 ]; then
    echo "slurm_test: FAILED (status $status); daemon logs:" >&2
    for log in "$T"/log/*.log; do echo "== $log" >&2; tail -n 20 "$log" >&2 || true; done
  fi
  if [ -z "${FF_KEEP_TEST_FILES:-}" ]; then rm -rf "$T"; else echo "slurm_test: kept $T" >&2; fi
  exit "$status"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# Waits up to $1 seconds for the command after it to succeed.
wait_for() {
  local seconds=$1
  shift
  for _ in $(seq $((seconds * 10))); do
    if "$@" >/dev/null 2>&1; then return 0; fi
    sleep 0.1
  done
  echo "slurm_test: timed out after ${seconds}s waiting for: $*" >&2
  return 1
}

user=$(id -un)
host=$(hostname -s)
mkdir -p "$T"/{munge,log,state,work} "$T/spool/$host"
chmod 700 "$T/munge"

# munge: a key of our own, a socket of our own.
dd if=/dev/urandom of="$T/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$T/munge/munge.key"
munged --foreground --force --key-file="$T/munge/munge.key" --socket="$T/munge/munge.socket" \
  --pid-file="$T/munge/munged.pid" --seed-file="$T/munge/munged.seed" \
  --log-file="$T/log/munged.log" >"$T/log/munged.out" 2>&1 &
pids+=($!)
wait_for 20 test -S "$T/munge/munge.socket"

# Two free ports side by side, from a random start (a port something listens
# on answers a connect).
listening() { (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }
for _ in $(seq 20); do
  ctld_port=$((20000 + RANDOM % 20000))
  slurmd_port=$((ctld_port + 1))
  if ! listening "$ctld_port" && ! listening "$slurmd_port"; then break; fi
done
cores=$(nproc)
cat >"$T/slurm.conf" <<CONF
ClusterName=fftest
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=$user
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$T/munge/munge.socket
StateSaveLocation=$T/state
SlurmdSpoolDir=$T/spool/%n
SlurmctldPidFile=$T/slurmctld.pid
SlurmdPidFile=$T/slurmd.pid
SlurmctldLogFile=$T/log/slurmctld.log
SlurmdLogFile=$T/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/builtin
SchedulerParameters=kill_invalid_depend
MpiDefault=none
ReturnToService=2
SlurmdParameters=config_overrides
# Oversubscribed on purpose: 3 tasks fit whatever the machine's cores.
NodeName=$host NodeAddr=127.0.0.1 CPUs=$((cores > 4 ? cores : 4)) State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=30 State=UP OverSubscribe=YES
CONF
export SLURM_CONF="$T/slurm.conf"
slurmctld -D -i -f "$SLURM_CONF" >"$T/log/slurmctld.out" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" >"$T/log/slurmd.out" 2>&1 &
pids+=($!)
wait_for 30 sh -c "sinfo -h -N -o %T | grep -Eq '^(idle|mixed|allocated)'"
echo "slurm_test: cluster up (munged, slurmctld :$ctld_port, slurmd :$slurmd_port)"

# OpenMPI refuses root unless told; harmless otherwise.
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
W="$T/work"
cat >"$W/recipe.yaml" <<'YAML'
version: 1
seed: 5
count: 24
input:
  builtin: {finish: brushed, width: 128, height: 128}
  pixel_size_um: 40
generator: surface
surface:
  lights: [{azimuth_deg: 30, elevation_deg: 20}]
  defects:
    - {type: pit, count: {choice: [0, 1, 2]}, depth_um: 90, radius_mm: 0.5}
patches: {size: 64, stride: 64, keep_ok: 1.0}
YAML
"$FF" -q generate "$W/recipe.yaml" -o "$W/one" --threads 2 --no-progress >/dev/null

digest() { (cd "$1" && find . -type f -print0 | sort -z | xargs -0 sha256sum); }
same_as_one() {
  if ! diff <(digest "$W/one") <(digest "$1") >"$T/diff.txt"; then
    echo "slurm_test: $1 differs from the one-process run:" >&2
    head -n 20 "$T/diff.txt" >&2
    return 1
  fi
}

# 1. Job array + merge (docs/cluster.md, "A job array of shards").
cat >"$W/shard.sbatch" <<SH
#!/bin/bash
#SBATCH --job-name=ff-shards
#SBATCH --array=0-2
#SBATCH --ntasks=1
#SBATCH --output=$W/shard-%a.out
exec "$FF" generate "$W/recipe.yaml" -o "$W/shard\$SLURM_ARRAY_TASK_ID" --threads 1 \\
  --shard "\$SLURM_ARRAY_TASK_ID/\$SLURM_ARRAY_TASK_COUNT" --no-progress
SH
array=$(sbatch --parsable "$W/shard.sbatch")
timeout 300 sbatch --wait --parsable --job-name=ff-merge --dependency=afterok:"$array" \
  --output="$W/merge.out" \
  --wrap "exec '$FF' merge '$W/shard0' '$W/shard1' '$W/shard2' -o '$W/merged'" >/dev/null || {
  echo "slurm_test: the merge job failed" >&2
  cat "$W"/shard-*.out "$W/merge.out" >&2 || true
  exit 1
}
same_as_one "$W/merged"
echo "slurm_test: job array of 3 shards + merge: same bytes as one process"

# 2. One MPI job of 3 ranks launched by srun (docs/cluster.md, "srun").
timeout 300 srun --mpi=pmix -n 3 --oversubscribe --job-name=ff-mpi --output="$W/mpi.out" \
  "$FF" generate "$W/recipe.yaml" -o "$W/mpi" --threads 1 --no-progress || {
  echo "slurm_test: the srun MPI job failed" >&2
  cat "$W/mpi.out" >&2 || true
  exit 1
}
grep -q "with 3 MPI ranks" "$W/mpi.out" || { echo "slurm_test: not 3 MPI ranks:" >&2; cat "$W/mpi.out" >&2; exit 1; }
same_as_one "$W/mpi"
echo "slurm_test: srun --mpi=pmix -n 3: same bytes as one process"

# 3. mpirun inside an sbatch allocation of 3 tasks (docs/cluster.md).
timeout 300 sbatch --wait -n 3 --oversubscribe --job-name=ff-mpirun --output="$W/mpirun.out" \
  --wrap "exec mpirun '$FF' generate '$W/recipe.yaml' -o '$W/mpirun' --threads 1 --no-progress" \
  >/dev/null || {
  echo "slurm_test: the sbatch + mpirun job failed" >&2
  cat "$W/mpirun.out" >&2 || true
  exit 1
}
grep -q "with 3 MPI ranks" "$W/mpirun.out" || { echo "slurm_test: not 3 MPI ranks:" >&2; cat "$W/mpirun.out" >&2; exit 1; }
same_as_one "$W/mpirun"
echo "slurm_test: sbatch -n 3 + mpirun: same bytes as one process"
echo "slurm_test: passed"
