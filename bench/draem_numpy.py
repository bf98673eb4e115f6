#!/usr/bin/python3
"""A DRAEM-style anomaly generator in plain numpy: the peer of bench/draem_bench.cc.

The same work per image as flawforge's surface::DraemAugment: rotated Perlin
noise at a random scale (2^0..2^5 cells per axis), threshold 0.5, three
distinct texture augmentations (brightness, gamma, invert, solarize,
posterize, rotate90) on an 8-bit texture, bilinear resize of the texture to the
image, sRGB decode, and the blend
  out = img (1 - m) + (1 - beta) tex m + beta img m,  beta ~ U[0, 0.8).
Written to be fast in numpy (float32, whole-array ops, the value ops folded
into one 256-entry table per channel), not to be slow. Run it with Debian's
/usr/bin/python3 (python3-numpy). Prints one line per size:
  numpy size=256 median_images_per_s=... reps=...
"""
import argparse
import time

import numpy as np

SQRT2 = np.float32(np.sqrt(2.0))
OPS = ("brightness", "gamma", "invert", "solarize", "posterize", "rotate90")


def fade(t):
    return t * t * t * (t * (t * np.float32(6) - np.float32(15)) + np.float32(10))


def perlin(h, w, res_y, res_x, angle, rng):
    """sqrt(2)-scaled gradient noise, pattern rotated by `angle` about the centre."""
    c, s = np.float32(np.cos(angle)), np.float32(np.sin(angle))
    xs = np.arange(w, dtype=np.float32)[None, :] - np.float32(w / 2)
    ys = np.arange(h, dtype=np.float32)[:, None] - np.float32(h / 2)
    u = (c * xs + s * ys + np.float32(w / 2)) * np.float32(res_x / w)
    v = (-s * xs + c * ys + np.float32(h / 2)) * np.float32(res_y / h)
    iu = np.floor(u)
    iv = np.floor(v)
    fu = u - iu
    fv = v - iv
    iu = iu.astype(np.intp)
    iv = iv.astype(np.intp)
    i0, j0 = iu.min(), iv.min()
    iu -= i0
    iv -= j0
    nu, nv = iu.max() + 2, iv.max() + 2
    theta = rng.random((nv, nu), dtype=np.float32) * np.float32(2 * np.pi)
    gx, gy = np.cos(theta).ravel(), np.sin(theta).ravel()
    k00 = iv * nu + iu
    k10, k01, k11 = k00 + 1, k00 + nu, k00 + nu + 1
    fu1, fv1 = fu - 1, fv - 1
    n00 = gx[k00] * fu + gy[k00] * fv
    n10 = gx[k10] * fu1 + gy[k10] * fv
    n01 = gx[k01] * fu + gy[k01] * fv1
    n11 = gx[k11] * fu1 + gy[k11] * fv1
    wu, wv = fade(fu), fade(fv)
    a = n00 + wu * (n10 - n00)
    b = n01 + wu * (n11 - n01)
    return SQRT2 * (a + wv * (b - a))


def texture_ops(rng, channels):
    """Three distinct ops: a (256, C) code table and the quarter turns."""
    table = np.tile(np.arange(256, dtype=np.float64)[:, None], (1, channels))
    quarters = 0
    for op in rng.choice(OPS, 3, replace=False):
        if op == "brightness":
            table = table * rng.uniform(0.8, 1.2) + rng.uniform(-30, 30)
        elif op == "gamma":
            table = 255.0 * (table / 255.0) ** rng.uniform(0.5, 2.0, channels)[None, :]
        elif op == "invert":
            table = 255.0 - table
        elif op == "solarize":
            t = rng.uniform(32, 128)
            table = np.where(table >= t, 255.0 - table, table)
        elif op == "posterize":
            bits = rng.integers(1, 8)
            table = (table.astype(np.int64) & ((0xFF << (8 - bits)) & 0xFF)).astype(np.float64)
        else:
            quarters = int(rng.integers(1, 4))
        table = np.clip(np.round(table), 0, 255)
    return table, quarters


def srgb_to_linear(v):
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def resize_bilinear(img, h, w):
    """Bilinear resize (pixel centres aligned, as cv::resize) of an HxWxC uint8 image."""
    H, W = img.shape[:2]
    sy = np.clip((np.arange(h, dtype=np.float32) + 0.5) * np.float32(H / h) - 0.5, 0, H - 1)
    sx = np.clip((np.arange(w, dtype=np.float32) + 0.5) * np.float32(W / w) - 0.5, 0, W - 1)
    y0 = sy.astype(np.intp)
    x0 = sx.astype(np.intp)
    y1 = np.minimum(y0 + 1, H - 1)
    x1 = np.minimum(x0 + 1, W - 1)
    wy = (sy - y0)[:, None, None]
    wx = (sx - x0)[None, :, None]
    f = img.astype(np.float32)
    rows = f[y0] + wy * (f[y1] - f[y0])
    out = rows[:, x0] + wx * (rows[:, x1] - rows[:, x0])
    return (out + 0.5).astype(np.uint8)


def draem(base, texture, rng):
    h, w, channels = base.shape
    ex, ey = rng.integers(0, 6, 2)
    angle = np.deg2rad(rng.uniform(-90, 90))
    beta = np.float32(rng.uniform(0, 0.8))
    table, quarters = texture_ops(rng, channels)
    noise = perlin(h, w, 1 << ey, 1 << ex, angle, rng)
    mask = noise > np.float32(0.5)
    tex = np.rot90(texture, quarters) if quarters else texture
    tex = resize_bilinear(tex, h, w)
    lut = srgb_to_linear(table / 255.0).astype(np.float32)
    tex = lut[tex, np.arange(channels)]
    out = np.where(mask[:, :, None], (1 - beta) * tex + beta * base, base)
    return out, mask


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=11)
    args = ap.parse_args()
    tex_rng = np.random.default_rng(2)
    textures = [tex_rng.integers(0, 256, (320, 320, 3), dtype=np.uint8) for _ in range(8)]
    for size in (256, 512):
        base = np.random.default_rng(1).random((size, size, 3), dtype=np.float32)
        images = 100 if size == 256 else 30
        rates = []
        checksum = 0.0
        for rep in range(-1, args.reps):  # rep -1 warms up
            t0 = time.perf_counter()
            for i in range(images):
                out, mask = draem(base, textures[i % len(textures)], np.random.default_rng(i))
                checksum += float(out[7, 7, 0]) + float(mask[0, 0])
            dt = time.perf_counter() - t0
            if rep >= 0:
                rates.append(images / dt)
        print(f"numpy size={size} median_images_per_s={np.median(rates):.1f} reps={args.reps}",
              flush=True)


if __name__ == "__main__":
    main()
