#!/bin/bash
# Photometric stereo on a capture flawforge did not make: the metal plate of
# bench/ps_cycles_plate.yaml rendered by Blender Cycles (3.4, Debian's
# `blender`, `scripts/setup --bench`) with glossy and diffuse bounces, written
# as a user's rig folder (16-bit linear PNGs on one scale, bench/cycles_rig.py),
# solved by `flawforge ps` with each solver, with the material given and
# self-calibrated, and scored per region (intact, dent, scratch, nick) against
# flawforge's normals of the same mesh (docs/photometric-stereo.md, "Captures
# from a real rig").
#
#   bench/ps_cycles_plate.sh [OUT=out/ps_cycles_plate]
#
# Environment: SCENE (bench/ps_cycles_plate.yaml; bench/ps_cycles_groove.yaml has a
# groove deep enough for interreflections), SIZE (512), SPP (16), BOUNCES (4), THREADS (2), BUILD (build),
# BLENDER (blender), PY (/usr/bin/python3: numpy, PIL). The Cycles images are
# kept in OUT/cycles_b<BOUNCES>_spp<SPP> and reused. Not part of CI (Blender,
# minutes of CPU).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/ps_cycles_plate}
SIZE=${SIZE:-512}
SPP=${SPP:-16}
BOUNCES=${BOUNCES:-4}
THREADS=${THREADS:-2}
BUILD=${BUILD:-build}
BLENDER=${BLENDER:-blender}
PY=${PY:-/usr/bin/python3}
FF="$BUILD/bin/flawforge"
for tool in "$FF" "$BUILD/bin/cycles_export" "$BLENDER" "$PY"; do
  command -v "$tool" >/dev/null || { echo "ps_cycles_plate: $tool not found (build; scripts/setup --bench installs blender)" >&2; exit 2; }
done
mkdir -p "$OUT"
SCENE=${SCENE:-bench/ps_cycles_plate.yaml}
# Ground truth (normals, defect ids, mask) from flawforge's render of the same mesh.
[ -f "$OUT/ff/defect_id.png" ] || "$FF" -q render "$SCENE" -o "$OUT/ff"
[ -f "$OUT/scene/scene.json" ] || "$BUILD/bin/cycles_export" "$SCENE" "$OUT/scene" "$SIZE" 1 "$THREADS" >/dev/null
CY="$OUT/cycles_b${BOUNCES}_spp$SPP"
if [ ! -f "$CY/times.json" ]; then
  "$BLENDER" -b --factory-startup --python bench/cycles_scene.py -- --scene "$OUT/scene" \
    --out "$CY" --spp "$SPP" --size "$SIZE" --threads "$THREADS" --bounces "$BOUNCES" 2>&1 |
    grep -E '^cycles |Error|error' || true
  [ -f "$CY/times.json" ] || { echo "ps_cycles_plate: Cycles render failed" >&2; exit 1; }
fi
"$PY" bench/cycles_rig.py "$CY" "$OUT/scene" "$OUT/ff/mask.png" "$OUT/rig"
"$PY" bench/cycles_rig.py "$CY" "$OUT/scene" "$OUT/ff/mask.png" "$OUT/rig_nomaterial" --no-material >/dev/null
run() {  # name rig solver
  echo "== $1"
  "$FF" -q ps "$2" -o "$OUT/ps_$1" --solver "$3" --gt "$OUT/ff/normal.exr" \
    --regions "$OUT/ff/defect_id.png" --threads "$THREADS" | sed -n '2,$p'
}
run lambertian "$OUT/rig" lambertian
run robust "$OUT/rig" robust
run material_given "$OUT/rig" material
run material_selfcalibrated "$OUT/rig_nomaterial" material
grep -E "^# round" "$OUT/ps_material_selfcalibrated/material.yaml" || true
