#!/usr/bin/env bash
# Builds flawforge's DRAEM bench and runs it beside the numpy peer in one go;
# prints both medians (images/s) and the ratio flawforge / numpy per size.
#   bench/compare_draem.sh [reps]        (BUILD_DIR=... to use another build folder)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${BUILD_DIR:-$ROOT/build}
REPS=${1:-11}
if [ ! -f "$BUILD/build.ninja" ]; then
  cmake -S "$ROOT" -B "$BUILD" -G Ninja -DFF_WERROR=ON
fi
ninja -C "$BUILD" -j2 draem_bench >/dev/null
ff=$("$BUILD/bin/draem_bench" "$REPS" 2>/dev/null)
# Debian's numpy, with the OpenBLAS overrides of this machine removed for it alone.
np=$(env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE /usr/bin/python3 "$ROOT/bench/draem_numpy.py" --reps "$REPS")
echo "$ff"
echo "$np"
value() { sed -n "s/.*median_images_per_s=\([0-9.]*\).*/\1/p"; }
for size in 256 512; do
  n=$(echo "$np" | grep "size=$size " | value)
  for threads in 1 2; do
    f=$(echo "$ff" | grep "size=$size threads=$threads " | value)
    awk -v s="$size" -v t="$threads" -v f="$f" -v n="$n" 'BEGIN {
      printf "size=%d threads=%d flawforge=%.1f numpy=%.1f ratio=%.1fx\n", s, t, f, n, f / n }'
  done
done
