#include "flawforge/design/cnr.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

namespace flawforge::design {
namespace {

// A 64² map: noise of sd `sigma` (fixed seed), a plane trend, and a disc of
// radius 6 px at the centre raised by `step`, as one channel.
cv::Mat NoisyDisc(double step, double sigma, double trend_per_px, cv::Mat* disc) {
  cv::Mat map(64, 64, CV_32FC1);
  cv::RNG rng(12345);
  rng.fill(map, cv::RNG::NORMAL, 0.0, sigma);
  *disc = cv::Mat::zeros(64, 64, CV_8UC1);
  cv::circle(*disc, {32, 32}, 6, cv::Scalar(255), -1);
  for (int y = 0; y < 64; ++y) {
    for (int x = 0; x < 64; ++x) {
      map.at<float>(y, x) += static_cast<float>(0.5 + trend_per_px * (x + 0.5 * y));
    }
  }
  cv::Mat raised = map + cv::Scalar::all(step);
  raised.copyTo(map, *disc);
  return map;
}

TEST(Cnr, PureNoiseScoresNearZeroAndAStepItsRatioToTheNoise) {
  const CnrOptions options;
  cv::Mat disc;
  const cv::Mat noise = NoisyDisc(0.0, 0.01, 0.0, &disc);
  const cv::Mat allowed = disc == 0;
  const cv::Mat ring = IntactRing(disc, allowed, options);
  EXPECT_LT(DefectCnr({noise}, disc, ring, options), 0.5);
  const cv::Mat step = NoisyDisc(0.05, 0.01, 0.0, &disc);
  EXPECT_NEAR(DefectCnr({step}, disc, ring, options), 5.0, 0.6);
}

TEST(Cnr, APlaneTrendIsNeitherContrastNorNoise) {
  const CnrOptions options;
  cv::Mat disc;
  const cv::Mat flat = NoisyDisc(0.05, 0.01, 0.0, &disc);
  const cv::Mat tilted = NoisyDisc(0.05, 0.01, 0.02, &disc);
  const cv::Mat ring = IntactRing(disc, disc == 0, options);
  EXPECT_NEAR(DefectCnr({tilted}, disc, ring, options), DefectCnr({flat}, disc, ring, options),
              1e-3);
}

TEST(Cnr, TheRingLiesOutsideTheDefectAndOnAllowedPixels) {
  CnrOptions options;
  cv::Mat disc = cv::Mat::zeros(64, 64, CV_8UC1);
  cv::circle(disc, {32, 32}, 6, cv::Scalar(255), -1);
  cv::Mat allowed = disc == 0;
  allowed.colRange(0, 32).setTo(0);  // only the right half counts
  const cv::Mat ring = IntactRing(disc, allowed, options);
  EXPECT_EQ(cv::countNonZero(ring & disc), 0);
  EXPECT_EQ(cv::countNonZero(ring.colRange(0, 32)), 0);
  EXPECT_GT(cv::countNonZero(ring), 50);
  // Too few ring pixels: no score.
  options.min_ring_pixels = 100000;
  cv::Mat map(64, 64, CV_32FC1, cv::Scalar(0.5));
  EXPECT_LT(DefectCnr({map}, disc, ring, options), 0.0);
}

TEST(Cnr, ASymmetricBrightDarkDefectScoresThoughItsMeanIsTheRings) {
  const CnrOptions options;
  cv::Mat disc;
  cv::Mat map = NoisyDisc(0.0, 0.01, 0.0, &disc);
  // The left half of the disc brighter, the right half darker by as much.
  for (int y = 0; y < 64; ++y) {
    for (int x = 0; x < 64; ++x) {
      if (disc.at<uint8_t>(y, x) != 0) map.at<float>(y, x) += x < 32 ? 0.05f : -0.05f;
    }
  }
  const cv::Mat ring = IntactRing(disc, disc == 0, options);
  EXPECT_GT(DefectCnr({map}, disc, ring, options), 4.0);
}

}  // namespace
}  // namespace flawforge::design
