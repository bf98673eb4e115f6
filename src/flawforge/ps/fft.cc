#include "flawforge/ps/fft.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <numbers>
#include <opencv2/core/utility.hpp>
#include <utility>

#include "flawforge/util/error.h"
#include "flawforge/util/simd.h"

namespace flawforge::ps::fft {
namespace {

// Eight float lanes: one AVX register in the avx2 clones, two SSE registers
// otherwise. Loads and stores through memcpy (no alignment needed).
using VF = simd::F8;
using VI = simd::I8;
constexpr int kV = simd::kLanesOf<VF>;
// Real sequences per strip: two lane groups share one complex FFT.
constexpr int kStrip = 2 * kV;

// Everything one length needs, in float.
struct Plan {
  int n = 0;
  // Radices of the Stockham stages, in order.
  std::vector<int> radix;
  // Per stage: twiddles w_len^(j k) (len = the stage's sequence length) for
  // j < len / p and k = 1 .. p-1, as (re, im) pairs at [2 * (j * (p - 1) + k - 1)].
  std::vector<std::vector<float>> twiddle;
  // Makhoul's reordering: v[i] = x[perm[i]].
  std::vector<int> perm;
  // cos and sin of pi k / (2 n).
  std::vector<float> cw, sw;
  // Forward: orthonormal scale / 2 (the two-for-one split's 1/2 folded in).
  // Inverse: 1 / (orthonormal scale * n).
  std::vector<float> fwd_scale, inv_scale;
};

Plan MakePlan(int n) {
  Plan p;
  p.n = n;
  int rest = n;
  while (rest % 4 == 0) p.radix.push_back(4), rest /= 4;
  while (rest % 2 == 0) p.radix.push_back(2), rest /= 2;
  while (rest % 3 == 0) p.radix.push_back(3), rest /= 3;
  while (rest % 5 == 0) p.radix.push_back(5), rest /= 5;
  FF_CHECK_MSG(rest == 1, "fft: size does not factor into 2, 3 and 5");
  int len = n;
  for (const int r : p.radix) {
    const int m = len / r;
    std::vector<float> tw(static_cast<size_t>(2 * m * (r - 1)));
    for (int j = 0; j < m; ++j) {
      for (int k = 1; k < r; ++k) {
        const double a = 2.0 * std::numbers::pi * static_cast<double>(j) * k / len;
        tw[2 * (j * (r - 1) + k - 1)] = static_cast<float>(std::cos(a));
        tw[2 * (j * (r - 1) + k - 1) + 1] = static_cast<float>(-std::sin(a));
      }
    }
    p.twiddle.push_back(std::move(tw));
    len = m;
  }
  p.perm.resize(n);
  for (int i = 0; i < n; ++i) p.perm[i] = i < (n + 1) / 2 ? 2 * i : 2 * (n - 1 - i) + 1;
  p.cw.resize(n), p.sw.resize(n), p.fwd_scale.resize(n), p.inv_scale.resize(n);
  for (int k = 0; k < n; ++k) {
    const double a = std::numbers::pi * k / (2.0 * n);
    p.cw[k] = static_cast<float>(std::cos(a));
    p.sw[k] = static_cast<float>(std::sin(a));
    const double s = k == 0 ? std::sqrt(1.0 / n) : std::sqrt(2.0 / n);
    p.fwd_scale[k] = static_cast<float>(0.5 * s);
    p.inv_scale[k] = static_cast<float>(1.0 / (s * n));
  }
  return p;
}

FF_ALWAYS_INLINE VF Load(const float* p) {
  VF v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
FF_ALWAYS_INLINE void Store(float* p, VF v) { std::memcpy(p, &v, sizeof v); }
// The first `count` (< kV allowed) lanes; the others 0 / not written.
FF_ALWAYS_INLINE VF LoadPartial(const float* p, int count) {
  if (count >= kV) return Load(p);
  VF v = {};
  if (count > 0) std::memcpy(&v, p, sizeof(float) * static_cast<size_t>(count));
  return v;
}
FF_ALWAYS_INLINE void StorePartial(float* p, VF v, int count) {
  if (count >= kV) return Store(p, v);
  if (count > 0) std::memcpy(p, &v, sizeof(float) * static_cast<size_t>(count));
}

// One Stockham stage of radix p on sequences of length `len` at stride s
// (len * s = n): x -> y, forward (e^{-2 pi i / len}).
FF_ALWAYS_INLINE void Stage(int p, int len, int s, const float* tw, const VF* xr, const VF* xi,
                            VF* yr, VF* yi) {
  const int m = len / p;
  const int sm = s * m;
  if (p == 4) {
    for (int j = 0; j < m; ++j) {
      const float* w = tw + 6 * j;
      const float w1r = w[0], w1i = w[1], w2r = w[2], w2i = w[3], w3r = w[4], w3i = w[5];
      for (int q = 0; q < s; ++q) {
        const int i0 = q + s * j;
        const VF a0r = xr[i0], a0i = xi[i0], a1r = xr[i0 + sm], a1i = xi[i0 + sm];
        const VF a2r = xr[i0 + 2 * sm], a2i = xi[i0 + 2 * sm];
        const VF a3r = xr[i0 + 3 * sm], a3i = xi[i0 + 3 * sm];
        const VF t0r = a0r + a2r, t0i = a0i + a2i, t1r = a0r - a2r, t1i = a0i - a2i;
        const VF t2r = a1r + a3r, t2i = a1i + a3i;
        // (a1 - a3) * (-i)
        const VF t3r = a1i - a3i, t3i = a3r - a1r;
        const VF c1r = t1r + t3r, c1i = t1i + t3i, c2r = t0r - t2r, c2i = t0i - t2i;
        const VF c3r = t1r - t3r, c3i = t1i - t3i;
        const int o = q + s * p * j;
        yr[o] = t0r + t2r;
        yi[o] = t0i + t2i;
        yr[o + s] = c1r * w1r - c1i * w1i;
        yi[o + s] = c1r * w1i + c1i * w1r;
        yr[o + 2 * s] = c2r * w2r - c2i * w2i;
        yi[o + 2 * s] = c2r * w2i + c2i * w2r;
        yr[o + 3 * s] = c3r * w3r - c3i * w3i;
        yi[o + 3 * s] = c3r * w3i + c3i * w3r;
      }
    }
  } else if (p == 2) {
    for (int j = 0; j < m; ++j) {
      const float w1r = tw[2 * j], w1i = tw[2 * j + 1];
      for (int q = 0; q < s; ++q) {
        const int i0 = q + s * j;
        const VF a0r = xr[i0], a0i = xi[i0], a1r = xr[i0 + sm], a1i = xi[i0 + sm];
        const VF dr = a0r - a1r, di = a0i - a1i;
        const int o = q + s * p * j;
        yr[o] = a0r + a1r;
        yi[o] = a0i + a1i;
        yr[o + s] = dr * w1r - di * w1i;
        yi[o + s] = dr * w1i + di * w1r;
      }
    }
  } else if (p == 3) {
    const float h = static_cast<float>(std::sqrt(3.0) / 2.0);
    for (int j = 0; j < m; ++j) {
      const float* w = tw + 4 * j;
      const float w1r = w[0], w1i = w[1], w2r = w[2], w2i = w[3];
      for (int q = 0; q < s; ++q) {
        const int i0 = q + s * j;
        const VF a0r = xr[i0], a0i = xi[i0], a1r = xr[i0 + sm], a1i = xi[i0 + sm];
        const VF a2r = xr[i0 + 2 * sm], a2i = xi[i0 + 2 * sm];
        const VF t1r = a1r + a2r, t1i = a1i + a2i, t2r = a1r - a2r, t2i = a1i - a2i;
        const VF mr = a0r - 0.5f * t1r, mi = a0i - 0.5f * t1i;
        // (-i sqrt(3)/2) t2
        const VF nr = h * t2i, ni = -h * t2r;
        const VF c1r = mr + nr, c1i = mi + ni, c2r = mr - nr, c2i = mi - ni;
        const int o = q + s * p * j;
        yr[o] = a0r + t1r;
        yi[o] = a0i + t1i;
        yr[o + s] = c1r * w1r - c1i * w1i;
        yi[o + s] = c1r * w1i + c1i * w1r;
        yr[o + 2 * s] = c2r * w2r - c2i * w2i;
        yi[o + 2 * s] = c2r * w2i + c2i * w2r;
      }
    }
  } else {  // p == 5
    const float c1 = static_cast<float>(std::cos(2.0 * std::numbers::pi / 5.0));
    const float c2 = static_cast<float>(std::cos(4.0 * std::numbers::pi / 5.0));
    const float s1 = static_cast<float>(std::sin(2.0 * std::numbers::pi / 5.0));
    const float s2 = static_cast<float>(std::sin(4.0 * std::numbers::pi / 5.0));
    for (int j = 0; j < m; ++j) {
      const float* w = tw + 8 * j;
      for (int q = 0; q < s; ++q) {
        const int i0 = q + s * j;
        const VF a0r = xr[i0], a0i = xi[i0];
        const VF a1r = xr[i0 + sm], a1i = xi[i0 + sm], a2r = xr[i0 + 2 * sm], a2i = xi[i0 + 2 * sm];
        const VF a3r = xr[i0 + 3 * sm], a3i = xi[i0 + 3 * sm], a4r = xr[i0 + 4 * sm],
                 a4i = xi[i0 + 4 * sm];
        const VF b1r = a1r + a4r, b1i = a1i + a4i, b2r = a2r + a3r, b2i = a2i + a3i;
        const VF d1r = a1r - a4r, d1i = a1i - a4i, d2r = a2r - a3r, d2i = a2i - a3i;
        const VF m1r = a0r + c1 * b1r + c2 * b2r, m1i = a0i + c1 * b1i + c2 * b2i;
        const VF m2r = a0r + c2 * b1r + c1 * b2r, m2i = a0i + c2 * b1i + c1 * b2i;
        const VF n1r = s1 * d1r + s2 * d2r, n1i = s1 * d1i + s2 * d2i;
        const VF n2r = s2 * d1r - s1 * d2r, n2i = s2 * d1i - s1 * d2i;
        // X1 = m1 - i n1, X4 = m1 + i n1, X2 = m2 - i n2, X3 = m2 + i n2.
        const VF cr[4] = {m1r + n1i, m2r + n2i, m2r - n2i, m1r - n1i};
        const VF ci[4] = {m1i - n1r, m2i - n2r, m2i + n2r, m1i + n1r};
        const int o = q + s * p * j;
        yr[o] = a0r + b1r + b2r;
        yi[o] = a0i + b1i + b2i;
        for (int k = 0; k < 4; ++k) {
          const float wr = w[2 * k], wi = w[2 * k + 1];
          yr[o + (k + 1) * s] = cr[k] * wr - ci[k] * wi;
          yi[o + (k + 1) * s] = cr[k] * wi + ci[k] * wr;
        }
      }
    }
  }
}

// Forward complex FFT of the kV sequences in (re, im); wr, wi are scratch of
// the same size. On return re / im point at the result (one of the buffers).
FF_ALWAYS_INLINE void Fft(const Plan& plan, VF*& re, VF*& im, VF*& wr, VF*& wi) {
  int len = plan.n, s = 1;
  for (size_t st = 0; st < plan.radix.size(); ++st) {
    const int p = plan.radix[st];
    Stage(p, len, s, plan.twiddle[st].data(), re, im, wr, wi);
    std::swap(re, wr);
    std::swap(im, wi);
    len /= p;
    s *= p;
  }
}

// Scratch of one strip: a, b (the two lane groups, natural order) and four
// complex work arrays, n vectors each.
struct Work {
  std::vector<float> buf;
  VF* Get(int n, int k) {
    const size_t floats = static_cast<size_t>(n) * k * kV + kV;
    if (buf.size() < floats) buf.resize(floats);
    // Aligned to the vector size (the vector's own storage is only 16-byte aligned).
    const uintptr_t p = reinterpret_cast<uintptr_t>(buf.data());
    return reinterpret_cast<VF*>((p + sizeof(VF) - 1) / sizeof(VF) * sizeof(VF));
  }
};

// DCT-II (orthonormal) of the 2 kV sequences in a, b (natural order, n each),
// in place; w: 4 n vectors of scratch.
FF_ALWAYS_INLINE void DctForward(const Plan& plan, VF* a, VF* b, VF* w) {
  const int n = plan.n;
  VF *re = w, *im = w + n, *wr = w + 2 * n, *wi = w + 3 * n;
  for (int i = 0; i < n; ++i) {
    re[i] = a[plan.perm[i]];
    im[i] = b[plan.perm[i]];
  }
  Fft(plan, re, im, wr, wi);
  for (int k = 0; k < n; ++k) {
    const int nk = k == 0 ? 0 : n - k;
    const VF zr = re[k], zi = im[k], yr = re[nk], yi = im[nk];
    const float c = plan.cw[k], s = plan.sw[k], g = plan.fwd_scale[k];
    // A = (Z[k] + conj Z[n-k]) / 2, B = (Z[k] - conj Z[n-k]) / 2i; X = Re(e^{-i pi k / 2n} .).
    a[k] = (c * (zr + yr) + s * (zi - yi)) * g;
    b[k] = (c * (zi + yi) + s * (yr - zr)) * g;
  }
}

// DCT-III (orthonormal; the inverse of DctForward), in place.
FF_ALWAYS_INLINE void DctInverse(const Plan& plan, VF* a, VF* b, VF* w) {
  const int n = plan.n;
  VF *re = w, *im = w + n, *wr = w + 2 * n, *wi = w + 3 * n;
  const VF zero = {};
  for (int k = 0; k < n; ++k) {
    const float c = plan.cw[k], s = plan.sw[k], g = plan.inv_scale[k];
    const VF ca = a[k] * g, cb = b[k] * g;
    const VF na = k == 0 ? zero : a[n - k] * plan.inv_scale[n - k];
    const VF nb = k == 0 ? zero : b[n - k] * plan.inv_scale[n - k];
    // V[k] = e^{i pi k / 2n} (C[k] - i C[n-k]); Z = Va + i Vb.
    const VF var = c * ca + s * na, vai = s * ca - c * na;
    const VF vbr = c * cb + s * nb, vbi = s * cb - c * nb;
    re[k] = var - vbi;
    im[k] = vai + vbr;
  }
  // Inverse FFT by the swap trick: FFT(im + i re) = swap(n * IFFT(re + i im)).
  VF *pr = im, *pi = re;
  Fft(plan, pr, pi, wr, wi);
  for (int i = 0; i < n; ++i) {
    a[plan.perm[i]] = pi[i];
    b[plan.perm[i]] = pr[i];
  }
}

// Transposes the 8 x 8 block held in r[0..7] (rows) into columns.
FF_ALWAYS_INLINE void Transpose8(VF r[8]) {
  const VI lo = {0, 8, 1, 9, 4, 12, 5, 13}, hi = {2, 10, 3, 11, 6, 14, 7, 15};
  const VI lo2 = {0, 1, 8, 9, 4, 5, 12, 13}, hi2 = {2, 3, 10, 11, 6, 7, 14, 15};
  const VI lo4 = {0, 1, 2, 3, 8, 9, 10, 11}, hi4 = {4, 5, 6, 7, 12, 13, 14, 15};
  VF t[8], u[8];
  for (int i = 0; i < 4; ++i) {
    t[2 * i] = FF_SHUFFLE(r[2 * i], r[2 * i + 1], lo);
    t[2 * i + 1] = FF_SHUFFLE(r[2 * i], r[2 * i + 1], hi);
  }
  for (int i = 0; i < 2; ++i) {
    u[4 * i] = FF_SHUFFLE(t[4 * i], t[4 * i + 2], lo2);
    u[4 * i + 1] = FF_SHUFFLE(t[4 * i], t[4 * i + 2], hi2);
    u[4 * i + 2] = FF_SHUFFLE(t[4 * i + 1], t[4 * i + 3], lo2);
    u[4 * i + 3] = FF_SHUFFLE(t[4 * i + 1], t[4 * i + 3], hi2);
  }
  for (int i = 0; i < 4; ++i) {
    r[i] = FF_SHUFFLE(u[i], u[i + 4], lo4);
    r[i + 4] = FF_SHUFFLE(u[i], u[i + 4], hi4);
  }
}

// Lane v of dst[c] = rows[v][c] for c < n (kV rows; a null row reads as 0).
FF_ALWAYS_INLINE void LoadRows(const float* const* rows, int n, const float* zeros, VF* dst) {
  const float* p[kV];
  for (int v = 0; v < kV; ++v) p[v] = rows[v] != nullptr ? rows[v] : zeros;
  int c = 0;
  for (; c + kV <= n; c += kV) {
    VF r[kV];
    for (int v = 0; v < kV; ++v) r[v] = Load(p[v] + c);
    Transpose8(r);
    for (int k = 0; k < kV; ++k) dst[c + k] = r[k];
  }
  for (; c < n; ++c) {
    VF x;
    for (int v = 0; v < kV; ++v) x[v] = p[v][c];
    dst[c] = x;
  }
}

// rows[v][c] = lane v of src[c] for the non-null rows.
FF_ALWAYS_INLINE void StoreRows(const VF* src, int n, float* const* rows) {
  int c = 0;
  for (; c + kV <= n; c += kV) {
    VF r[kV];
    for (int k = 0; k < kV; ++k) r[k] = src[c + k];
    Transpose8(r);
    for (int v = 0; v < kV; ++v) {
      if (rows[v] != nullptr) Store(rows[v] + c, r[v]);
    }
  }
  for (; c < n; ++c) {
    for (int v = 0; v < kV; ++v) {
      if (rows[v] != nullptr) rows[v][c] = src[c][v];
    }
  }
}

// Columns [c0, c0 + count) (count <= kStrip) of `image` transformed in place.
FF_CLONES_AVX2 void ColumnStrip(const Plan& plan, cv::Mat& image, int c0, int count, bool inverse,
                                VF* w) {
  const int n = plan.n;
  VF* a = w;
  VF* b = w + n;
  const int ca = std::min(count, kV), cb = count - ca;
  for (int r = 0; r < n; ++r) {
    const float* p = image.ptr<float>(r) + c0;
    a[r] = LoadPartial(p, ca);
    b[r] = LoadPartial(p + kV, cb);
  }
  if (inverse) {
    DctInverse(plan, a, b, w + 2 * n);
  } else {
    DctForward(plan, a, b, w + 2 * n);
  }
  for (int r = 0; r < n; ++r) {
    float* p = image.ptr<float>(r) + c0;
    StorePartial(p, a[r], ca);
    StorePartial(p + kV, b[r], cb);
  }
}

// Row pointers of rows [r0, r0 + kStrip) of `image` (null past the end).
void StripRows(cv::Mat& image, int r0, float* rows[kStrip]) {
  for (int v = 0; v < kStrip; ++v) {
    rows[v] = r0 + v < image.rows ? image.ptr<float>(r0 + v) : nullptr;
  }
}

// What the row pass does between the forward and the inverse row transform.
enum class Spectral { kNone, kPoisson, kFrankotChellappa };

// Per-frequency tables of the spectral steps.
struct SpectralTables {
  // Poisson: Laplacian eigenvalues along x (per column) and y (per row).
  std::vector<float> ex, ey;
  // Frankot-Chellappa: pi k / n along x and y, and their squares.
  std::vector<float> wx, wx2, wy, wy2;
};

// Rows [r0, r0 + kStrip) of `image`: the forward DCT, the spectral step and
// the inverse DCT (kNone with inverse: only the inverse; kNone without: only
// the forward). Frankot-Chellappa: `image` is ax and `other` ay (columns
// already transformed), rows of ay read at H - row.
FF_CLONES_AVX2 void RowStrip(const Plan& plan, cv::Mat& image, const cv::Mat* other, int r0,
                             Spectral step, bool inverse, const SpectralTables& tab,
                             const float* zeros, VF* w) {
  const int n = plan.n, h = image.rows;
  VF* a = w;
  VF* b = w + n;
  VF* scratch = w + 2 * n;
  float* rows[kStrip];
  StripRows(image, r0, rows);
  LoadRows(rows, n, zeros, a);
  LoadRows(rows + kV, n, zeros, b);
  if (step == Spectral::kNone) {
    if (inverse) {
      DctInverse(plan, a, b, scratch);
    } else {
      DctForward(plan, a, b, scratch);
    }
    StoreRows(a, n, rows);
    StoreRows(b, n, rows + kV);
    return;
  }
  DctForward(plan, a, b, scratch);
  if (step == Spectral::kPoisson) {
    VF eya, eyb;
    // Rows past the end get an eigenvalue no ex can cancel (ex > -4): a NaN
    // there would reach the real row that shares its complex FFT lane.
    for (int v = 0; v < kV; ++v) {
      eya[v] = r0 + v < h ? tab.ey[r0 + v] : -8.0f;
      eyb[v] = r0 + kV + v < h ? tab.ey[r0 + kV + v] : -8.0f;
    }
    for (int k = 0; k < n; ++k) {
      a[k] = a[k] / (tab.ex[k] + eya);
      b[k] = b[k] / (tab.ex[k] + eyb);
    }
    if (r0 == 0) a[0][0] = 0.0f;  // the mean, free under Neumann boundaries: 0
  } else {
    // Rows of ay's spectrum at H - ky (none for ky = 0).
    const float* orow[kStrip];
    for (int v = 0; v < kStrip; ++v) {
      const int ky = r0 + v;
      orow[v] = ky > 0 && ky < h ? other->ptr<float>(h - ky) : nullptr;
    }
    VF* da = scratch + 4 * n;
    VF* db = da + n;
    LoadRows(orow, n, zeros, da);
    LoadRows(orow + kV, n, zeros, db);
    DctForward(plan, da, db, scratch);
    VF wya, wyb, wy2a, wy2b;
    for (int v = 0; v < kV; ++v) {
      const int ra = std::min(r0 + v, h - 1), rb = std::min(r0 + kV + v, h - 1);
      wya[v] = tab.wy[ra], wy2a[v] = tab.wy2[ra];
      wyb[v] = tab.wy[rb], wy2b[v] = tab.wy2[rb];
    }
    const VF zero = {};
    // a[kx] is needed at n - kx while z is written over a: compute into the scratch.
    VF* za = scratch;
    VF* zb = scratch + n;
    for (int kx = 0; kx < n; ++kx) {
      const VF sxa = kx > 0 ? a[n - kx] : zero, sxb = kx > 0 ? b[n - kx] : zero;
      const float wx = tab.wx[kx], wx2 = tab.wx2[kx];
      const VF dena = wx2 + wy2a, denb = wx2 + wy2b;
      const auto oka = dena > zero;
      const auto okb = denb > zero;
      const VF qa = -(wx * sxa + wya * da[kx]) / (oka ? dena : dena + 1.0f);
      const VF qb = -(wx * sxb + wyb * db[kx]) / (okb ? denb : denb + 1.0f);
      za[kx] = oka ? qa : zero;
      zb[kx] = okb ? qb : zero;
    }
    std::copy(za, za + n, a);
    std::copy(zb, zb + n, b);
  }
  DctInverse(plan, a, b, scratch);
  StoreRows(a, n, rows);
  StoreRows(b, n, rows + kV);
}

// Per-thread scratch.
VF* ThreadWork(int n, int k) {
  thread_local Work work;
  return work.Get(n, k);
}

void ColumnPass(const Plan& plan, cv::Mat& image, bool inverse) {
  const int strips = (image.cols + kStrip - 1) / kStrip;
  cv::parallel_for_(cv::Range(0, strips), [&](const cv::Range& range) {
    VF* w = ThreadWork(plan.n, 6);
    for (int s = range.start; s < range.end; ++s) {
      const int c0 = s * kStrip;
      ColumnStrip(plan, image, c0, std::min(kStrip, image.cols - c0), inverse, w);
    }
  });
}

void RowPass(const Plan& plan, cv::Mat& image, const cv::Mat* other, Spectral step, bool inverse,
             const SpectralTables& tab) {
  const int strips = (image.rows + kStrip - 1) / kStrip;
  const std::vector<float> zeros(static_cast<size_t>(plan.n) + kV, 0.0f);
  cv::parallel_for_(cv::Range(0, strips), [&](const cv::Range& range) {
    VF* w = ThreadWork(plan.n, 8);
    for (int s = range.start; s < range.end; ++s) {
      RowStrip(plan, image, other, s * kStrip, step, inverse, tab, zeros.data(), w);
    }
  });
}

void CheckImage(const cv::Mat& image) {
  FF_CHECK_MSG(image.type() == CV_32FC1, "fft: image must be CV_32FC1");
  FF_CHECK_MSG(Supported(image.rows) && Supported(image.cols),
               "fft: image sides must factor into 2, 3 and 5");
}

}  // namespace

bool Supported(int n) {
  if (n < 1) return false;
  for (const int p : {2, 3, 5}) {
    while (n % p == 0) n /= p;
  }
  return n == 1;
}

void DctSequences(std::vector<float>& data, int n, bool inverse) {
  FF_CHECK(Supported(n) && data.size() % static_cast<size_t>(n) == 0);
  const int count = static_cast<int>(data.size() / static_cast<size_t>(n));
  // As columns of a count-wide image.
  cv::Mat image(n, count, CV_32FC1);
  for (int j = 0; j < count; ++j) {
    for (int k = 0; k < n; ++k) image.at<float>(k, j) = data[static_cast<size_t>(j) * n + k];
  }
  ColumnPass(MakePlan(n), image, inverse);
  for (int j = 0; j < count; ++j) {
    for (int k = 0; k < n; ++k) data[static_cast<size_t>(j) * n + k] = image.at<float>(k, j);
  }
}

void Dct2(cv::Mat& image, bool inverse) {
  CheckImage(image);
  const SpectralTables none;
  if (inverse) {
    RowPass(MakePlan(image.cols), image, nullptr, Spectral::kNone, true, none);
    ColumnPass(MakePlan(image.rows), image, true);
  } else {
    ColumnPass(MakePlan(image.rows), image, false);
    RowPass(MakePlan(image.cols), image, nullptr, Spectral::kNone, false, none);
  }
}

void SolveNeumannPoisson(cv::Mat& rhs) {
  CheckImage(rhs);
  const int h = rhs.rows, w = rhs.cols;
  SpectralTables tab;
  tab.ex.resize(w);
  tab.ey.resize(h);
  for (int c = 0; c < w; ++c) {
    tab.ex[c] = static_cast<float>(2.0 * std::cos(std::numbers::pi * c / w) - 2.0);
  }
  for (int r = 0; r < h; ++r) {
    tab.ey[r] = static_cast<float>(2.0 * std::cos(std::numbers::pi * r / h) - 2.0);
  }
  const Plan ph = MakePlan(h), pw = MakePlan(w);
  ColumnPass(ph, rhs, false);
  RowPass(pw, rhs, nullptr, Spectral::kPoisson, false, tab);
  ColumnPass(ph, rhs, true);
}

void FrankotChellappa(cv::Mat& ax, cv::Mat& ay) {
  CheckImage(ax);
  FF_CHECK(ay.type() == CV_32FC1 && ay.size() == ax.size());
  const int h = ax.rows, w = ax.cols;
  SpectralTables tab;
  for (int k = 0; k < w; ++k) {
    const float v = static_cast<float>(std::numbers::pi * k / w);
    tab.wx.push_back(v);
    tab.wx2.push_back(v * v);
  }
  for (int k = 0; k < h; ++k) {
    const float v = static_cast<float>(std::numbers::pi * k / h);
    tab.wy.push_back(v);
    tab.wy2.push_back(v * v);
  }
  const Plan ph = MakePlan(h), pw = MakePlan(w);
  ColumnPass(ph, ax, false);
  ColumnPass(ph, ay, false);
  RowPass(pw, ax, &ay, Spectral::kFrankotChellappa, false, tab);
  ColumnPass(ph, ax, true);
}

}  // namespace flawforge::ps::fft
