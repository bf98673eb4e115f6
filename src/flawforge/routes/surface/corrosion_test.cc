#include <gtest/gtest.h>

#include <cmath>

#include "flawforge/routes/surface/defects.h"

namespace flawforge::surface {
namespace {

DefectInstance Draw(const std::string& yaml, uint64_t index = 0) {
  const recipe::Dict dict = recipe::Dict::Parse("type: corrosion\n" + yaml, "test.yaml");
  const DefectEntry entry = ParseDefectEntry(dict);
  dict.ReportUnused();
  DefectContext ctx;
  ctx.center_px = {300.3, 200.7};
  ctx.pixel_size_um = 40.0;
  Rng rng = Rng(5, index, Stream::kDefect).Fork(0);
  return entry.model->Draw(ctx, rng);
}

// Depth-weighted spread along the unit direction (ux, uy) (image coordinates).
double Spread(const cv::Mat& depth, double ux, double uy) {
  double w = 0, mx = 0, my = 0;
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x) {
      const double d = depth.at<float>(y, x);
      w += d, mx += d * x, my += d * y;
    }
  mx /= w, my /= w;
  double var = 0;
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x) {
      const double t = (x - mx) * ux + (y - my) * uy;
      var += depth.at<float>(y, x) * t * t;
    }
  return var / w;
}

double Sum(const cv::Mat& m) { return cv::sum(m)[0]; }

TEST(CorrosionTest, DepthBoundedZeroOutsideAndDeterministic) {
  const std::string yaml = "max_depth_um: 120\nradius_mm: 2\n";
  const DefectInstance a = Draw(yaml), b = Draw(yaml), c = Draw(yaml, 1);
  ASSERT_EQ(a.depth_um.type(), CV_32FC1);
  ASSERT_EQ(a.depth_um.size(), a.window.size());
  double lo, hi;
  cv::minMaxLoc(a.depth_um, &lo, &hi);
  EXPECT_GE(lo, 0.0);
  EXPECT_LE(hi, 120.0 + 1e-3);
  EXPECT_GT(hi, 60.0);
  // Exactly zero outside the footprint: the window's border, and no dust below the threshold.
  for (int x = 0; x < a.depth_um.cols; ++x) {
    EXPECT_EQ(a.depth_um.at<float>(0, x), 0.0f);
    EXPECT_EQ(a.depth_um.at<float>(a.depth_um.rows - 1, x), 0.0f);
  }
  for (int y = 0; y < a.depth_um.rows; ++y) {
    EXPECT_EQ(a.depth_um.at<float>(y, 0), 0.0f);
    EXPECT_EQ(a.depth_um.at<float>(y, a.depth_um.cols - 1), 0.0f);
    for (int x = 0; x < a.depth_um.cols; ++x) {
      const float d = a.depth_um.at<float>(y, x);
      ASSERT_TRUE(d == 0.0f || d >= kMinDepthUm);
    }
  }
  // The window is centred on the requested centre.
  EXPECT_NEAR(a.window.x + 0.5 * a.window.width, 300.3, 1.0);
  EXPECT_NEAR(a.window.y + 0.5 * a.window.height, 200.7, 1.0);
  EXPECT_EQ(a.window, b.window);
  EXPECT_EQ(cv::norm(a.depth_um, b.depth_um, cv::NORM_INF), 0.0);
  EXPECT_EQ(a.params, b.params);
  EXPECT_FALSE(a.window == c.window && cv::norm(a.depth_um, c.depth_um, cv::NORM_INF) == 0.0);
  EXPECT_EQ(a.params["max_depth_um"], 120.0);
}

TEST(CorrosionTest, GrowsWithSteps) {
  const std::string base = "max_depth_um: 5000\nradius_mm: 3\ndepth_step_um: 4\nroughness: 0\n";
  const DefectInstance few = Draw(base + "steps: 8\n");
  const DefectInstance more = Draw(base + "steps: 30\n");
  const DefectInstance most = Draw(base + "steps: 80\n");
  const int area_few = cv::countNonZero(few.depth_um), area_more = cv::countNonZero(more.depth_um);
  const int area_most = cv::countNonZero(most.depth_um);
  EXPECT_LT(area_few, area_more);
  EXPECT_LT(area_more, area_most);
  double max_few, max_most;
  cv::minMaxLoc(few.depth_um, nullptr, &max_few);
  cv::minMaxLoc(most.depth_um, nullptr, &max_most);
  EXPECT_LT(max_few, max_most);
  EXPECT_LT(Sum(few.depth_um), Sum(more.depth_um));
  EXPECT_LT(few.params["corroded_cells"].get<int>(), most.params["corroded_cells"].get<int>());
}

TEST(CorrosionTest, ClampsToMaxDepth) {
  const DefectInstance d = Draw("max_depth_um: 80\nradius_mm: 2\ndepth_step_um: 40\nsteps: 60\n");
  double hi;
  cv::minMaxLoc(d.depth_um, nullptr, &hi);
  EXPECT_FLOAT_EQ(static_cast<float>(hi), 80.0f);
  // Deep enough steps make a flat floor at the limit, not a single spike.
  EXPECT_GT(cv::countNonZero(d.depth_um >= 79.99f), 50);
}

TEST(CorrosionTest, AnisotropyElongatesAlongItsAngle) {
  const std::string base = "radius_mm: 2.5\nanisotropy: 3\nnuclei: 1\nnuclei_spread: 0\n";
  const DefectInstance along_x = Draw(base + "anisotropy_angle_deg: 0\n");
  EXPECT_GT(Spread(along_x.depth_um, 1, 0), 2.0 * Spread(along_x.depth_um, 0, 1));
  const DefectInstance along_y = Draw(base + "anisotropy_angle_deg: 90\n");
  EXPECT_GT(Spread(along_y.depth_um, 0, 1), 2.0 * Spread(along_y.depth_um, 1, 0));
  // 45° counter-clockwise with y up runs to the upper right: (1, -1) in image rows.
  const DefectInstance diag = Draw(base + "anisotropy_angle_deg: 45\n");
  const double s = std::sqrt(0.5);
  EXPECT_GT(Spread(diag.depth_um, s, -s), 2.0 * Spread(diag.depth_um, s, s));
  const DefectInstance round = Draw("radius_mm: 2.5\nanisotropy: 1\nnuclei: 1\nnuclei_spread: 0\n");
  const double ratio = Spread(round.depth_um, 1, 0) / Spread(round.depth_um, 0, 1);
  EXPECT_GT(ratio, 0.6);
  EXPECT_LT(ratio, 1.6);
}

TEST(CorrosionTest, BadValuesAreErrorsWithLocation) {
  try {
    Draw("max_depth_um: -5\n");
    FAIL() << "negative depth accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.field(), "max_depth_um");
    EXPECT_EQ(e.where(), "test.yaml:2:1");
  }
  try {
    Draw("dissolution_probability: 1.5\n");
    FAIL() << "probability > 1 accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "test.yaml:2:1");
  }
  try {
    Draw("max_depht_um: 50\n");
    FAIL() << "typo accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "test.yaml:2:1");
    EXPECT_NE(e.fix().find("max_depth_um"), std::string::npos) << e.Format();
  }
  try {
    Draw("tint: {color_bgr: [0.1, 0.2]}\n");
    FAIL() << "two-value colour accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "test.yaml:2:8");
  }
}

}  // namespace
}  // namespace flawforge::surface
