#!/bin/bash
# Fidelity of flawforge's renderer to Blender Cycles (3.4, Debian's `blender`,
# installed by `scripts/setup --bench`): the same scene — the example metal
# plate with one 50 µm dent (examples/plate_dent_render.yaml), Principled
# metallic 1 / roughness 0.35, 8 suns at 45° each rendered alone, telecentric
# camera looking straight down — rendered by flawforge and by Cycles on the
# CPU, then compared per light against a Cycles reference (SSIM and mean
# absolute difference on images divided by the reference's 99.9th
# percentile; targets SSIM >= 0.97 and MAD <= 0.02).
#
#   bench/cycles_compare.sh [SIZE=256] [FF_SPPS="1 4 16"] [CYCLES_SPPS="1 4 16"] [REF_SPP=1024]
#
# Environment: BUILD (build dir, default build), OUT (default
# out/cycles_compare), PY (default /usr/bin/python3: needs numpy and skimage),
# BLENDER (default blender), SCENE (default examples/plate_dent_render.yaml),
# THREADS (default 2). The reference (8 × REF_SPP spp) is kept in
# OUT/size<SIZE>/cycles_spp<REF_SPP> and reused by later runs; delete it to
# render it again. Not part of CI (it needs Blender and minutes of CPU).
set -euo pipefail
cd "$(dirname "$0")/.."
SIZE=${1:-256}
FF_SPPS=${2:-"1 4 16"}
CYCLES_SPPS=${3:-"1 4 16"}
REF_SPP=${4:-1024}
BUILD=${BUILD:-build}
OUT=${OUT:-out/cycles_compare}
PY=${PY:-/usr/bin/python3}
BLENDER=${BLENDER:-blender}
SCENE=${SCENE:-examples/plate_dent_render.yaml}
THREADS=${THREADS:-2}
DIR="$OUT/size$SIZE"

for tool in "$BUILD/bin/cycles_export" "$BLENDER" "$PY"; do
  command -v "$tool" >/dev/null || { echo "cycles_compare: $tool not found (build cycles_export; scripts/setup --bench installs blender)" >&2; exit 2; }
done

cycles() {  # cycles SPP: Cycles' 8 images into $DIR/cycles_spp$SPP
  "$BLENDER" -b --factory-startup --python bench/cycles_scene.py -- \
    --scene "$DIR/scene" --out "$DIR/cycles_spp$1" --spp "$1" --size "$SIZE" \
    --threads "$THREADS" 2>&1 | grep -E '^cycles |Error|error' || true
  [ -f "$DIR/cycles_spp$1/times.json" ] || { echo "cycles_compare: Cycles render failed" >&2; exit 1; }
}

tests=()
for spp in $FF_SPPS; do
  "$BUILD/bin/cycles_export" "$SCENE" "$DIR/scene" "$SIZE" "$spp" "$THREADS"
  tests+=("$DIR/scene/ff_spp$spp")
done
if [ ! -f "$DIR/cycles_spp$REF_SPP/times.json" ]; then
  echo "rendering the Cycles reference: 8 lights x $REF_SPP spp at ${SIZE}^2 on $THREADS threads"
  cycles "$REF_SPP"
fi
for spp in $CYCLES_SPPS; do
  [ "$spp" = "$REF_SPP" ] && continue
  cycles "$spp"
  tests+=("$DIR/cycles_spp$spp")
done
"$PY" bench/cycles_metrics.py "$DIR/cycles_spp$REF_SPP" "${tests[@]}"
