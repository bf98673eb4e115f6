#!/bin/sh
# Judge classifier throughput: flawforge's libtorch C++ MobileNetV2
# (build/bin/train_bench) side by side in one run with torchvision's from
# Python (bench/train_torch.py, Debian's python3-torch / python3-torchvision),
# both on OpenBLAS (pthread) through Debian's libtorch.
#   bench/compare_train.sh [threads=2] [reps=5] [steps=3] [build dir=build]
set -eu
here=$(cd "$(dirname "$0")" && pwd)
threads=${1:-2}
reps=${2:-5}
steps=${3:-3}
build=${4:-$here/../build}
echo "BLAS: $(readlink -f /usr/lib/x86_64-linux-gnu/libblas.so.3)"
export OMP_NUM_THREADS="$threads"
"$build/bin/train_bench" "$threads" "$reps" "$steps"
/usr/bin/python3 "$here/train_torch.py" "$threads" "$reps" "$steps"
# A TorchScript model written by flawforge loads in Python (when given one).
if [ -n "${FF_MODEL_PT:-}" ]; then
  /usr/bin/python3 "$here/load_torchscript.py" "$FF_MODEL_PT"
fi
