#include "flawforge/routes/surface/defects.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>

namespace flawforge::surface {
namespace {

DefectInstance Draw(const std::string& yaml, uint64_t index = 0) {
  const recipe::Dict dict = recipe::Dict::Parse(yaml, "test.yaml");
  const DefectEntry entry = ParseDefectEntry(dict);
  dict.ReportUnused();
  DefectContext ctx;
  ctx.center_px = {200.5, 150.5};  // the centre of pixel (200, 150)
  ctx.pixel_size_um = 40.0;
  Rng rng = Rng(11, index, Stream::kDefect).Fork(0);
  return entry.model->Draw(ctx, rng);
}

TEST(DefectRegistryTest, KnowsTheBuiltInTypes) {
  const auto names = DefectModelNames();
  for (const char* t : {"corrosion", "pit", "scratch", "crack"}) {
    EXPECT_NE(std::find(names.begin(), names.end(), t), names.end()) << t;
  }
}

TEST(DefectRegistryTest, UnknownTypeNamesTheNearestOne) {
  try {
    Draw("count: 2\ntype: scrach\n");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("did you mean 'scratch'"), std::string::npos)
        << e.Format();
    EXPECT_EQ(e.where(), "test.yaml:2:1");
  }
  EXPECT_THROW(Draw("count: 2\n"), Error);  // type is required
  EXPECT_THROW(Draw("type: pit\ncount: -1\n"), Error);
}

TEST(PitTest, ProfilesHaveTheirShape) {
  // radius 0.4 mm = 10 px at 40 µm per pixel, centred on a pixel centre.
  auto at = [](const DefectInstance& d, double dx) {
    return d.depth_um.at<float>(150 - d.window.y, static_cast<int>(200 - d.window.x + dx));
  };
  const DefectInstance hemi =
      Draw("type: pit\nprofile: hemisphere\ndepth_um: 50\nradius_mm: 0.4\n");
  const DefectInstance cone = Draw("type: pit\nprofile: cone\ndepth_um: 50\nradius_mm: 0.4\n");
  const DefectInstance gauss = Draw("type: pit\nprofile: gaussian\ndepth_um: 50\nradius_mm: 0.4\n");
  EXPECT_NEAR(at(hemi, 0), 50.0, 1e-3);
  EXPECT_NEAR(at(hemi, 5), 50.0 * std::sqrt(0.75), 1e-3);
  EXPECT_NEAR(at(cone, 5), 25.0, 1e-3);
  EXPECT_LT(at(gauss, 5), at(cone, 5));
  EXPECT_EQ(at(hemi, 10), 0.0f);
  // Footprint: about π r² pixels.
  EXPECT_NEAR(cv::countNonZero(hemi.depth_um), M_PI * 100, 20);
  EXPECT_EQ(hemi.params["profile"], "hemisphere");
}

TEST(PitTest, NegativeDepthIsAnErrorWithLocation) {
  try {
    Draw("type: pit\nradius_mm: 0.2\ndepth_um: {uniform: [-10, 5]}\n");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.field(), "depth_um");
    EXPECT_EQ(e.where(), "test.yaml:3:1");
  }
}

// Depth profile across a horizontal scratch at its middle column.
std::vector<float> Across(const DefectInstance& d) {
  std::vector<float> v;
  const int x = 200 - d.window.x;
  for (int y = 0; y < d.depth_um.rows; ++y) v.push_back(d.depth_um.at<float>(y, x));
  return v;
}

TEST(ScratchTest, VAndUCrossSections) {
  const std::string base =
      "type: scratch\nwidth_mm: 1.0\nlength_mm: 8\ndepth_um: 20\nangle_deg: 0\n"
      "curvature: 0\ndepth_variation: 0\n";
  const auto v = Across(Draw(base + "profile: V\n"));
  const auto u = Across(Draw(base + "profile: U\n"));
  const auto peak = [](const std::vector<float>& p) {
    return static_cast<int>(std::max_element(p.begin(), p.end()) - p.begin());
  };
  const int cv_ = peak(v), cu = peak(u);
  ASSERT_NEAR(v[cv_], 20.0f, 0.01f);
  ASSERT_NEAR(u[cu], 20.0f, 0.01f);
  // Half width is 12.5 px: 6 px out (t = 0.48), V is at 0.52 of the peak, U at 0.88.
  const float v_half = 0.5f * (v[cv_ + 6] + v[cv_ - 6]) / v[cv_];
  const float u_half = 0.5f * (u[cu + 6] + u[cu - 6]) / u[cu];
  EXPECT_NEAR(v_half, 0.52f, 0.02f);
  EXPECT_NEAR(u_half, 0.877f, 0.02f);
  // Same width for both.
  const int wv = static_cast<int>(std::count_if(v.begin(), v.end(), [](float d) { return d > 0; }));
  const int wu = static_cast<int>(std::count_if(u.begin(), u.end(), [](float d) { return d > 0; }));
  EXPECT_NEAR(wv, 25, 2);
  EXPECT_NEAR(wu, 25, 2);
}

TEST(ScratchTest, DepthTapersAtTheEndsAndFollowsTheAngle) {
  const DefectInstance d = Draw(
      "type: scratch\nwidth_mm: 0.2\nlength_mm: 8\ndepth_um: 20\nangle_deg: 0\ncurvature: 0\n"
      "depth_variation: 0\ntaper: 0.25\n");
  // 8 mm = 200 px along x: the window is long and flat.
  EXPECT_GT(d.window.width, 4 * d.window.height);
  const int row = 150 - d.window.y;
  const float middle = d.depth_um.at<float>(row, 200 - d.window.x);
  const float near_end = d.depth_um.at<float>(row, 200 - d.window.x + 90);
  EXPECT_NEAR(middle, 20.0f, 0.5f);
  EXPECT_GT(near_end, 0.0f);
  EXPECT_LT(near_end, 0.5f * middle);
  const DefectInstance vertical = Draw(
      "type: scratch\nwidth_mm: 0.2\nlength_mm: 8\ndepth_um: 20\nangle_deg: 90\ncurvature: 0\n");
  EXPECT_GT(vertical.window.height, 4 * vertical.window.width);
}

TEST(ScratchTest, DepthVariesAlongThePath) {
  const DefectInstance d = Draw(
      "type: scratch\nwidth_mm: 0.2\nlength_mm: 8\ndepth_um: 20\nangle_deg: 0\ncurvature: 0\n"
      "depth_variation: 0.5\ntaper: 0.1\n");
  float lo = 1e9f, hi = 0;
  for (int dx = -60; dx <= 60; dx += 5) {
    float m = 0;
    for (int y = 0; y < d.depth_um.rows; ++y)
      m = std::max(m, d.depth_um.at<float>(y, 200 - d.window.x + dx));
    lo = std::min(lo, m), hi = std::max(hi, m);
  }
  EXPECT_GT(hi - lo, 2.0f);
  EXPECT_LE(hi, 20.0f + 1e-3f);
}

TEST(CrackTest, ConnectedBranchingAndShallowAtTheTips) {
  int branched = 0;
  for (uint64_t i = 0; i < 6; ++i) {
    const DefectInstance d = Draw(
        "type: crack\ndepth_um: 40\nlength_mm: 6\nbranch_probability: 0.2\nmax_branches: 3\n", i);
    const cv::Mat mask = d.depth_um > 0;
    cv::Mat labels;
    EXPECT_EQ(cv::connectedComponents(mask, labels, 8), 2) << "crack " << i << " is in pieces";
    const int branches = d.params["branches"].get<int>();
    EXPECT_LE(branches, 3);
    branched += branches > 0;
    // Narrow: the area is a few pixels times the length (150 px).
    EXPECT_LT(cv::countNonZero(mask), 150 * 4 * (1 + branches));
    double hi;
    cv::Point deepest;
    cv::minMaxLoc(d.depth_um, nullptr, &hi, nullptr, &deepest);
    EXPECT_LE(hi, 40.0 + 1e-3);
    // Deepest near where it started (the centre), not at a tip.
    EXPECT_LT(cv::norm(cv::Point2d(deepest + d.window.tl()) - cv::Point2d(200, 150)), 10.0);
  }
  EXPECT_GE(branched, 4);
  const DefectInstance none = Draw("type: crack\nbranch_probability: 0\n");
  EXPECT_EQ(none.params["branches"].get<int>(), 0);
}

}  // namespace
}  // namespace flawforge::surface
