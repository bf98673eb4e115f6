#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <opencv2/imgproc.hpp>

#include "flawforge/photo/input.h"
#include "flawforge/photo/route.h"

namespace flawforge::baselines {
namespace {

struct Fixture {
  dataset::GeneratorContext ctx;
  std::shared_ptr<const photo::InputSource> input;
  std::unique_ptr<dataset::Generator> gen;
};

Fixture Make(const std::string& yaml, int w = 128, int h = 96) {
  Fixture f;
  photo::InputOptions in;
  in.builtin.width = w;
  in.builtin.height = h;
  f.ctx.seed = 3;
  f.input = std::make_shared<photo::InputSource>(in, 3);
  const recipe::Dict d = recipe::Dict::Parse(yaml, "r.yaml");
  f.gen = photo::MakePhotoGenerator("cutpaste", d, f.ctx, f.input);
  d.ReportUnused();
  return f;
}

cv::Rect RectOf(const nlohmann::json& j) {
  return {j[0].get<int>(), j[1].get<int>(), j[2].get<int>(), j[3].get<int>()};
}

bool SameRegion(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int y = 0; y < a.rows; ++y) {
    if (std::memcmp(a.ptr(y), b.ptr(y), a.cols * a.elemSize()) != 0) return false;
  }
  return true;
}

// Outside `mask`, the image is the base, bit for bit.
void ExpectOutsideUnchanged(const dataset::Sample& s, const cv::Mat& base, const cv::Mat& mask) {
  for (int y = 0; y < base.rows; ++y) {
    for (int x = 0; x < base.cols; ++x) {
      if (mask.at<uint8_t>(y, x) != 0) continue;
      ASSERT_EQ(std::memcmp(s.image.ptr(y, x), base.ptr(y, x), base.elemSize()), 0);
    }
  }
}

TEST(CutPaste, PatchAreaAspectAndPastedPixels) {
  const Fixture f = Make("variant: patch\npatch_color_jitter: 0\n");
  const double image_area = 128.0 * 96.0;
  for (int64_t i = 0; i < 30; ++i) {
    const dataset::Sample s = f.gen->Generate(i);
    const cv::Mat base = f.input->Load(i).linear;
    ASSERT_EQ(s.masks.size(), 1u);
    const auto& d = s.defects[0];
    EXPECT_EQ(d.type, "cutpaste_patch");
    EXPECT_TRUE(std::isnan(d.max_depth_um));
    const double ratio = d.area_px / image_area;
    // Rounding each side of a >= 9 px patch moves the area by at most ~12 %.
    EXPECT_GE(ratio, 0.02 * 0.88) << i;
    EXPECT_LE(ratio, 0.15 * 1.12) << i;
    const cv::Rect from = RectOf(d.params.at("source"));
    const cv::Rect to = RectOf(d.params.at("target"));
    EXPECT_EQ(d.bbox, to);
    EXPECT_EQ(d.area_px, to.area());
    const double aspect = static_cast<double>(to.width) / to.height;
    EXPECT_GE(aspect, 0.3 * 0.8);
    EXPECT_LE(aspect, 3.3 * 1.25);
    EXPECT_TRUE(SameRegion(s.image(to), base(from))) << i;
    ExpectOutsideUnchanged(s, base, s.masks[0]);
  }
}

TEST(CutPaste, UnrotatedScarIsAnExactCopy) {
  const Fixture f = Make("variant: scar\nscar_rotation_deg: 0\nscar_color_jitter: 0\n");
  for (int64_t i = 0; i < 30; ++i) {
    const dataset::Sample s = f.gen->Generate(i);
    const cv::Mat base = f.input->Load(i).linear;
    const auto& d = s.defects[0];
    EXPECT_EQ(d.type, "cutpaste_scar");
    const cv::Rect from = RectOf(d.params.at("source"));
    EXPECT_GE(from.width, 2);
    EXPECT_LE(from.width, 16);
    EXPECT_GE(from.height, 10);
    EXPECT_LE(from.height, 25);
    EXPECT_EQ(d.area_px, from.area());
    EXPECT_EQ(d.bbox.size(), from.size());
    EXPECT_TRUE(SameRegion(s.image(d.bbox), base(from))) << i;
    ExpectOutsideUnchanged(s, base, s.masks[0]);
  }
}

TEST(CutPaste, RotatedScarTakesItsPixelsFromTheSource) {
  const Fixture f = Make("variant: scar\nscar_color_jitter: 0\n");
  for (int64_t i = 0; i < 20; ++i) {
    const dataset::Sample s = f.gen->Generate(i);
    const cv::Mat base = f.input->Load(i).linear;
    const auto& d = s.defects[0];
    const cv::Rect from = RectOf(d.params.at("source"));
    // A rasterised rotated bar keeps its area up to its outline.
    EXPECT_NEAR(d.area_px, from.area(), 0.5 * (from.width + from.height) + 4) << i;
    const double angle = d.params.at("angle_deg").get<double>();
    EXPECT_GE(angle, -45.0);
    EXPECT_LE(angle, 45.0);
    const cv::Mat src = base(from);
    for (int y = 0; y < s.image.rows; ++y) {
      for (int x = 0; x < s.image.cols; ++x) {
        if (s.masks[0].at<uint8_t>(y, x) == 0) continue;
        bool found = false;
        for (int v = 0; v < src.rows && !found; ++v) {
          for (int u = 0; u < src.cols && !found; ++u) {
            found = std::memcmp(src.ptr(v, u), s.image.ptr(y, x), src.elemSize()) == 0;
          }
        }
        ASSERT_TRUE(found) << "pixel " << x << "," << y << " of sample " << i;
      }
    }
    ExpectOutsideUnchanged(s, base, s.masks[0]);
  }
}

TEST(CutPaste, JitterVariantsProbabilityAndDeterminism) {
  const Fixture f = Make("variant: {choice: [patch, scar]}\npatch_color_jitter: 0.3\n");
  int patches = 0, scars = 0;
  for (int64_t i = 0; i < 40; ++i) {
    const dataset::Sample s = f.gen->Generate(i);
    ASSERT_EQ(s.defects.size(), 1u);
    (s.defects[0].type == "cutpaste_patch" ? patches : scars)++;
    double lo = 0, hi = 0;
    cv::minMaxLoc(s.image.reshape(1), &lo, &hi);
    EXPECT_GE(lo, 0.0);
    EXPECT_LE(hi, 1.0);
    const dataset::Sample again = f.gen->Generate(i);
    EXPECT_EQ(cv::norm(s.image, again.image, cv::NORM_INF), 0.0);
    EXPECT_EQ(s.defects[0].params, again.defects[0].params);
  }
  EXPECT_GT(patches, 5);
  EXPECT_GT(scars, 5);

  const Fixture none = Make("anomaly_probability: 0\n");
  const dataset::Sample s = none.gen->Generate(0);
  EXPECT_TRUE(s.defects.empty());
  EXPECT_EQ(cv::norm(s.image, none.input->Load(0).linear, cv::NORM_INF), 0.0);
}

TEST(CutPaste, BadRecipeValuesNameTheirLocation) {
  const std::pair<std::string, std::string> cases[] = {
      {"variant: blob\n", "r.yaml:1"},
      {"variant: patch\npatch_area_ratio: {uniform: [0, 0.1]}\n", "r.yaml:2"},
      {"patch_aspect_ratio: [3, 1]\n", "r.yaml:1"},
      {"scar_width_px: 0.5\n", "r.yaml:1"},
      {"scar_color_jitter: 0.9\n", "r.yaml:1"},
  };
  for (const auto& [yaml, where] : cases) {
    try {
      Make(yaml);
      ADD_FAILURE() << "accepted: " << yaml;
    } catch (const Error& e) {
      EXPECT_NE(e.where().find(where), std::string::npos) << e.Format();
    }
  }
}

}  // namespace
}  // namespace flawforge::baselines
