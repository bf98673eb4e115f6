#!/usr/bin/python3
# Compare step of bench/cycles_compare.sh (run by Debian's /usr/bin/python3,
# which has numpy and scikit-image): per light, SSIM and mean absolute
# difference between a reference folder and one or more test folders of
# light_NN.npy images (float32 H×W×3 linear RGB).
#
# Both images of a light are divided by the REFERENCE's 99.9th percentile
# (over all pixels and channels), so 1 is the reference's near-peak value;
# MAD is then in units of that scale (0.02 = 2 %). SSIM is scikit-image's
# structural_similarity on the scaled RGB images, data_range 1, Gaussian
# window σ = 1.5 without sample-covariance correction (Wang et al. 2004),
# averaged over the channels.
#
#   cycles_metrics.py REF_DIR TEST_DIR [TEST_DIR ...] [--ssim 0.97] [--mad 0.02]
#
# Prints one line per light and test folder and a summary line per folder;
# exits 1 if any test folder misses a target.
import argparse
import glob
import os
import sys

import numpy as np
from skimage.metrics import structural_similarity


def metrics(ref, test):
    scale = float(np.percentile(ref, 99.9))
    if not scale > 0:
        raise SystemExit("reference image is black")
    r = ref / scale
    t = test / scale
    ssim = structural_similarity(r, t, data_range=1.0, channel_axis=2, gaussian_weights=True,
                                 sigma=1.5, use_sample_covariance=False)
    mad = float(np.mean(np.abs(r - t)))
    # Ratio of the means: an overall brightness (units, Fresnel) mismatch.
    ratio = float(t.mean() / r.mean())
    return ssim, mad, ratio, scale


def main():
    p = argparse.ArgumentParser()
    p.add_argument("ref")
    p.add_argument("tests", nargs="+")
    p.add_argument("--ssim", type=float, default=0.97)
    p.add_argument("--mad", type=float, default=0.02)
    a = p.parse_args()
    names = sorted(os.path.basename(f) for f in glob.glob(os.path.join(a.ref, "light_*.npy")))
    if not names:
        raise SystemExit(f"no light_*.npy in {a.ref}")
    failed = False
    for test in a.tests:
        worst_ssim, worst_mad = 1.0, 0.0
        for n in names:
            ref = np.load(os.path.join(a.ref, n)).astype(np.float64)
            path = os.path.join(test, n)
            if not os.path.exists(path):
                raise SystemExit(f"missing {path}")
            img = np.load(path).astype(np.float64)
            if img.shape != ref.shape:
                raise SystemExit(f"{path}: shape {img.shape} != reference {ref.shape}")
            ssim, mad, ratio, scale = metrics(ref, img)
            worst_ssim = min(worst_ssim, ssim)
            worst_mad = max(worst_mad, mad)
            print(f"{test} {n[:-4]} ssim={ssim:.4f} mad={mad:.4f} mean_ratio={ratio:.4f} "
                  f"ref_p99.9={scale:.5g}")
        ok = worst_ssim >= a.ssim and worst_mad <= a.mad
        failed |= not ok
        print(f"{test} SUMMARY min_ssim={worst_ssim:.4f} max_mad={worst_mad:.4f} "
              f"targets ssim>={a.ssim} mad<={a.mad}: {'PASS' if ok else 'FAIL'}")
    sys.exit(1 if failed else 0)


main()
