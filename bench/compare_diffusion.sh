#!/bin/sh
# Route 3's diffusion UNet: flawforge's libtorch C++ (build/bin/diffusion_bench)
# side by side with the same UNet, training step and DDIM sampler in PyTorch
# (bench/diffusion_torch.py, Debian's python3-torch), both on Debian's libtorch.
# They alternate for `rounds` rounds so that a change in the machine's load
# hits both. PyTorch runs as its users run it, and, as a second peer line,
# with glibc's malloc told to keep freed memory as flawforge does
# (GLIBC_TUNABLES; util/huge_pages.h: KeepFreedMemoryForReuse). The last
# lines are the ratios flawforge / PyTorch per round.
#   bench/compare_diffusion.sh [threads=2] [reps=5] [steps=3] [build dir=build] [rounds=2]
set -eu
here=$(cd "$(dirname "$0")" && pwd)
threads=${1:-2}
reps=${2:-5}
steps=${3:-3}
build=${4:-$here/../build}
rounds=${5:-2}
tuned="glibc.malloc.mmap_threshold=33554432:glibc.malloc.trim_threshold=1073741824"
echo "load: $(uptime)"
log=$(mktemp)
trap 'rm -f "$log"' EXIT
r=1
while [ "$r" -le "$rounds" ]; do
  echo "--- round $r"
  "$build/bin/diffusion_bench" "$threads" "$reps" "$steps" | sed 's/^/ff  /' | tee -a "$log"
  /usr/bin/python3 "$here/diffusion_torch.py" "$threads" "$reps" "$steps" | sed 's/^/pt  /' | tee -a "$log"
  GLIBC_TUNABLES=$tuned /usr/bin/python3 "$here/diffusion_torch.py" "$threads" "$reps" "$steps" |
    sed 's/^/ptm /' | tee -a "$log"
  r=$((r + 1))
done
echo "load: $(uptime)"
awk '
  $2 == "train" { v = $(NF-1); if ($1 == "ff") ft[++nf] = v; else if ($1 == "pt") pt[++np] = v; else mt[++nm] = v }
  $2 == "sample" { v = $(NF-1); if ($1 == "ff") fs[++kf] = v; else if ($1 == "pt") ps[++kp] = v; else ms[++km] = v }
  END {
    for (i = 1; i <= nf; i++)
      printf "round %d: train %.2fx PyTorch, %.2fx PyTorch with the malloc tuning; sample %.2fx, %.2fx\n",
             i, ft[i] / pt[i], ft[i] / mt[i], fs[i] / ps[i], fs[i] / ms[i]
  }' "$log"
