#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "flawforge/photo/input.h"

namespace flawforge::photo {
namespace {

cv::Mat Make(const std::string& finish, uint64_t index, bool color = false) {
  ProceduralOptions o;
  o.finish = finish;
  o.width = 256;
  o.height = 192;
  o.color = color;
  o.tint_bgr = {0.9, 1.0, 1.1};
  Rng rng(42, index, Stream::kSurface);
  return MakeProceduralSurface(o, rng);
}

// Mean absolute difference of neighbouring pixels along a direction (dx, dy).
double Roughness(const cv::Mat& m, int dx, int dy) {
  double sum = 0;
  int n = 0;
  for (int y = 2; y < m.rows - 2; ++y) {
    for (int x = 2; x < m.cols - 2; ++x) {
      sum += std::abs(m.at<float>(y, x) - m.at<float>(y + dy, x + dx));
      ++n;
    }
  }
  return sum / n;
}

class ProceduralTest : public ::testing::TestWithParam<std::string> {};

TEST_P(ProceduralTest, DeterministicInRangeWithMeanNearBaseLevel) {
  const cv::Mat a = Make(GetParam(), 3), b = Make(GetParam(), 3), c = Make(GetParam(), 4);
  ASSERT_EQ(a.type(), CV_32FC1);
  ASSERT_EQ(a.size(), cv::Size(256, 192));
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(a, c, cv::NORM_L1), 0.0);
  double lo, hi;
  cv::minMaxLoc(a, &lo, &hi);
  EXPECT_GE(lo, 0.0);
  EXPECT_LE(hi, 1.0);
  EXPECT_NEAR(cv::mean(a)[0], 0.45, 0.03);
  cv::Scalar mean, stddev;
  cv::meanStdDev(a, mean, stddev);
  EXPECT_GT(stddev[0], 0.01) << "the finish should have visible texture";
}

TEST_P(ProceduralTest, TextureStrengthZeroIsFlatAndColourUsesTint) {
  ProceduralOptions o;
  o.finish = GetParam();
  o.texture_strength = 0.0;
  Rng rng(1, 0, Stream::kSurface);
  const cv::Mat flat = MakeProceduralSurface(o, rng);
  double lo, hi;
  cv::minMaxLoc(flat, &lo, &hi);
  EXPECT_FLOAT_EQ(static_cast<float>(lo), 0.45f);
  EXPECT_FLOAT_EQ(static_cast<float>(hi), 0.45f);
  const cv::Mat gray = Make(GetParam(), 5), color = Make(GetParam(), 5, true);
  ASSERT_EQ(color.type(), CV_32FC3);
  const cv::Vec3f p = color.at<cv::Vec3f>(10, 10);
  const float g = gray.at<float>(10, 10);
  EXPECT_FLOAT_EQ(p[0], g * 0.9f);
  EXPECT_FLOAT_EQ(p[1], g * 1.0f);
  EXPECT_FLOAT_EQ(p[2], std::min(1.0f, g * 1.1f));
}

INSTANTIATE_TEST_SUITE_P(Finishes, ProceduralTest, ::testing::Values("brushed", "cast", "ground"));

TEST(ProceduralTest, FinishesAreDistinct) {
  const cv::Mat brushed = Make("brushed", 0), cast = Make("cast", 0), ground = Make("ground", 0);
  EXPECT_GT(cv::norm(brushed, cast, cv::NORM_L1) / brushed.total(), 0.01);
  EXPECT_GT(cv::norm(brushed, ground, cv::NORM_L1) / brushed.total(), 0.01);
  EXPECT_GT(cv::norm(cast, ground, cv::NORM_L1) / brushed.total(), 0.01);
}

TEST(ProceduralTest, BrushedVariesMostAcrossTheLay) {
  ProceduralOptions o;
  o.lay_angle_deg = 0.0;  // lay along x: streaks are horizontal
  Rng rng(9, 0, Stream::kSurface);
  const cv::Mat m = MakeProceduralSurface(o, rng);
  EXPECT_GT(Roughness(m, 0, 1), 1.5 * Roughness(m, 1, 0));
  o.lay_angle_deg = 90.0;
  Rng rng2(9, 0, Stream::kSurface);
  const cv::Mat v = MakeProceduralSurface(o, rng2);
  EXPECT_GT(Roughness(v, 1, 0), 1.5 * Roughness(v, 0, 1));
}

TEST(ProceduralTest, CastHasDarkPores) {
  const cv::Mat cast = Make("cast", 1);
  // Pores are small, much darker spots: the darkest pixels of a casting lie
  // far below what the mottling alone reaches.
  double lo;
  cv::minMaxLoc(cast, &lo, nullptr);
  EXPECT_LT(lo, 0.45 * 0.6);
}

}  // namespace
}  // namespace flawforge::photo
