#include "flawforge/fit/defect_fit.h"

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/dataset/generator.h"
#include "flawforge/image/io.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/recipe/recipe.h"
#include "flawforge/routes/surface/defects.h"
#include "flawforge/testing/chromium.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/rng.h"

namespace flawforge::fit {
namespace {

namespace fs = std::filesystem;
using testing::ScratchDir;

// Grey "good part" photos: a mid-grey surface with fine noise and a gentle gradient.
void WriteGoodPhotos(const fs::path& dir, int n, int size = 128) {
  fs::create_directories(dir);
  for (int i = 0; i < n; ++i) {
    Rng rng(7, static_cast<uint64_t>(i), Stream::kNoise);
    cv::Mat img(size, size, CV_8UC1);
    for (int y = 0; y < size; ++y) {
      for (int x = 0; x < size; ++x) {
        img.at<uint8_t>(y, x) =
            static_cast<uint8_t>(std::clamp(140.0 + 0.1 * x + rng.Normal(0, 4), 0.0, 255.0));
      }
    }
    cv::imwrite((dir / ("good_" + std::to_string(100 + i) + ".png")).string(), img);
  }
}

std::string PitRecipe(const std::string& depth, const std::string& radius) {
  return "version: 1\nseed: 3\ncount: 10\n"
         "input: {images: good, pixel_size_um: 50}\n"
         "generator: surface\n"
         "surface:\n"
         "  lights:\n"
         "    - {azimuth_deg: 30, elevation_deg: 30, intensity: 1}\n"
         "  ambient: 0.1\n"
         "  defects:\n"
         "    - type: pit\n"
         "      profile: hemisphere\n"
         "      depth_um: " +
         depth +
         "\n"
         "      radius_mm: " +
         radius + "\n";
}

void WriteText(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream(p) << text;
}

// Generates `n` samples of `recipe` and writes them as a real-defect folder
// DIR/<type>/NAME.png + NAME_mask.png.
void WriteRealFolder(const fs::path& recipe, const fs::path& dir, const std::string& type, int n,
                     int first_index) {
  const pipeline::Plan plan = pipeline::BuildPlan(recipe::LoadRecipe(recipe.string()));
  fs::create_directories(dir / type);
  for (int i = 0; i < n; ++i) {
    const dataset::Sample s = plan.generator->Generate(first_index + i);
    cv::Mat mask = cv::Mat::zeros(s.image.size(), CV_8UC1);
    for (const cv::Mat& m : s.masks) mask |= m;
    const std::string name = "real_" + std::to_string(i);
    image::Write((dir / type / (name + ".png")).string(),
                 image::ToFixed(s.image, 8, image::ColorSpace::kSrgb));
    cv::imwrite((dir / type / (name + "_mask.png")).string(), mask);
  }
}

// Centre (geometric mean of the bounds) of a fitted {uniform: [a, b]} or a number.
double Centre(const YAML::Node& node) {
  if (node.IsScalar()) return node.as<double>();
  const YAML::Node u = node["uniform"];
  return std::sqrt(u[0].as<double>() * u[1].as<double>());
}

// A fit of pits whose truth is known: the "real" pits are flawforge's own
// with depth ~ 50 µm and radius ~ 0.5 mm; the fit starts far from both.
struct PitFit {
  ScratchDir dir;
  FitDefectsOptions o;
  PitFit() {
    WriteGoodPhotos(dir / "good", 40);
    WriteText(dir / "truth.yaml", PitRecipe("{uniform: [40, 60]}", "{uniform: [0.4, 0.6]}"));
    WriteRealFolder(dir / "truth.yaml", dir / "real", "Pit", 16, 20);
    WriteText(dir / "start.yaml", PitRecipe("{uniform: [8, 12]}", "{uniform: [0.15, 0.2]}"));
    o.recipe_path = (dir / "start.yaml").string();
    o.real_path = (dir / "real").string();
    o.output_path = (dir / "out/fitted.yaml").string();
    o.budget = 70;
    o.samples_per_type = 16;
    o.fit_shading = false;  // depth and light elevation trade off; the truth's lights are known
    o.threads = 2;
    o.progress = false;
  }
};

TEST(DefectFitTest, RecoversKnownPitSizeAndDepth) {
  PitFit f;
  const FitDefectsResult r = RunFitDefects(f.o);
  ASSERT_EQ(r.types.size(), 1u);
  EXPECT_EQ(r.types[0].model_type, "pit");
  EXPECT_LT(r.distance_after, 0.5 * r.distance_before);
  const YAML::Node fitted = YAML::LoadFile(f.o.output_path);
  const YAML::Node pit = fitted["surface"]["defects"][0];
  // Stated tolerance: the size within 15 %, the depth (seen only through its
  // shading) within 30 % of the truth's centre.
  EXPECT_NEAR(Centre(pit["radius_mm"]), std::sqrt(0.4 * 0.6), 0.15 * std::sqrt(0.4 * 0.6))
      << YAML::Dump(pit);
  EXPECT_NEAR(Centre(pit["depth_um"]), std::sqrt(40.0 * 60.0), 0.3 * std::sqrt(40.0 * 60.0))
      << YAML::Dump(pit);
  EXPECT_EQ(pit["weight"].as<double>(), 1.0);
  EXPECT_EQ(pit["profile"].as<std::string>(), "hemisphere");  // other keys kept
  EXPECT_TRUE(fs::exists(r.report_path));
}

TEST(DefectFitTest, FittedRecipeValidatesCommentsAndIsDeterministic) {
  PitFit f;
  f.o.budget = 16;
  f.o.fit_shading = true;
  RunFitDefects(f.o);
  const std::string first = ReadFile(f.o.output_path);
  // Valid input to generate: builds and makes a defective sample.
  const pipeline::Plan plan = pipeline::BuildPlan(recipe::LoadRecipe(f.o.output_path));
  EXPECT_FALSE(plan.generator->Generate(0).defects.empty());
  EXPECT_NE(first.find("# fitted to the size/depth of Pit; was {uniform: [8, 12]}"),
            std::string::npos)
      << first;
  EXPECT_NE(first.find("contrast of all types (shading)"), std::string::npos);
  EXPECT_NE(first.find("images: ../good"), std::string::npos) << "paths follow the output";
  f.o.output_path = (f.dir / "out2/fitted.yaml").string();
  RunFitDefects(f.o);
  EXPECT_EQ(ReadFile(f.o.output_path), first);
}

TEST(DefectFitTest, ReportLoadsInChromium) {
  PitFit f;
  f.o.budget = 8;
  // A real type nothing models: named in the report, not dropped silently.
  fs::create_directories(f.dir / "real/Smudge");
  fs::copy_file(f.dir / "real/Pit/real_0.png", f.dir / "real/Smudge/a.png");
  fs::copy_file(f.dir / "real/Pit/real_0_mask.png", f.dir / "real/Smudge/a_mask.png");
  const FitDefectsResult r = RunFitDefects(f.o);
  ASSERT_EQ(r.unmodelled, std::vector<std::string>{"Smudge"});
  testing::ChromiumPage page;
  ASSERT_TRUE(testing::LoadInChromium(r.report_path, f.dir.path(), 1200, 1600, &page));
  EXPECT_NE(page.dom.find("Fitted values"), std::string::npos);
  EXPECT_NE(page.dom.find("id=\"unmodelled\""), std::string::npos);
  EXPECT_NE(page.dom.find("Smudge"), std::string::npos);
  size_t imgs = 0;
  for (size_t p = page.dom.find("<img"); p != std::string::npos; p = page.dom.find("<img", p + 1)) {
    ++imgs;
  }
  EXPECT_GE(imgs, 3u * 4u);  // real, before and after crops
  EXPECT_NE(page.dom.find("<svg"), std::string::npos);
}

// Median of one statistic over the rows of a TypeComparison side.
double MedianStat(const std::vector<std::vector<double>>& rows, const std::string& name) {
  const auto& names = metrics::DefectStatNames();
  const auto j = static_cast<size_t>(std::find(names.begin(), names.end(), name) - names.begin());
  std::vector<double> v;
  for (const auto& r : rows) v.push_back(r[j]);
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// Frays whose real counterparts are compact dark blotches on the image edge
// (half discs, solidity ~1): a fray stretched along the whole outline as a
// thin ring matches their area and (a ring being round) their elongation,
// but not their solidity. The fit must keep the fray a blotch and its length
// within the part (without the cap and the shape terms this fit reached a
// 21 mm fray on 12.8 mm photos, its solidity distance growing).
TEST(DefectFitTest, SizeMatchingKeepsACompactFrayCompact) {
  ScratchDir dir;
  constexpr int kSize = 128;  // 12.8 mm at 100 um
  WriteGoodPhotos(dir / "good", 24, kSize);
  fs::create_directories(dir / "real/Fray");
  for (int i = 0; i < 10; ++i) {
    Rng rng(11, static_cast<uint64_t>(i), Stream::kNoise);
    cv::Mat img = cv::imread((dir / ("good/good_" + std::to_string(100 + i) + ".png")).string(),
                             cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(img.empty());
    const int r = 36 + i % 4 * 2;
    const int side = i % 4;
    const int along = 30 + (i * 7) % 36;
    const cv::Point c = side == 0   ? cv::Point(0, along)
                        : side == 1 ? cv::Point(kSize - 1, along)
                        : side == 2 ? cv::Point(along, 0)
                                    : cv::Point(along, kSize - 1);
    cv::Mat mask = cv::Mat::zeros(img.size(), CV_8UC1);
    cv::circle(mask, c, r, 255, cv::FILLED);
    for (int y = 0; y < kSize; ++y) {
      for (int x = 0; x < kSize; ++x) {
        if (mask.at<uint8_t>(y, x)) {
          img.at<uint8_t>(y, x) =
              static_cast<uint8_t>(std::clamp(30.0 + rng.Normal(0, 5), 0.0, 255.0));
        }
      }
    }
    const std::string name = "real_" + std::to_string(i);
    cv::imwrite((dir / "real/Fray" / (name + ".png")).string(), img);
    cv::imwrite((dir / "real/Fray" / (name + "_mask.png")).string(), mask);
  }
  WriteText(dir / "start.yaml",
            "version: 1\nseed: 3\ncount: 10\n"
            "input: {images: good, pixel_size_um: 100, foreground: none}\n"
            "generator: surface\nsurface:\n  defects:\n"
            "    - {type: fray, length_mm: {uniform: [3, 12]}, depth_mm: {uniform: [0.5, 2]}}\n");
  FitDefectsOptions o;
  o.recipe_path = (dir / "start.yaml").string();
  o.real_path = (dir / "real").string();
  o.output_path = (dir / "out/fitted.yaml").string();
  o.budget = 60;
  o.samples_per_type = 16;
  o.fit_shading = false;
  o.threads = 2;
  o.progress = false;
  const FitDefectsResult r = RunFitDefects(o);
  ASSERT_EQ(r.types.size(), 1u);
  const TypeComparison& t = r.types[0];
  const double real_solidity = MedianStat(t.real, "solidity");
  ASSERT_GT(real_solidity, 0.85);
  // A ring measures ~0.1-0.2; the fray model's ragged edge costs some.
  EXPECT_GT(MedianStat(t.after, "solidity"), real_solidity - 0.4)
      << "the fitted frays are rings or slivers, not blotches";
  // The shape got closer to the real one, not only the size.
  const size_t solidity = static_cast<size_t>(
      std::find(r.objective_stats.begin(), r.objective_stats.end(), "solidity") -
      r.objective_stats.begin());
  ASSERT_LT(solidity, t.stat_distance_after.size());
  EXPECT_LT(t.stat_distance_after[solidity], t.stat_distance_before[solidity]);
  // No length beyond the part: the longest fitted fray fits in the photo.
  const YAML::Node fray = YAML::LoadFile(o.output_path)["surface"]["defects"][0];
  const YAML::Node length = fray["length_mm"];
  const double longest =
      length.IsScalar() ? length.as<double>() : length["uniform"][1].as<double>();
  EXPECT_LE(longest, kSize * 0.1 + 1e-6) << YAML::Dump(fray);
  EXPECT_LT(r.distance_after, r.distance_before);
}

std::string ErrorOf(const FitDefectsOptions& o) {
  try {
    RunFitDefects(o);
  } catch (const Error& e) {
    return e.Format();
  }
  return "no error";
}

TEST(DefectFitTest, BadInputsAreErrorsWithFileAndFix) {
  PitFit f;
  // Not route 1.
  WriteText(f.dir / "draem.yaml", "version: 1\ncount: 2\ngenerator: draem\n");
  FitDefectsOptions o = f.o;
  o.recipe_path = (f.dir / "draem.yaml").string();
  EXPECT_NE(ErrorOf(o).find("route-1"), std::string::npos) << ErrorOf(o);
  // An empty folder, a type folder without masks, a mask of the wrong size.
  o = f.o;
  fs::create_directories(f.dir / "empty");
  o.real_path = (f.dir / "empty").string();
  EXPECT_NE(ErrorOf(o).find("no type folders"), std::string::npos) << ErrorOf(o);
  fs::create_directories(f.dir / "nomask/Pit");
  fs::copy_file(f.dir / "real/Pit/real_0.png", f.dir / "nomask/Pit/a.jpg");
  o.real_path = (f.dir / "nomask").string();
  EXPECT_NE(ErrorOf(o).find("has a mask"), std::string::npos) << ErrorOf(o);
  fs::create_directories(f.dir / "badsize/Pit");
  fs::copy_file(f.dir / "real/Pit/real_0.png", f.dir / "badsize/Pit/a.png");
  cv::imwrite((f.dir / "badsize/Pit/a_mask.png").string(), cv::Mat::zeros(10, 10, CV_8UC1));
  o.real_path = (f.dir / "badsize").string();
  EXPECT_NE(ErrorOf(o).find("but its photo is"), std::string::npos) << ErrorOf(o);
  // Only unmodelled types.
  o.real_path = (f.dir / "real").string();
  o.map = {"Pit=none"};
  EXPECT_NE(ErrorOf(o).find("--map"), std::string::npos) << ErrorOf(o);
  o.map = {"Pit=pitt"};
  EXPECT_NE(ErrorOf(o).find("did you mean 'pit'"), std::string::npos) << ErrorOf(o);
}

TEST(DefectFitTest, MapsRealTypesByNameSynonymAndOverride) {
  const std::vector<std::string> reg = {"crack", "pit", "scratch"};
  const auto m = MapRealTypes({"Blowhole", "CRACK", "Break", "Scuff"}, reg, {"Scuff=scratch"});
  EXPECT_EQ(m.at("Blowhole"), "pit");  // blowhole is not registered here: pit
  EXPECT_EQ(m.at("CRACK"), "crack");
  EXPECT_EQ(m.at("Break"), "");  // chip is not registered: unmodelled
  EXPECT_EQ(m.at("Scuff"), "scratch");
  EXPECT_EQ(MapRealTypes({"Blowhole"}, {"blowhole", "pit"}, {}).at("Blowhole"), "blowhole");
  EXPECT_THROW(MapRealTypes({"A"}, reg, {"A"}), Error);
}

TEST(DefectFitTest, WassersteinIsShiftOverScale) {
  const std::vector<double> a = {0, 1, 2, 3}, b = {1, 2, 3, 4};
  EXPECT_NEAR(Wasserstein1(a, b, 1.0), 1.0, 1e-9);
  EXPECT_NEAR(Wasserstein1(a, b, 2.0), 0.5, 1e-9);
  EXPECT_NEAR(Wasserstein1(a, a, 1.0), 0.0, 1e-12);
  EXPECT_EQ(Wasserstein1(a, {}, 1.0, 4.0), 4.0);
}

TEST(DefectFitTest, WarnsWhenTheJudgeCannotSeeTheDefects) {
  EXPECT_EQ(VisibilityWarning(0.85, "r.yaml"), "");
  const std::string w = VisibilityWarning(0.55, "r.yaml");
  EXPECT_NE(w.find("0.550"), std::string::npos);
  EXPECT_NE(w.find("r.yaml"), std::string::npos);
  EXPECT_NE(w.find("--tiles"), std::string::npos);
  EXPECT_NE(VisibilityWarning(0.55, "r.yaml", /*tiled=*/true).find("smaller tiles"),
            std::string::npos);
}

TEST(DefectFitTest, TypeMixGivesEachDefectiveSampleOneEntryByWeight) {
  ScratchDir dir;
  WriteGoodPhotos(dir / "good", 4, 64);
  auto recipe = [&](const std::string& w0, const std::string& w1) {
    WriteText(dir / "mix.yaml",
              "version: 1\ncount: 40\ninput: {images: good, pixel_size_um: 50}\n"
              "generator: surface\nsurface:\n  defects:\n"
              "    - {type: pit, count: 0, weight: " +
                  w0 +
                  "}\n"
                  "    - {type: scratch, count: 2, weight: " +
                  w1 + "}\n");
    return pipeline::BuildPlan(recipe::LoadRecipe((dir / "mix.yaml").string()));
  };
  const pipeline::Plan half = recipe("1", "1");
  int pits = 0, scratches = 0;
  for (int i = 0; i < 40; ++i) {
    const dataset::Sample s = half.generator->Generate(i);
    ASSERT_FALSE(s.defects.empty()) << i;
    const std::string type = s.defects[0].type;
    for (const auto& d : s.defects) EXPECT_EQ(d.type, type);
    (type == "pit" ? pits : scratches)++;
    if (type == "pit") {
      EXPECT_EQ(s.defects.size(), 1u);  // count 0 becomes 1 when chosen
    }
  }
  EXPECT_GT(pits, 8);
  EXPECT_GT(scratches, 8);
  const pipeline::Plan only = recipe("0", "1");
  for (int i = 0; i < 10; ++i) {
    for (const auto& d : only.generator->Generate(i).defects) EXPECT_EQ(d.type, "scratch");
  }
  WriteText(dir / "half.yaml",
            "version: 1\ninput: {images: good}\ngenerator: surface\nsurface:\n  defects:\n"
            "    - {type: pit, weight: 1}\n    - {type: scratch}\n");
  EXPECT_THROW(pipeline::BuildPlan(recipe::LoadRecipe((dir / "half.yaml").string())), Error);
}

}  // namespace
}  // namespace flawforge::fit
