#!/usr/bin/env python3
"""SSIM peer: scikit-image's structural_similarity (gaussian_weights=True,
sigma=1.5, use_sample_covariance=False, data_range=1) on the raw float32
images ssim_bench wrote (a_SIZE.f32, b_SIZE.f32). Prints one line per size:

  size=1024 skimage_ms=... ssim_skimage=... reps=...

Usage: ssim_skimage.py DIR [--reps N]   (bench/compare_ssim.sh runs it)
"""
import argparse
import statistics
import time

import numpy as np
from skimage.metrics import structural_similarity

ap = argparse.ArgumentParser()
ap.add_argument("dir")
ap.add_argument("--reps", type=int, default=5)
args = ap.parse_args()
for size in (1024, 4096):
    a = np.fromfile(f"{args.dir}/a_{size}.f32", dtype=np.float32).reshape(size, size)
    b = np.fromfile(f"{args.dir}/b_{size}.f32", dtype=np.float32).reshape(size, size)
    # skimage is slow at 4096^2: fewer repetitions there.
    reps = args.reps if size <= 1024 else max(1, args.reps // 3)
    times, value = [], None
    for _ in range(reps):
        t0 = time.perf_counter()
        value = structural_similarity(a, b, gaussian_weights=True, sigma=1.5,
                                      use_sample_covariance=False, data_range=1.0)
        times.append((time.perf_counter() - t0) * 1000.0)
    print(f"size={size} skimage_ms={statistics.median(times):.2f} "
          f"ssim_skimage={value:.8f} reps={reps}", flush=True)
