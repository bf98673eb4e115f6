#include "flawforge/routes/baselines/perlin.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>

#include "flawforge/util/error.h"

namespace flawforge::baselines {
namespace {

// The hot loops work on row buffers padded to a multiple of kBlock and are
// written as fixed-length inner loops over __restrict pointers: that is the
// shape GCC's default -O2 ("very cheap") vectoriser accepts, since the vector
// code then replaces the scalar code without an epilogue or alias checks.
constexpr int kBlock = 8;
constexpr float kSqrt2 = 1.41421356237309505f;

// 4096 evenly spaced unit directions: a random gradient is one table entry,
// picked by 12 random bits, which saves a sin/cos per lattice point.
constexpr int kGradientBits = 12;
const std::array<float, 2 << kGradientBits>& GradientTable() {
  static const std::array<float, 2 << kGradientBits> table = [] {
    std::array<float, 2 << kGradientBits> t{};
    constexpr int n = 1 << kGradientBits;
    for (int k = 0; k < n; ++k) {
      const double a = 2.0 * 3.14159265358979323846 * (k + 0.5) / n;
      t[2 * k] = static_cast<float>(std::cos(a));
      t[2 * k + 1] = static_cast<float>(std::sin(a));
    }
    return t;
  }();
  return table;
}

inline const float* GradientPtr(const Rng& rng, int64_t i, int64_t j) {
  // Casting to uint32 wraps negative lattice indices of the rotated path onto
  // distinct counters, so every lattice point has its own gradient.
  const uint32_t bits = rng.At(static_cast<uint32_t>(i), static_cast<uint32_t>(j), 0);
  return GradientTable().data() + 2 * (bits >> (32 - kGradientBits));
}

inline float Fade(float t) { return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f); }

// Lattice gradients for columns [i0, i0 + nu) and rows [j0, j0 + nv), as
// separate x and y planes of row stride nu.
void FillLattice(const Rng& rng, int64_t i0, int64_t j0, int nu, int nv, std::vector<float>* gx,
                 std::vector<float>* gy) {
  gx->resize(static_cast<size_t>(nu) * nv);
  gy->resize(static_cast<size_t>(nu) * nv);
  for (int j = 0; j < nv; ++j) {
    for (int i = 0; i < nu; ++i) {
      const float* g = GradientPtr(rng, i0 + i, j0 + j);
      (*gx)[static_cast<size_t>(j) * nu + i] = g[0];
      (*gy)[static_cast<size_t>(j) * nu + i] = g[1];
    }
  }
}

// The per-pixel kernels take their rows as __restrict parameters: GCC honours
// restrict on parameters (also after inlining), not on local pointers.
//
// Axis-aligned rows: per-column offsets fx (and fx - 1) and fades wx, a row's
// offset fy (and fy - 1) and fade wy; g is 8 planes of n corner gradients,
// (x, y) of corners 00, 10, 01, 11 (first digit: x lattice step).
void AxisAlignedRow(int n, const float* __restrict g, const float* __restrict fx,
                    const float* __restrict fx1, const float* __restrict wx, float fy, float fy1,
                    float wy, float* __restrict out) {
  const float* __restrict g00x = g;
  const float* __restrict g00y = g + n;
  const float* __restrict g10x = g + 2 * n;
  const float* __restrict g10y = g + 3 * n;
  const float* __restrict g01x = g + 4 * n;
  const float* __restrict g01y = g + 5 * n;
  const float* __restrict g11x = g + 6 * n;
  const float* __restrict g11y = g + 7 * n;
  for (int x0 = 0; x0 < n; x0 += kBlock) {
    for (int k = 0; k < kBlock; ++k) {
      const int x = x0 + k;
      const float n00 = g00x[x] * fx[x] + g00y[x] * fy;
      const float n10 = g10x[x] * fx1[x] + g10y[x] * fy;
      const float n01 = g01x[x] * fx[x] + g01y[x] * fy1;
      const float n11 = g11x[x] * fx1[x] + g11y[x] * fy1;
      const float a = n00 + wx[x] * (n10 - n00);
      const float b = n01 + wx[x] * (n11 - n01);
      out[x] = kSqrt2 * (a + wy * (b - a));
    }
  }
}

// Rotated rows, pass 1: lattice coordinates u = u0 + x du, v = v0 + x dv of
// each pixel, split into cell (index into a cells_u-wide grid) and offsets,
// with their fades.
void RotatedCoords(int n, const float* __restrict xf, float u0, float du, float v0, float dv,
                   int32_t max_i, int32_t max_j, int32_t cells_u, float* __restrict fu,
                   float* __restrict fv, float* __restrict wu, float* __restrict wv,
                   int32_t* __restrict cell) {
  for (int x0 = 0; x0 < n; x0 += kBlock) {
    for (int k = 0; k < kBlock; ++k) {
      const int x = x0 + k;
      const float u = u0 + xf[x] * du;
      const float v = v0 + xf[x] * dv;
      // u, v > 0 by construction, so truncation is floor.
      const int32_t i = std::clamp(static_cast<int32_t>(u), int32_t{0}, max_i);
      const int32_t j = std::clamp(static_cast<int32_t>(v), int32_t{0}, max_j);
      const float a = u - static_cast<float>(i);
      const float b = v - static_cast<float>(j);
      fu[x] = a;
      fv[x] = b;
      wu[x] = Fade(a);
      wv[x] = Fade(b);
      cell[x] = j * cells_u + i;
    }
  }
}

// Rotated rows, pass 3: as AxisAlignedRow with per-pixel offsets in both axes.
void RotatedRow(int n, const float* __restrict g, const float* __restrict fu,
                const float* __restrict fv, const float* __restrict wu, const float* __restrict wv,
                float* __restrict out) {
  const float* __restrict g00x = g;
  const float* __restrict g00y = g + n;
  const float* __restrict g10x = g + 2 * n;
  const float* __restrict g10y = g + 3 * n;
  const float* __restrict g01x = g + 4 * n;
  const float* __restrict g01y = g + 5 * n;
  const float* __restrict g11x = g + 6 * n;
  const float* __restrict g11y = g + 7 * n;
  for (int x0 = 0; x0 < n; x0 += kBlock) {
    for (int k = 0; k < kBlock; ++k) {
      const int x = x0 + k;
      const float a1 = fu[x] - 1.0f;
      const float b1 = fv[x] - 1.0f;
      const float n00 = g00x[x] * fu[x] + g00y[x] * fv[x];
      const float n10 = g10x[x] * a1 + g10y[x] * fv[x];
      const float n01 = g01x[x] * fu[x] + g01y[x] * b1;
      const float n11 = g11x[x] * a1 + g11y[x] * b1;
      const float p = n00 + wu[x] * (n10 - n00);
      const float q = n01 + wu[x] * (n11 - n01);
      out[x] = kSqrt2 * (p + wv[x] * (q - p));
    }
  }
}

void AxisAligned(cv::Size size, int res_x, int res_y, const Rng& rng, cv::Mat* out,
                 PerlinScratch* s) {
  const int w = size.width;
  const int wp = (w + kBlock - 1) / kBlock * kBlock;
  const int nu = res_x + 1;
  std::vector<float> gx, gy;
  FillLattice(rng, 0, 0, nu, res_y + 1, &gx, &gy);

  // Per-column terms: offset in the cell, offset - 1, fade, cell index.
  s->floats.assign(static_cast<size_t>(wp) * 12, 0.0f);
  s->ints.assign(static_cast<size_t>(wp), 0);
  float* fx = s->floats.data();
  float* fx1 = fx + wp;
  float* wx = fx1 + wp;
  float* row = wx + wp;
  float* corner = row + wp;  // 8 planes of wp
  int32_t* ix = s->ints.data();
  for (int x = 0; x < wp; ++x) {
    // Double keeps u exact at lattice points; the padding clamps to the last cell.
    const double u = std::min(static_cast<double>(x) * res_x / w, static_cast<double>(res_x));
    int i = static_cast<int>(std::floor(u));
    if (i >= res_x) i = res_x - 1;
    ix[x] = i;
    fx[x] = static_cast<float>(u - i);
    fx1[x] = fx[x] - 1.0f;
    wx[x] = Fade(fx[x]);
  }
  int cached_j = -1;
  for (int y = 0; y < size.height; ++y) {
    const double v = static_cast<double>(y) * res_y / size.height;
    int j = static_cast<int>(std::floor(v));
    if (j >= res_y) j = res_y - 1;
    const float fy = static_cast<float>(v - j);
    const float fy1 = fy - 1.0f;
    const float wy = Fade(fy);
    if (j != cached_j) {
      // The corner gradients of a pixel depend on its row only through the
      // lattice row, so they are gathered once per lattice row.
      const float* r0x = gx.data() + static_cast<size_t>(j) * nu;
      const float* r0y = gy.data() + static_cast<size_t>(j) * nu;
      const float* r1x = r0x + nu;
      const float* r1y = r0y + nu;
      for (int x = 0; x < wp; ++x) {
        const int i = ix[x];
        corner[x] = r0x[i];
        corner[wp + x] = r0y[i];
        corner[2 * wp + x] = r0x[i + 1];
        corner[3 * wp + x] = r0y[i + 1];
        corner[4 * wp + x] = r1x[i];
        corner[5 * wp + x] = r1y[i];
        corner[6 * wp + x] = r1x[i + 1];
        corner[7 * wp + x] = r1y[i + 1];
      }
      cached_j = j;
    }
    AxisAlignedRow(wp, corner, fx, fx1, wx, fy, fy1, wy, row);
    std::memcpy(out->ptr<float>(y), row, sizeof(float) * static_cast<size_t>(w));
  }
}

void Rotated(cv::Size size, int res_x, int res_y, double angle_rad, const Rng& rng, cv::Mat* out,
             PerlinScratch* s) {
  const int w = size.width;
  const int h = size.height;
  const int wp = (w + kBlock - 1) / kBlock * kBlock;
  const double sx = static_cast<double>(res_x) / w;
  const double sy = static_cast<double>(res_y) / h;
  const double cs = std::cos(angle_rad), sn = std::sin(angle_rad);
  const double cx = 0.5 * w, cy = 0.5 * h;
  // Lattice coordinates of pixel (x, y): the unrotated pattern sampled at the
  // pixel rotated by -angle about the centre.
  auto lattice_u = [&](double x, double y) { return sx * (cs * (x - cx) + sn * (y - cy) + cx); };
  auto lattice_v = [&](double x, double y) { return sy * (-sn * (x - cx) + cs * (y - cy) + cy); };
  double umin = 1e300, umax = -1e300, vmin = 1e300, vmax = -1e300;
  for (const double x : {0.0, static_cast<double>(wp - 1)}) {
    for (const double y : {0.0, static_cast<double>(h - 1)}) {
      umin = std::min(umin, lattice_u(x, y));
      umax = std::max(umax, lattice_u(x, y));
      vmin = std::min(vmin, lattice_v(x, y));
      vmax = std::max(vmax, lattice_v(x, y));
    }
  }
  // One spare lattice line on each side absorbs float rounding at the edges.
  const int64_t i0 = static_cast<int64_t>(std::floor(umin)) - 1;
  const int64_t j0 = static_cast<int64_t>(std::floor(vmin)) - 1;
  const int nu = static_cast<int>(static_cast<int64_t>(std::floor(umax)) - i0 + 3);
  const int nv = static_cast<int>(static_cast<int64_t>(std::floor(vmax)) - j0 + 3);
  std::vector<float> gx, gy;
  FillLattice(rng, i0, j0, nu, nv, &gx, &gy);
  // Per cell, its four corner gradients side by side: one 32-byte read per pixel.
  const int cells_u = nu - 1, cells_v = nv - 1;
  std::vector<float> cells(static_cast<size_t>(cells_u) * cells_v * 8);
  for (int j = 0; j < cells_v; ++j) {
    for (int i = 0; i < cells_u; ++i) {
      float* c = cells.data() + (static_cast<size_t>(j) * cells_u + i) * 8;
      const size_t p = static_cast<size_t>(j) * nu + i;
      c[0] = gx[p];
      c[1] = gy[p];
      c[2] = gx[p + 1];
      c[3] = gy[p + 1];
      c[4] = gx[p + nu];
      c[5] = gy[p + nu];
      c[6] = gx[p + nu + 1];
      c[7] = gy[p + nu + 1];
    }
  }

  s->floats.assign(static_cast<size_t>(wp) * 16, 0.0f);
  s->ints.assign(static_cast<size_t>(wp), 0);
  float* xf = s->floats.data();
  float* fu = xf + wp;
  float* fv = fu + wp;
  float* wu = fv + wp;
  float* wv = wu + wp;
  float* row = wv + wp;
  float* corner = row + wp;  // 8 planes of wp
  int32_t* cell = s->ints.data();
  for (int x = 0; x < wp; ++x) xf[x] = static_cast<float>(x);
  const float du = static_cast<float>(sx * cs);
  const float dv = static_cast<float>(-sy * sn);
  const int32_t max_i = cells_u - 1, max_j = cells_v - 1;
  for (int y = 0; y < h; ++y) {
    const float u_row = static_cast<float>(lattice_u(0.0, y) - static_cast<double>(i0));
    const float v_row = static_cast<float>(lattice_v(0.0, y) - static_cast<double>(j0));
    RotatedCoords(wp, xf, u_row, du, v_row, dv, max_i, max_j, cells_u, fu, fv, wu, wv, cell);
    // The only scalar pass: a gather of each pixel's cell record.
    for (int x = 0; x < wp; ++x) {
      const float* g = cells.data() + static_cast<size_t>(cell[x]) * 8;
      corner[x] = g[0];
      corner[wp + x] = g[1];
      corner[2 * wp + x] = g[2];
      corner[3 * wp + x] = g[3];
      corner[4 * wp + x] = g[4];
      corner[5 * wp + x] = g[5];
      corner[6 * wp + x] = g[6];
      corner[7 * wp + x] = g[7];
    }
    RotatedRow(wp, corner, fu, fv, wu, wv, row);
    std::memcpy(out->ptr<float>(y), row, sizeof(float) * static_cast<size_t>(w));
  }
}

}  // namespace

void PerlinNoise(cv::Size size, int res_x, int res_y, double angle_rad, const Rng& rng,
                 cv::Mat* out, PerlinScratch* scratch) {
  FF_CHECK(size.width > 0 && size.height > 0);
  FF_CHECK(res_x >= 1 && res_y >= 1);
  FF_CHECK(std::isfinite(angle_rad));
  out->create(size, CV_32FC1);
  PerlinScratch local;
  PerlinScratch* s = scratch != nullptr ? scratch : &local;
  if (angle_rad == 0.0) {
    AxisAligned(size, res_x, res_y, rng, out, s);
  } else {
    Rotated(size, res_x, res_y, angle_rad, rng, out, s);
  }
}

cv::Mat PerlinNoise(cv::Size size, int res_x, int res_y, double angle_rad, const Rng& rng) {
  cv::Mat out;
  PerlinNoise(size, res_x, res_y, angle_rad, rng, &out);
  return out;
}

cv::Vec2f PerlinGradient(const Rng& rng, int64_t i, int64_t j) {
  const float* g = GradientPtr(rng, i, j);
  return {g[0], g[1]};
}

}  // namespace flawforge::baselines
