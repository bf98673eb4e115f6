#include "flawforge/ps/curvature.h"

#include <gtest/gtest.h>

#include <cmath>

#include "flawforge/ps/integrate.h"
#include "flawforge/ps/ps_testing.h"

namespace flawforge::ps {
namespace {

// Height (um) of a sphere of radius r_um seen from above, pixel size d_um.
cv::Mat SphereHeight(int size, double r_um, double d_um, cv::Mat* mask) {
  cv::Mat z = cv::Mat::zeros(size, size, CV_32FC1);
  *mask = cv::Mat::zeros(size, size, CV_8UC1);
  for (int r = 0; r < size; ++r) {
    for (int c = 0; c < size; ++c) {
      const double x = (c + 0.5 - size / 2.0) * d_um, y = (r + 0.5 - size / 2.0) * d_um;
      const double rr = x * x + y * y;
      if (rr >= 0.81 * r_um * r_um) continue;
      z.at<float>(r, c) = static_cast<float>(std::sqrt(r_um * r_um - rr));
      mask->at<uint8_t>(r, c) = 255;
    }
  }
  return z;
}

TEST(Curvature, SphereHasMeanOneOverRAndGaussOneOverRSquared) {
  const double r_um = 500.0, d_um = 5.0;  // 100 px radius
  cv::Mat mask;
  const cv::Mat z = SphereHeight(220, r_um, d_um, &mask);
  CurvatureOptions opt;
  opt.pixel_size = d_um;
  const CurvatureMaps k = ComputeCurvature(z, mask, opt);
  // Interior: within 0.7 R of the centre.
  cv::Mat interior = cv::Mat::zeros(z.size(), CV_8UC1);
  for (int r = 0; r < z.rows; ++r) {
    for (int c = 0; c < z.cols; ++c) {
      const double x = c + 0.5 - 110, y = r + 0.5 - 110;
      if (x * x + y * y < 70.0 * 70.0) interior.at<uint8_t>(r, c) = 255;
    }
  }
  const double h = cv::mean(k.mean, interior)[0], g = cv::mean(k.gauss, interior)[0];
  std::printf("sphere R=%.0f um: mean curvature %.6g (1/R %.6g), Gauss %.6g (1/R^2 %.6g)\n", r_um,
              h, 1 / r_um, g, 1 / (r_um * r_um));
  EXPECT_NEAR(h * r_um, 1.0, 0.01);
  EXPECT_NEAR(g * r_um * r_um, 1.0, 0.02);
  double min_h = 0, max_h = 0;
  cv::minMaxLoc(k.mean, &min_h, &max_h, nullptr, nullptr, interior);
  EXPECT_GT(min_h * r_um, 0.97);
  EXPECT_LT(max_h * r_um, 1.03);
  // A dent (the sphere upside down) has negative mean curvature, same Gauss.
  const CurvatureMaps dent = ComputeCurvature(-z, mask, opt);
  EXPECT_NEAR(cv::mean(dent.mean, interior)[0] * r_um, -1.0, 0.01);
  EXPECT_NEAR(cv::mean(dent.gauss, interior)[0] * r_um * r_um, 1.0, 0.02);
}

TEST(Curvature, FromIntegratedNormals) {
  // The full chain: sphere normals -> height (um) -> curvature.
  cv::Mat mask;
  const cv::Mat n = testing::SphereNormals(200, 95.0, &mask);
  IntegrateOptions io;
  io.pixel_size_um = 2.0;
  const cv::Mat z = HeightFromNormals(n, mask, io);
  CurvatureOptions opt;
  opt.pixel_size = 2.0;
  const CurvatureMaps k = ComputeCurvature(z, mask, opt);
  cv::Mat interior = cv::Mat::zeros(z.size(), CV_8UC1);
  for (int r = 0; r < z.rows; ++r) {
    for (int c = 0; c < z.cols; ++c) {
      const double x = c + 0.5 - 100, y = r + 0.5 - 100;
      if (x * x + y * y < 50.0 * 50.0) interior.at<uint8_t>(r, c) = 255;
    }
  }
  const double r_um = 95.0 * 2.0;
  const double h = cv::mean(k.mean, interior)[0] * r_um;
  const double g = cv::mean(k.gauss, interior)[0] * r_um * r_um;
  std::printf("integrated sphere: mean curvature * R = %.4f, Gauss * R^2 = %.4f\n", h, g);
  EXPECT_NEAR(h, 1.0, 0.05);
  EXPECT_NEAR(g, 1.0, 0.1);
}

TEST(Curvature, IrregularityShowsADentAndIgnoresATilt) {
  const int size = 96;
  cv::Mat z(size, size, CV_32FC1), dent = cv::Mat::zeros(size, size, CV_32FC1);
  for (int r = 0; r < size; ++r) {
    for (int c = 0; c < size; ++c) {
      const double dx = c - 48, dy = r - 48;
      const double d = -20.0 * std::exp(-(dx * dx + dy * dy) / (2 * 2.0 * 2.0));
      dent.at<float>(r, c) = static_cast<float>(d);
      z.at<float>(r, c) = static_cast<float>(0.5 * c - 0.25 * r + d);
    }
  }
  const cv::Mat irr = LocalIrregularity(z, {}, 8.0);
  // The 20 um dent keeps most of its depth; the tilt vanishes away from it.
  EXPECT_LT(irr.at<float>(48, 48), -15.0f);
  EXPECT_NEAR(irr.at<float>(20, 20), 0.0f, 0.05f);
  EXPECT_NEAR(irr.at<float>(70, 75), 0.0f, 0.05f);
}

}  // namespace
}  // namespace flawforge::ps
