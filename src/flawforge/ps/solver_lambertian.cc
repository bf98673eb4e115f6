// The Lambertian least-squares solver, one row at a time in one pass over the
// images (SIMD clones per target; non-temporal stores for large outputs).
#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>
#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "flawforge/ps/lanes.h"
#include "flawforge/ps/solver_internal.h"
#include "flawforge/util/cpu_features.h"

namespace flawforge::ps::solver_internal {
namespace {

// Per-pixel sums of one tile of a row, for the least-squares solver. Every
// quantity the fit needs is linear in the observations, so one pass over the
// images suffices: b = L+ Y gives the normal n = b / |b| and the luminance
// albedo |b| (the least-squares albedo given n), and with the Gram matrix
// G = L^T L the fit's sums are sum s^2 = n^T G n and sum s Y = |b| n^T G n
// (s = n.l), so the residual needs only sum Y and sum Y^2 besides.
struct LambertianSums {
  // b = L+ Y, max Y, sum Y^2, sum Y.
  float* bx;
  float* by;
  float* bz;
  float* ymax;
  float* yy;
  float* ysum;
  // Colour albedo: per channel c and axis k, sum_i l_ik I_ic / e_ic: [(3 * c + k) * tile + x].
  float* q;
};

// Lights added per pass over a tile's sums: their rows are read side by side
// and the sums stay in registers, so the sums are loaded and stored once per
// group instead of once per light.
constexpr int kLightGroup = 8;

// The float loads of ps/lanes.h, overloaded here for 16-bit codes.
using ps::LoadVF;
// Sixteen 16-bit codes as floats (exact: every uint16 is a float).
FF_ALWAYS_INLINE VF LoadVF(const uint16_t* p) {
  simd::U16x16 v;
  std::memcpy(&v, p, sizeof v);
  return __builtin_convertvector(v, VF);
}
using VI = simd::I16;
using VB = simd::S8x16;

// Square roots of 16 floats in place (GCC does not vectorise a lane-wise
// sqrt at -O2): the widest instruction set this CPU has, chosen once.
#if defined(__x86_64__)
__attribute__((target("avx512f"))) void Sqrt16Avx512(float* p) {
  // The masked form: _mm512_sqrt_ps's undefined pass-through trips -Wuninitialized.
  const __m512 v = _mm512_loadu_ps(p);
  _mm512_storeu_ps(p, _mm512_mask_sqrt_ps(v, static_cast<__mmask16>(0xFFFF), v));
}
__attribute__((target("avx"))) void Sqrt16Avx(float* p) {
  _mm256_storeu_ps(p, _mm256_sqrt_ps(_mm256_loadu_ps(p)));
  _mm256_storeu_ps(p + 8, _mm256_sqrt_ps(_mm256_loadu_ps(p + 8)));
}
void Sqrt16Sse(float* p) {
  for (int i = 0; i < 16; i += 4) _mm_storeu_ps(p + i, _mm_sqrt_ps(_mm_loadu_ps(p + i)));
}
using Sqrt16Fn = void (*)(float*);
Sqrt16Fn PickSqrt16() {
  if (cpu::HasAvx512f()) return Sqrt16Avx512;
  if (cpu::HasAvx()) return Sqrt16Avx;
  return Sqrt16Sse;
}
const Sqrt16Fn kSqrt16 = PickSqrt16();
#else
void kSqrt16(float* p) {
  for (int i = 0; i < 16; ++i) p[i] = std::sqrt(p[i]);
}
#endif

FF_ALWAYS_INLINE VF SqrtVF(VF v) {
  float t[kLanes];
  std::memcpy(t, &v, sizeof t);
  kSqrt16(t);
  std::memcpy(&v, t, sizeof t);
  return v;
}

// Adds the lights [i0, i1) (at most kLightGroup) of a grey capture to the sums
// of pixels [0, n) of a tile; rows[i] points at pixel 0 of the tile in image i
// (T: float, or uint16_t codes). first: the sums start at 0 (they are not read).
template <typename T>
FF_ALWAYS_INLINE void AccumulateGreyBody(const LightTable& t, const T* const* rows, int i0, int i1,
                                         int n, bool first, const LambertianSums& s) {
  float lc[kLightGroup], p0[kLightGroup], p1[kLightGroup], p2[kLightGroup];
  const T* src[kLightGroup];
  const int g = i1 - i0;
  for (int i = i0; i < i1; ++i) {
    lc[i - i0] = t.luma_coeff[static_cast<size_t>(i)];
    p0[i - i0] = t.px[i];
    p1[i - i0] = t.py[i];
    p2[i - i0] = t.pz[i];
    src[i - i0] = rows[i];
  }
  int x = 0;
  for (; x + kLanes <= n; x += kLanes) {
    VF bx = {}, by = {}, bz = {}, ymax = {}, yy = {}, ysum = {};
    if (!first) {
      bx = LoadVF(s.bx + x), by = LoadVF(s.by + x), bz = LoadVF(s.bz + x);
      ymax = LoadVF(s.ymax + x), yy = LoadVF(s.yy + x), ysum = LoadVF(s.ysum + x);
    }
    for (int k = 0; k < g; ++k) {
      const VF y = LoadVF(src[k] + x) * lc[k];
      bx += p0[k] * y;
      by += p1[k] * y;
      bz += p2[k] * y;
      ymax = ymax > y ? ymax : y;
      yy += y * y;
      ysum += y;
    }
    StoreVF(s.bx + x, bx);
    StoreVF(s.by + x, by);
    StoreVF(s.bz + x, bz);
    StoreVF(s.ymax + x, ymax);
    StoreVF(s.yy + x, yy);
    StoreVF(s.ysum + x, ysum);
  }
  for (; x < n; ++x) {
    float bx = 0, by = 0, bz = 0, ymax = 0, yy = 0, ysum = 0;
    if (!first)
      bx = s.bx[x], by = s.by[x], bz = s.bz[x], ymax = s.ymax[x], yy = s.yy[x], ysum = s.ysum[x];
    for (int k = 0; k < g; ++k) {
      const float y = src[k][x] * lc[k];
      bx += p0[k] * y;
      by += p1[k] * y;
      bz += p2[k] * y;
      ymax = ymax > y ? ymax : y;
      yy += y * y;
      ysum += y;
    }
    s.bx[x] = bx, s.by[x] = by, s.bz[x] = bz, s.ymax[x] = ymax, s.yy[x] = yy, s.ysum[x] = ysum;
  }
}

// The body for each pixel type, cloned per instruction set (GCC clones
// functions, not templates).
FF_CLONES_AVX512_AVX2 void AccumulateGrey(const LightTable& t, const float* const* rows, int i0,
                                          int i1, int n, bool first, const LambertianSums& s) {
  AccumulateGreyBody(t, rows, i0, i1, n, first, s);
}
FF_CLONES_AVX512_AVX2 void AccumulateGrey(const LightTable& t, const uint16_t* const* rows, int i0,
                                          int i1, int n, bool first, const LambertianSums& s) {
  AccumulateGreyBody(t, rows, i0, i1, n, first, s);
}

// Turns the sums of pixels [0, n) of a tile into normals (in bx, by, bz), the
// luminance albedo |b| (in ymax) and the residual (in yy); ss (in ysum) is
// n^T G n, and 0 marks a pixel without a solution.
FF_CLONES_AVX512_AVX2 void FinishSums(const LightTable& t, float min_intensity, int n,
                                      const LambertianSums& s) {
  const float g00 = static_cast<float>(t.gram[0]), g11 = static_cast<float>(t.gram[3]),
              g22 = static_cast<float>(t.gram[5]), g01 = static_cast<float>(2.0 * t.gram[1]),
              g02 = static_cast<float>(2.0 * t.gram[2]), g12 = static_cast<float>(2.0 * t.gram[4]);
  const float inv_m = 1.0f / static_cast<float>(t.num_lights);
  // Pixels [0, n) in vectors; the last vector may overlap the one before (the
  // pixel step is elementwise, so recomputing a pixel from its old sums is
  // not possible: the tail is done lane by lane instead).
  int x = 0;
  const VF zero = {}, one = zero + 1.0f;
  for (; x + kLanes <= n; x += kLanes) {
    const VF bx = LoadVF(s.bx + x), by = LoadVF(s.by + x), bz = LoadVF(s.bz + x);
    const VF len2 = bx * bx + by * by + bz * bz;
    const VF len = SqrtVF(len2);
    const auto ok_b = (len2 > zero) & (LoadVF(s.ymax + x) > min_intensity);
    const VF inv = ok_b ? one / (ok_b ? len : one) : zero;
    const VF nx = bx * inv, ny = by * inv, nz = bz * inv;
    const VF ss = g00 * nx * nx + g11 * ny * ny + g22 * nz * nz + g01 * nx * ny + g02 * nx * nz +
                  g12 * ny * nz;
    const auto ok = ok_b & (ss > zero);
    // sum (Y - |b| s)^2 = sum Y^2 - |b|^2 n^T G n; RMS over the mean of Y.
    VF sq = LoadVF(s.yy + x) - len2 * ss;
    sq = sq > zero ? sq : zero;
    const VF mean_y = LoadVF(s.ysum + x) * inv_m;
    const VF q = sq * inv_m;
    const VF root = SqrtVF(q);
    const auto pos = mean_y > zero;
    const VF residual = pos ? root / (pos ? mean_y : one) : one;
    StoreVF(s.bx + x, ok ? nx : zero);
    StoreVF(s.by + x, ok ? ny : zero);
    StoreVF(s.bz + x, ok ? nz : zero);
    StoreVF(s.ymax + x, ok ? len : zero);
    StoreVF(s.yy + x, residual);
    StoreVF(s.ysum + x, ok ? ss : zero);
  }
  for (; x < n; ++x) {
    const float bx = s.bx[x], by = s.by[x], bz = s.bz[x];
    const float len2 = bx * bx + by * by + bz * bz, len = std::sqrt(len2);
    bool ok = len2 > 0.0f && s.ymax[x] > min_intensity;
    const float inv = ok ? 1.0f / len : 0.0f;
    const float nx = bx * inv, ny = by * inv, nz = bz * inv;
    const float ss = g00 * nx * nx + g11 * ny * ny + g22 * nz * nz + g01 * nx * ny + g02 * nx * nz +
                     g12 * ny * nz;
    ok = ok && ss > 0.0f;
    const float sq = std::max(0.0f, s.yy[x] - len2 * ss);
    const float mean_y = s.ysum[x] * inv_m;
    s.yy[x] = mean_y > 0.0f ? std::sqrt(sq * inv_m) / mean_y : 1.0f;
    s.bx[x] = ok ? nx : 0.0f;
    s.by[x] = ok ? ny : 0.0f;
    s.bz[x] = ok ? nz : 0.0f;
    s.ymax[x] = ok ? len : 0.0f;
    s.ysum[x] = ok ? ss : 0.0f;
  }
}

// Writes the finished sums of a grey-albedo tile (pixels [0, n), at column x0
// of the row) to the outputs; every output pixel is written (zero where
// unsolved), so the outputs need no clearing.
FF_CLONES_AVX512_AVX2 void WriteGreyTile(const LambertianSums& s, int n, int x0,
                                         const RowOut& out) {
  const VF zero = {}, one = zero + 1.0f;
  // Interleaving nx, ny, nz into (x, y, z) triples: output vector j holds
  // floats 16 j .. 16 j + 15 of the triples; stage 1 takes x and y, stage 2 z.
  constexpr VI kXY[3] = {{0, 16, 0, 1, 17, 0, 2, 18, 0, 3, 19, 0, 4, 20, 0, 5},
                         {21, 0, 6, 22, 0, 7, 23, 0, 8, 24, 0, 9, 25, 0, 10, 26},
                         {0, 11, 27, 0, 12, 28, 0, 13, 29, 0, 14, 30, 0, 15, 31, 0}};
  constexpr VI kZ[3] = {{0, 1, 16, 3, 4, 17, 6, 7, 18, 9, 10, 19, 12, 13, 20, 15},
                        {0, 21, 2, 3, 22, 5, 6, 23, 8, 9, 24, 11, 12, 25, 14, 15},
                        {26, 1, 2, 27, 4, 5, 28, 7, 8, 29, 10, 11, 30, 13, 14, 31}};
  int x = 0;
  for (; x + kLanes <= n; x += kLanes) {
    const int xo = x0 + x;
    const VF ss = LoadVF(s.ysum + x);
    VI solved = ss > zero;
    if (out.mask != nullptr) {
      VB m;
      std::memcpy(&m, out.mask + xo, sizeof m);
      solved &= __builtin_convertvector(m, VI) != 0;
    }
    const VF k = solved ? one : zero;
    const VF nx = k * LoadVF(s.bx + x), ny = k * LoadVF(s.by + x), nz = k * LoadVF(s.bz + x);
    for (int j = 0; j < 3; ++j) {
      StoreVF(out.normal + 3 * xo + kLanes * j, FF_SHUFFLE(FF_SHUFFLE(nx, ny, kXY[j]), nz, kZ[j]));
    }
    StoreVF(out.albedo + xo, k * LoadVF(s.ymax + x));
    const VF res = LoadVF(s.yy + x);
    StoreVF(out.residual + xo, k * res);
    VF conf = one - res;
    conf = conf > zero ? conf : zero;
    StoreVF(out.confidence + xo, k * conf);
    const VB valid = __builtin_convertvector(solved, VB);  // -1 (255) or 0
    std::memcpy(out.valid + xo, &valid, sizeof valid);
  }
  for (; x < n; ++x) {
    const int xo = x0 + x;
    const float ss = s.ysum[x];
    const bool solved = ss > 0.0f && (out.mask == nullptr || out.mask[xo] != 0);
    const float k = solved ? 1.0f : 0.0f;
    out.normal[3 * xo] = k * s.bx[x];
    out.normal[3 * xo + 1] = k * s.by[x];
    out.normal[3 * xo + 2] = k * s.bz[x];
    out.albedo[xo] = k * s.ymax[x];
    out.residual[xo] = k * s.yy[x];
    out.confidence[xo] = k * std::max(0.0f, 1.0f - s.yy[x]);
    out.valid[xo] = solved ? 255 : 0;
  }
}

// Columns of a row tile of the lambertian solve, whose sums stay in L1.
constexpr int kTile = 512;

// Copies `bytes` bytes from `src` to `dst` (not overlapping) with
// non-temporal stores where `dst` is 16-byte aligned: large outputs then go
// to memory without first being read for ownership. The caller fences.
void StreamCopy(void* dst, const void* src, size_t bytes) {
  auto* d = static_cast<unsigned char*>(dst);
  const auto* p = static_cast<const unsigned char*>(src);
#if defined(__x86_64__)
  const size_t head = std::min(bytes, (16 - reinterpret_cast<uintptr_t>(d) % 16) % 16);
  std::memcpy(d, p, head);
  size_t i = head;
  for (; i + 16 <= bytes; i += 16) {
    _mm_stream_si128(reinterpret_cast<__m128i*>(d + i),
                     _mm_loadu_si128(reinterpret_cast<const __m128i*>(p + i)));
  }
  std::memcpy(d + i, p + i, bytes - i);
#else
  std::memcpy(d, p, bytes);
#endif
}

// WriteGreyTile into a per-thread staging tile in the L1 cache, then streamed
// to the outputs (see RowOut::stream).
void WriteGreyTileStreamed(const LambertianSums& s, int n, int x0, const RowOut& out) {
  thread_local std::vector<float> stage(static_cast<size_t>(kTile) * 7);
  thread_local std::vector<uint8_t> stage_valid(kTile);
  float* base = stage.data();
  const RowOut tile{base,
                    base + 3 * kTile,
                    base + 5 * kTile,
                    base + 6 * kTile,
                    stage_valid.data(),
                    out.mask == nullptr ? nullptr : out.mask + x0,
                    1};
  WriteGreyTile(s, n, 0, tile);
  const size_t f = sizeof(float);
  StreamCopy(out.normal + 3 * static_cast<size_t>(x0), tile.normal, 3 * f * n);
  StreamCopy(out.albedo + x0, tile.albedo, f * n);
  StreamCopy(out.residual + x0, tile.residual, f * n);
  StreamCopy(out.confidence + x0, tile.confidence, f * n);
  StreamCopy(out.valid + x0, tile.valid, n);
#if defined(__x86_64__)
  _mm_sfence();
#endif
}

}  // namespace

// Least squares on all lights, one row, in one pass over the images: tiles of
// columns whose sums stay in the L1 cache while every light's row is added.
template <typename T>
void SolveRowLambertian(const Capture& capture, const LightTable& t, const SolverOptions& /*opt*/,
                        int r, const RowOut& out) {
  const int w = capture.images[0].cols, m = t.num_lights, nc = t.channels;
  const int ac = out.albedo_channels;
  thread_local std::vector<float> buf;
  thread_local std::vector<const T*> rows;
  buf.assign(static_cast<size_t>(kTile) * (6 + (ac == 3 ? 9 : 0)), 0.0f);
  rows.resize(static_cast<size_t>(m));
  float* base = buf.data();
  const LambertianSums s{base,
                         base + kTile,
                         base + 2 * kTile,
                         base + 3 * kTile,
                         base + 4 * kTile,
                         base + 5 * kTile,
                         base + 6 * kTile};
  for (int x0 = 0; x0 < w; x0 += kTile) {
    const int n = std::min(kTile, w - x0);
    // The grey path's first light group overwrites the sums; the colour one adds to them.
    if (nc != 1) std::fill(buf.begin(), buf.end(), 0.0f);
    for (int i = 0; i < m; ++i) {
      rows[i] = capture.images[i].ptr<T>(r) + static_cast<size_t>(nc) * x0;
    }
    if (nc == 1) {
      for (int i0 = 0; i0 < m; i0 += kLightGroup) {
        AccumulateGrey(t, rows.data(), i0, std::min(m, i0 + kLightGroup), n, i0 == 0, s);
      }
    } else {
      for (int i = 0; i < m; ++i) {
        const T* img = rows[i];
        const float* lc = &t.luma_coeff[static_cast<size_t>(i) * nc];
        const float* ic = &t.inv_intensity[static_cast<size_t>(i) * nc];
        const float l[3] = {t.lx[i], t.ly[i], t.lz[i]};
        for (int x = 0; x < n; ++x) {
          const T* px = img + 3 * x;
          const float y = lc[0] * px[0] + lc[1] * px[1] + lc[2] * px[2];
          s.bx[x] += t.px[i] * y;
          s.by[x] += t.py[i] * y;
          s.bz[x] += t.pz[i] * y;
          s.ymax[x] = std::max(s.ymax[x], y);
          s.yy[x] += y * y;
          s.ysum[x] += y;
          if (ac == 3) {
            for (int c = 0; c < 3; ++c) {
              const float v = ic[c] * px[c];
              for (int k = 0; k < 3; ++k) s.q[(3 * c + k) * kTile + x] += l[k] * v;
            }
          }
        }
      }
    }
    FinishSums(t, t.signal_floor, n, s);
    if (ac != 3) {
      if (out.stream) {
        WriteGreyTileStreamed(s, n, x0, out);
      } else {
        WriteGreyTile(s, n, x0, out);
      }
      continue;
    }
    // Every output pixel is written (zero where unsolved), so the outputs need no clearing.
    for (int x = 0; x < n; ++x) {
      const int xo = x0 + x;
      const float ss = s.ysum[x];
      const bool solved = ss > 0.0f && (out.mask == nullptr || out.mask[xo] != 0);
      const float k = solved ? 1.0f : 0.0f;
      out.normal[3 * xo] = k * s.bx[x];
      out.normal[3 * xo + 1] = k * s.by[x];
      out.normal[3 * xo + 2] = k * s.bz[x];
      for (int c = 0; c < 3; ++c) {
        const float* qc = s.q + 3 * c * kTile + x;
        out.albedo[3 * xo + c] =
            solved ? (s.bx[x] * qc[0] + s.by[x] * qc[kTile] + s.bz[x] * qc[2 * kTile]) / ss : 0.0f;
      }
      out.residual[xo] = k * s.yy[x];
      out.confidence[xo] = k * std::max(0.0f, 1.0f - s.yy[x]);
      out.valid[xo] = solved ? 255 : 0;
    }
  }
}

template void SolveRowLambertian<float>(const Capture& capture, const LightTable& t,
                                        const SolverOptions& opt, int r, const RowOut& out);
template void SolveRowLambertian<uint16_t>(const Capture& capture, const LightTable& t,
                                           const SolverOptions& opt, int r, const RowOut& out);

}  // namespace flawforge::ps::solver_internal
