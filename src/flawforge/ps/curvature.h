// Differential maps of a height field: mean and Gaussian curvature, and the
// local irregularity (height minus its smooth trend) where dents stand out.
#pragma once

#include <opencv2/core.hpp>

namespace flawforge::ps {

// Mean and Gaussian curvature of a height field.
struct CurvatureMaps {
  // CV_32FC1 mean curvature H, in 1 / (height unit); positive where the surface
  // bulges toward the camera (a sphere seen from outside: +1/R), negative in dents.
  cv::Mat mean;
  // CV_32FC1 Gaussian curvature K, in 1 / (height unit)^2 (a sphere: +1/R^2).
  cv::Mat gauss;
};

// Options of the curvature maps.
struct CurvatureOptions {
  // Pixel size in the height's unit (micrometres when heights are); 0 means 1.
  double pixel_size = 0.0;
  // Gaussian smoothing of the height before differentiation, in pixels (0: none).
  double smoothing_sigma_px = 0.0;

  // Throws flawforge::Error naming the first invalid field.
  void Check() const;
};

// Curvature of the graph z(x, y) (CV_32FC1) from central second differences,
// with H = ((1 + zx^2) zyy - 2 zx zy zxy + (1 + zy^2) zxx) / (2 (1 + |grad z|^2)^1.5)
// negated so that a bump is positive, and K = (zxx zyy - zxy^2) / (1 + |grad z|^2)^2.
// Pixels whose 3x3 neighbourhood leaves `mask` (CV_8UC1; empty = all) or the
// image are 0.
CurvatureMaps ComputeCurvature(const cv::Mat& height, const cv::Mat& mask,
                               const CurvatureOptions& options);

// Local irregularity: height minus its Gaussian-smoothed version (sigma in
// pixels), in the height's unit. The smoothing is normalised by the smoothed
// mask, so the mask border does not pull the trend toward the outside; 0
// outside the mask.
cv::Mat LocalIrregularity(const cv::Mat& height, const cv::Mat& mask, double sigma_px);

}  // namespace flawforge::ps
