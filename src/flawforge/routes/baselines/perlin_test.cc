#include "flawforge/routes/baselines/perlin.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

namespace flawforge::baselines {
namespace {

constexpr double kPi = 3.14159265358979323846;

bool BitIdentical(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int y = 0; y < a.rows; ++y) {
    if (std::memcmp(a.ptr(y), b.ptr(y), a.cols * a.elemSize()) != 0) return false;
  }
  return true;
}

TEST(Perlin, ZeroAtLatticePoints) {
  const Rng rng(3, 0, Stream::kBaseline);
  // 4 x 2 cells of 64 x 64 pixels.
  const cv::Mat n = PerlinNoise({256, 128}, 4, 2, 0.0, rng);
  ASSERT_EQ(n.type(), CV_32FC1);
  int checked = 0;
  for (int j = 0; j < 2; ++j) {
    for (int i = 0; i < 4; ++i) {
      EXPECT_EQ(n.at<float>(64 * j, 64 * i), 0.0f) << i << "," << j;
      ++checked;
    }
  }
  EXPECT_EQ(checked, 8);
  // ...and not zero in between.
  EXPECT_NE(n.at<float>(32, 32), 0.0f);
}

TEST(Perlin, SlopeAtLatticePointIsTheGradient) {
  const Rng rng(5, 1, Stream::kBaseline);
  const cv::Mat n = PerlinNoise({256, 256}, 4, 4, 0.0, rng);
  // One pixel right of / below lattice point (1, 2) is 1/64 cell away; the
  // fades are ~0 there, so the value is sqrt(2) g . d.
  const cv::Vec2f g = PerlinGradient(rng, 1, 2);
  EXPECT_NEAR(std::hypot(g[0], g[1]), 1.0, 1e-6);
  EXPECT_NEAR(n.at<float>(128, 65), std::sqrt(2.0) * g[0] / 64.0, 1e-4);
  EXPECT_NEAR(n.at<float>(129, 64), std::sqrt(2.0) * g[1] / 64.0, 1e-4);
}

TEST(Perlin, RangeAndMoments) {
  double sum = 0, sum2 = 0, max_abs = 0;
  int64_t count = 0;
  for (int k = 0; k < 20; ++k) {
    const Rng rng(11, static_cast<uint64_t>(k), Stream::kBaseline);
    const double angle = k % 2 == 0 ? 0.0 : 0.3 * k;
    const cv::Mat n = PerlinNoise({200, 160}, 8, 4, angle, rng);
    for (int y = 0; y < n.rows; ++y) {
      for (int x = 0; x < n.cols; ++x) {
        const double v = n.at<float>(y, x);
        ASSERT_TRUE(std::isfinite(v));
        sum += v;
        sum2 += v * v;
        max_abs = std::max(max_abs, std::abs(v));
        ++count;
      }
    }
  }
  const double mean = sum / count;
  const double std = std::sqrt(sum2 / count - mean * mean);
  // 2-D gradient noise with unit gradients stays within sqrt(2)/2, so the
  // sqrt(2)-scaled noise stays within 1; it reaches well past half of that.
  EXPECT_LE(max_abs, 1.0 + 1e-5);
  EXPECT_GT(max_abs, 0.6);
  EXPECT_LT(std::abs(mean), 0.05);
  EXPECT_GT(std, 0.15);
  EXPECT_LT(std, 0.5);
}

TEST(Perlin, Deterministic) {
  const Rng rng(1, 2, Stream::kBaseline);
  PerlinScratch scratch;
  cv::Mat a, b;
  PerlinNoise({123, 77}, 8, 2, 0.7, rng, &a, &scratch);
  PerlinNoise({123, 77}, 8, 2, 0.7, rng, &b);  // no scratch: same result
  EXPECT_TRUE(BitIdentical(a, b));
  PerlinNoise({123, 77}, 8, 2, 0.0, rng, &a, &scratch);
  PerlinNoise({123, 77}, 8, 2, 0.0, rng, &b, &scratch);
  EXPECT_TRUE(BitIdentical(a, b));
  const cv::Mat other = PerlinNoise({123, 77}, 8, 2, 0.0, Rng(1, 3, Stream::kBaseline));
  EXPECT_FALSE(BitIdentical(a, other));
}

TEST(Perlin, RotationChangesThePattern) {
  const Rng rng(4, 4, Stream::kBaseline);
  const cv::Mat flat = PerlinNoise({128, 128}, 4, 4, 0.0, rng);
  const cv::Mat turned = PerlinNoise({128, 128}, 4, 4, 0.5, rng);
  EXPECT_GT(cv::norm(flat, turned, cv::NORM_INF), 0.1);
}

TEST(Perlin, RotatedPathAgreesWithAxisAlignedPath) {
  const Rng rng(8, 0, Stream::kBaseline);
  const cv::Mat flat = PerlinNoise({96, 64}, 4, 2, 0.0, rng);
  // A tiny angle takes the general (rotated) code path.
  const cv::Mat almost = PerlinNoise({96, 64}, 4, 2, 1e-7, rng);
  EXPECT_LT(cv::norm(flat, almost, cv::NORM_INF), 1e-3);
}

TEST(Perlin, QuarterTurnRotatesAboutTheCentre) {
  const Rng rng(9, 0, Stream::kBaseline);
  const int w = 128;
  const cv::Mat flat = PerlinNoise({w, w}, 4, 4, 0.0, rng);
  const cv::Mat turned = PerlinNoise({w, w}, 4, 4, kPi / 2, rng);
  // Pixel (x, y) samples the unrotated pattern at (y, w - x).
  double worst = 0;
  for (int y = 0; y < w; ++y) {
    for (int x = 1; x < w; ++x) {
      worst = std::max(
          worst, static_cast<double>(std::abs(turned.at<float>(y, x) - flat.at<float>(w - x, y))));
    }
  }
  EXPECT_LT(worst, 1e-4);
}

TEST(Perlin, NonDividingResolutionsAndTinyImages) {
  const Rng rng(2, 0, Stream::kBaseline);
  for (const cv::Size size : {cv::Size(1, 1), cv::Size(3, 17), cv::Size(101, 37)}) {
    for (const double angle : {0.0, 1.0, -2.5}) {
      const cv::Mat n = PerlinNoise(size, 7, 3, angle, rng);
      ASSERT_EQ(n.size(), size);
      EXPECT_LE(cv::norm(n, cv::NORM_INF), 1.0 + 1e-5);
    }
  }
}

}  // namespace
}  // namespace flawforge::baselines
