#!/bin/bash
# Renderer speed beside Blender Cycles (3.4, CPU) in one run: seconds per
# 8-light capture of examples/plate_dent_render.yaml (metal Principled plate,
# one dent, 8 directional lights at 45°, shadows) at 512² and 1024² on 2
# threads, flawforge at FF_SPP and Cycles at CYCLES_SPP samples per pixel —
# the spp each needs for SSIM >= 0.97 against the 1024-spp Cycles reference
# (bench/cycles_compare.sh measures that at 256²: 1 spp for both, since with
# delta lights and no bounces only the pixel-footprint jitter is random).
#
#   bench/render_vs_cycles.sh [FF_SPP=1] [CYCLES_SPP=1] [FF_REPS=5]
#
# flawforge: bench/render_bench (median of FF_REPS captures, the integrator
# alone, scene built once; it also prints the scene build time and the BVH
# build alone), and again with every shadow ray traced (escape test off);
# the ratios are also given with the BVH build added to flawforge's time,
# and for the all-traced run. Cycles: one
# Blender process per size renders the 8 images (each light alone, as
# flawforge's images are); the time per capture is the sum of the 8
# bpy.ops.render.render() calls, which include Cycles' scene sync and BVH
# build but not Blender's start-up. Cycles' rays/s counts one camera and one
# shadow ray per sample. Also prints SSIM / MAD of flawforge's images against
# Cycles' at the same size (bench/cycles_metrics.py). Environment: BUILD
# (default build), OUT (default out/render_vs_cycles), PY (/usr/bin/python3),
# BLENDER (blender).
set -euo pipefail
cd "$(dirname "$0")/.."
FF_SPP=${1:-1}
CYCLES_SPP=${2:-1}
FF_REPS=${3:-5}
BUILD=${BUILD:-build}
OUT=${OUT:-out/render_vs_cycles}
PY=${PY:-/usr/bin/python3}
BLENDER=${BLENDER:-blender}
SCENE=examples/plate_dent_render.yaml
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
ff_lines=$("$BUILD/bin/render_bench" "$SCENE" "$FF_SPP" "$FF_REPS")
echo "$ff_lines"
# The same with every shadow ray traced (IntegratorOptions::escape_test off).
ff_traced=$("$BUILD/bin/render_bench" "$SCENE" "$FF_SPP" "$FF_REPS" 0)
echo "$ff_traced" | sed 's/^render /render(all traced) /'
for size in 512 1024; do
  dir="$OUT/size$size"
  "$BUILD/bin/cycles_export" "$SCENE" "$dir/scene" "$size" "$FF_SPP" 2 >/dev/null
  "$BLENDER" -b --factory-startup --python bench/cycles_scene.py -- --scene "$dir/scene" \
    --out "$dir/cycles_spp$CYCLES_SPP" --spp "$CYCLES_SPP" --size "$size" --threads 2 \
    2>&1 | grep -E '^cycles |Error' || true
  ff_line=$(echo "$ff_lines" | grep "size=$size ")
  ff_s=$(echo "$ff_line" | sed -E 's/.*median_s_per_capture=([0-9.]+).*/\1/')
  ff_cpu=$(echo "$ff_line" | sed -E 's/.*cpu_s_per_capture=([0-9.]+).*/\1/')
  ff_bvh=$(echo "$ff_line" | sed -E 's/.*bvh_s=([0-9.]+).*/\1/')
  ff_all=$(echo "$ff_traced" | grep "size=$size " |
    sed -E 's/.*median_s_per_capture=([0-9.]+).*/\1/')
  "$PY" - "$dir/cycles_spp$CYCLES_SPP/times.json" "$ff_s" "$ff_cpu" "$FF_SPP" "$ff_bvh" "$ff_all" <<'EOF'
import json, sys
t = json.load(open(sys.argv[1]))
ff_s, ff_cpu, ff_spp = float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
ff_bvh, ff_all = float(sys.argv[5]), float(sys.argv[6])
per = sorted(t["render_s"].values())
capture = sum(per)
cpu = sum(t["cpu_s"].values())
n = t["size"] ** 2 * t["spp"] * 2 * len(per)
print(f"cycles size={t['size']} lights={len(per)} spp={t['spp']} threads={t['threads']} "
      f"s_per_capture={capture:.3f} cpu_s_per_capture={cpu:.3f} "
      f"(median image {per[len(per) // 2]:.3f} s) rays_per_s={n / capture:.3g}")
print(f"ratio size={t['size']} cycles/flawforge wall={capture / ff_s:.1f}x cpu={cpu / ff_cpu:.1f}x "
      f"(flawforge spp={ff_spp} {ff_s:.3f} s, cycles spp={t['spp']} {capture:.3f} s)")
print(f"ratio size={t['size']} with flawforge's BVH build ({ff_bvh:.4f} s) "
      f"wall={capture / (ff_s + ff_bvh):.1f}x; every shadow ray traced ({ff_all:.4f} s) "
      f"wall={capture / ff_all:.1f}x")
EOF
  "$PY" bench/cycles_metrics.py "$dir/cycles_spp$CYCLES_SPP" "$dir/scene/ff_spp$FF_SPP" | grep SUMMARY || true
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
