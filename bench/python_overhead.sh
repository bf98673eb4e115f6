#!/usr/bin/env bash
# flawforge from Python vs from C++ / the command line, per sample, on one
# thread, in one run: Recipe.sample against the same work in C++
# (build/bin/sample_bench), and Recipe.generate against `flawforge generate
# --threads 1` (same folder contents). Alternates the two sides `rounds`
# times; prints each side's medians and the overheads.
#   bench/python_overhead.sh [recipe=examples/corrosion_pipe.yaml] [samples=20] [reps=5] [rounds=3]
set -euo pipefail
cd "$(dirname "$0")/.."
recipe=${1:-examples/corrosion_pipe.yaml}
samples=${2:-20}
reps=${3:-5}
rounds=${4:-3}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
export PYTHONPATH=$PWD/build/python
cli_ms() {
  local best=()
  for _ in $(seq "$reps"); do
    rm -rf "$tmp/cli"
    local t0 t1
    t0=$(date +%s.%N)
    build/bin/flawforge generate "$recipe" -o "$tmp/cli" --count "$samples" --threads 1 >/dev/null 2>&1
    t1=$(date +%s.%N)
    best+=("$(awk -v a="$t0" -v b="$t1" -v n="$samples" 'BEGIN {print (b - a) * 1000 / n}')")
  done
  printf '%s\n' "${best[@]}" | sort -g | awk '{a[NR]=$1} END {printf "%.3f", a[int((NR+1)/2)]}'
}
echo "recipe $recipe, $samples samples x $reps reps, $rounds rounds, 1 thread"
for round in $(seq "$rounds"); do
  cpp=$(build/bin/sample_bench "$recipe" "$samples" "$reps")
  py=$(/usr/bin/python3 bench/python_overhead.py "$recipe" "$tmp/py" "$samples" "$reps")
  cli=$(cli_ms)
  c=$(echo "$cpp" | sed -n 's/.*median \([0-9.]*\) ms.*/\1/p')
  p=$(echo "$py" | sed -n '1s/.*median \([0-9.]*\) ms.*/\1/p')
  g=$(echo "$py" | sed -n '2s/.*median \([0-9.]*\) ms.*/\1/p')
  printf 'round %d: sample C++ %s ms, Python %s ms (%+.1f %%); generate CLI %s ms, Python %s ms (%+.1f %%)\n' \
    "$round" "$c" "$p" "$(awk -v a="$p" -v b="$c" 'BEGIN {print (a / b - 1) * 100}')" "$cli" "$g" \
    "$(awk -v a="$g" -v b="$cli" 'BEGIN {print (a / b - 1) * 100}')"
done
