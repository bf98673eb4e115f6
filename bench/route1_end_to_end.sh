#!/usr/bin/env bash
# End-to-end route-1 throughput of the CLI: 512x512 samples with 3 corrosion
# defects, shaded, written with every writer (samples, ImageFolder, MVTec,
# COCO, manifest), on 1 and 2 threads. Prints the median of N runs.
#   bench/route1_end_to_end.sh [samples=60] [runs=3]     (BUILD_DIR=... for another build)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${BUILD_DIR:-$ROOT/build}
N=${1:-60}
RUNS=${2:-3}
ninja -C "$BUILD" -j2 flawforge >/dev/null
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
for threads in 1 2; do
  rates=()
  for run in $(seq "$RUNS"); do
    rm -rf "$work/out"
    t0=$(date +%s.%N)
    "$BUILD/bin/flawforge" -q generate "$work/recipe.yaml" -o "$work/out" --count "$N" \
      --threads "$threads" --no-progress >/dev/null
    t1=$(date +%s.%N)
    rates+=("$(awk -v n="$N" -v a="$t0" -v b="$t1" 'BEGIN { printf "%.2f", n / (b - a) }')")
  done
  median=$(printf '%s\n' "${rates[@]}" | sort -g | awk '{ a[NR] = $1 } END { print a[int((NR + 1) / 2)] }')
  echo "route1 end-to-end size=512 corrosion=3 threads=$threads median_samples_per_s=$median runs=${rates[*]}"
done
