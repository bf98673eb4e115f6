#include "flawforge/metrics/defect_stats.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>

namespace flawforge::metrics {
namespace {

// A flat grey image with a dark disc of `radius` at (40, 30) and its mask.
void DarkDisc(int radius, float inside, cv::Mat* image, cv::Mat* mask) {
  *image = cv::Mat(60, 80, CV_32FC1, cv::Scalar(0.5f));
  *mask = cv::Mat::zeros(60, 80, CV_8UC1);
  cv::circle(*image, {40, 30}, radius, cv::Scalar(inside), -1);
  cv::circle(*mask, {40, 30}, radius, cv::Scalar(255), -1);
}

TEST(DefectStatsTest, DiscIsRoundDarkAndCrisp) {
  cv::Mat image, mask;
  DarkDisc(6, 0.25f, &image, &mask);
  DefectStatsOptions o;
  o.pixel_size_um = 100;
  const DefectStats s = ComputeDefectStats(image, mask, o);
  EXPECT_NEAR(s.area_px, 113, 6);  // π 6² ≈ 113
  EXPECT_NEAR(s.area_mm2, s.area_px * 0.01, 1e-9);
  EXPECT_NEAR(s.elongation, 1.0, 0.05);
  EXPECT_GT(s.solidity, 0.9);
  ASSERT_TRUE(s.has_ring);
  EXPECT_NEAR(s.contrast, -0.5, 1e-6);
  EXPECT_NEAR(s.darkness_q50, 0.5, 1e-6);
  EXPECT_GT(s.edge_sharpness, 10.0);          // a step edge on a flat background
  EXPECT_NEAR(s.border_position, 1.0, 0.05);  // centre of a 60-px-high image
  EXPECT_TRUE(std::isnan(s.outline_distance_mm));
}

TEST(DefectStatsTest, LineElongationAndOrientationWithYUp) {
  cv::Mat image(100, 100, CV_32FC1, cv::Scalar(0.5f));
  cv::Mat mask = cv::Mat::zeros(100, 100, CV_8UC1);
  // From lower left to upper right in the picture: +45° with y up.
  cv::line(mask, {20, 80}, {80, 20}, cv::Scalar(255), 2);
  const DefectStats s = ComputeDefectStats(image, mask, {});
  EXPECT_GT(s.elongation, 10.0);
  EXPECT_NEAR(s.orientation_deg, 45.0, 2.0);
  EXPECT_NEAR(s.contrast, 0.0, 1e-6);
}

TEST(DefectStatsTest, RingShapedMaskHasLowSolidity) {
  const cv::Mat image(80, 80, CV_32FC1, cv::Scalar(0.5f));
  cv::Mat ring = cv::Mat::zeros(80, 80, CV_8UC1);
  cv::circle(ring, {40, 40}, 30, cv::Scalar(255), 2);
  const DefectStats s = ComputeDefectStats(image, ring, {});
  EXPECT_LT(s.elongation, 1.2);  // round, like a disc
  EXPECT_LT(s.solidity, 0.2);    // but hollow
}

TEST(DefectStatsTest, RingLeavesOtherDefectsOutAndOutlineIsSigned) {
  cv::Mat image, mask;
  DarkDisc(5, 0.25f, &image, &mask);
  // A bright neighbour inside the ring would lift the ring mean.
  cv::Mat other = cv::Mat::zeros(image.size(), CV_8UC1);
  cv::rectangle(image, cv::Rect(47, 25, 6, 10), cv::Scalar(1.0f), -1);
  cv::rectangle(other, cv::Rect(47, 25, 6, 10), cv::Scalar(255), -1);
  cv::Mat fg = cv::Mat::zeros(image.size(), CV_8UC1);
  cv::rectangle(fg, cv::Rect(0, 0, 50, 60), cv::Scalar(255), -1);  // outline at x = 50
  DefectStatsOptions o;
  o.pixel_size_um = 1000;  // 1 mm per pixel
  const DefectStats with = ComputeDefectStats(image, mask, o, other, fg);
  EXPECT_NEAR(with.contrast, -0.5, 1e-6);
  EXPECT_NEAR(with.outline_distance_mm, 9.5, 1.0);
  const DefectStats without = ComputeDefectStats(image, mask, o);
  EXPECT_LT(without.contrast, -0.55);
}

TEST(DefectStatsTest, SplitsRegionsMergesGapsAndDropsSpecks) {
  cv::Mat mask = cv::Mat::zeros(50, 50, CV_8UC1);
  cv::rectangle(mask, cv::Rect(5, 5, 10, 10), cv::Scalar(255), -1);
  // A line broken by a 1-px gap is one region.
  cv::line(mask, {25, 30}, {32, 30}, cv::Scalar(255), 1);
  cv::line(mask, {34, 30}, {45, 30}, cv::Scalar(255), 1);
  mask.at<uint8_t>(45, 5) = 255;  // a speck
  DefectStatsOptions o;
  const std::vector<cv::Mat> regions = SplitDefectRegions(mask, o);
  ASSERT_EQ(regions.size(), 2u);
  EXPECT_EQ(cv::countNonZero(regions[0]), 100);
  EXPECT_EQ(cv::countNonZero(regions[1]), 20);
  const cv::Mat image(50, 50, CV_32FC1, cv::Scalar(0.5f));
  EXPECT_EQ(ComputeMaskStats(image, mask, o).size(), 2u);
}

TEST(DefectStatsTest, NamesMatchValuesAndCropHasItsSize) {
  EXPECT_EQ(DefectStatNames().size(), DefectStatValues(DefectStats{}).size());
  cv::Mat image, mask;
  DarkDisc(4, 0.1f, &image, &mask);
  const cv::Mat crop = DefectCrop(image, mask, 64);
  EXPECT_EQ(crop.size(), cv::Size(64, 64));
  EXPECT_EQ(crop.type(), CV_8UC3);
  cv::Mat c3;
  cv::cvtColor(image, c3, cv::COLOR_GRAY2BGR);
  EXPECT_EQ(DefectCrop(c3, mask, 50).size(), cv::Size(50, 50));
}

}  // namespace
}  // namespace flawforge::metrics
