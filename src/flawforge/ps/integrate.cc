#include "flawforge/ps/integrate.h"

#include <cmath>
#include <numbers>
#include <opencv2/core/utility.hpp>
#include <vector>

#include "flawforge/ps/fft.h"
#include "flawforge/util/error.h"
#include "flawforge/util/huge_pages.h"

namespace flawforge::ps {
namespace {

// Mirrors a single-channel image to twice its size about its right and bottom
// edges (half-sample symmetric), multiplying the mirrored copies by the signs
// a derivative field needs: sign_x for the copy mirrored in x, sign_y in y.
cv::Mat Mirror(const cv::Mat& src, double sign_x, double sign_y) {
  const int h = src.rows, w = src.cols;
  cv::Mat out(2 * h, 2 * w, src.type());
  src.copyTo(out(cv::Rect(0, 0, w, h)));
  cv::Mat fx, fy, fxy;
  cv::flip(src, fx, 1);
  cv::flip(src, fy, 0);
  cv::flip(src, fxy, -1);
  cv::Mat(fx * sign_x).copyTo(out(cv::Rect(w, 0, w, h)));
  cv::Mat(fy * sign_y).copyTo(out(cv::Rect(0, h, w, h)));
  cv::Mat(fxy * (sign_x * sign_y)).copyTo(out(cv::Rect(w, h, w, h)));
  return out;
}

// Eigenvalue of the grid graph Laplacian for DCT frequency k of n samples.
double LaplaceEigen(int k, int n) { return 2.0 * std::cos(std::numbers::pi * k / n) - 2.0; }

// Orthonormal DCT-II (or, inverse, DCT-III) of every row of a CV_32FC1 image,
// in place, rows split over OpenCV's threads. Each row is transformed on its
// own, so the result does not depend on the thread count.
void DctRows(cv::Mat& image, bool inverse) {
  const int flags = cv::DCT_ROWS | (inverse ? cv::DCT_INVERSE : 0);
  cv::parallel_for_(
      cv::Range(0, image.rows),
      [&](const cv::Range& r) {
        cv::Mat rows = image.rowRange(r.start, r.end);
        cv::dct(rows, rows, flags);
      },
      16);
}

// Transposes a single-channel image into `dst` (allocated here if it is not
// of the right size), in row blocks over OpenCV's threads.
void Transpose(const cv::Mat& src, cv::Mat& dst) {
  if (dst.rows != src.cols || dst.cols != src.rows || dst.type() != src.type()) {
    dst = MakeHugePageMat(src.cols, src.rows, src.type());
  }
  cv::parallel_for_(
      cv::Range(0, src.rows),
      [&](const cv::Range& r) {
        cv::Mat out = dst.colRange(r.start, r.end);
        cv::transpose(src.rowRange(r.start, r.end), out);
      },
      16);
}

// The 2-D orthonormal DCT-II of a CV_32FC1 image (overwritten), returned
// TRANSPOSED (row = x frequency, column = y frequency): OpenCV's 2-D DCT
// transforms columns far slower than rows, so the columns are done as rows of
// the transpose.
cv::Mat Dct2Transposed(cv::Mat& image) {
  DctRows(image, false);
  cv::Mat spec_t;
  Transpose(image, spec_t);
  DctRows(spec_t, false);
  return spec_t;
}

// Inverse of Dct2Transposed: `spec_t` (overwritten) back to an image, written
// to `out` (allocated if needed).
void Idct2FromTransposed(cv::Mat& spec_t, cv::Mat& out) {
  DctRows(spec_t, true);
  Transpose(spec_t, out);
  DctRows(out, true);
}

// Solves sum_{neighbours}(z_n - z) = rhs on the grid with reflecting (Neumann)
// boundary, mean 0; even sizes, CV_32FC1, through the real DCT.
cv::Mat SolveNeumannPoissonEven(cv::Mat& rhs) {
  const int h = rhs.rows, w = rhs.cols;
  cv::Mat spec_t = Dct2Transposed(rhs);
  std::vector<float> ey(h);
  for (int r = 0; r < h; ++r) ey[r] = static_cast<float>(LaplaceEigen(r, h));
  spec_t.at<float>(0, 0) = 0.0f;  // the mean, free under Neumann boundaries: 0
  cv::parallel_for_(
      cv::Range(0, w),
      [&](const cv::Range& cols) {
        for (int c = cols.start; c < cols.end; ++c) {
          float* row = spec_t.ptr<float>(c);
          const float ex = static_cast<float>(LaplaceEigen(c, w));
          for (int r = (c == 0 ? 1 : 0); r < h; ++r) row[r] /= ex + ey[r];
        }
      },
      16);
  Idct2FromTransposed(spec_t, rhs);
  return rhs;
}

// Solves sum_{neighbours}(z_n - z) = rhs on the grid with reflecting (Neumann)
// boundary, mean 0. rhs is CV_64FC1; any size.
cv::Mat SolveNeumannPoisson(const cv::Mat& rhs) {
  const int h = rhs.rows, w = rhs.cols;
  // OpenCV's DCT takes even sizes only; the DFT of the symmetric extension is
  // the same transform (DCT-II) for any size, so the solution is identical.
  const cv::Mat ext = Mirror(rhs, 1.0, 1.0);
  cv::Mat spec;
  cv::dft(ext, spec, cv::DFT_COMPLEX_OUTPUT);
  for (int r = 0; r < 2 * h; ++r) {
    cv::Vec2d* row = spec.ptr<cv::Vec2d>(r);
    const double ey = LaplaceEigen(r, h);  // cos(2 pi r / 2h) = cos(pi r / h)
    for (int c = 0; c < 2 * w; ++c) {
      const double lambda = ey + LaplaceEigen(c, w);
      row[c] = (r == 0 && c == 0) ? cv::Vec2d(0, 0) : row[c] / lambda;
    }
  }
  cv::Mat z;
  cv::idft(spec, z, cv::DFT_REAL_OUTPUT | cv::DFT_SCALE);
  return z(cv::Rect(0, 0, w, h)).clone();
}

// Frankot-Chellappa on the mirrored field for even sizes, without building
// the mirror: the even extension of z transforms as the DCT-II of z, and the
// odd extensions of its derivatives as DST-II along their own axis, which is
// the DCT-II of the field with alternating signs read backwards
// (S[k] = C[(-1)^n g][N - k]). So Z = -(wx S_x + wy S_y) / (wx^2 + wy^2) with
// wx = pi kx / W, wy = pi ky / H, all in real transforms of the original size.
// The Nyquist terms (kx = W or ky = H) have no DCT-II counterpart and are
// dropped, as the real inverse of the mirrored spectrum drops them.
cv::Mat FrankotChellappaEven(const cv::Mat& gradients) {
  const int h = gradients.rows, w = gradients.cols;
  cv::Mat ax = MakeHugePageMat(h, w, CV_32FC1), ay = MakeHugePageMat(h, w, CV_32FC1);
  for (int r = 0; r < h; ++r) {
    const cv::Vec2f* g = gradients.ptr<cv::Vec2f>(r);
    float* px = ax.ptr<float>(r);
    float* py = ay.ptr<float>(r);
    const float row_sign = (r % 2 == 0) ? 1.0f : -1.0f;
    for (int c = 0; c < w; ++c) {
      px[c] = (c % 2 == 0) ? g[c][0] : -g[c][0];
      py[c] = row_sign * g[c][1];
    }
  }
  const cv::Mat dx = Dct2Transposed(ax), dy = Dct2Transposed(ay);  // [kx][ky]
  cv::Mat spec_t = MakeHugePageMat(w, h, CV_32FC1);
  std::vector<float> wy(h), wy2(h);
  for (int ky = 0; ky < h; ++ky) {
    wy[ky] = static_cast<float>(std::numbers::pi * ky / h);
    wy2[ky] = wy[ky] * wy[ky];
  }
  cv::parallel_for_(
      cv::Range(0, w),
      [&](const cv::Range& rows) {
        for (int kx = rows.start; kx < rows.end; ++kx) {
          const float wx = static_cast<float>(std::numbers::pi * kx / w), wx2 = wx * wx;
          const float* sx = dx.ptr<float>(kx > 0 ? w - kx : 0);
          const float* sy = dy.ptr<float>(kx);
          float* z = spec_t.ptr<float>(kx);
          // ky = 0: no y term (and at kx = 0 the mean, 0).
          z[0] = kx > 0 ? -sx[0] / wx : 0.0f;
          for (int ky = 1; ky < h; ++ky) {
            const float term_x = kx > 0 ? wx * sx[ky] : 0.0f;
            z[ky] = -(term_x + wy[ky] * sy[h - ky]) / (wx2 + wy2[ky]);
          }
        }
      },
      16);
  Idct2FromTransposed(spec_t, ax);
  return ax;
}

void CheckGradients(const cv::Mat& gradients) {
  FF_CHECK_MSG(gradients.type() == CV_32FC2, "gradients must be CV_32FC2");
  FF_CHECK(gradients.rows >= 2 && gradients.cols >= 2);
}

}  // namespace

void IntegrateOptions::Check() const {
  FF_CHECK_OPTION(method == "poisson" || method == "frankot_chellappa", "method",
                  "use 'poisson' or 'frankot_chellappa'");
  FF_CHECK_OPTION(pixel_size_um >= 0.0 && std::isfinite(pixel_size_um), "pixel_size_um",
                  "give the pixel size on the part in micrometres, or 0 for heights in pixels");
  FF_CHECK_OPTION(min_normal_z > 0.0 && min_normal_z < 1.0, "min_normal_z",
                  "use a value in (0, 1), e.g. 0.05");
}

cv::Mat GradientsFromNormals(const cv::Mat& normal, const cv::Mat& mask,
                             const IntegrateOptions& options) {
  options.Check();
  FF_CHECK_MSG(normal.type() == CV_32FC3, "normal map must be CV_32FC3");
  FF_CHECK(mask.empty() || (mask.type() == CV_8UC1 && mask.size() == normal.size()));
  const double scale = options.pixel_size_um > 0.0 ? options.pixel_size_um : 1.0;
  cv::Mat g = cv::Mat::zeros(normal.size(), CV_32FC2);
  for (int r = 0; r < normal.rows; ++r) {
    const cv::Vec3f* n = normal.ptr<cv::Vec3f>(r);
    const uint8_t* m = mask.empty() ? nullptr : mask.ptr<uint8_t>(r);
    cv::Vec2f* out = g.ptr<cv::Vec2f>(r);
    for (int c = 0; c < normal.cols; ++c) {
      if (m != nullptr && m[c] == 0) continue;
      if (!(n[c][2] >= options.min_normal_z)) continue;
      // dz/dx = -nx/nz; rows run down (y = -row), so dz/drow = +ny/nz.
      out[c][0] = static_cast<float>(-n[c][0] / n[c][2] * scale);
      out[c][1] = static_cast<float>(n[c][1] / n[c][2] * scale);
    }
  }
  return g;
}

cv::Mat IntegratePoisson(const cv::Mat& gradients) {
  CheckGradients(gradients);
  const int h = gradients.rows, w = gradients.cols;
  // Divergence of the edge gradients: edge (c, c+1) carries the mean of its
  // ends, added at c and subtracted at c+1. Summed per pixel in the order of
  // an edge-by-edge scatter (the edge above, the left one, the right one, the
  // one below), so every size gives the same floats as that scatter would.
  cv::Mat rhs = MakeHugePageMat(h, w, CV_32FC1);
  cv::parallel_for_(
      cv::Range(0, h),
      [&](const cv::Range& rows) {
        std::vector<float> ex(static_cast<size_t>(w) + 1);
        for (int r = rows.start; r < rows.end; ++r) {
          const float* g = gradients.ptr<float>(r);
          const float* g_up = r > 0 ? gradients.ptr<float>(r - 1) : nullptr;
          const float* g_down = r + 1 < h ? gradients.ptr<float>(r + 1) : nullptr;
          float* d = rhs.ptr<float>(r);
          // ex[c + 1]: the edge (c, c+1); ex[0] and ex[w]: none.
          ex[0] = 0.0f;
          for (int c = 0; c + 1 < w; ++c) ex[c + 1] = 0.5f * (g[2 * c] + g[2 * c + 2]);
          ex[w] = 0.0f;
          for (int c = 0; c < w; ++c) {
            const float up = g_up != nullptr ? 0.5f * (g_up[2 * c + 1] + g[2 * c + 1]) : 0.0f;
            const float down = g_down != nullptr ? 0.5f * (g[2 * c + 1] + g_down[2 * c + 1]) : 0.0f;
            d[c] = (((0.0f - up) - ex[c]) + ex[c + 1]) + down;
          }
        }
      },
      16);
  if (fft::Supported(h) && fft::Supported(w)) {
    fft::SolveNeumannPoisson(rhs);
    return rhs;
  }
  if (h % 2 == 0 && w % 2 == 0) return SolveNeumannPoissonEven(rhs);
  cv::Mat rhs64, out;
  rhs.convertTo(rhs64, CV_64F);
  SolveNeumannPoisson(rhs64).convertTo(out, CV_32F);
  return out;
}

cv::Mat IntegrateFrankotChellappa(const cv::Mat& gradients) {
  CheckGradients(gradients);
  const int h = gradients.rows, w = gradients.cols;
  if (fft::Supported(h) && fft::Supported(w)) {
    // The DCT / DST form of FrankotChellappaEven, which holds for odd sizes too.
    cv::Mat ax = MakeHugePageMat(h, w, CV_32FC1), ay = MakeHugePageMat(h, w, CV_32FC1);
    cv::parallel_for_(
        cv::Range(0, h),
        [&](const cv::Range& rows) {
          for (int r = rows.start; r < rows.end; ++r) {
            const float* g = gradients.ptr<float>(r);
            float* px = ax.ptr<float>(r);
            float* py = ay.ptr<float>(r);
            const float row_sign = (r % 2 == 0) ? 1.0f : -1.0f;
            for (int c = 0; c < w; ++c) {
              px[c] = (c % 2 == 0) ? g[2 * c] : -g[2 * c];
              py[c] = row_sign * g[2 * c + 1];
            }
          }
        },
        16);
    fft::FrankotChellappa(ax, ay);
    return ax;
  }
  if (h % 2 == 0 && w % 2 == 0) return FrankotChellappaEven(gradients);
  cv::Mat gc, gr;
  {
    cv::Mat ch[2];
    cv::split(gradients, ch);
    ch[0].convertTo(gc, CV_64F);
    ch[1].convertTo(gr, CV_64F);
  }
  // An even extension of z makes d/dcol odd in x and d/drow odd in y.
  const cv::Mat ec = Mirror(gc, -1.0, 1.0), er = Mirror(gr, 1.0, -1.0);
  cv::Mat sc, sr;
  cv::dft(ec, sc, cv::DFT_COMPLEX_OUTPUT);
  cv::dft(er, sr, cv::DFT_COMPLEX_OUTPUT);
  const int hh = 2 * h, ww = 2 * w;
  cv::Mat spec(hh, ww, CV_64FC2);
  for (int r = 0; r < hh; ++r) {
    const double wy = 2.0 * std::numbers::pi * (r < hh / 2 ? r : r - hh) / hh;
    const cv::Vec2d* a = sc.ptr<cv::Vec2d>(r);
    const cv::Vec2d* b = sr.ptr<cv::Vec2d>(r);
    cv::Vec2d* z = spec.ptr<cv::Vec2d>(r);
    for (int c = 0; c < ww; ++c) {
      const double wx = 2.0 * std::numbers::pi * (c < ww / 2 ? c : c - ww) / ww;
      const double denom = wx * wx + wy * wy;
      if (denom == 0.0) {
        z[c] = cv::Vec2d(0, 0);
        continue;
      }
      // Z = -j (wx Gx + wy Gy) / (wx^2 + wy^2); -j (u + jv) = v - ju.
      const double u = wx * a[c][0] + wy * b[c][0];
      const double v = wx * a[c][1] + wy * b[c][1];
      z[c] = cv::Vec2d(v / denom, -u / denom);
    }
  }
  cv::Mat zfull;
  cv::idft(spec, zfull, cv::DFT_REAL_OUTPUT | cv::DFT_SCALE);
  cv::Mat out;
  zfull(cv::Rect(0, 0, w, h)).convertTo(out, CV_32F);
  return out;
}

cv::Mat HeightFromNormals(const cv::Mat& normal, const cv::Mat& mask,
                          const IntegrateOptions& options) {
  const cv::Mat g = GradientsFromNormals(normal, mask, options);
  cv::Mat z = options.method == "poisson" ? IntegratePoisson(g) : IntegrateFrankotChellappa(g);
  const cv::Mat inside = mask.empty() ? cv::Mat(z.size(), CV_8UC1, cv::Scalar(255)) : mask;
  if (cv::countNonZero(inside) == 0) return cv::Mat::zeros(z.size(), CV_32FC1);
  const double mean = cv::mean(z, inside)[0];
  z -= mean;
  cv::Mat out = cv::Mat::zeros(z.size(), CV_32FC1);
  z.copyTo(out, inside);
  return out;
}

}  // namespace flawforge::ps
