#include "flawforge/metrics/ssim.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "flawforge/util/error.h"
#include "flawforge/util/simd.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::metrics {
namespace {

constexpr int kRadius = kSsimWindow / 2;  // 5 = int(3.5 * 1.5 + 0.5)
constexpr double kSigma = 1.5, kK1 = 0.01, kK2 = 0.03;
// Interior rows handed out per task.
constexpr int kRowsPerTask = 32;

// Half of the normalised 1-D Gaussian (scipy's _gaussian_kernel1d): g[0] centre,
// g[k] at distance k.
std::array<float, kRadius + 1> GaussianHalf() {
  std::array<double, kRadius + 1> w{};
  double sum = 0.0;
  for (int k = 0; k <= kRadius; ++k) {
    w[k] = std::exp(-0.5 * k * k / (kSigma * kSigma));
    sum += k == 0 ? w[k] : 2.0 * w[k];
  }
  std::array<float, kRadius + 1> g{};
  for (int k = 0; k <= kRadius; ++k) g[k] = static_cast<float>(w[k] / sum);
  return g;
}

// Sixteen float lanes (GCC vector extension): one AVX-512 register in the
// avx512f clone, two AVX registers in the avx2 clone, four SSE registers
// otherwise. Loads and stores through memcpy (no alignment needed).
using VF = simd::F16;
constexpr int kLanes = simd::kLanesOf<VF>;

// One interior output row of the SSIM map: the vertical pass filters the five
// moments over all columns into `scratch` (5 x width floats), the horizontal
// pass finishes them over the interior columns and sums SSIM and CS there.
// xrows[i], yrows[i] (i = 0..10): image rows centre - 5 + i of the centred
// images. With -ffp-contract=off every clone does the same float operations in
// the same order, so they agree to the bit.
FF_CLONES_AVX512_AVX2 void SsimRow(const float* const* xrows, const float* const* yrows, int width,
                                   const float* g, float c1, float c2, float* scratch,
                                   double* ssim_sum, double* cs_sum) {
  float* mx = scratch;
  float* my = mx + width;
  float* mxx = my + width;
  float* myy = mxx + width;
  float* mxy = myy + width;
  const float* xr = xrows[kRadius];
  const float* yr = yrows[kRadius];

  int c = 0;
  for (; c + kLanes <= width; c += kLanes) {
    VF a, b;
    std::memcpy(&a, xr + c, sizeof a);
    std::memcpy(&b, yr + c, sizeof b);
    VF sx = a * g[0], sy = b * g[0], sxx = a * a * g[0], syy = b * b * g[0], sxy = a * b * g[0];
    for (int k = 1; k <= kRadius; ++k) {
      VF a0, a1, b0, b1;
      std::memcpy(&a0, xrows[kRadius - k] + c, sizeof a0);
      std::memcpy(&a1, xrows[kRadius + k] + c, sizeof a1);
      std::memcpy(&b0, yrows[kRadius - k] + c, sizeof b0);
      std::memcpy(&b1, yrows[kRadius + k] + c, sizeof b1);
      sx += (a0 + a1) * g[k];
      sy += (b0 + b1) * g[k];
      sxx += (a0 * a0 + a1 * a1) * g[k];
      syy += (b0 * b0 + b1 * b1) * g[k];
      sxy += (a0 * b0 + a1 * b1) * g[k];
    }
    std::memcpy(mx + c, &sx, sizeof sx);
    std::memcpy(my + c, &sy, sizeof sy);
    std::memcpy(mxx + c, &sxx, sizeof sxx);
    std::memcpy(myy + c, &syy, sizeof syy);
    std::memcpy(mxy + c, &sxy, sizeof sxy);
  }
  for (; c < width; ++c) {
    const float a = xr[c], b = yr[c];
    float sx = a * g[0], sy = b * g[0], sxx = a * a * g[0], syy = b * b * g[0], sxy = a * b * g[0];
    for (int k = 1; k <= kRadius; ++k) {
      const float a0 = xrows[kRadius - k][c], a1 = xrows[kRadius + k][c];
      const float b0 = yrows[kRadius - k][c], b1 = yrows[kRadius + k][c];
      sx += (a0 + a1) * g[k];
      sy += (b0 + b1) * g[k];
      sxx += (a0 * a0 + a1 * a1) * g[k];
      syy += (b0 * b0 + b1 * b1) * g[k];
      sxy += (a0 * b0 + a1 * b1) * g[k];
    }
    mx[c] = sx;
    my[c] = sy;
    mxx[c] = sxx;
    myy[c] = syy;
    mxy[c] = sxy;
  }

  // Horizontal pass and the SSIM formula. ux, uy are the local means of the
  // [0, 1]-scaled images (the centring offset added back).
  VF acc_ssim = {}, acc_cs = acc_ssim;
  float tail_ssim = 0.0f, tail_cs = 0.0f;
  const int end = width - kRadius;
  c = kRadius;
  for (; c + kLanes <= end; c += kLanes) {
    VF fx, fy, fxx, fyy, fxy;
    std::memcpy(&fx, mx + c, sizeof fx);
    std::memcpy(&fy, my + c, sizeof fy);
    std::memcpy(&fxx, mxx + c, sizeof fxx);
    std::memcpy(&fyy, myy + c, sizeof fyy);
    std::memcpy(&fxy, mxy + c, sizeof fxy);
    fx *= g[0];
    fy *= g[0];
    fxx *= g[0];
    fyy *= g[0];
    fxy *= g[0];
    for (int k = 1; k <= kRadius; ++k) {
      VF p, q;
      std::memcpy(&p, mx + c - k, sizeof p);
      std::memcpy(&q, mx + c + k, sizeof q);
      fx += (p + q) * g[k];
      std::memcpy(&p, my + c - k, sizeof p);
      std::memcpy(&q, my + c + k, sizeof q);
      fy += (p + q) * g[k];
      std::memcpy(&p, mxx + c - k, sizeof p);
      std::memcpy(&q, mxx + c + k, sizeof q);
      fxx += (p + q) * g[k];
      std::memcpy(&p, myy + c - k, sizeof p);
      std::memcpy(&q, myy + c + k, sizeof q);
      fyy += (p + q) * g[k];
      std::memcpy(&p, mxy + c - k, sizeof p);
      std::memcpy(&q, mxy + c + k, sizeof q);
      fxy += (p + q) * g[k];
    }
    const VF vx = fxx - fx * fx, vy = fyy - fy * fy, vxy = fxy - fx * fy;
    const VF ux = fx + 0.5f, uy = fy + 0.5f;
    const VF a2 = 2.0f * vxy + c2, b2 = vx + vy + c2;
    const VF a1 = 2.0f * ux * uy + c1, b1 = ux * ux + uy * uy + c1;
    // One division: ssim = a1 a2 / (b1 b2), cs = a2 / b2 = a2 b1 / (b1 b2).
    const VF inv = 1.0f / (b1 * b2);
    acc_ssim += a1 * a2 * inv;
    acc_cs += a2 * b1 * inv;
  }
  for (; c < end; ++c) {
    float fx = mx[c] * g[0], fy = my[c] * g[0], fxx = mxx[c] * g[0], fyy = myy[c] * g[0],
          fxy = mxy[c] * g[0];
    for (int k = 1; k <= kRadius; ++k) {
      fx += (mx[c - k] + mx[c + k]) * g[k];
      fy += (my[c - k] + my[c + k]) * g[k];
      fxx += (mxx[c - k] + mxx[c + k]) * g[k];
      fyy += (myy[c - k] + myy[c + k]) * g[k];
      fxy += (mxy[c - k] + mxy[c + k]) * g[k];
    }
    const float vx = fxx - fx * fx, vy = fyy - fy * fy, vxy = fxy - fx * fy;
    const float ux = fx + 0.5f, uy = fy + 0.5f;
    const float a2 = 2.0f * vxy + c2, b2 = vx + vy + c2;
    const float a1 = 2.0f * ux * uy + c1, b1 = ux * ux + uy * uy + c1;
    const float inv = 1.0f / (b1 * b2);
    tail_ssim += a1 * a2 * inv;
    tail_cs += a2 * b1 * inv;
  }
  double row_ssim = tail_ssim, row_cs = tail_cs;
  for (int l = 0; l < kLanes; ++l) {
    row_ssim += acc_ssim[l];
    row_cs += acc_cs[l];
  }
  *ssim_sum = row_ssim;
  *cs_sum = row_cs;
}

// Rows [r0, r1) of channel `ch` of `m` as float v * scale + offset, packed
// (`width` floats per row) into `dst`.
template <typename T>
void ConvertRowsOf(const cv::Mat& m, int ch, float scale, float offset, int r0, int r1,
                   float* dst) {
  const int cn = m.channels(), width = m.cols;
  for (int r = r0; r < r1; ++r, dst += width) {
    const T* src = m.ptr<T>(r) + ch;
    for (int c = 0; c < width; ++c) dst[c] = static_cast<float>(src[c * cn]) * scale + offset;
  }
}

void ConvertRows(const cv::Mat& m, int ch, float scale, float offset, int r0, int r1, float* dst) {
  switch (m.depth()) {
    case CV_8U:
      return ConvertRowsOf<uint8_t>(m, ch, scale, offset, r0, r1, dst);
    case CV_16U:
      return ConvertRowsOf<uint16_t>(m, ch, scale, offset, r0, r1, dst);
    case CV_32F:
      return ConvertRowsOf<float>(m, ch, scale, offset, r0, r1, dst);
    default:
      return ConvertRowsOf<double>(m, ch, scale, offset, r0, r1, dst);
  }
}

// Mean SSIM and CS of channel `ch` of `a` and `b`, whose pixels v become
// v * scale + offset (scale = 1 / data range, offset -0.5 centres [0, 1]; or
// 1 and 0 for images already prepared so). Each task converts the rows of its
// band one by one into a thread-local ring of 11 rows (cache-sized, and reused
// from call to call: fresh large allocations cost a page fault per 4 KiB).
SsimTerms Terms(const cv::Mat& a, const cv::Mat& b, int ch, float scale, float offset,
                ThreadPool* pool) {
  const int height = a.rows, width = a.cols;
  const int rows = height - 2 * kRadius, cols = width - 2 * kRadius;
  FF_CHECK(rows > 0 && cols > 0 && a.size() == b.size());
  static const std::array<float, kRadius + 1> g = GaussianHalf();
  const float c1 = static_cast<float>(kK1 * kK1), c2 = static_cast<float>(kK2 * kK2);
  std::vector<double> ssim_rows(static_cast<size_t>(rows)), cs_rows(static_cast<size_t>(rows));
  const int64_t tasks = (rows + kRowsPerTask - 1) / kRowsPerTask;
  auto band = [&](int64_t t) {
    // A ring of the 11 converted rows the window covers, per image.
    thread_local std::vector<float> ring_x, ring_y, scratch;
    const size_t w = static_cast<size_t>(width);
    if (ring_x.size() < kSsimWindow * w) {
      ring_x.resize(kSsimWindow * w);
      ring_y.resize(kSsimWindow * w);
    }
    if (scratch.size() < 5 * w) scratch.resize(5 * w);
    const int r0 = static_cast<int>(t) * kRowsPerTask;
    const int r1 = std::min(rows, r0 + kRowsPerTask);
    // Interior row r is image row r + kRadius and needs image rows [r, r + 2 kRadius];
    // image row i lives in ring slot i % 11.
    auto convert = [&](int i) {
      const size_t slot = static_cast<size_t>(i % kSsimWindow) * w;
      ConvertRows(a, ch, scale, offset, i, i + 1, ring_x.data() + slot);
      ConvertRows(b, ch, scale, offset, i, i + 1, ring_y.data() + slot);
    };
    for (int i = r0; i < r0 + 2 * kRadius; ++i) convert(i);
    const float* xrows[kSsimWindow];
    const float* yrows[kSsimWindow];
    for (int r = r0; r < r1; ++r) {
      convert(r + 2 * kRadius);
      for (int i = 0; i < kSsimWindow; ++i) {
        const size_t slot = static_cast<size_t>((r + i) % kSsimWindow) * w;
        xrows[i] = ring_x.data() + slot;
        yrows[i] = ring_y.data() + slot;
      }
      SsimRow(xrows, yrows, width, g.data(), c1, c2, scratch.data(),
              &ssim_rows[static_cast<size_t>(r)], &cs_rows[static_cast<size_t>(r)]);
    }
  };
  if (pool != nullptr && pool->num_threads() > 1) {
    ParallelFor(*pool, 0, tasks, band);
  } else {
    for (int64_t t = 0; t < tasks; ++t) band(t);
  }
  // Row order, whatever the thread count.
  SsimTerms out;
  for (int r = 0; r < rows; ++r) {
    out.ssim += ssim_rows[static_cast<size_t>(r)];
    out.cs += cs_rows[static_cast<size_t>(r)];
  }
  const double count = static_cast<double>(rows) * static_cast<double>(cols);
  out.ssim /= count;
  out.cs /= count;
  return out;
}

void CheckPair(const cv::Mat& a, const cv::Mat& b, double data_range, int min_side,
               const char* what) {
  if (a.empty() || b.empty()) throw Error(std::string(what) + " of an empty image");
  if (a.size() != b.size() || a.channels() != b.channels()) {
    throw Error(std::string(what) + " needs images of one size and channel count, got " +
                    std::to_string(a.cols) + "x" + std::to_string(a.rows) + "x" +
                    std::to_string(a.channels()) + " and " + std::to_string(b.cols) + "x" +
                    std::to_string(b.rows) + "x" + std::to_string(b.channels()),
                {}, "compare images of the same size (crop or resize them first)");
  }
  if (a.depth() != b.depth()) {
    throw Error(std::string(what) + " needs images of one pixel type", {},
                "convert both images to the same bit depth");
  }
  const int d = a.depth();
  if (d != CV_8U && d != CV_16U && d != CV_32F && d != CV_64F) {
    throw Error(std::string(what) + " supports 8-bit, 16-bit, float and double images");
  }
  if (a.channels() > 4) throw Error(std::string(what) + " supports 1 to 4 channels");
  if (!(data_range > 0.0) || !std::isfinite(data_range)) {
    throw Error("data range must be > 0, got " + std::to_string(data_range), {},
                "give the span of possible pixel values: 1 for float images, 255 for 8-bit");
  }
  if (std::min(a.rows, a.cols) < min_side) {
    throw Error(std::string(what) + " needs images of at least " + std::to_string(min_side) + "x" +
                    std::to_string(min_side) + " pixels, got " + std::to_string(a.cols) + "x" +
                    std::to_string(a.rows),
                {}, "compare larger images");
  }
}

// Channel `ch` of `m` as float, scaled to [0, 1] by the data range and
// centred on 0 (x / R - 0.5).
cv::Mat Prepare(const cv::Mat& m, int ch, double data_range) {
  cv::Mat out(m.size(), CV_32FC1);
  ConvertRows(m, ch, static_cast<float>(1.0 / data_range), -0.5f, 0, m.rows, out.ptr<float>(0));
  return out;
}

// 2 x 2 average, odd last row / column dropped.
cv::Mat Halve(const cv::Mat& m) {
  cv::Mat out(m.rows / 2, m.cols / 2, CV_32FC1);
  for (int r = 0; r < out.rows; ++r) {
    const float* p0 = m.ptr<float>(2 * r);
    const float* p1 = m.ptr<float>(2 * r + 1);
    float* o = out.ptr<float>(r);
    for (int c = 0; c < out.cols; ++c) {
      o[c] = 0.25f * ((p0[2 * c] + p0[2 * c + 1]) + (p1[2 * c] + p1[2 * c + 1]));
    }
  }
  return out;
}

}  // namespace

SsimTerms SsimChannel(const cv::Mat& a, const cv::Mat& b, double data_range, ThreadPool* pool) {
  CheckPair(a, b, data_range, kSsimWindow, "SSIM");
  if (a.channels() != 1) throw Error("SsimChannel takes one channel");
  return Terms(a, b, 0, static_cast<float>(1.0 / data_range), -0.5f, pool);
}

double Ssim(const cv::Mat& a, const cv::Mat& b, double data_range, ThreadPool* pool) {
  CheckPair(a, b, data_range, kSsimWindow, "SSIM");
  double sum = 0.0;
  for (int ch = 0; ch < a.channels(); ++ch) {
    sum += Terms(a, b, ch, static_cast<float>(1.0 / data_range), -0.5f, pool).ssim;
  }
  return sum / a.channels();
}

double MsSsim(const cv::Mat& a, const cv::Mat& b, double data_range, ThreadPool* pool) {
  static constexpr double kWeights[] = {0.0448, 0.2856, 0.3001, 0.2363, 0.1333};
  constexpr int kScales = 5;
  CheckPair(a, b, data_range, kSsimWindow << (kScales - 1), "MS-SSIM");
  double sum = 0.0;
  for (int ch = 0; ch < a.channels(); ++ch) {
    cv::Mat x = Prepare(a, ch, data_range), y = Prepare(b, ch, data_range);
    double value = 1.0;
    for (int s = 0; s < kScales; ++s) {
      const SsimTerms t = Terms(x, y, 0, 1.0f, 0.0f, pool);
      const double term = s + 1 < kScales ? t.cs : t.ssim;
      value *= std::pow(std::max(term, 0.0), kWeights[s]);
      if (s + 1 < kScales) {
        x = Halve(x);
        y = Halve(y);
      }
    }
    sum += value;
  }
  return sum / a.channels();
}

double MaskedSsim(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask, double data_range) {
  CheckPair(a, b, data_range, 1, "masked SSIM");
  if (a.channels() != 1) throw Error("masked SSIM takes one channel", {}, "compare grey images");
  if (mask.type() != CV_8UC1 || mask.size() != a.size()) {
    throw Error("masked SSIM needs an 8-bit one-channel mask of the images' size", {},
                "resize the mask with the images");
  }
  const double count = cv::countNonZero(mask);
  if (count == 0) throw Error("masked SSIM of an empty mask", {}, "give a mask with pixels set");
  const cv::Mat x = Prepare(a, 0, data_range), y = Prepare(b, 0, data_range);
  const cv::Size window(kSsimWindow, kSsimWindow);
  const auto blur = [&](const cv::Mat& m) {
    cv::Mat out;
    cv::GaussianBlur(m, out, window, kSigma, kSigma, cv::BORDER_REFLECT_101);
    return out;
  };
  const cv::Mat mx = blur(x), my = blur(y);
  const cv::Mat vx = blur(x.mul(x)) - mx.mul(mx), vy = blur(y.mul(y)) - my.mul(my);
  const cv::Mat vxy = blur(x.mul(y)) - mx.mul(my);
  const double c1 = kK1 * kK1, c2 = kK2 * kK2;
  double sum = 0.0;
  for (int r = 0; r < a.rows; ++r) {
    const uint8_t* m = mask.ptr<uint8_t>(r);
    for (int c = 0; c < a.cols; ++c) {
      if (m[c] == 0) continue;
      const double ux = mx.at<float>(r, c) + 0.5, uy = my.at<float>(r, c) + 0.5;
      sum += (2.0 * ux * uy + c1) * (2.0 * vxy.at<float>(r, c) + c2) /
             ((ux * ux + uy * uy + c1) * (vx.at<float>(r, c) + vy.at<float>(r, c) + c2));
    }
  }
  return sum / count;
}

double Psnr(const cv::Mat& a, const cv::Mat& b, double data_range) {
  CheckPair(a, b, data_range, 1, "PSNR");
  cv::Mat da, db;
  a.convertTo(da, CV_64F);
  b.convertTo(db, CV_64F);
  const double sse = cv::norm(da, db, cv::NORM_L2SQR);
  const double mse = sse / (static_cast<double>(a.total()) * a.channels());
  if (mse == 0.0) return std::numeric_limits<double>::infinity();
  return 10.0 * std::log10(data_range * data_range / mse);
}

}  // namespace flawforge::metrics
