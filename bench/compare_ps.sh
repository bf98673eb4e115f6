#!/usr/bin/env bash
# Builds flawforge's photometric-stereo bench and runs it beside the numpy /
# scipy peer, alternating ROUNDS times so that both see the same machine load;
# prints every round's lines, then per case the median over rounds of each
# side's median and the ratio peer / flawforge (> 1: flawforge is faster).
#   bench/compare_ps.sh [reps] [rounds]
#   (BUILD_DIR=... another build folder, PYTHON=... another python with numpy/scipy)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${BUILD_DIR:-$ROOT/build}
PY=${PYTHON:-/usr/bin/python3}
REPS=${1:-11}
ROUNDS=${2:-3}
if [ ! -f "$BUILD/build.ninja" ]; then
  cmake -S "$ROOT" -B "$BUILD" -G Ninja -DFF_WERROR=ON
fi
ninja -C "$BUILD" -j2 ps_bench >/dev/null
ff="" py=""
for ((r = 1; r <= ROUNDS; r++)); do
  ff+=$("$BUILD/bin/ps_bench" "$REPS" 2>/dev/null)$'\n'
  # Debian's numpy / scipy on 2 threads, with this machine's OpenBLAS overrides removed for them alone.
  py+=$(env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE OPENBLAS_NUM_THREADS=2 OMP_NUM_THREADS=2 \
    "$PY" "$ROOT/bench/ps_numpy.py" --reps "$REPS")$'\n'
done
echo -n "$ff"
echo -n "$py" | grep -v '^# blas' || true
echo "$py" | grep -m1 '^# blas' || true
median_ms() {  # lines matching $2 in $1 -> median of their median_ms
  echo "$1" | grep -- "$2" | sed -n "s/.*median_ms=\([0-9.]*\).*/\1/p" | sort -g |
    awk '{ v[NR] = $1 } END { if (NR) print (NR % 2 ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2) }'
}
ratio() {  # label, flawforge line pattern, peer line pattern
  local f p
  f=$(median_ms "$ff" "$2")
  p=$(median_ms "$py" "$3")
  [ -n "$f" ] && [ -n "$p" ] || return 0
  awk -v l="$1" -v f="$f" -v p="$p" -v r="$ROUNDS" 'BEGIN {
    printf "%s: flawforge_ms=%.2f peer_ms=%.2f speedup=%.2fx (median of %d rounds)\n", l, f, p, p / f, r }'
}
ratio "solve 1024x8 vs numpy" "case=solve size=1024 lights=8 " "numpy case=solve size=1024 lights=8 "
ratio "solve 2048x96 vs numpy" "case=solve size=2048 lights=96 " "numpy case=solve size=2048 lights=96 "
ratio "solve16 1024x8 vs numpy" "case=solve16 size=1024 lights=8 " "numpy case=solve16 size=1024 lights=8 "
ratio "solve16 2048x96 vs numpy" "case=solve16 size=2048 lights=96 " "numpy case=solve16 size=2048 lights=96 "
for m in poisson frankot_chellappa; do
  ratio "$m 1024 vs numpy.fft" "case=$m size=1024 " "numpy case=$m size=1024 "
  ratio "$m 1024 vs scipy.fft" "case=$m size=1024 " "scipy case=$m size=1024 "
done
