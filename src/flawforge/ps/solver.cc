#include "flawforge/ps/solver.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <numeric>
#include <string>
#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "flawforge/ps/lanes.h"
#include "flawforge/ps/material_solver.h"
#include "flawforge/util/cpu_features.h"
#include "flawforge/util/error.h"
#include "flawforge/util/huge_pages.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::ps {
namespace {

// Per-light constants shared by both solvers, in float for the inner loops.
struct LightTable {
  int num_lights = 0;
  int channels = 1;
  // Light direction components.
  std::vector<float> lx, ly, lz;
  // Rows of the pseudo-inverse (3 x m), so b = sum_i p_i * Y_i.
  std::vector<float> px, py, pz;
  // Per light and channel: 1 / intensity (channel order of the images).
  std::vector<float> inv_intensity;  // [i * channels + c]
  // Per light and channel: luminance weight / intensity.
  std::vector<float> luma_coeff;  // [i * channels + c]
  // The light matrix's Gram matrix L^T L: {g00, g01, g02, g11, g12, g22}.
  double gram[6] = {0, 0, 0, 0, 0, 0};
};

LightTable MakeLightTable(const Capture& capture) {
  LightTable t;
  const int m = static_cast<int>(capture.images.size());
  t.num_lights = m;
  t.channels = capture.images[0].channels();
  cv::Mat light_matrix(m, 3, CV_64F);
  for (int i = 0; i < m; ++i) {
    for (int k = 0; k < 3; ++k) light_matrix.at<double>(i, k) = capture.light_directions[i][k];
  }
  cv::Mat pinv;
  cv::invert(light_matrix, pinv, cv::DECOMP_SVD);
  const double luma_bgr[3] = {kLumaB, kLumaG, kLumaR};
  for (int i = 0; i < m; ++i) {
    const cv::Vec3d& l = capture.light_directions[i];
    t.lx.push_back(static_cast<float>(l[0]));
    t.ly.push_back(static_cast<float>(l[1]));
    t.lz.push_back(static_cast<float>(l[2]));
    t.px.push_back(static_cast<float>(pinv.at<double>(0, i)));
    t.py.push_back(static_cast<float>(pinv.at<double>(1, i)));
    t.pz.push_back(static_cast<float>(pinv.at<double>(2, i)));
    t.gram[0] += l[0] * l[0], t.gram[1] += l[0] * l[1], t.gram[2] += l[0] * l[2];
    t.gram[3] += l[1] * l[1], t.gram[4] += l[1] * l[2], t.gram[5] += l[2] * l[2];
    const cv::Vec3d& e = capture.light_intensities[i];  // (r, g, b)
    // The images' scale to linear values is folded into the normalisation.
    const double scale = capture.image_scale;
    if (t.channels == 1) {
      // A grey camera sees the light's luminance.
      const double grey = kLumaR * e[0] + kLumaG * e[1] + kLumaB * e[2];
      t.inv_intensity.push_back(static_cast<float>(scale / grey));
      t.luma_coeff.push_back(static_cast<float>(scale / grey));
    } else {
      for (int c = 0; c < 3; ++c) {
        const double ec = e[2 - c];  // BGR channel c is RGB component 2 - c
        t.inv_intensity.push_back(static_cast<float>(scale / ec));
        t.luma_coeff.push_back(static_cast<float>(luma_bgr[c] * scale / ec));
      }
    }
  }
  return t;
}

// Output rows of one image row.
struct RowOut {
  float* normal;
  float* albedo;
  float* residual;
  float* confidence;
  uint8_t* valid;
  const uint8_t* mask;  // null: every pixel
  int albedo_channels;
  // Write the grey least-squares outputs with non-temporal stores (large outputs).
  bool stream = false;
};

RowOut OutRow(SolverResult& res, const cv::Mat& mask, int r) {
  return {res.normal.ptr<float>(r),   res.albedo.ptr<float>(r),
          res.residual.ptr<float>(r), res.confidence.ptr<float>(r),
          res.valid.ptr<uint8_t>(r),  mask.empty() ? nullptr : mask.ptr<uint8_t>(r),
          res.albedo.channels()};
}

// Writes one solved pixel. `rho_channels` holds the per-channel (or luminance) albedo.
void WritePixel(const RowOut& out, int x, const float n[3], const float* rho, float residual) {
  for (int k = 0; k < 3; ++k) out.normal[3 * x + k] = n[k];
  for (int c = 0; c < out.albedo_channels; ++c) out.albedo[out.albedo_channels * x + c] = rho[c];
  out.residual[x] = residual;
  out.confidence[x] = std::max(0.0f, 1.0f - residual);
  out.valid[x] = 255;
}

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
      StoreVF(out.normal + 3 * xo + kLanes * j,
              __builtin_shuffle(__builtin_shuffle(nx, ny, kXY[j]), nz, kZ[j]));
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

// Least squares on all lights, one row, in one pass over the images: tiles of
// columns whose sums stay in the L1 cache while every light's row is added.
template <typename T>
void SolveRowLambertian(const Capture& capture, const LightTable& t, const SolverOptions& opt,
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
    FinishSums(t, static_cast<float>(opt.min_intensity), n, s);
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

// Outputs of at least this many bytes are written with non-temporal stores.
constexpr size_t kStreamOutputBytes = size_t{16} << 20;

// Solves the symmetric 3x3 system a * b = rhs by Cramer's rule; false if
// (nearly) singular relative to a's scale.
bool Solve3x3(const double a[6], const double rhs[3], double b[3]) {
  // a = {a00, a01, a02, a11, a12, a22}
  const double c00 = a[3] * a[5] - a[4] * a[4];
  const double c01 = a[2] * a[4] - a[1] * a[5];
  const double c02 = a[1] * a[4] - a[2] * a[3];
  const double c11 = a[0] * a[5] - a[2] * a[2];
  const double c12 = a[1] * a[2] - a[0] * a[4];
  const double c22 = a[0] * a[3] - a[1] * a[1];
  const double det = a[0] * c00 + a[1] * c01 + a[2] * c02;
  const double trace = a[0] + a[3] + a[5];
  // Kept lights nearly coplanar: the normal is ill-determined.
  if (!(det > 1e-6 * trace * trace * trace)) return false;
  b[0] = (c00 * rhs[0] + c01 * rhs[1] + c02 * rhs[2]) / det;
  b[1] = (c01 * rhs[0] + c11 * rhs[1] + c12 * rhs[2]) / det;
  b[2] = (c02 * rhs[0] + c12 * rhs[1] + c22 * rhs[2]) / det;
  return true;
}

// Rank-trimmed least squares, one row.
template <typename T>
void SolveRowRobust(const Capture& capture, const LightTable& t, const SolverOptions& opt,
                    int drop_dark, int drop_bright, int r, const RowOut& out) {
  const int w = capture.images[0].cols, m = t.num_lights, nc = t.channels;
  const int ac = out.albedo_channels;
  std::vector<const T*> rows(m);
  for (int i = 0; i < m; ++i) rows[i] = capture.images[i].ptr<T>(r);
  std::vector<float> lum(static_cast<size_t>(m) * w);  // [i * w + x]
  for (int i = 0; i < m; ++i) {
    const float* lc = &t.luma_coeff[static_cast<size_t>(i) * nc];
    float* dst = &lum[static_cast<size_t>(i) * w];
    for (int x = 0; x < w; ++x) {
      float y = 0.0f;
      for (int c = 0; c < nc; ++c) y += lc[c] * rows[i][nc * x + c];
      dst[x] = y;
    }
  }
  std::vector<int> order(m), all(m);
  std::iota(all.begin(), all.end(), 0);
  std::vector<float> vals(m);
  std::vector<int> selected(m);
  const int need = std::max(3, std::min(m, opt.min_lights));
  for (int x = 0; x < w; ++x) {
    if (out.mask != nullptr && out.mask[x] == 0) continue;
    float ymax = 0.0f;
    for (int i = 0; i < m; ++i) {
      vals[i] = lum[static_cast<size_t>(i) * w + x];
      ymax = std::max(ymax, vals[i]);
    }
    if (!(ymax > opt.min_intensity)) continue;
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return vals[a] < vals[b]; });
    const int* kept = order.data() + drop_dark;
    int num_kept = m - drop_dark - drop_bright;
    double a[6] = {0, 0, 0, 0, 0, 0}, rhs[3] = {0, 0, 0}, b[3];
    auto accumulate = [&](const int* idx, int count) {
      std::fill(a, a + 6, 0.0);
      std::fill(rhs, rhs + 3, 0.0);
      for (int k = 0; k < count; ++k) {
        const int i = idx[k];
        const double l0 = t.lx[i], l1 = t.ly[i], l2 = t.lz[i], y = vals[i];
        a[0] += l0 * l0, a[1] += l0 * l1, a[2] += l0 * l2;
        a[3] += l1 * l1, a[4] += l1 * l2, a[5] += l2 * l2;
        rhs[0] += l0 * y, rhs[1] += l1 * y, rhs[2] += l2 * y;
      }
    };
    accumulate(kept, num_kept);
    if (!Solve3x3(a, rhs, b)) {
      // The kept lights do not span 3-D here; use them all.
      kept = all.data();
      num_kept = m;
      accumulate(kept, num_kept);
      if (!Solve3x3(a, rhs, b)) continue;
    }
    // Drop kept observations that the current normal puts in attached shadow
    // (n.l <= shadow_cos): shadows beyond the trimmed fraction bias the fit.
    for (int iter = 0; iter < opt.refine_iterations && kept != all.data(); ++iter) {
      const double len = std::sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]);
      if (!(len > 0.0)) break;
      int count = 0;
      for (int k = 0; k < num_kept; ++k) {
        const int i = kept[k];
        const double s = (b[0] * t.lx[i] + b[1] * t.ly[i] + b[2] * t.lz[i]) / len;
        if (s > opt.shadow_cos) selected[count++] = i;
      }
      if (count == num_kept || count < need) break;
      double a2[6], rhs2[3], b2[3];
      std::copy(a, a + 6, a2);
      std::copy(rhs, rhs + 3, rhs2);
      accumulate(selected.data(), count);
      if (!Solve3x3(a, rhs, b2)) {
        std::copy(a2, a2 + 6, a);
        std::copy(rhs2, rhs2 + 3, rhs);
        break;
      }
      std::copy(b2, b2 + 3, b);
      std::copy(selected.begin(), selected.begin() + count, order.begin() + drop_dark);
      num_kept = count;
    }
    const double len = std::sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]);
    if (!(len > 0.0)) continue;
    const float n[3] = {static_cast<float>(b[0] / len), static_cast<float>(b[1] / len),
                        static_cast<float>(b[2] / len)};
    double ss = 0, sy = 0, yy = 0, ysum = 0, si[3] = {0, 0, 0};
    for (int k = 0; k < num_kept; ++k) {
      const int i = kept[k];
      const double s = n[0] * t.lx[i] + n[1] * t.ly[i] + n[2] * t.lz[i];
      const double y = vals[i];
      ss += s * s, sy += s * y, yy += y * y, ysum += y;
      if (ac == 3) {
        const float* ic = &t.inv_intensity[static_cast<size_t>(i) * nc];
        for (int c = 0; c < 3; ++c) si[c] += s * ic[c] * rows[i][3 * x + c];
      }
    }
    if (!(ss > 0.0)) continue;
    const double rho_y = sy / ss;
    float rho[3] = {static_cast<float>(rho_y), static_cast<float>(rho_y),
                    static_cast<float>(rho_y)};
    if (ac == 3) {
      for (int c = 0; c < 3; ++c) rho[c] = static_cast<float>(si[c] / ss);
    }
    const double sq = std::max(0.0, yy - 2.0 * rho_y * sy + rho_y * rho_y * ss);
    const double mean_y = ysum / num_kept;
    const float residual =
        mean_y > 0.0 ? static_cast<float>(std::sqrt(sq / num_kept) / mean_y) : 1.0f;
    WritePixel(out, x, n, rho, residual);
  }
}

}  // namespace

void SolverOptions::Check() const {
  FF_CHECK_OPTION(solver == "lambertian" || solver == "robust" || solver == "material", "solver",
                  "use 'lambertian', 'robust' or 'material'");
  FF_CHECK_OPTION(dark_fraction >= 0.0 && dark_fraction < 1.0, "dark_fraction",
                  "use a fraction in [0, 1), e.g. 0.25");
  FF_CHECK_OPTION(bright_fraction >= 0.0 && bright_fraction < 1.0, "bright_fraction",
                  "use a fraction in [0, 1), e.g. 0.15");
  FF_CHECK_OPTION(dark_fraction + bright_fraction < 1.0, "dark_fraction",
                  "dark_fraction + bright_fraction must leave some observations");
  FF_CHECK_OPTION(min_lights >= 3, "min_lights", "a normal and an albedo need at least 3 lights");
  FF_CHECK_OPTION(refine_iterations >= 0, "refine_iterations", "use 0 (off) or a few, e.g. 2");
  FF_CHECK_OPTION(shadow_cos >= -1.0 && shadow_cos < 1.0, "shadow_cos",
                  "use a small cosine, e.g. 0.02");
  FF_CHECK_OPTION(min_intensity >= 0.0, "min_intensity", "use 0 or a small positive value");
  FF_CHECK_OPTION(material_shadow_ratio >= 0.0 && material_shadow_ratio < 1.0,
                  "material_shadow_ratio",
                  "use a fraction in [0, 1), e.g. 0.3 (0: no shadow test)");
  FF_CHECK_OPTION(material_iterations >= 0, "material_iterations",
                  "use 0 (lookup only) or e.g. 12");
}

void CheckCapture(const Capture& capture) {
  const size_t m = capture.images.size();
  auto name = [&](size_t i) {
    return i < capture.image_paths.size() ? capture.image_paths[i] : "image " + std::to_string(i);
  };
  if (m < 3) {
    throw Error("photometric stereo needs at least 3 images, got " + std::to_string(m), {},
                "capture one image per light, with 3 or more lights");
  }
  if (capture.light_directions.size() != m || capture.light_intensities.size() != m) {
    throw Error("got " + std::to_string(m) + " images but " +
                    std::to_string(capture.light_directions.size()) + " light directions and " +
                    std::to_string(capture.light_intensities.size()) + " light intensities",
                {}, "give exactly one light direction and intensity per image");
  }
  if (!(capture.image_scale > 0.0 && std::isfinite(capture.image_scale))) {
    throw Error("the images' scale to linear values is not a positive number", {},
                "give image_scale > 0, e.g. 1 / 65535 for 16-bit codes");
  }
  const cv::Size size = capture.images[0].size();
  const int type = capture.images[0].type();
  for (size_t i = 0; i < m; ++i) {
    const cv::Mat& img = capture.images[i];
    if (img.type() != CV_32FC1 && img.type() != CV_32FC3 && img.type() != CV_16UC1 &&
        img.type() != CV_16UC3) {
      throw Error("image is neither linear float nor 16-bit, grey or colour", name(i),
                  "read captures with image::ReadLinear, or keep 16-bit codes with image_scale");
    }
    if (img.size() != size) {
      throw Error("image is " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                      " but the first is " + std::to_string(size.width) + "x" +
                      std::to_string(size.height),
                  name(i), "give every image of a capture the same size");
    }
    if (img.type() != type) {
      throw Error(img.depth() != capture.images[0].depth()
                      ? "image is " + std::string(img.depth() == CV_16U ? "16-bit" : "float") +
                            " but the first is " +
                            (capture.images[0].depth() == CV_16U ? "16-bit" : "float")
                      : "image has " + std::to_string(img.channels()) +
                            " channels but the first has " +
                            std::to_string(capture.images[0].channels()),
                  name(i), "use all grey or all colour images, all float or all 16-bit");
    }
    const cv::Vec3d& l = capture.light_directions[i];
    if (!(std::abs(cv::norm(l) - 1.0) < 1e-3)) {
      throw Error("light direction " + std::to_string(i) + " is not a unit vector", name(i),
                  "normalise the light directions");
    }
    const cv::Vec3d& e = capture.light_intensities[i];
    if (!(e[0] > 0 && e[1] > 0 && e[2] > 0 && std::isfinite(e[0] + e[1] + e[2]))) {
      throw Error("light intensity " + std::to_string(i) + " is not positive", name(i),
                  "give positive (r, g, b) intensities");
    }
  }
  if (!capture.mask.empty() && (capture.mask.size() != size || capture.mask.type() != CV_8UC1)) {
    throw Error("the mask is not a " + std::to_string(size.width) + "x" +
                    std::to_string(size.height) + " 8-bit single-channel image",
                {}, "give a mask of the images' size");
  }
  cv::Mat light_matrix(static_cast<int>(m), 3, CV_64F);
  for (size_t i = 0; i < m; ++i) {
    for (int k = 0; k < 3; ++k) {
      light_matrix.at<double>(static_cast<int>(i), k) = capture.light_directions[i][k];
    }
  }
  cv::Mat singular;
  cv::SVD::compute(light_matrix, singular, cv::SVD::NO_UV);
  if (!(singular.at<double>(2) > 1e-3 * singular.at<double>(0))) {
    throw Error("the light directions are (nearly) coplanar, so normals cannot be solved", {},
                "use lights from at least 3 directions that are not in one plane");
  }
}

SolverResult Solve(const Capture& capture, const SolverOptions& options) {
  options.Check();
  if (options.solver == "material") return SolveMaterial(capture, options);
  CheckCapture(capture);
  const LightTable table = MakeLightTable(capture);
  const cv::Size size = capture.images[0].size();
  const int m = table.num_lights;
  const bool robust = options.solver == "robust";
  const bool codes = capture.images[0].depth() == CV_16U;
  SolverResult res;
  // The least-squares solver writes every pixel; the robust one only those it solves.
  auto make = [&](int type) {
    cv::Mat mat = MakeHugePageMat(size, type);
    if (robust) mat.setTo(0);
    return mat;
  };
  res.normal = make(CV_32FC3);
  res.albedo = make(table.channels == 3 && options.color_albedo ? CV_32FC3 : CV_32FC1);
  res.residual = make(CV_32FC1);
  res.confidence = make(CV_32FC1);
  res.valid = make(CV_8UC1);

  int drop_dark = static_cast<int>(std::floor(options.dark_fraction * m));
  int drop_bright = static_cast<int>(std::floor(options.bright_fraction * m));
  const int need = std::min(m, options.min_lights);
  // Give back trimmed observations (highlights first, they are rarer) until enough remain.
  while (m - drop_dark - drop_bright < need) {
    if (drop_bright > 0) {
      --drop_bright;
    } else {
      --drop_dark;
    }
  }

  // Outputs far larger than the caches are streamed to memory (RowOut::stream).
  const size_t out_bytes = static_cast<size_t>(size.area()) *
                           (res.normal.elemSize() + res.albedo.elemSize() + 2 * sizeof(float) + 1);
  const bool stream = !robust && out_bytes >= kStreamOutputBytes && options.stream_outputs;

  ThreadPool pool(options.threads);
  ParallelFor(pool, 0, size.height, [&](int64_t row) {
    const int r = static_cast<int>(row);
    RowOut out = OutRow(res, capture.mask, r);
    out.stream = stream;
    if (robust) {
      if (codes) {
        SolveRowRobust<uint16_t>(capture, table, options, drop_dark, drop_bright, r, out);
      } else {
        SolveRowRobust<float>(capture, table, options, drop_dark, drop_bright, r, out);
      }
    } else if (codes) {
      SolveRowLambertian<uint16_t>(capture, table, options, r, out);
    } else {
      SolveRowLambertian<float>(capture, table, options, r, out);
    }
  });
  return res;
}

}  // namespace flawforge::ps
