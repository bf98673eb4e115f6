#!/usr/bin/env bash
# design-optics on the blade (examples/blade_scene.yaml, 256², 8 spp, 8-light
# rings and a dome, 4 defect samples per rig) on 2 threads: rigs scored per
# minute (every rig rendered over every sample, the report's re-render of
# the best included), and where the time goes (render, processing, scoring).
# Usage: bench/design_optics_blade.sh [runs=3] [processing=raw]
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-3}"
processing="${2:-raw}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
sed "s/^processing: raw/processing: $processing/" examples/blade_optics_space.yaml >"$tmp/space.yaml"
if [ "$processing" != raw ]; then
  # Photometric stereo needs the rings alone.
  sed -i 's/type: \[ring, dome\]/type: [ring]/' "$tmp/space.yaml"
fi
for i in $(seq "$runs"); do
  start=$(date +%s.%N)
  out=$(build/bin/flawforge design-optics examples/blade_scene.yaml --space "$tmp/space.yaml" \
    -o "$tmp/out$i" --threads 2)
  end=$(date +%s.%N)
  echo "$out" | awk -v s="$start" -v e="$end" -v p="$processing" '
    /rig\(s\) rendered/ {
      n = $1; r = $6; q = $9; c = $12
      printf "%s: %d rigs in %.1f s wall: %.1f rigs/min; render %.1f s, processing %.1f s, scoring %.1f s\n",
             p, n, e - s, 60 * n / (e - s), r, q, c }'
done
