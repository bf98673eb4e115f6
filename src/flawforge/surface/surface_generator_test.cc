#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "flawforge/dataset/generator.h"
#include "flawforge/image/io.h"

namespace flawforge {
namespace {

constexpr const char* kRecipe = R"(input:
  builtin: {finish: brushed, width: 160, height: 128, color: true}
  pixel_size_um: 40
surface:
  lights: [{azimuth_deg: 30, elevation_deg: 25, intensity: 1.0}]
  defects:
    - type: corrosion
      count: 1
      radius_mm: 0.8
      tint: {strength: 0.6}
    - type: pit
      count: {choice: [1, 2]}
    - type: scratch
      length_mm: {uniform: [1, 3]}
    - type: crack
      length_mm: 2
)";

struct Built {
  recipe::Dict root;
  std::shared_ptr<const surface::InputSource> input;
  std::unique_ptr<dataset::Generator> generator;
};

Built Build(const std::string& yaml, uint64_t seed = 3) {
  Built b{recipe::Dict::Parse(yaml, "recipe.yaml"), nullptr, nullptr};
  auto in = surface::ParseInputOptions(b.root.Child("input"), "");
  b.input = std::make_shared<surface::InputSource>(in, seed);
  dataset::GeneratorContext ctx;
  ctx.seed = seed;
  ctx.input = b.input;
  b.generator = dataset::MakeGenerator("surface", b.root.Child("surface"), ctx);
  b.root.ReportUnused();
  return b;
}

bool BitIdentical(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() &&
         std::memcmp(a.data, b.data, a.total() * a.elemSize()) == 0;
}

TEST(SurfaceGeneratorTest, DeterministicWithMasksMatchingRecords) {
  const Built b = Build(kRecipe);
  for (int64_t index = 0; index < 3; ++index) {
    const dataset::Sample s = b.generator->Generate(index), again = b.generator->Generate(index);
    ASSERT_TRUE(BitIdentical(s.image, again.image));
    ASSERT_TRUE(BitIdentical(s.depth_um, again.depth_um));
    ASSERT_EQ(s.masks.size(), again.masks.size());
    ASSERT_EQ(s.masks.size(), s.defects.size());
    EXPECT_GE(s.defects.size(), 3u);  // a pit or two, a scratch, a crack (corrosion may clip)
    EXPECT_EQ(s.image.type(), CV_32FC3);
    EXPECT_EQ(s.depth_um.type(), CV_32FC1);
    EXPECT_EQ(s.pixel_size_um, 40.0);
    EXPECT_EQ(s.source, "builtin:brushed");
    EXPECT_EQ(s.params["lights"].size(), 1u);
    cv::Mat union_mask = cv::Mat::zeros(s.image.size(), CV_8UC1);
    for (size_t i = 0; i < s.masks.size(); ++i) {
      const cv::Mat& m = s.masks[i];
      const dataset::DefectRecord& r = s.defects[i];
      ASSERT_EQ(m.type(), CV_8UC1);
      ASSERT_EQ(m.size(), s.image.size());
      EXPECT_TRUE(BitIdentical(m, again.masks[i]));
      EXPECT_EQ(r.instance, static_cast<int>(i));
      EXPECT_EQ(r.area_px, cv::countNonZero(m));
      EXPECT_EQ(r.bbox, cv::boundingRect(m));
      EXPECT_GT(r.max_depth_um, 0.0);
      // The mask is binary and is where this instance has depth.
      EXPECT_EQ(cv::countNonZero((m != 0) & (m != 255)), 0);
      double deepest;
      cv::minMaxLoc(s.depth_um, nullptr, &deepest, nullptr, nullptr, m);
      EXPECT_GE(deepest + 1e-4, r.max_depth_um);
      union_mask |= m;
    }
    // The combined depth is non-zero exactly on the union of the masks.
    EXPECT_EQ(cv::countNonZero((s.depth_um > 0) != union_mask), 0);
    // Outside the defects the photo is returned bit for bit.
    const cv::Mat base = b.input->Load(index).linear;
    for (int y = 0; y < base.rows; ++y)
      for (int x = 0; x < base.cols; ++x) {
        if (union_mask.at<uint8_t>(y, x) == 0) {
          ASSERT_EQ(base.at<cv::Vec3f>(y, x), s.image.at<cv::Vec3f>(y, x));
        }
      }
    EXPECT_GT(cv::norm(base, s.image, cv::NORM_L1), 0.0);
  }
  EXPECT_FALSE(BitIdentical(b.generator->Generate(0).depth_um, b.generator->Generate(1).depth_um));
}

TEST(SurfaceGeneratorTest, ZeroDefectsGivesTheBaseImage) {
  const Built b = Build(
      "input: {builtin: {width: 64, height: 64}}\n"
      "surface:\n  defects:\n    - {type: corrosion, count: 0}\n    - {type: pit, count: 0}\n");
  const dataset::Sample s = b.generator->Generate(5);
  EXPECT_TRUE(s.masks.empty());
  EXPECT_TRUE(s.defects.empty());
  EXPECT_TRUE(BitIdentical(s.image, b.input->Load(5).linear));
  EXPECT_EQ(cv::countNonZero(s.depth_um), 0);
}

TEST(SurfaceGeneratorTest, DefaultsMakeOneCorrosionPatch) {
  const Built b = Build("input: {builtin: {width: 256, height: 256}}\nsurface: {}\n");
  const dataset::Sample s = b.generator->Generate(0);
  ASSERT_EQ(s.defects.size(), 1u);
  EXPECT_EQ(s.defects[0].type, "corrosion");
}

TEST(SurfaceGeneratorTest, TintOnlyInsideCorrosion) {
  // No shading contrast (ambient only): the image changes only by the tint.
  const Built b = Build(
      "input: {builtin: {width: 160, height: 160, color: true}}\n"
      "surface:\n  ambient: 1\n  diffuse: 0\n  specular: 0\n  defects:\n"
      "    - {type: corrosion, radius_mm: 0.8, tint: {}}\n    - {type: pit, count: 3}\n"
      "    - {type: scratch}\n");
  const dataset::Sample s = b.generator->Generate(1);
  const cv::Mat base = b.input->Load(1).linear;
  cv::Mat corrosion = cv::Mat::zeros(base.size(), CV_8UC1);
  for (size_t i = 0; i < s.defects.size(); ++i) {
    if (s.defects[i].type == "corrosion") corrosion |= s.masks[i];
  }
  ASSERT_GT(cv::countNonZero(corrosion), 0);
  int changed = 0;
  for (int y = 0; y < base.rows; ++y)
    for (int x = 0; x < base.cols; ++x) {
      const bool same = base.at<cv::Vec3f>(y, x) == s.image.at<cv::Vec3f>(y, x);
      if (corrosion.at<uint8_t>(y, x) == 0) {
        ASSERT_TRUE(same) << x << "," << y;
      } else {
        changed += !same;
      }
    }
  EXPECT_GT(changed, cv::countNonZero(corrosion) / 2);
}

TEST(SurfaceGeneratorTest, DefectCentresStayInsideTheRoi) {
  const char* tmp = std::getenv("FF_TEST_TMP");
  const std::filesystem::path dir =
      std::filesystem::path(tmp ? tmp : "/tmp") / "surface_generator_test";
  std::filesystem::create_directories(dir);
  cv::Mat roi = cv::Mat::zeros(128, 128, CV_8UC1);
  roi(cv::Rect(0, 0, 40, 128)).setTo(255);  // left strip only
  const std::string roi_path = (dir / "roi.png").string();
  image::Write(roi_path, roi);
  const Built b = Build("input: {builtin: {width: 128, height: 128}, roi_mask: " + roi_path +
                        "}\nsurface:\n  defects:\n    - {type: pit, count: 6, radius_mm: 0.1}\n");
  for (int64_t index = 0; index < 4; ++index) {
    const dataset::Sample s = b.generator->Generate(index);
    ASSERT_EQ(s.defects.size(), 6u);
    for (const auto& r : s.defects) {
      EXPECT_LT(r.bbox.x + 0.5 * r.bbox.width, 41.0);
    }
  }
}

TEST(SurfaceGeneratorTest, BadRecipesAreErrorsWithLocation) {
  try {
    Build(
        "input: {builtin: {width: 64, height: 64}}\nsurface:\n  defects:\n    - type: corosion\n");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("did you mean 'corrosion'"), std::string::npos)
        << e.Format();
    EXPECT_EQ(e.where(), "recipe.yaml:4:7");
  }
  try {
    Build(
        "input: {builtin: {width: 64, height: 64}}\nsurface:\n  defects:\n"
        "    - type: pit\n      depth_um: -3\n");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "recipe.yaml:5:7");
  }
  try {
    Build(
        "input: {builtin: {width: 64, height: 64}}\nsurface:\n  defects:\n"
        "    - type: scratch\n      widht_mm: 0.1\n");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "recipe.yaml:5:7");
    EXPECT_NE(e.fix().find("width_mm"), std::string::npos) << e.Format();
  }
  try {
    Build("input: {builtin: {width: 64, height: 64}}\nsurface:\n  shininesss: 10\n");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "recipe.yaml:3:3");
  }
}

}  // namespace
}  // namespace flawforge
