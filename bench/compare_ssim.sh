#!/usr/bin/env bash
# Builds ssim_bench and runs it beside scikit-image on the same images; prints
# the medians (ms), the speed-ups of flawforge over OpenCV's five-GaussianBlur
# recipe and over skimage, and checks that flawforge's SSIM matches skimage
# to 1e-4 (exit 1 if not).
#   bench/compare_ssim.sh [reps]        (BUILD_DIR=... to use another build folder)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${BUILD_DIR:-$ROOT/build}
REPS=${1:-9}
if [ ! -f "$BUILD/build.ninja" ]; then
  cmake -S "$ROOT" -B "$BUILD" -G Ninja -DFF_WERROR=ON
fi
ninja -C "$BUILD" -j2 ssim_bench >/dev/null
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
ff=$("$BUILD/bin/ssim_bench" "$REPS" "$TMP")
# Debian's Python (scikit-image), single-threaded numpy/scipy.
sk=$(env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE "${FF_PYTHON:-/usr/bin/python3}" \
  "$ROOT/bench/ssim_skimage.py" "$TMP" --reps "$REPS")
echo "$ff"
echo "$sk"
field() { sed -n "s/.*$1=\([-0-9.e]*\).*/\1/p"; }
status=0
for size in 1024 4096; do
  f_line=$(echo "$ff" | grep "size=$size ")
  s_line=$(echo "$sk" | grep "size=$size ")
  awk -v s="$size" -v f="$(echo "$f_line" | field flawforge_ms)" \
      -v o="$(echo "$f_line" | field opencv_ms)" -v n="$(echo "$f_line" | field opencv_naive_ms)" \
      -v k="$(echo "$s_line" | field skimage_ms)" \
      -v vf="$(echo "$f_line" | field ssim_flawforge)" -v vk="$(echo "$s_line" | field ssim_skimage)" \
      'BEGIN { d = vf - vk; if (d < 0) d = -d;
        printf "size=%d flawforge=%.2fms opencv=%.2fms opencv_naive=%.2fms skimage=%.2fms vs_opencv=%.2fx vs_opencv_naive=%.1fx vs_skimage=%.1fx |ssim-skimage|=%.2e %s\n",
               s, f, o, n, k, o / f, n / f, k / f, d, (d <= 1e-4 ? "OK" : "MISMATCH");
        exit (d <= 1e-4 ? 0 : 1) }' || status=1
done
exit $status
