// Tests of the `optical` generator: a plate with one 50 µm dent rendered
// under an 8-light ring and solved back to a normal map.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/dataset/generator.h"
#include "flawforge/dataset/manifest.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/testing/test_util.h"

namespace flawforge::render {
namespace {

// The `optical:` section: small and fast (64 × 64, spp 2).
constexpr const char* kSection =
    R"(part: {type: plate, width_mm: 12, height_mm: 12, edge_length_mm: 0.5}
defects:
  - {type: dent, depth_um: 50, radius_mm: 1.2, profile: spherical_cap}
refine: {max_edge_um: 80}
material: {type: principled, base_color: [0.9, 0.9, 0.9], metallic: 1.0, roughness: 0.4}
camera: {type: orthographic, field_of_view_mm: 8, position_mm: [0, 0, 100],
         look_at_mm: [0, 0, 0], up: [0, 1, 0]}
lights:
  - {type: ring, count: 8, elevation_deg: 45, irradiance: 1.0}
render: {width: 64, height: 64, spp: 2}
sensor: {enabled: true, bit_depth: 16}
ps: {solver: robust}
)";

std::string Indented(const std::string& text) {
  std::string out = "  ";
  for (char c : text) {
    out += c;
    if (c == '\n') out += "  ";
  }
  return out;
}

struct Built {
  recipe::Dict root;
  std::unique_ptr<dataset::Generator> generator;
};

Built Build() {
  Built b{recipe::Dict::Parse("optical:\n" + Indented(kSection), "recipe.yaml"), nullptr};
  dataset::GeneratorContext ctx;
  ctx.seed = 5;
  b.generator = dataset::MakeGenerator("optical", b.root.Child("optical"), ctx);
  b.root.ReportUnused();
  return b;
}

bool BitIdentical(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() &&
         std::memcmp(a.data, b.data, a.total() * a.elemSize()) == 0;
}

TEST(OpticalGeneratorTest, NormalMapMasksAndDepth) {
  const Built b = Build();
  const dataset::Sample s = b.generator->Generate(0);
  ASSERT_EQ(s.image.type(), CV_32FC3);
  ASSERT_EQ(s.image.size(), cv::Size(64, 64));
  EXPECT_EQ(s.encoding, image::ColorSpace::kLinear);
  EXPECT_EQ(s.bit_depth, 16);
  EXPECT_EQ(s.source, "optical:plate");
  EXPECT_NEAR(s.pixel_size_um, 8000.0 / 64.0, 1e-9);

  ASSERT_EQ(s.masks.size(), 1u);
  ASSERT_EQ(s.defects.size(), 1u);
  const cv::Mat& mask = s.masks[0];
  ASSERT_EQ(mask.type(), CV_8UC1);
  const int area = cv::countNonZero(mask);
  EXPECT_GT(area, 0);
  EXPECT_EQ(cv::countNonZero(mask == 0) + cv::countNonZero(mask == 255), 64 * 64);
  EXPECT_EQ(s.defects[0].type, "dent");
  EXPECT_NEAR(s.defects[0].max_depth_um, 50.0, 5.0);
  EXPECT_EQ(s.defects[0].area_px, area);

  // Off the defect (and a little away from it) the plate is flat: (0, 0, 1).
  cv::Mat near_defect;
  cv::dilate(mask, near_defect, cv::Mat::ones(7, 7, CV_8U));
  double worst_deg = 0.0;
  int checked = 0;
  for (int y = 0; y < 64; ++y) {
    for (int x = 0; x < 64; ++x) {
      if (near_defect.at<uint8_t>(y, x) != 0) continue;
      const cv::Vec3f e = s.image.at<cv::Vec3f>(y, x);  // BGR = (z, y, x)
      const cv::Vec3d n(2.0 * e[2] - 1.0, 2.0 * e[1] - 1.0, 2.0 * e[0] - 1.0);
      const double cos_angle = n[2] / std::max(1e-9, cv::norm(n));
      worst_deg = std::max(worst_deg, std::acos(std::min(1.0, cos_angle)) * 180.0 / CV_PI);
      ++checked;
    }
  }
  EXPECT_GT(checked, 1000);
  EXPECT_LT(worst_deg, 5.0);
  // On the dent the normals tilt.
  double tilt_deg = 0.0;
  for (int y = 0; y < 64; ++y) {
    for (int x = 0; x < 64; ++x) {
      if (mask.at<uint8_t>(y, x) == 0) continue;
      const cv::Vec3f e = s.image.at<cv::Vec3f>(y, x);
      tilt_deg = std::max(tilt_deg, std::acos(std::min(1.0, 2.0 * e[0] - 1.0)) * 180.0 / CV_PI);
    }
  }
  EXPECT_GT(tilt_deg, 2.0);
  std::printf("off-defect worst %.2f deg, dent max tilt %.2f deg, area %d px, max depth %.2f um\n",
              worst_deg, tilt_deg, area, s.defects[0].max_depth_um);
}

TEST(OpticalGeneratorTest, DeterministicPerIndex) {
  const Built b = Build();
  const dataset::Sample a = b.generator->Generate(0), again = b.generator->Generate(0);
  EXPECT_TRUE(BitIdentical(a.image, again.image));
  EXPECT_TRUE(BitIdentical(a.depth_um, again.depth_um));
  ASSERT_EQ(a.masks.size(), again.masks.size());
  EXPECT_TRUE(BitIdentical(a.masks[0], again.masks[0]));
  const dataset::Sample other = b.generator->Generate(1);
  EXPECT_FALSE(BitIdentical(a.image, other.image));
  ASSERT_EQ(other.masks.size(), 1u);
  EXPECT_FALSE(BitIdentical(a.masks[0], other.masks[0]));  // placed elsewhere
}

TEST(OpticalGeneratorTest, PipelineMakesNgPatches) {
  testing::ScratchDir dir;
  const auto recipe_path = dir / "optical.yaml";
  std::ofstream(recipe_path) << "version: 1\nseed: 5\ncount: 3\ngenerator: optical\noptical:\n"
                             << Indented(kSection) << "\n"
                             << "patches: {size: 32, stride: 16, ng_min_pixels: 10, "
                                "ng_min_depth_um: 5}\n";
  pipeline::GenerateOptions o;
  o.recipe_path = recipe_path.string();
  o.output_dir = (dir / "out").string();
  o.threads = 2;
  o.progress = false;
  const pipeline::GenerateResult r = pipeline::RunGenerate(o);
  EXPECT_EQ(r.generated, 3);
  const auto records = dataset::ReadManifestRecords(dir / "out" / "manifest.sqlite");
  ASSERT_EQ(records.size(), 3u);
  int64_t ng = 0;
  for (const auto& rec : records) {
    EXPECT_EQ(rec.channels, 3);
    EXPECT_EQ(rec.bit_depth, 16);
    for (const auto& patch : rec.patches) ng += patch.label == "NG" ? 1 : 0;
  }
  EXPECT_GT(ng, 0);
  std::printf("NG patches over 3 samples: %lld\n", static_cast<long long>(ng));
}

}  // namespace
}  // namespace flawforge::render
