#include "flawforge/ps/curvature.h"

#include <opencv2/imgproc.hpp>

#include "flawforge/util/error.h"

namespace flawforge::ps {

void CurvatureOptions::Check() const {
  FF_CHECK_OPTION(pixel_size >= 0.0, "pixel_size", "give the pixel size, or 0 for 1");
  FF_CHECK_OPTION(smoothing_sigma_px >= 0.0, "smoothing_sigma_px", "use 0 (off) or a sigma > 0");
}

CurvatureMaps ComputeCurvature(const cv::Mat& height, const cv::Mat& mask,
                               const CurvatureOptions& options) {
  options.Check();
  FF_CHECK_MSG(height.type() == CV_32FC1, "height must be CV_32FC1");
  FF_CHECK(mask.empty() || (mask.type() == CV_8UC1 && mask.size() == height.size()));
  cv::Mat z;
  height.convertTo(z, CV_64F);
  if (options.smoothing_sigma_px > 0.0) {
    cv::GaussianBlur(z, z, cv::Size(), options.smoothing_sigma_px, options.smoothing_sigma_px,
                     cv::BORDER_REPLICATE);
  }
  const double d = options.pixel_size > 0.0 ? options.pixel_size : 1.0;
  const int h = z.rows, w = z.cols;
  CurvatureMaps out{cv::Mat::zeros(h, w, CV_32FC1), cv::Mat::zeros(h, w, CV_32FC1)};
  // The mask eroded by one pixel: where the whole 3x3 stencil is inside.
  cv::Mat inner;
  if (!mask.empty())
    cv::erode(mask, inner, cv::Mat(), cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, 0);
  for (int r = 1; r + 1 < h; ++r) {
    const double* up = z.ptr<double>(r - 1);
    const double* mid = z.ptr<double>(r);
    const double* dn = z.ptr<double>(r + 1);
    const uint8_t* m = inner.empty() ? nullptr : inner.ptr<uint8_t>(r);
    float* hm = out.mean.ptr<float>(r);
    float* km = out.gauss.ptr<float>(r);
    for (int c = 1; c + 1 < w; ++c) {
      if (m != nullptr && m[c] == 0) continue;
      // x along columns, y up (against rows): d/dy = -d/drow.
      const double zx = (mid[c + 1] - mid[c - 1]) / (2 * d);
      const double zy = -(dn[c] - up[c]) / (2 * d);
      const double zxx = (mid[c + 1] - 2 * mid[c] + mid[c - 1]) / (d * d);
      const double zyy = (dn[c] - 2 * mid[c] + up[c]) / (d * d);
      const double zxy = -(dn[c + 1] - dn[c - 1] - up[c + 1] + up[c - 1]) / (4 * d * d);
      const double g = 1.0 + zx * zx + zy * zy;
      const double mean =
          ((1 + zx * zx) * zyy - 2 * zx * zy * zxy + (1 + zy * zy) * zxx) / (2 * g * std::sqrt(g));
      hm[c] = static_cast<float>(-mean);
      km[c] = static_cast<float>((zxx * zyy - zxy * zxy) / (g * g));
    }
  }
  return out;
}

cv::Mat LocalIrregularity(const cv::Mat& height, const cv::Mat& mask, double sigma_px) {
  FF_CHECK_MSG(height.type() == CV_32FC1, "height must be CV_32FC1");
  FF_CHECK(mask.empty() || (mask.type() == CV_8UC1 && mask.size() == height.size()));
  if (!(sigma_px > 0.0)) {
    throw Error("the irregularity smoothing sigma must be > 0 pixels", {},
                "give a sigma of a few pixels, larger than the defects to show");
  }
  cv::Mat weight = mask.empty() ? cv::Mat(height.size(), CV_32FC1, cv::Scalar(1.0f))
                                : cv::Mat(height.size(), CV_32FC1, cv::Scalar(0.0f));
  if (!mask.empty()) weight.setTo(1.0f, mask);
  cv::Mat weighted = height.mul(weight), trend, norm;
  cv::GaussianBlur(weighted, trend, cv::Size(), sigma_px, sigma_px, cv::BORDER_REFLECT);
  cv::GaussianBlur(weight, norm, cv::Size(), sigma_px, sigma_px, cv::BORDER_REFLECT);
  cv::Mat out = cv::Mat::zeros(height.size(), CV_32FC1);
  for (int r = 0; r < height.rows; ++r) {
    const float* z = height.ptr<float>(r);
    const float* t = trend.ptr<float>(r);
    const float* n = norm.ptr<float>(r);
    const float* wgt = weight.ptr<float>(r);
    float* o = out.ptr<float>(r);
    for (int c = 0; c < height.cols; ++c) {
      if (wgt[c] > 0.0f && n[c] > 1e-6f) o[c] = z[c] - t[c] / n[c];
    }
  }
  return out;
}

}  // namespace flawforge::ps
