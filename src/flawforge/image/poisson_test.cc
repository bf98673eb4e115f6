#include "flawforge/image/poisson.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "flawforge/util/error.h"

namespace flawforge::image {
namespace {

cv::Mat Disc(cv::Size size, cv::Point centre, int radius) {
  cv::Mat m = cv::Mat::zeros(size, CV_8UC1);
  cv::circle(m, centre, radius, cv::Scalar(255), cv::FILLED);
  return m;
}

// A source that differs from the destination by a constant: the clone is the
// destination itself (the offset is the harmonic field, the gradients agree).
TEST(PoissonClone, ConstantOffsetVanishes) {
  cv::Mat dst(40, 50, CV_32FC1);
  for (int y = 0; y < dst.rows; ++y) {
    for (int x = 0; x < dst.cols; ++x) dst.at<float>(y, x) = 0.3f + 0.004f * x + 0.002f * y;
  }
  const cv::Mat src = dst + 0.25;
  const cv::Mat out = PoissonClone(src, dst, Disc(dst.size(), {25, 20}, 12));
  EXPECT_LT(cv::norm(out, dst, cv::NORM_INF), 1e-4);
}

// A dark spot moved onto a brighter, shaded surface keeps its contrast (the
// step from its rim to its centre) and takes the surface's level at its rim.
TEST(PoissonClone, KeepsTheSourcesGradientsAndMeetsTheBorder) {
  const cv::Size size(60, 60);
  cv::Mat src(size, CV_32FC1, cv::Scalar(0.2f));
  cv::circle(src, {30, 30}, 6, cv::Scalar(0.05f), cv::FILLED);
  cv::Mat dst(size, CV_32FC1);
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) dst.at<float>(y, x) = 0.5f + 0.003f * x;
  }
  const cv::Mat region = Disc(size, {30, 30}, 14);
  const cv::Mat out = PoissonClone(src, dst, region);
  // Outside the region: the destination, untouched.
  cv::Mat diff;
  cv::absdiff(out, dst, diff);
  double outside = 0.0;
  cv::minMaxLoc(diff, nullptr, &outside, nullptr, nullptr, region == 0);
  EXPECT_EQ(outside, 0.0);
  // Just inside the rim: the destination's level (no step at the seam).
  EXPECT_NEAR(out.at<float>(30, 17), dst.at<float>(30, 17), 0.01);
  EXPECT_NEAR(out.at<float>(30, 43), dst.at<float>(30, 43), 0.01);
  // The spot: 0.15 darker than around it, as in the source.
  const double around = 0.5 * (out.at<float>(30, 22) + out.at<float>(30, 38));
  EXPECT_NEAR(around - out.at<float>(30, 30), 0.15, 0.01);
}

// Colour images are solved per channel; the border of the image is free (a
// region that reaches it meets the destination only where it has neighbours).
TEST(PoissonClone, ColourAndImageBorder) {
  const cv::Size size(30, 20);
  cv::Mat dst(size, CV_32FC3, cv::Scalar(0.2f, 0.4f, 0.6f));
  cv::Mat src(size, CV_32FC3, cv::Scalar(0.5f, 0.5f, 0.5f));
  cv::Mat region = cv::Mat::zeros(size, CV_8UC1);
  region(cv::Rect(0, 0, 10, 20)).setTo(255);  // a band along the left border
  const cv::Mat out = PoissonClone(src, dst, region);
  EXPECT_LT(cv::norm(out, dst, cv::NORM_INF), 1e-4);
}

// A region with no outside neighbour (the whole image) keeps the source.
TEST(PoissonClone, RegionWithoutBorderKeepsTheSource) {
  cv::Mat src(8, 8, CV_32FC1, cv::Scalar(0.7f));
  src.at<float>(3, 3) = 0.1f;
  const cv::Mat dst(8, 8, CV_32FC1, cv::Scalar(0.2f));
  const cv::Mat region(8, 8, CV_8UC1, cv::Scalar(255));
  EXPECT_LT(cv::norm(PoissonClone(src, dst, region), src, cv::NORM_INF), 1e-4);
}

TEST(PoissonClone, RejectsMismatchedInputs) {
  const cv::Mat a(8, 8, CV_32FC1, cv::Scalar(0.5f));
  const cv::Mat b(8, 9, CV_32FC1, cv::Scalar(0.5f));
  const cv::Mat region(8, 8, CV_8UC1, cv::Scalar(255));
  EXPECT_THROW(PoissonClone(a, b, region), InternalError);
  const cv::Mat bytes(8, 8, CV_8UC1, cv::Scalar(5));
  EXPECT_THROW(PoissonClone(bytes, bytes, region), InternalError);
}

}  // namespace
}  // namespace flawforge::image
