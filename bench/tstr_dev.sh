#!/usr/bin/env bash
# The realism benchmark: does a classifier trained on flawforge's images catch
# real defects? Train on synthetic (or few real) data, test on held-out real
# magnetic tiles (../shared/data/magnetic-tile-dev, see its README), 3 seeds,
# one table of AUROC mean ± sd and TPR at FPR 5 %.
#
#   bench/tstr_dev.sh [OUT=out/tstr_dev]
#
# Environment (all optional):
#   DATA      the development data (default ../shared/data/magnetic-tile-dev)
#   SEEDS     training seeds (default "0 1 2")
#   SOURCES   training data: fitted exemplar example draem cutpaste real50 diffusion
#             (default all but diffusion, whose generator trains for about an hour;
#             GENERATOR_PRESET and GENERATOR_FLAGS pass train-generator options)
#   JUDGES    cpu (--preset cpu: resnet_small on 96-px tiles, each image normalised)
#             cpu_backbone (cpu from a backbone: pretrain --preset cpu on the good photos)
#             fixed (whole image at 128 px) tiles (--tiles 128:96) backbone (tiles + pretrained)
#             shift (tiles, training tiles moved and brightness-jittered: --shift 0.25 --jitter 0.2)
#   COUNT     synthetic samples per generator (default 1200; half defect-free where the
#             generator allows)
#   TRAIN     extra flags for every tstr run but the cpu judge's (default "--preset fast")
#   THREADS   threads (default: all cores)
#   EXEMPLAR_SET  a YAML mapping merged into each exemplar entry of the
#             exemplar source, e.g. '{blend: alpha}' (default: the example's)
#   SURFACE_SET   a YAML mapping merged into its surface section, e.g.
#             '{decoy_fraction: 0}'
#   CALIB     good photos held out of the 380 generation photos (the last CALIB by
#             name) to set each run's threshold on (tstr --calibrate; default 0: the
#             threshold of the synthetic validation split). It changes the generation
#             photos, so use another OUT than runs without it.
#   BUILD_DIR the build (default build/)
#
# The split: good tiles sorted by name; the first 380 are the "photos of good
# parts" every generator (and the pretrained backbone) reads; the other 286
# and the 144 defects not in few_shot.txt are the test set, which no generator
# and no fit reads. fit-defects and the real50 baseline read only few_shot.txt.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${BUILD_DIR:-$ROOT/build}
FF="$BUILD/bin/flawforge"
DATA=${DATA:-$ROOT/../shared/data/magnetic-tile-dev}
OUT=${1:-$ROOT/out/tstr_dev}
SEEDS=${SEEDS:-0 1 2}
SOURCES=${SOURCES:-fitted exemplar example draem cutpaste real50}
JUDGES=${JUDGES:-cpu fixed tiles backbone}
COUNT=${COUNT:-1200}
TRAIN=${TRAIN:---preset fast}
THREADS=${THREADS:-$(nproc)}
CALIB=${CALIB:-0}
PY=/usr/bin/python3
[ -x "$PY" ] || PY=python3

if [ ! -f "$DATA/few_shot.txt" ]; then
  echo "tstr_dev: no development data at $DATA (set DATA=...)" >&2
  exit 2
fi
[ -n "${NO_BUILD:-}" ] || ninja -C "$BUILD" -j"$THREADS" flawforge >/dev/null
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
W="$OUT/work"
mkdir -p "$W"

# --- the split (symlinks; rebuilt each run so it always matches the data) ---
rm -rf "$W/split"
mkdir -p "$W/split/photos" "$W/split/test/OK" "$W/split/real50/OK" "$W/split/real50/NG"
mapfile -t good < <(find "$DATA/good" -maxdepth 1 -name '*.jpg' | sort)
mkdir -p "$W/split/calib"
for i in "${!good[@]}"; do
  if [ "$i" -lt $((380 - CALIB)) ]; then
    ln -s "${good[$i]}" "$W/split/photos/"
    ln -s "${good[$i]}" "$W/split/real50/OK/"
  elif [ "$i" -lt 380 ]; then
    ln -s "${good[$i]}" "$W/split/calib/"
  else
    ln -s "${good[$i]}" "$W/split/test/OK/"
  fi
done
declare -A few=()
while read -r rel; do
  [ -n "$rel" ] || continue
  few["$rel"]=1
  name="$(basename "$(dirname "$rel")")_$(basename "${rel%.*}")"
  ln -s "$DATA/$rel" "$W/split/real50/NG/$name.${rel##*.}"
  ln -s "$DATA/${rel%.*}.png" "$W/split/real50/NG/$name.png"  # its mask, for --tiles
done < "$DATA/few_shot.txt"
for img in "$DATA"/defects/*/*.jpg; do
  rel=${img#"$DATA"/}
  [ -z "${few[$rel]:-}" ] || continue
  type=$(basename "$(dirname "$img")")
  mkdir -p "$W/split/test/NG/$type"
  ln -s "$img" "$W/split/test/NG/$type/"
done
echo "split: $(ls "$W/split/photos" | wc -l) good photos for generation," \
  "test $(ls "$W/split/test/OK" | wc -l) good + $(find "$W/split/test/NG" -name '*.jpg' | wc -l) defects," \
  "few-shot $(ls "$W/split/real50/NG" | grep -vc "\.png$")"

# --- synthetic datasets ---
# A recipe from an example: its generator section, our photos, whole-image samples.
recipe_from_example() {  # example out_recipe
  "$PY" - "$1" "$2" "$COUNT" <<'PY'
import sys, yaml
src, dst, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
r = yaml.safe_load(open(src))
r["count"] = count
inp = r.get("input") or {}
inp.pop("builtin", None)
inp.update({"images": "split/photos", "pixel_size_um": inp.get("pixel_size_um", 100)})
r["input"] = inp
r["patches"] = {"enabled": False}
r["split"] = {"val_fraction": 0.2}
r["writers"] = {"imagefolder": {"unit": "sample"}}
yaml.safe_dump(r, open(dst, "w"), sort_keys=False)
PY
}

make_dataset() {  # name recipe
  local name=$1 recipe=$2
  if [ -f "$W/data_$name/manifest.sqlite" ]; then return; fi
  "$FF" -q generate "$recipe" -o "$W/data_$name" --threads "$THREADS" --no-progress --resume
}

for src in $SOURCES; do
  case $src in
    example)
      recipe_from_example "$ROOT/examples/magnetic_tile_surface.yaml" "$W/example.yaml"
      make_dataset example "$W/example.yaml" ;;
    fitted)
      recipe_from_example "$ROOT/examples/magnetic_tile_surface.yaml" "$W/fit_start.yaml"
      if [ ! -f "$W/fitted.yaml" ]; then
        t0=$(date +%s)
        "$FF" fit-defects "$W/fit_start.yaml" --real "$DATA/few_shot.txt" -o "$W/fitted.yaml" \
          --visibility-tiles 128:96 \
          --threads "$THREADS" 2>&1 | tee "$W/fit.log" | tail -5
        echo "fit-defects: $(($(date +%s) - t0)) s"
      fi
      make_dataset fitted "$W/fitted.yaml" ;;
    exemplar)
      recipe_from_example "$ROOT/examples/magnetic_tile_exemplar.yaml" "$W/exemplar.yaml"
      # The exemplars are the user's few real defects: few_shot.txt only.
      "$PY" - "$W/exemplar.yaml" "$DATA/few_shot.txt" "${EXEMPLAR_SET:-}" "${SURFACE_SET:-}" <<'PY'
import sys, yaml
r = yaml.safe_load(open(sys.argv[1]))
for d in r["surface"]["defects"]:
    if d.get("type") == "exemplar":
        d["real"] = sys.argv[2]
        d.update(yaml.safe_load(sys.argv[3]) or {})
r["surface"].update(yaml.safe_load(sys.argv[4]) or {})
yaml.safe_dump(r, open(sys.argv[1], "w"), sort_keys=False)
PY
      make_dataset exemplar "$W/exemplar.yaml" ;;
    draem)
      recipe_from_example "$ROOT/examples/draem_baseline.yaml" "$W/draem.yaml"
      make_dataset draem "$W/draem.yaml" ;;
    cutpaste)
      recipe_from_example "$ROOT/examples/cutpaste_baseline.yaml" "$W/cutpaste.yaml"
      # The example makes every sample anomalous (CutPaste's self-supervised
      # task); here half stay defect-free like the other sources, so the
      # judge has OK images to learn from.
      "$PY" - "$W/cutpaste.yaml" <<'PY'
import sys, yaml
r = yaml.safe_load(open(sys.argv[1]))
r["cutpaste"]["anomaly_probability"] = 0.5
yaml.safe_dump(r, open(sys.argv[1], "w"), sort_keys=False)
PY
      make_dataset cutpaste "$W/cutpaste.yaml" ;;
    diffusion)
      # Route 3: train-generator on the generation photos and few_shot.txt only.
      if [ ! -f "$W/generator/generator.json" ]; then
        t0=$(date +%s)
        resume=()
        [ ! -f "$W/generator/checkpoint.json" ] || resume=(--resume)
        "$FF" train-generator --good "$W/split/photos" --defects "$DATA/few_shot.txt" \
          -o "$W/generator" --preset "${GENERATOR_PRESET:-cpu}" --threads "$THREADS" --seed 0 \
          ${GENERATOR_FLAGS:-} "${resume[@]}" 2>&1 | tee "$W/generator.log" | tail -3
        echo "train-generator: $(($(date +%s) - t0)) s"
      fi
      recipe_from_example "$ROOT/examples/magnetic_tile_diffusion.yaml" "$W/diffusion.yaml"
      "$PY" - "$W/diffusion.yaml" "$W/generator" "${DIFFUSION_SET:-}" <<'PY'
import sys, yaml
r = yaml.safe_load(open(sys.argv[1]))
r["diffusion"]["model"] = sys.argv[2]
r["diffusion"].update(yaml.safe_load(sys.argv[3]) or {})
yaml.safe_dump(r, open(sys.argv[1], "w"), sort_keys=False)
PY
      make_dataset diffusion "$W/diffusion.yaml" ;;
    real50) ;;
    *) echo "tstr_dev: unknown source $src" >&2; exit 2 ;;
  esac
done

# --- the pretrained backbones (good photos of the generation split only) ---
if [[ " $JUDGES " == *" cpu_backbone "* ]] && [ ! -f "$W/backbone_cpu/backbone.json" ]; then
  t0=$(date +%s)
  "$FF" pretrain "$W/split/photos" -o "$W/backbone_cpu" --preset cpu --threads "$THREADS" --seed 0
  echo "pretrain (cpu): $(($(date +%s) - t0)) s"
fi
if [[ " $JUDGES " == *" backbone "* ]] && [ ! -f "$W/backbone/backbone.json" ]; then
  t0=$(date +%s)
  "$FF" pretrain "$W/split/photos" -o "$W/backbone" --preset fast --tiles 128 \
    --threads "$THREADS" --seed 0
  echo "pretrain: $(($(date +%s) - t0)) s"
fi

# --- train on each source, test on the real held-out tiles ---
for src in $SOURCES; do
  data="$W/data_$src"
  [ "$src" = real50 ] && data="$W/split/real50"
  for judge in $JUDGES; do
    # shellcheck disable=SC2206
    train=($TRAIN)
    case $judge in
      # The CPU judge (docs/judge.md): its own preset, not TRAIN's.
      cpu) jflags=(--preset cpu); train=() ;;
      cpu_backbone) jflags=(--preset cpu --backbone "$W/backbone_cpu"); train=() ;;
      fixed) jflags=() ;;
      # 15 epochs of 1000 balanced draws: as many images seen as the fixed judge.
      tiles) jflags=(--tiles 128:96 --epoch-items 1000) ;;
      shift) jflags=(--tiles 128:96 --epoch-items 1000 --shift 0.25 --jitter 0.2) ;;
      backbone) jflags=(--tiles 128:96 --epoch-items 1000 --backbone "$W/backbone") ;;
      *) echo "tstr_dev: unknown judge $judge" >&2; exit 2 ;;
    esac
    for seed in $SEEDS; do
      run="$OUT/runs/${src}_${judge}_s$seed"
      mkdir -p "$OUT/runs"
      if [ -f "$run/metrics.json" ]; then continue; fi
      t0=$(date +%s)
      calib=()
      [ "$CALIB" -eq 0 ] || calib=(--calibrate "$W/split/calib")
      "$FF" -q tstr --synthetic "$data" --real "$W/split/test" -o "$run" "${train[@]}" \
        "${jflags[@]}" "${calib[@]}" --seed "$seed" --threads "$THREADS" >"$run.log" 2>&1 ||
        { echo "tstr failed: $run.log" >&2; tail -5 "$run.log" >&2; continue; }
      echo "$src $judge seed $seed: $(($(date +%s) - t0)) s"
    done
  done
done

# --- the table ---
"$PY" - "$OUT" <<'PY'
import csv, json, os, statistics, sys, glob
out = sys.argv[1]
def tpr_at_fpr(path, fpr=0.05):
    rows = list(csv.DictReader(open(path)))
    ok = sorted((float(r["score"]) for r in rows if r["label"] in ("0", "OK")), reverse=True)
    ng = [float(r["score"]) for r in rows if r["label"] in ("1", "NG")]
    if not ok or not ng:
        return float("nan")
    k = int(fpr * len(ok))            # at most k OK images above the threshold
    thr = ok[k] if k < len(ok) else -1e30
    return sum(s > thr for s in ng) / len(ng)
runs = {}
for m in sorted(glob.glob(os.path.join(out, "runs", "*", "metrics.json"))):
    name = os.path.basename(os.path.dirname(m))
    src, rest = name.split("_", 1)        # sources have no "_"; judges may (cpu_backbone)
    judge, seed = rest.rsplit("_", 1)
    j = json.load(open(m))
    sc = os.path.join(os.path.dirname(m), "scores.csv")
    runs.setdefault((src, judge), []).append((j["auroc"], tpr_at_fpr(sc) if os.path.exists(sc) else float("nan"), j))
def ms(v):
    v = [x for x in v if x == x]
    if not v: return "–"
    if len(v) == 1: return f"{v[0]:.3f} (1 seed)"
    return f"{statistics.mean(v):.3f} ± {statistics.stdev(v):.3f}"
lines = ["| training data | judge | seeds | AUROC on real | TPR at FPR 5 % | TPR / FPR at the run's threshold | per-type AUROC (mean) |",
         "|---|---|---|---|---|---|---|"]
for (src, judge), rs in sorted(runs.items()):
    per = {}
    for _, _, j in rs:
        for t, v in (j.get("per_type") or {}).items():
            if isinstance(v, dict) and "auroc" in v:
                per.setdefault(t, []).append(v["auroc"])
    pt = ", ".join(f"{t} {statistics.mean(v):.2f}" for t, v in sorted(per.items()))
    at = f"{statistics.mean(r[2]['tpr'] for r in rs):.2f} / {statistics.mean(r[2]['fpr'] for r in rs):.2f}"
    if any("calibration" in r[2] for r in rs):
        at += " (calibrated)"
    lines.append(f"| {src} | {judge} | {len(rs)} | {ms([r[0] for r in rs])} | {ms([r[1] for r in rs])} | {at} | {pt} |")
table = "\n".join(lines)
open(os.path.join(out, "table.md"), "w").write(table + "\n")
print(table)
PY
