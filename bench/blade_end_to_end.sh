#!/usr/bin/env bash
# End-to-end route-2 throughput of the CLI on 2 threads: examples/
# blade_photometric_stereo.yaml (a procedural blade with dents, scratches and
# nicks, 8 captures per sample rendered at 256² and 8 spp through the 16-bit
# sensor, material-aware photometric stereo, height and curvature maps,
# 200 × 200 patches, every writer) with its count overridden by --count.
# Prints the median over runs of patches/s and samples/s (patches: those the
# manifest lists).
#   bench/blade_end_to_end.sh [samples=10] [runs=3]     (BUILD_DIR=... for another build)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${BUILD_DIR:-$ROOT/build}
N=${1:-10}
RUNS=${2:-3}
ninja -C "$BUILD" -j2 flawforge >/dev/null
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
median() { sort -g | awk '{ a[NR] = $1 } END { print a[int((NR + 1) / 2)] }'; }
patch_rates=() sample_rates=() patches=0
for run in $(seq "$RUNS"); do
  rm -rf "$work/out"
  t0=$(date +%s.%N)
  "$BUILD/bin/flawforge" -q generate "$ROOT/examples/blade_photometric_stereo.yaml" \
    -o "$work/out" --count "$N" --threads 2 --no-progress >/dev/null
  t1=$(date +%s.%N)
  # One patch per image of the ImageFolder writer (ok/ and ng/ folders).
  patches=$(find "$work/out/imagefolder" -type f -name '*.png' | wc -l)
  patch_rates+=("$(awk -v n="$patches" -v a="$t0" -v b="$t1" 'BEGIN { printf "%.2f", n / (b - a) }')")
  sample_rates+=("$(awk -v n="$N" -v a="$t0" -v b="$t1" 'BEGIN { printf "%.3f", n / (b - a) }')")
done
echo "blade end-to-end samples=$N patches=$patches threads=2" \
  "median_patches_per_s=$(printf '%s\n' "${patch_rates[@]}" | median)" \
  "median_samples_per_s=$(printf '%s\n' "${sample_rates[@]}" | median)" \
  "runs_patches_per_s=${patch_rates[*]}"
