#include "flawforge/routes/surface/shading.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "flawforge/image/value_noise.h"

namespace flawforge::surface {
namespace {

constexpr double kPixelUm = 40.0;

cv::Mat TexturedImage(int channels) {
  cv::Mat gray(96, 96, CV_32FC1, cv::Scalar(0.5));
  image::AddValueNoise(gray, 0.3, 6, 6, 0.2f, Rng(1, 0, Stream::kNoise), 1);
  if (channels == 1) return gray;
  cv::Mat color;
  cv::merge(std::vector<cv::Mat>{gray * 0.9, gray, gray * 1.1}, color);
  return color;
}

// A hemispherical pit of `depth_um` and `radius_px` centred on pixel (cx, cy).
cv::Mat PitDepth(cv::Size size, int cx, int cy, double radius_px, double depth_um) {
  cv::Mat d = cv::Mat::zeros(size, CV_32FC1);
  for (int y = 0; y < size.height; ++y)
    for (int x = 0; x < size.width; ++x) {
      const double r2 = ((x - cx) * (x - cx) + (y - cy) * (y - cy)) / (radius_px * radius_px);
      if (r2 < 1) d.at<float>(y, x) = static_cast<float>(depth_um * std::sqrt(1 - r2));
    }
  return d;
}

bool BitIdentical(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() &&
         std::memcmp(a.data, b.data, a.total() * a.elemSize()) == 0;
}

class ShadingChannels : public ::testing::TestWithParam<int> {};

TEST_P(ShadingChannels, NoDefectLeavesTheImageBitIdentical) {
  const cv::Mat base = TexturedImage(GetParam());
  cv::Mat image = base.clone();
  ShadeDefects(image, cv::Mat::zeros(base.size(), CV_32FC1), kPixelUm, ShadingOptions());
  EXPECT_TRUE(BitIdentical(image, base));
}

TEST_P(ShadingChannels, PixelsOutsideTheDefectAreUntouched) {
  const cv::Mat base = TexturedImage(GetParam());
  cv::Mat image = base.clone();
  const cv::Mat depth = PitDepth(base.size(), 48, 48, 12, 150);
  ShadeDefects(image, depth, kPixelUm, ShadingOptions());
  int changed_inside = 0;
  for (int y = 0; y < base.rows; ++y)
    for (int x = 0; x < base.cols; ++x) {
      const bool same = std::memcmp(image.ptr(y, x), base.ptr(y, x), base.elemSize()) == 0;
      if (depth.at<float>(y, x) == 0) {
        ASSERT_TRUE(same) << x << "," << y;
      } else {
        changed_inside += !same;
      }
    }
  EXPECT_GT(changed_inside, 200);
}

INSTANTIATE_TEST_SUITE_P(Channels, ShadingChannels, ::testing::Values(1, 3));

TEST(ShadingTest, NormalsOfALinearSlope) {
  // Height rises 0.5 µm per µm toward +x: n ∝ (-0.5, 0, 1).
  cv::Mat h(16, 16, CV_32FC1);
  for (int y = 0; y < 16; ++y)
    for (int x = 0; x < 16; ++x) h.at<float>(y, x) = static_cast<float>(0.5 * x * kPixelUm);
  const cv::Vec3f n = HeightNormal(h, 7, 7, kPixelUm);
  const float k = 1.0f / std::sqrt(1.25f);
  EXPECT_NEAR(n[0], -0.5f * k, 1e-5);
  EXPECT_NEAR(n[1], 0.0f, 1e-6);
  EXPECT_NEAR(n[2], k, 1e-5);
  // Border pixels use one-sided differences and agree on a plane.
  const cv::Vec3f e = HeightNormal(h, 0, 15, kPixelUm);
  EXPECT_NEAR(e[0], -0.5f * k, 1e-5);
  // Height rising toward the top of the image (-row) is rising toward +y: n ∝ (0, -0.3, 1).
  for (int y = 0; y < 16; ++y)
    for (int x = 0; x < 16; ++x) h.at<float>(y, x) = static_cast<float>(-0.3 * y * kPixelUm);
  const cv::Vec3f m = HeightNormal(h, 5, 9, kPixelUm);
  const float j = 1.0f / std::sqrt(1.09f);
  EXPECT_NEAR(m[0], 0.0f, 1e-6);
  EXPECT_NEAR(m[1], -0.3f * j, 1e-5);
  EXPECT_NEAR(m[2], j, 1e-5);
}

TEST(ShadingTest, PitLitFromPlusXIsDarkOnTheLightSideAndLitOnTheFarWall) {
  const cv::Mat base(96, 96, CV_32FC1, cv::Scalar(0.5));
  const cv::Mat depth = PitDepth(base.size(), 48, 48, 14, 250);
  ShadingOptions o;
  o.lights = {Light{0.0, 20.0, 1.0}};  // from +x (the right), low
  cv::Mat image = base.clone();
  ShadeDefects(image, depth, kPixelUm, o);
  double toward = 0, away = 0;
  int n_toward = 0, n_away = 0;
  for (int y = 40; y <= 56; ++y)
    for (int x = 34; x <= 62; ++x) {
      if (depth.at<float>(y, x) <= 0 || x == 48) continue;
      if (x > 48)
        toward += image.at<float>(y, x), ++n_toward;
      else
        away += image.at<float>(y, x), ++n_away;
    }
  toward /= n_toward, away /= n_away;
  // The wall on the light's side faces away from it and lies in the rim's
  // shadow; the far wall (toward -x) faces the light.
  EXPECT_LT(toward, 0.5 * 0.5);
  EXPECT_GT(away, 0.5 * 1.2);
  // Mirror the light: the sides swap.
  o.lights = {Light{180.0, 20.0, 1.0}};
  cv::Mat mirrored = base.clone();
  ShadeDefects(mirrored, depth, kPixelUm, o);
  EXPECT_GT(mirrored.at<float>(48, 56), mirrored.at<float>(48, 40));
  EXPECT_LT(image.at<float>(48, 56), image.at<float>(48, 40));
}

TEST(ShadingTest, CastShadowsDependOnElevation) {
  const cv::Mat depth = PitDepth(cv::Size(64, 64), 32, 32, 10, 200);
  const cv::Mat height = -depth;
  // From the pit's floor the rim 10 px (400 µm) away hides a light 15° up
  // (the ray gains only ~107 µm) but not one 80° up.
  EXPECT_EQ(LightVisibility(height, 32, 32, kPixelUm, Light{0.0, 15.0, 1.0}, 0.0), 0.0f);
  EXPECT_EQ(LightVisibility(height, 32, 32, kPixelUm, Light{0.0, 80.0, 1.0}, 0.0), 1.0f);
  // The undamaged surface is never shadowed.
  EXPECT_EQ(LightVisibility(height, 2, 2, kPixelUm, Light{0.0, 1.0, 1.0}, 0.0), 1.0f);
  // Turning shadows off brightens the shadowed floor.
  ShadingOptions o;
  o.lights = {Light{0.0, 15.0, 1.0}};
  cv::Mat with = cv::Mat(64, 64, CV_32FC1, cv::Scalar(0.5)), without = with.clone();
  ShadeDefects(with, depth, kPixelUm, o);
  o.shadows = false;
  ShadeDefects(without, depth, kPixelUm, o);
  EXPECT_LT(with.at<float>(32, 34), without.at<float>(32, 34));
}

TEST(ShadingTest, TintOnlyInsideTheDefect) {
  cv::Mat image = TexturedImage(3), base = image.clone();
  const cv::Rect window(20, 30, 40, 30);
  const cv::Mat depth = PitDepth(window.size(), 20, 15, 12, 100);
  TintOptions tint;
  ApplyTint(image, window, depth, kPixelUm, tint, Rng(2, 0, Stream::kNoise));
  double red_gain = 0;
  for (int y = 0; y < image.rows; ++y)
    for (int x = 0; x < image.cols; ++x) {
      const bool inside =
          window.contains({x, y}) && depth.at<float>(y - window.y, x - window.x) > 0;
      const cv::Vec3f a = image.at<cv::Vec3f>(y, x), b = base.at<cv::Vec3f>(y, x);
      if (!inside) {
        ASSERT_EQ(a, b) << x << "," << y;
      } else {
        red_gain += (a[2] / std::max(a[0], 1e-3f)) - (b[2] / b[0]);
      }
    }
  // Rust is redder than grey steel (R/B ratio up).
  EXPECT_GT(red_gain, 0.0);
  // At the pit's deepest point the colour is mostly the deposit's.
  const cv::Vec3f centre = image.at<cv::Vec3f>(30 + 15, 20 + 20);
  EXPECT_GT(centre[2], 1.5f * centre[0]);
}

TEST(ShadingTest, ParsesLightsAndReportsBadValuesWithLocation) {
  const recipe::Dict d = recipe::Dict::Parse(
      "lights:\n  - {azimuth_deg: 45, elevation_deg: 30, intensity: 0.8}\n  - {azimuth_deg: 200}\n"
      "ambient: 0.2\nshadows: false\n",
      "s.yaml");
  const ShadingOptions o = ParseShadingOptions(d);
  d.ReportUnused();
  ASSERT_EQ(o.lights.size(), 2u);
  EXPECT_EQ(o.lights[0].azimuth_deg, 45.0);
  EXPECT_EQ(o.lights[0].intensity, 0.8);
  EXPECT_EQ(o.lights[1].elevation_deg, Light().elevation_deg);
  EXPECT_EQ(o.ambient, 0.2);
  EXPECT_FALSE(o.shadows);
  try {
    ParseShadingOptions(recipe::Dict::Parse("lights:\n  - {elevation_deg: -10}\n", "s.yaml"));
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.field(), "elevation_deg");
    EXPECT_EQ(e.where(), "s.yaml:2:6");
  }
}

}  // namespace
}  // namespace flawforge::surface
