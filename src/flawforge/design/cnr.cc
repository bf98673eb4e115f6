#include "flawforge/design/cnr.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "flawforge/util/error.h"

namespace flawforge::design {

void CnrOptions::Check() const {
  FF_CHECK_OPTION(gap_px >= 0, "gap_px", "use 0 or more pixels");
  FF_CHECK_OPTION(ring_width_radii > 0.0, "ring_width_radii", "use a positive width");
  FF_CHECK_OPTION(min_ring_px >= 1 && max_ring_px >= min_ring_px, "min_ring_px",
                  "use 1 <= min_ring_px <= max_ring_px");
  FF_CHECK_OPTION(min_ring_pixels >= 4, "min_ring_pixels", "use at least 4 (a plane is fitted)");
  FF_CHECK_OPTION(min_defect_pixels >= 1, "min_defect_pixels", "use at least 1");
  FF_CHECK_OPTION(min_noise_variance >= 0.0, "min_noise_variance", "use 0 or more");
}

cv::Mat IntactRing(const cv::Mat& defect, const cv::Mat& allowed, const CnrOptions& options) {
  FF_CHECK(defect.type() == CV_8UC1 && allowed.type() == CV_8UC1 &&
           defect.size() == allowed.size());
  const double area = cv::countNonZero(defect);
  const double radius = std::sqrt(area / M_PI);
  const double width =
      std::clamp(options.ring_width_radii * radius, static_cast<double>(options.min_ring_px),
                 static_cast<double>(options.max_ring_px));
  // Distance of every pixel to the nearest defect pixel.
  cv::Mat outside = defect == 0;
  cv::Mat distance;
  cv::distanceTransform(outside, distance, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  const double lo = options.gap_px, hi = options.gap_px + width;
  cv::Mat ring = (distance > lo) & (distance <= hi);
  ring &= allowed != 0;
  return ring;
}

double DefectCnr(const std::vector<cv::Mat>& channels, const cv::Mat& defect, const cv::Mat& ring,
                 const CnrOptions& options) {
  FF_CHECK(!channels.empty());
  std::vector<cv::Point> d_pts, r_pts;
  cv::findNonZero(defect, d_pts);
  cv::findNonZero(ring, r_pts);
  if (static_cast<int>(d_pts.size()) < options.min_defect_pixels ||
      static_cast<int>(r_pts.size()) < options.min_ring_pixels) {
    return -1.0;
  }
  // Coordinates about the defect's centroid keep the plane fit well conditioned.
  double cx = 0.0, cy = 0.0;
  for (const cv::Point& p : d_pts) {
    cx += p.x;
    cy += p.y;
  }
  cx /= static_cast<double>(d_pts.size());
  cy /= static_cast<double>(d_pts.size());
  Eigen::MatrixXd a(static_cast<Eigen::Index>(r_pts.size()), 3);
  for (size_t i = 0; i < r_pts.size(); ++i) {
    const auto row = static_cast<Eigen::Index>(i);
    a(row, 0) = 1.0;
    a(row, 1) = r_pts[i].x - cx;
    a(row, 2) = r_pts[i].y - cy;
  }
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(a);
  double noise = 0.0, signal = 0.0;
  for (const cv::Mat& c : channels) {
    FF_CHECK(c.type() == CV_32FC1 && c.size() == defect.size());
    Eigen::VectorXd b(a.rows());
    for (size_t i = 0; i < r_pts.size(); ++i) {
      b(static_cast<Eigen::Index>(i)) = c.at<float>(r_pts[i]);
    }
    const Eigen::Vector3d plane = qr.solve(b);
    noise += std::max(options.min_noise_variance,
                      (a * plane - b).squaredNorm() / static_cast<double>(a.rows() - 3));
    double s = 0.0;
    for (const cv::Point& p : d_pts) {
      const double r = c.at<float>(p) - (plane[0] + plane[1] * (p.x - cx) + plane[2] * (p.y - cy));
      s += r * r;
    }
    signal += s / static_cast<double>(d_pts.size());
  }
  const double excess = std::max(0.0, signal - noise);
  constexpr double kNoiseFree = 1e6;
  if (noise <= 0.0) return excess > 0.0 ? kNoiseFree : 0.0;
  return std::min(kNoiseFree, std::sqrt(excess / noise));
}

}  // namespace flawforge::design
