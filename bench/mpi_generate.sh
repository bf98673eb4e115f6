#!/usr/bin/env bash
# generate over MPI on this machine: the route-1 recipe of
# route1_end_to_end.sh (512x512, 3 corrosion defects, every writer) made by
# one plain process on 2 threads, then by mpirun with 1 rank of 2 threads and
# 2 ranks of 1 thread (--bind-to none, so that OpenMPI's default binding of
# each rank to one core does not hide a thread). Prints the median samples/s
# of N runs, wall time from start to exit (process and MPI start-up included),
# and checks that every MPI run wrote the plain run's bytes.
#   bench/mpi_generate.sh [samples=60] [runs=3]     (BUILD_DIR=... for another build)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${BUILD_DIR:-$ROOT/build}
N=${1:-60}
RUNS=${2:-3}
ninja -C "$BUILD" -j2 flawforge >/dev/null
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cat > "$work/recipe.yaml" <<'YAML'
version: 1
seed: 1
count: 60
input:
  builtin: {finish: brushed, width: 512, height: 512, color: true}
  pixel_size_um: 40
generator: surface
surface:
  lights: [{azimuth_deg: 30, elevation_deg: 25, intensity: 1.0}]
  shadows: true
  defects:
    - type: corrosion
      count: 3
      tint: {}
patches: {size: 200, stride: 156}
YAML
ff=("$BUILD/bin/flawforge" -q generate "$work/recipe.yaml" --count "$N" --no-progress)
# label|launcher words (empty: plain)|threads per process
configs=("plain 2 threads||2"
         "mpirun 1 rank x 2 threads|mpirun --bind-to none -n 1|2"
         "mpirun 2 ranks x 1 thread|mpirun --bind-to none -n 2|1")
reference=""
for config in "${configs[@]}"; do
  IFS='|' read -r label launcher threads <<<"$config"
  rates=()
  for _ in $(seq "$RUNS"); do
    rm -rf "$work/out"
    t0=$(date +%s.%N)
    # shellcheck disable=SC2086  # the launcher is words
    $launcher "${ff[@]}" -o "$work/out" --threads "$threads" >/dev/null
    t1=$(date +%s.%N)
    rates+=("$(awk -v n="$N" -v a="$t0" -v b="$t1" 'BEGIN { printf "%.2f", n / (b - a) }')")
    sums=$(cd "$work/out" && find . -type f -print0 | sort -z | xargs -0 sha256sum | sha256sum)
    if [ -z "$reference" ]; then reference=$sums; fi
    if [ "$sums" != "$reference" ]; then
      echo "mpi_generate: $label wrote other bytes than the plain run" >&2
      exit 1
    fi
  done
  median=$(printf '%s\n' "${rates[@]}" | sort -g | awk '{ a[NR] = $1 } END { print a[int((NR + 1) / 2)] }')
  echo "mpi generate size=512 samples=$N $label: median_samples_per_s=$median runs=${rates[*]}"
done
echo "mpi generate: every run wrote the same bytes"
