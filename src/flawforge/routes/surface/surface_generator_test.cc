#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <opencv2/imgproc.hpp>
#include <set>

#include "flawforge/image/io.h"
#include "flawforge/photo/route.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/recipe/recipe.h"
#include "flawforge/testing/test_util.h"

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
  std::shared_ptr<const photo::InputSource> input;
  std::unique_ptr<dataset::Generator> generator;
};

Built Build(const std::string& yaml, uint64_t seed = 3) {
  Built b{recipe::Dict::Parse(yaml, "recipe.yaml"), nullptr, nullptr};
  auto in = photo::ParseInputOptions(b.root.Child("input"), "");
  b.input = std::make_shared<photo::InputSource>(in, seed);
  dataset::GeneratorContext ctx;
  ctx.seed = seed;
  b.generator = photo::MakePhotoGenerator("surface", b.root.Child("surface"), ctx, b.input);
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

// Pixels where any channel of `out` differs from `base` (CV_8UC1, 0/255).
cv::Mat Changed(const cv::Mat& base, const cv::Mat& out) {
  cv::Mat diff;
  cv::compare(base, out, diff, cv::CMP_NE);
  if (diff.channels() > 1) {
    std::vector<cv::Mat> planes;
    cv::split(diff, planes);
    cv::Mat any = planes[0];
    for (size_t i = 1; i < planes.size(); ++i) any |= planes[i];
    return any;
  }
  return diff;
}

TEST(SurfaceGeneratorTest, NewTypesChangeExactlyTheirMasks) {
  // chip, break, fray: edge types on the image border (the built-in surface fills
  // the image); blowhole: depth + occlusion; stain, uneven: albedo only.
  for (const char* type : {"chip", "break", "fray", "blowhole", "stain", "uneven"}) {
    SCOPED_TRACE(type);
    const Built b = Build(std::string("input: {builtin: {width: 160, height: 128, color: true}}\n"
                                      "surface:\n  defects:\n    - {type: ") +
                          type + ", count: 2}\n");
    int instances = 0;
    for (int64_t index = 0; index < 4; ++index) {
      const dataset::Sample s = b.generator->Generate(index);
      const cv::Mat base = b.input->Load(index).linear;
      const cv::Mat union_mask = dataset::UnionMask(s);
      EXPECT_EQ(cv::countNonZero(Changed(base, s.image) != union_mask), 0) << "sample " << index;
      for (size_t i = 0; i < s.defects.size(); ++i) {
        const dataset::DefectRecord& r = s.defects[i];
        EXPECT_EQ(r.type, type);
        EXPECT_EQ(r.area_px, cv::countNonZero(s.masks[i]));
        EXPECT_EQ(r.bbox, cv::boundingRect(s.masks[i]));
        // Only the blowhole has a depth; the others are NaN (not modelled).
        EXPECT_EQ(std::isnan(r.max_depth_um), std::string(type) != "blowhole");
        ++instances;
      }
      // A recipe of depthless types carries no depth map (zeros would claim
      // 0 µm); the blowhole's map holds its depth.
      if (std::string(type) != "blowhole") {
        EXPECT_TRUE(s.depth_um.empty());
      } else {
        ASSERT_EQ(s.depth_um.size(), s.image.size());
        if (!s.defects.empty()) {
          EXPECT_GT(cv::countNonZero(s.depth_um), 0);
        }
      }
    }
    EXPECT_GE(instances, 6);
  }
}

TEST(SurfaceGeneratorTest, BlowholesAreDarkerTheDeeperTheyAre) {
  auto mean_inside = [](const char* depth) {
    // Overhead light and no specular: shading alone barely darkens a flat floor.
    const Built b = Build(std::string("input: {builtin: {width: 96, height: 96}}\n"
                                      "surface:\n  lights: [{elevation_deg: 90}]\n  specular: 0\n"
                                      "  defects:\n    - {type: blowhole, radius_mm: 0.4, "
                                      "elongation: 1, depth_um: ") +
                          depth + "}\n");
    const dataset::Sample s = b.generator->Generate(0);
    const cv::Mat base = b.input->Load(0).linear;
    EXPECT_EQ(s.defects.size(), 1u);
    return cv::mean(s.image, s.masks[0])[0] / cv::mean(base, s.masks[0])[0];
  };
  const double shallow = mean_inside("100"), deep = mean_inside("1600");
  EXPECT_LT(deep, 0.45);  // depth / radius = 4 (1.6 mm / 0.4 mm): most of the sky is hidden
  EXPECT_GT(shallow, 0.8);
  EXPECT_LT(deep, shallow);
}

TEST(SurfaceGeneratorTest, ChipsAtTheImageBorderShowTheBackgroundLevel) {
  const Built b = Build(
      "input: {builtin: {width: 128, height: 128}}\n"
      "surface:\n  defects:\n    - {type: chip, count: 3, width_mm: 1.6, background_level: 0.03, "
      "background_noise: 0}\n");
  const dataset::Sample s = b.generator->Generate(2);
  ASSERT_EQ(s.defects.size(), 3u);
  for (size_t i = 0; i < s.defects.size(); ++i) {
    const auto& c = s.defects[i].params["center_px"];
    const double x = c[0].get<double>(), y = c[1].get<double>();
    // On the outline: the part fills the image, so its outline is the image border.
    EXPECT_TRUE(x < 1 || y < 1 || x > 127 || y > 127) << x << "," << y;
    // The bite touches the border it was placed on.
    const cv::Rect r = s.defects[i].bbox;
    EXPECT_TRUE(r.x == 0 || r.y == 0 || r.br().x == 128 || r.br().y == 128);
  }
  // Fully covered pixels are the background level (the only ones that dark).
  double lo;
  cv::minMaxLoc(s.image, &lo);
  EXPECT_NEAR(lo, 0.03, 1e-6);
}

// A synthetic part: a bright disc on a grey, slightly noisy background.
cv::Mat DiscImage(cv::Size size, cv::Point2d centre, double radius, uint64_t seed) {
  cv::Mat img(size, CV_8UC1);
  Rng rng(seed, 0, Stream::kUser);
  for (int y = 0; y < size.height; ++y)
    for (int x = 0; x < size.width; ++x) {
      const bool in = std::hypot(x + 0.5 - centre.x, y + 0.5 - centre.y) < radius;
      img.at<uint8_t>(y, x) = static_cast<uint8_t>((in ? 200 : 90) + rng.Uniform(-12, 12));
    }
  return img;
}

TEST(SurfaceGeneratorTest, ForegroundAutoPutsSurfaceDefectsOnThePartAndEdgeDefectsOnItsOutline) {
  testing::ScratchDir dir;
  const std::vector<cv::Point2d> centres = {{70, 60}, {130, 90}, {95, 100}, {60, 115}};
  const std::vector<double> radii = {45, 40, 55, 35};
  for (size_t i = 0; i < centres.size(); ++i) {
    image::Write((dir / ("part" + std::to_string(i) + ".png")).string(),
                 DiscImage({200, 160}, centres[i], radii[i], i));
  }
  const Built b = Build("input: {images: " + (dir / "*.png").string() +
                        ", foreground: auto, pixel_size_um: 100}\n"
                        "surface:\n  defects:\n"
                        "    - {type: pit, count: 3, radius_mm: 0.2}\n"
                        "    - {type: blowhole, count: 2, radius_mm: 0.2}\n"
                        "    - {type: chip, count: 2, width_mm: 1.5}\n"
                        "    - {type: burr, count: 2, width_mm: 1.5}\n"
                        "    - {type: fray, count: 1, length_mm: 2}\n");
  int surface = 0, edge = 0;
  for (int64_t index = 0; index < 8; ++index) {
    const dataset::Sample s = b.generator->Generate(index);
    const cv::Point2d centre = centres[static_cast<size_t>(index) % centres.size()];
    const double radius = radii[static_cast<size_t>(index) % centres.size()];
    cv::Mat disc = cv::Mat::zeros(s.image.size(), CV_8UC1);
    cv::circle(disc, cv::Point(cvRound(centre.x - 0.5), cvRound(centre.y - 0.5)), cvRound(radius),
               255, cv::FILLED);
    EXPECT_EQ(s.defects.size(), 10u) << "sample " << index;
    const cv::Mat foreground = b.input->Load(index).foreground;
    ASSERT_FALSE(foreground.empty());
    // The part found is the disc, to within a pixel at its rim.
    EXPECT_LT(cv::countNonZero(foreground != disc), 2 * M_PI * radius);
    for (size_t i = 0; i < s.defects.size(); ++i) {
      const dataset::DefectRecord& r = s.defects[i];
      if (r.type == "pit" || r.type == "blowhole") {
        const cv::Point2d c(r.bbox.x + 0.5 * r.bbox.width, r.bbox.y + 0.5 * r.bbox.height);
        EXPECT_LT(cv::norm(c - centre), radius) << r.type << " off the part in sample " << index;
        ++surface;
      } else {
        const auto& p = r.params["center_px"];
        const cv::Point2d c(p[0].get<double>(), p[1].get<double>());
        EXPECT_NEAR(cv::norm(c - centre), radius, 2.0) << r.type << " off the outline";
        // A chip or fray removes only part (and the seam of mixed pixels within
        // 2 px of the mask found), a burr adds only beyond it.
        cv::Mat grown;
        cv::dilate(foreground, grown, cv::Mat(), {-1, -1}, 2);
        const int on_part = cv::countNonZero(s.masks[i] & (r.type == "burr" ? foreground : grown));
        EXPECT_EQ(on_part, r.type == "burr" ? 0 : r.area_px) << r.type << " in sample " << index;
        ++edge;
      }
    }
    const cv::Mat base = b.input->Load(index).linear;
    EXPECT_EQ(cv::countNonZero(Changed(base, s.image) != dataset::UnionMask(s)), 0);
  }
  EXPECT_EQ(surface, 8 * 5);
  EXPECT_EQ(edge, 8 * 5);
}

TEST(SurfaceGeneratorTest, DefectFreeFractionIsMetAndDeterministic) {
  const Built b = Build(
      "input: {builtin: {width: 48, height: 48}}\n"
      "surface:\n  defect_free_fraction: 0.3\n  defects:\n    - {type: pit, count: 1}\n");
  int free = 0;
  constexpr int kSamples = 400;
  for (int64_t index = 0; index < kSamples; ++index) {
    const dataset::Sample s = b.generator->Generate(index);
    if (s.defects.empty()) {
      ++free;
      EXPECT_TRUE(s.params["defect_free"].get<bool>());
      EXPECT_TRUE(BitIdentical(s.image, b.input->Load(index).linear));
    }
    // Decided by the index alone: the same answer again, in any order.
    EXPECT_EQ(b.generator->Generate(index).defects.size(), s.defects.size());
  }
  // A low-discrepancy sequence: within 1 % (4 samples) of 30 %, not ±√N.
  EXPECT_NEAR(free, 0.3 * kSamples, 4);
  const Built none = Build(
      "input: {builtin: {width: 48, height: 48}}\n"
      "surface:\n  defects:\n    - {type: pit, count: 1}\n");
  for (int64_t index = 0; index < 50; ++index) {
    EXPECT_EQ(none.generator->Generate(index).defects.size(), 1u);
  }
  EXPECT_THROW(Build("input: {builtin: {width: 48, height: 48}}\n"
                     "surface:\n  defect_free_fraction: 1.5\n"),
               Error);
}

TEST(SurfaceGeneratorTest, MagneticTileExampleValidatesAndRuns) {
  testing::ScratchDir dir;
  std::filesystem::create_directories(dir / "photos");
  const std::string text =
      ReadFile(testing::SourceDir() / "examples" / "magnetic_tile_surface.yaml");
  std::ofstream(dir / "tiles.yaml") << text;
  // Grey "tiles" with vertical streaks, as the example expects (photos/*.jpg).
  for (int i = 0; i < 3; ++i) {
    cv::Mat tile(180 + 20 * i, 220, CV_8UC1);
    Rng rng(9, static_cast<uint64_t>(i), Stream::kUser);
    for (int x = 0; x < tile.cols; ++x) {
      const double streak = rng.Uniform(-15, 15);
      for (int y = 0; y < tile.rows; ++y) {
        tile.at<uint8_t>(y, x) = static_cast<uint8_t>(110 + streak + rng.Uniform(-8, 8));
      }
    }
    image::Write((dir / "photos" / ("tile" + std::to_string(i) + ".jpg")).string(), tile);
  }
  const pipeline::Plan plan =
      pipeline::BuildPlan(recipe::LoadRecipe((dir / "tiles.yaml").string()));
  EXPECT_EQ(plan.recipe.generator, "surface");
  const auto input =
      photo::InputFromRecipe(plan.recipe.root, plan.recipe.base_dir, plan.recipe.seed);
  EXPECT_EQ(input->files().size(), 3u);
  EXPECT_EQ(plan.generator->Describe(), "input 3 image(s)");
  int ok = 0, ng = 0;
  for (int64_t index = 0; index < 20; ++index) {
    const dataset::Sample s = plan.generator->Generate(index);
    (s.defects.empty() ? ok : ng) += 1;
    const cv::Mat base = input->Load(index).linear;
    // Nothing changes outside the masks; every pixel of a new type's mask
    // changes (a depth-only crack may leave a flat, lit pixel of its floor as it was).
    const cv::Mat changed = Changed(base, s.image);
    EXPECT_EQ(cv::countNonZero(changed & ~dataset::UnionMask(s)), 0);
    for (size_t i = 0; i < s.masks.size(); ++i) {
      if (s.defects[i].type == "crack") continue;
      EXPECT_EQ(cv::countNonZero(s.masks[i] & ~changed), 0) << s.defects[i].type << " " << index;
    }
  }
  EXPECT_GE(ok, 6);
  EXPECT_GE(ng, 6);
}

// Grey "tiles" with vertical streaks, `n` of them, written to `dir` as JPEG.
void WriteStreakyTiles(const std::filesystem::path& dir, int n, uint64_t seed) {
  std::filesystem::create_directories(dir);
  for (int i = 0; i < n; ++i) {
    cv::Mat tile(180 + 20 * i, 220, CV_8UC1);
    Rng rng(seed, static_cast<uint64_t>(i), Stream::kUser);
    for (int x = 0; x < tile.cols; ++x) {
      const double streak = rng.Uniform(-15, 15);
      for (int y = 0; y < tile.rows; ++y) {
        tile.at<uint8_t>(y, x) = static_cast<uint8_t>(110 + streak + rng.Uniform(-8, 8));
      }
    }
    image::Write((dir / ("tile" + std::to_string(i) + ".jpg")).string(), tile);
  }
}

TEST(SurfaceGeneratorTest, ExemplarExampleMovesRealDefectsWithTheirMasks) {
  testing::ScratchDir dir;
  WriteStreakyTiles(dir / "photos", 3, 9);
  // The user's real defects: a dark spot inside a tile (a blowhole) and a
  // dark bite out of a tile's bottom border (a break), with masks.
  for (const char* type : {"Blowhole", "Break", "Crack", "Fray", "Uneven"}) {
    const auto folder = dir / "real" / type;
    std::filesystem::create_directories(folder);
    cv::Mat img(120, 150, CV_8UC1, cv::Scalar(150)), mask(120, 150, CV_8UC1, cv::Scalar(0));
    const bool edge = std::string(type) == "Break" || std::string(type) == "Fray";
    const cv::Point c = edge ? cv::Point(70, 119) : cv::Point(60, 50);
    cv::circle(img, c, 9, cv::Scalar(30), cv::FILLED);
    cv::circle(mask, c, 9, cv::Scalar(255), cv::FILLED);
    image::Write((folder / "a.jpg").string(), img);
    image::Write((folder / "a.png").string(), mask);
  }
  std::ofstream(dir / "tiles.yaml")
      << ReadFile(testing::SourceDir() / "examples" / "magnetic_tile_exemplar.yaml");
  const pipeline::Plan plan =
      pipeline::BuildPlan(recipe::LoadRecipe((dir / "tiles.yaml").string()));
  const auto input =
      photo::InputFromRecipe(plan.recipe.root, plan.recipe.base_dir, plan.recipe.seed);
  int ng = 0, edges = 0;
  std::set<std::string> types;
  for (int64_t index = 0; index < 30; ++index) {
    const dataset::Sample s = plan.generator->Generate(index);
    const cv::Mat base = input->Load(index).linear;
    const cv::Mat changed = Changed(base, s.image);
    // Nothing changes outside the masks, and the masks are where it changed
    // (a seam pixel whose blend happens to equal the photo may stay: 2 % allowed).
    EXPECT_EQ(cv::countNonZero(changed & ~dataset::UnionMask(s)), 0) << index;
    ng += s.defects.empty() ? 0 : 1;
    for (size_t i = 0; i < s.masks.size(); ++i) {
      types.insert(s.defects[i].type);
      const int area = cv::countNonZero(s.masks[i]);
      EXPECT_LE(cv::countNonZero(s.masks[i] & ~changed), area / 50) << index;
      // The spot is dark wherever it lands: its pixels scaled to the surface
      // around it (150 there, ~110 here), ~30 * 110 / 150 in sRGB terms.
      cv::Mat core;
      cv::erode(s.masks[i], core, cv::Mat(), cv::Point(-1, -1), 4);
      if (cv::countNonZero(core) > 0) {
        EXPECT_LT(cv::mean(s.image, core)[0], 0.5 * cv::mean(base, core)[0]) << index;
      }
      // A break was at its photo's bottom border: it lands on a border.
      if (s.defects[i].type == "break" || s.defects[i].type == "fray") {
        cv::Rect box = cv::boundingRect(s.masks[i]);
        const bool on_border = box.y == 0 || box.br().y == s.image.rows;
        EXPECT_TRUE(on_border) << index << " " << box;
        edges += on_border ? 1 : 0;
      }
    }
  }
  EXPECT_GE(ng, 8);
  EXPECT_GE(edges, 1);
  EXPECT_EQ(types.size(), 5u);  // the records carry each entry's `name`
}

// A real defect that crossed its photo from border to border (a band of
// uneven finish across a tile) crosses every new photo, whatever its width:
// no end of the band inside the part.
TEST(SurfaceGeneratorTest, ExemplarAcrossItsPhotoSpansTheNewOne) {
  testing::ScratchDir dir;
  WriteStreakyTiles(dir / "photos", 3, 5);  // 220 px wide
  std::filesystem::create_directories(dir / "real" / "Uneven");
  cv::Mat img(120, 150, CV_8UC1, cv::Scalar(150)), mask(120, 150, CV_8UC1, cv::Scalar(0));
  img(cv::Rect(0, 0, 150, 40)).setTo(90);
  mask(cv::Rect(0, 0, 150, 40)).setTo(255);
  image::Write((dir / "real" / "Uneven" / "a.jpg").string(), img);
  image::Write((dir / "real" / "Uneven" / "a.png").string(), mask);
  std::ofstream(dir / "r.yaml") << "version: 1\ncount: 6\ninput: {images: photos}\n"
                                   "generator: surface\nsurface:\n  defects:\n"
                                   "    - {type: exemplar, real: real}\n";
  const pipeline::Plan plan = pipeline::BuildPlan(recipe::LoadRecipe((dir / "r.yaml").string()));
  int spans = 0;
  for (int64_t index = 0; index < 6; ++index) {
    const dataset::Sample s = plan.generator->Generate(index);
    for (size_t i = 0; i < s.masks.size(); ++i) {
      const cv::Rect box = cv::boundingRect(s.masks[i]);
      EXPECT_EQ(box.x, 0) << index;
      EXPECT_EQ(box.br().x, s.image.cols) << index;
      // Against the top or (flipped) the bottom border, 40 px high, scaled.
      EXPECT_TRUE(box.y == 0 || box.br().y == s.image.rows) << index << " " << box;
      EXPECT_LE(box.height, 60) << index;
      EXPECT_EQ(s.defects[i].params.value("span", false), true) << index;
      spans += 1;
    }
  }
  EXPECT_GE(spans, 3);
}

// A real dark spot on a brighter surface (150 grey) than the new photos'.
void WriteDarkSpot(const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir / "Spot");
  cv::Mat img(80, 80, CV_8UC1, cv::Scalar(150)), mask(80, 80, CV_8UC1, cv::Scalar(0));
  cv::circle(img, {40, 40}, 8, cv::Scalar(40), cv::FILLED);
  cv::circle(mask, {40, 40}, 8, cv::Scalar(255), cv::FILLED);
  image::Write((dir / "Spot" / "a.jpg").string(), img);
  image::Write((dir / "Spot" / "a.png").string(), mask);
}

// Poisson blending: the moved spot keeps its darkness, and its rim meets the
// new photo without a step (the seam is where the photo's own level carries on).
TEST(SurfaceGeneratorTest, ExemplarPoissonBlendHasNoStepAtTheSeam) {
  testing::ScratchDir dir;
  WriteStreakyTiles(dir / "photos", 3, 4);
  WriteDarkSpot(dir / "real");
  auto run = [&](const std::string& blend) {
    std::ofstream(dir / "r.yaml") << "version: 1\ncount: 6\ninput: {images: photos}\n"
                                     "generator: surface\nsurface:\n  defects:\n"
                                     "    - {type: exemplar, real: real, match: none, blend: "
                                  << blend << "}\n";
    return pipeline::BuildPlan(recipe::LoadRecipe((dir / "r.yaml").string()));
  };
  const pipeline::Plan poisson = run("poisson"), alpha = run("alpha");
  const auto input =
      photo::InputFromRecipe(poisson.recipe.root, poisson.recipe.base_dir, poisson.recipe.seed);
  for (int64_t index = 0; index < 6; ++index) {
    const dataset::Sample s = poisson.generator->Generate(index);
    const dataset::Sample a = alpha.generator->Generate(index);
    ASSERT_EQ(s.masks.size(), 1u);
    const cv::Mat base = input->Load(index).linear;
    const cv::Mat changed = Changed(base, s.image);
    EXPECT_EQ(cv::countNonZero(changed & ~s.masks[0]), 0) << index;
    EXPECT_EQ(s.defects[0].params.value("blend", ""), "poisson");
    // The mask's outermost pixels: the photo's level (the source there is 150
    // grey against ~110 here, a step that alpha blending keeps).
    cv::Mat inner, rim;
    cv::erode(s.masks[0], inner, cv::Mat());
    rim = s.masks[0] & ~inner;
    cv::Mat step_p, step_a;
    cv::absdiff(s.image, base, step_p);
    cv::absdiff(a.image, base, step_a);
    const double seam_poisson = cv::mean(step_p, rim)[0];
    const double seam_alpha = cv::mean(step_a, a.masks[0] & ~inner)[0];
    EXPECT_LT(seam_poisson, 0.03) << index;
    EXPECT_GT(seam_alpha, 2 * seam_poisson) << index;
    // The spot's core stays much darker than the photo around it.
    cv::Mat core;
    cv::erode(s.masks[0], core, cv::Mat(), cv::Point(-1, -1), 6);
    ASSERT_GT(cv::countNonZero(core), 0);
    EXPECT_LT(cv::mean(s.image, core)[0], 0.5 * cv::mean(base, core)[0]) << index;
  }
}

// Decoys: defect-free samples get an exemplar's cut and seam with the photo's
// own surface inside; they stay OK (no mask, no record), say so in their
// params, and the defective samples are the same as without decoys.
TEST(SurfaceGeneratorTest, DecoysSitOnDefectFreeSamplesOnly) {
  testing::ScratchDir dir;
  WriteStreakyTiles(dir / "photos", 3, 6);
  WriteDarkSpot(dir / "real");
  auto run = [&](const std::string& extra) {
    std::ofstream(dir / "r.yaml") << "version: 1\ncount: 20\ninput: {images: photos}\n"
                                     "generator: surface\nsurface:\n  defect_free_fraction: 0.5\n"
                                  << extra << "  defects:\n    - {type: exemplar, real: real}\n";
    return pipeline::BuildPlan(recipe::LoadRecipe((dir / "r.yaml").string()));
  };
  const pipeline::Plan with = run("  decoy_fraction: 1\n"), without = run("");
  const auto input =
      photo::InputFromRecipe(with.recipe.root, with.recipe.base_dir, with.recipe.seed);
  int decoys = 0;
  for (int64_t index = 0; index < 20; ++index) {
    const dataset::Sample d = with.generator->Generate(index);
    const dataset::Sample n = without.generator->Generate(index);
    const cv::Mat base = input->Load(index).linear;
    if (!n.defects.empty()) {
      EXPECT_EQ(cv::norm(d.image, n.image, cv::NORM_INF), 0.0) << index;
      EXPECT_FALSE(d.params.contains("decoys")) << index;
      continue;
    }
    EXPECT_TRUE(d.defects.empty() && d.masks.empty()) << index;
    EXPECT_EQ(cv::norm(n.image, base, cv::NORM_INF), 0.0) << index;
    ASSERT_TRUE(d.params.contains("decoys")) << index;
    EXPECT_EQ(d.params["decoys"].size(), 1u);
    EXPECT_EQ(d.params["decoys"][0].value("type", ""), "exemplar");
    // The photo's own surface moved: changed, but nothing as dark as the spot.
    const cv::Mat changed = Changed(base, d.image);
    EXPECT_GT(cv::countNonZero(changed), 50) << index;
    double lo = 0.0;
    cv::minMaxLoc(d.image, &lo, nullptr, nullptr, nullptr, changed);
    double base_lo = 0.0;
    cv::minMaxLoc(base, &base_lo);
    EXPECT_GT(lo, 0.6 * base_lo) << index;
    decoys += 1;
  }
  EXPECT_GE(decoys, 6);
  // Decoys need a model that draws them.
  std::ofstream(dir / "bad.yaml") << "version: 1\ncount: 2\ninput: {images: photos}\n"
                                     "generator: surface\nsurface:\n  decoy_fraction: 0.5\n"
                                     "  defects:\n    - {type: pit}\n";
  try {
    pipeline::BuildPlan(recipe::LoadRecipe((dir / "bad.yaml").string()));
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(e.Format().find("decoy_fraction"), std::string::npos) << e.Format();
  }
}

TEST(SurfaceGeneratorTest, ExemplarErrorsNameTheKey) {
  testing::ScratchDir dir;
  WriteStreakyTiles(dir / "photos", 1, 3);
  auto build = [&](const std::string& defects) {
    std::ofstream(dir / "r.yaml") << "version: 1\ncount: 2\ninput: {images: photos}\n"
                                     "generator: surface\nsurface:\n  defects:\n"
                                  << defects;
    return pipeline::BuildPlan(recipe::LoadRecipe((dir / "r.yaml").string()));
  };
  auto message = [&](const std::string& defects) {
    try {
      build(defects);
    } catch (const Error& e) {
      return e.Format();
    }
    return std::string("no error");
  };
  // No `real`, a folder that is not there, a type it does not hold.
  EXPECT_NE(message("    - {type: exemplar}\n").find("real"), std::string::npos);
  EXPECT_NE(message("    - {type: exemplar, real: nowhere}\n").find("nowhere"), std::string::npos);
  std::filesystem::create_directories(dir / "real" / "Spot");
  cv::Mat img(20, 20, CV_8UC1, cv::Scalar(100)), mask(20, 20, CV_8UC1, cv::Scalar(0));
  mask(cv::Rect(5, 5, 4, 4)).setTo(255);
  image::Write((dir / "real" / "Spot" / "a.jpg").string(), img);
  image::Write((dir / "real" / "Spot" / "a.png").string(), mask);
  const std::string wrong = message("    - {type: exemplar, real: real, real_types: [Hole]}\n");
  EXPECT_NE(wrong.find("Hole"), std::string::npos) << wrong;
  EXPECT_NE(wrong.find("Spot"), std::string::npos) << wrong;
  EXPECT_NO_THROW(build("    - {type: exemplar, real: real, name: spot}\n"));
}

}  // namespace
}  // namespace flawforge
