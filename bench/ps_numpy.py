#!/usr/bin/python3
"""Photometric-stereo peers of bench/ps_bench.cc in numpy and scipy.

The same synthetic data and the same work as flawforge's bench:
  solve    least-squares normals with a precomputed pseudo-inverse, b = L+ I,
           n = b / |b|, albedo |b|; I is the (lights x pixels) float32 matrix.
           Two formulations, the faster reported: one matmul (BLAS sgemm), and
           a loop over lights accumulating b += p_i * I_i.
  solve16  the same from a (lights x pixels) uint16 matrix of codes (16-bit
           PNGs; linear = code / 60000): the scale folded into L+, and the
           codes converted to float32 either all at once into a preallocated
           buffer (np.copyto) then one matmul, or in column chunks that stay in
           the cache (copyto + matmul per chunk), or by the loop over lights
           (b += p_i * I_i, numpy widening each row): the fastest reported.
  poisson  the Neumann (DCT) Poisson solution of the gradients' divergence:
           numpy.fft on the mirrored field (rfft2, numpy has no DCT);
           scipy.fft dctn / idctn (orthonormal, float32, workers=2).
  frankot_chellappa  the mirrored-field projection: numpy.fft rfft2 of the
           mirrored field; scipy.fft either that with workers=2 or the DCT/DST
           form (dct/dst along each axis), the faster reported.
Run with Debian's /usr/bin/python3 (python3-numpy, python3-scipy). Prints
  numpy case=solve size=1024 lights=8 median_ms=... mpix_per_s=... variant=...
"""
import argparse
import time

import numpy as np

try:
    import scipy.fft as sfft
except ImportError:  # scipy missing: the numpy lines still print
    sfft = None


def median_seconds(reps, fn):
    fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def lights(m):
    k = np.arange(m)
    el = np.radians(30.0 + 50.0 * (k + 0.5) / m)
    az = 2.0 * np.pi * k * 0.618034
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)


def normals(n):
    c = np.arange(n, dtype=np.float64)[None, :]
    r = np.arange(n, dtype=np.float64)[:, None]
    gx = 0.3 * np.cos(2 * np.pi * 3 * c / n) + 0 * r
    gy = 0.3 * np.cos(2 * np.pi * 2 * r / n) + 0 * c
    ln = np.sqrt(gx * gx + gy * gy + 1)
    return -gx / ln, -gy / ln, 1 / ln


def line(lib, case, n, seconds, reps, extra=""):
    print(f"{lib} case={case} size={n}{extra} median_ms={seconds * 1e3:.2f} "
          f"mpix_per_s={n * n / seconds * 1e-6:.1f} reps={reps}", flush=True)


def bench_solve(n, m, reps):
    L = lights(m)
    nx, ny, nz = normals(n)
    N = np.stack([nx.ravel(), ny.ravel(), nz.ravel()])  # 3 x P
    I = np.maximum(0.0, L @ N).astype(np.float32)  # m x P, the images as one matrix
    del N
    P = np.linalg.pinv(L).astype(np.float32)  # 3 x m

    def matmul():
        b = P @ I
        rho = np.sqrt(np.einsum("ij,ij->j", b, b))
        return b / np.maximum(rho, np.float32(1e-12)), rho

    def loop():
        b = np.zeros((3, I.shape[1]), np.float32)
        for i in range(m):
            b += P[:, i:i + 1] * I[i]
        rho = np.sqrt(np.einsum("ij,ij->j", b, b))
        return b / np.maximum(rho, np.float32(1e-12)), rho

    best = None
    for name, fn in (("matmul", matmul), ("light_loop", loop)):
        s = median_seconds(reps, fn)
        if best is None or s < best[1]:
            best = (name, s)
    line("numpy", "solve", n, best[1], reps, f" lights={m} variant={best[0]}")


def bench_solve16(n, m, reps):
    L = lights(m)
    nx, ny, nz = normals(n)
    N = np.stack([nx.ravel(), ny.ravel(), nz.ravel()])
    I16 = np.rint(np.maximum(0.0, L @ N) * 60000.0).astype(np.uint16)  # m x P codes
    del N
    P = (np.linalg.pinv(L) / 60000.0).astype(np.float32)  # the scale folded in
    F = np.empty(I16.shape, np.float32)  # preallocated, reused by every call
    chunk = 16384
    Fc = np.empty((m, chunk), np.float32)

    def finish(b):
        rho = np.sqrt(np.einsum("ij,ij->j", b, b))
        return b / np.maximum(rho, np.float32(1e-12)), rho

    def copyto_matmul():
        np.copyto(F, I16, casting="unsafe")
        return finish(P @ F)

    def chunked():
        b = np.empty((3, I16.shape[1]), np.float32)
        for j in range(0, I16.shape[1], chunk):
            k = min(chunk, I16.shape[1] - j)
            np.copyto(Fc[:, :k], I16[:, j:j + k], casting="unsafe")
            np.matmul(P, Fc[:, :k], out=b[:, j:j + k])
        return finish(b)

    def loop():
        b = np.zeros((3, I16.shape[1]), np.float32)
        for i in range(m):
            b += P[:, i:i + 1] * I16[i]
        return finish(b)

    best = None
    for name, fn in (("copyto_matmul", copyto_matmul), ("chunked", chunked), ("light_loop", loop)):
        s = median_seconds(reps, fn)
        if best is None or s < best[1]:
            best = (name, s)
    line("numpy", "solve16", n, best[1], reps, f" lights={m} variant={best[0]}")


def gradients(n):
    nx, ny, nz = normals(n)
    return (-nx / nz).astype(np.float32), (ny / nz).astype(np.float32)


def divergence(gc, gr):
    d = np.zeros_like(gc)
    e = np.float32(0.5) * (gc[:, :-1] + gc[:, 1:])
    d[:, :-1] += e
    d[:, 1:] -= e
    e = np.float32(0.5) * (gr[:-1, :] + gr[1:, :])
    d[:-1, :] += e
    d[1:, :] -= e
    return d


def mirror(a, sx, sy):
    top = np.concatenate([a, sx * a[:, ::-1]], 1)
    return np.concatenate([top, sy * top[::-1, :]], 0)


def bench_integrate(n, reps):
    gc, gr = gradients(n)
    h, w = gc.shape
    ky = np.arange(h, dtype=np.float32)[:, None]
    kx = np.arange(w, dtype=np.float32)[None, :]
    lam = (2 * np.cos(np.pi * ky / h) - 2) + (2 * np.cos(np.pi * kx / w) - 2)
    lam[0, 0] = 1
    # Mirrored field: frequencies of the 2h x 2w rfft2.
    fy = np.fft.fftfreq(2 * h).astype(np.float32)[:, None] * np.float32(2 * np.pi)
    fx = np.fft.rfftfreq(2 * w).astype(np.float32)[None, :] * np.float32(2 * np.pi)
    lam_m = (2 * np.cos(fy) - 2) + (2 * np.cos(fx) - 2)
    lam_m[0, 0] = 1
    den_m = fx * fx + fy * fy
    den_m[0, 0] = 1

    def poisson_numpy():
        s = np.fft.rfft2(mirror(divergence(gc, gr), 1, 1)) / lam_m
        s[0, 0] = 0
        return np.fft.irfft2(s, (2 * h, 2 * w))[:h, :w].astype(np.float32)

    def fc_mirror(fft, **kw):
        a = fft.rfft2(mirror(gc, -1, 1), **kw)
        b = fft.rfft2(mirror(gr, 1, -1), **kw)
        z = -1j * (fx * a + fy * b) / den_m
        z[0, 0] = 0
        return fft.irfft2(z, (2 * h, 2 * w), **kw)[:h, :w].astype(np.float32)

    line("numpy", "poisson", n, median_seconds(reps, poisson_numpy), reps, " variant=rfft2_mirror")
    line("numpy", "frankot_chellappa", n, median_seconds(reps, lambda: fc_mirror(np.fft)), reps,
         " variant=rfft2_mirror")
    if sfft is None:
        return
    wx = np.float32(np.pi) * kx / w
    wy = np.float32(np.pi) * ky / h
    den = wx * wx + wy * wy
    den[0, 0] = 1

    def poisson_scipy():
        s = sfft.dctn(divergence(gc, gr), type=2, norm="ortho", workers=2) / lam
        s[0, 0] = 0
        return sfft.idctn(s, type=2, norm="ortho", workers=2)

    def fc_dct():
        # DST-II along the derivative's own axis, DCT-II along the other.
        sx = sfft.dst(sfft.dct(gc, 2, axis=0, norm="ortho", workers=2), 2, axis=1, norm="ortho",
                      workers=2)
        sy = sfft.dst(sfft.dct(gr, 2, axis=1, norm="ortho", workers=2), 2, axis=0, norm="ortho",
                      workers=2)
        z = np.zeros_like(gc)
        # DST index k - 1 holds frequency k.
        z[:, 1:] -= wx[:, 1:] * sx[:, :-1]
        z[1:, :] -= wy[1:, :] * sy[:-1, :]
        z /= den
        z[0, 0] = 0
        return sfft.idctn(z, type=2, norm="ortho", workers=2)

    line("scipy", "poisson", n, median_seconds(reps, poisson_scipy), reps, " variant=dctn")
    best = None
    for name, fn in (("dct_dst", fc_dct), ("rfft2_mirror", lambda: fc_mirror(sfft, workers=2))):
        s = median_seconds(reps, fn)
        if best is None or s < best[1]:
            best = (name, s)
    line("scipy", "frankot_chellappa", n, best[1], reps, f" variant={best[0]}")


def blas_info():
    """Which BLAS numpy runs, and (OpenBLAS) which kernel it picked for this CPU."""
    try:
        import threadpoolctl
        for lib in threadpoolctl.threadpool_info():
            print(f"# blas {lib.get('internal_api')} {lib.get('version')} "
                  f"kernel={lib.get('architecture')} threads={lib.get('num_threads')}")
        return
    except ImportError:
        pass
    import ctypes
    with open("/proc/self/maps") as f:
        libs = sorted({ln.split()[-1] for ln in f if "libopenblas" in ln and ".so" in ln})
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
            lib.openblas_get_config.restype = ctypes.c_char_p
            lib.openblas_get_corename.restype = ctypes.c_char_p
            print(f"# blas {path}: {lib.openblas_get_config().decode()} "
                  f"kernel={lib.openblas_get_corename().decode()} "
                  f"threads={lib.openblas_get_num_threads()}")
        except (OSError, AttributeError):
            print(f"# blas {path}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=11)
    args = ap.parse_args()
    blas_info()
    bench_solve(1024, 8, args.reps)
    bench_solve(2048, 96, max(3, args.reps // 2))
    bench_solve16(1024, 8, args.reps)
    bench_solve16(2048, 96, max(3, args.reps // 2))
    bench_integrate(1024, args.reps)


if __name__ == "__main__":
    main()
