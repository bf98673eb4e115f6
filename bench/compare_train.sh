#!/bin/sh
# Judge classifier throughput: flawforge's libtorch C++ MobileNetV2
# (build/bin/train_bench) side by side with torchvision's from Python
# (bench/train_torch.py, Debian's python3-torch / python3-torchvision), both on
# OpenBLAS (pthread) through Debian's libtorch. The two alternate for `rounds`
# rounds (so that a change in machine load hits both), then the ratios
# flawforge / PyTorch of each round are printed. PyTorch runs as torchvision's
# default usage (NCHW batches) and, as a second peer line, with channels-last
# batches as flawforge uses.
#   bench/compare_train.sh [threads=2] [reps=5] [steps=3] [build dir=build] [rounds=2]
set -eu
here=$(cd "$(dirname "$0")" && pwd)
threads=${1:-2}
reps=${2:-5}
steps=${3:-3}
build=${4:-$here/../build}
rounds=${5:-2}
echo "BLAS: $(readlink -f /usr/lib/x86_64-linux-gnu/libblas.so.3)"
echo "load: $(uptime)"
export OMP_NUM_THREADS="$threads"
log=$(mktemp)
trap 'rm -f "$log"' EXIT
r=1
while [ "$r" -le "$rounds" ]; do
  echo "--- round $r"
  "$build/bin/train_bench" "$threads" "$reps" "$steps" | sed 's/^/ff  /' | tee -a "$log"
  /usr/bin/python3 "$here/train_torch.py" "$threads" "$reps" "$steps" channels_last |
    sed 's/^/pt  /' | tee -a "$log"
  r=$((r + 1))
done
echo "load: $(uptime)"
# Ratios per round: flawforge / PyTorch (default NCHW) and / PyTorch channels-last.
awk '
  $1 == "ff" && /img\/s/ { k = ($2 == "mobilenet_v2") ? "paper" : "fast"; n[k]++; ft[k, n[k]] = $(NF-4); fi[k, n[k]] = $(NF-1) }
  $1 == "pt" && /img\/s/ {
    k = ($2 == "mobilenet_v2" || $3 == "200px") ? "paper" : "fast"
    c = ($4 == "channels_last") ? "cl" : "nchw"; m[k, c]++
    pt[k, c, m[k, c]] = $(NF-4); pi[k, c, m[k, c]] = $(NF-1) }
  END {
    for (kk = 1; kk <= 2; kk++) {
      k = (kk == 1) ? "paper" : "fast"
      for (i = 1; i <= n[k]; i++)
        printf "ratio %-5s round %d: train %.2fx (vs channels_last %.2fx), inference %.2fx (vs channels_last %.2fx)\n",
          k, i, ft[k, i] / pt[k, "nchw", i], ft[k, i] / pt[k, "cl", i], fi[k, i] / pi[k, "nchw", i], fi[k, i] / pi[k, "cl", i]
    }
  }' "$log"
# A TorchScript model written by flawforge loads in Python (when given one).
if [ -n "${FF_MODEL_PT:-}" ]; then
  /usr/bin/python3 "$here/load_torchscript.py" "$FF_MODEL_PT"
fi
