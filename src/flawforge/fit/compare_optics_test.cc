#include "flawforge/fit/compare_optics.h"

#include <gtest/gtest.h>

#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/image/io.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/scene.h"
#include "flawforge/render/sensor.h"
#include "flawforge/testing/chromium.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::fit {
namespace {

constexpr char kBrdf[] =
    "version: 1\n"
    "material:\n"
    "  type: principled\n"
    "  base_color: [0.6, 0.6, 0.6]\n"
    "  metallic: 1\n"
    "  roughness: 0.45\n";

std::string SceneYaml(const std::string& material, int seed, int spp) {
  return "version: 1\n"
         "seed: " +
         std::to_string(seed) +
         "\n"
         "part: {type: plate, width_mm: 20, height_mm: 20, edge_length_mm: 2}\n"
         "material: " +
         material +
         "\n"
         "camera: {type: orthographic, width_px: 64, height_px: 64, field_of_view_mm: 20, "
         "position_mm: [0, 0, 100]}\n"
         "lights:\n"
         "  - {type: directional, azimuth_deg: 0, elevation_deg: 75, irradiance: 3}\n"
         "  - {type: directional, azimuth_deg: 180, elevation_deg: 55, irradiance: 3}\n"
         "render: {spp: " +
         std::to_string(spp) +
         ", threads: 2}\n"
         "sensor: {enabled: false}\n";
}

// A texture folder with ambientCG names (a checker colour map and a striped
// roughness map), the BRDF file, and two noisy 16-bit photos rendered with
// BRDF + textures at another seed and sample count than compare-optics uses.
struct Fixture {
  fs::path scene, brdf, textures;
  std::vector<std::string> photos;
};

Fixture MakeFixture(const testing::ScratchDir& dir) {
  Fixture f;
  f.textures = dir / "set";
  fs::create_directories(f.textures);
  cv::Mat color(64, 64, CV_8UC3), rough(64, 64, CV_8U);
  for (int y = 0; y < 64; ++y) {
    for (int x = 0; x < 64; ++x) {
      const bool a = ((x / 16) + (y / 16)) % 2 == 0;
      color.at<cv::Vec3b>(y, x) = a ? cv::Vec3b(40, 120, 230) : cv::Vec3b(210, 200, 60);
      rough.at<uint8_t>(y, x) = (x / 8) % 2 == 0 ? 50 : 170;
    }
  }
  image::Write((f.textures / "Plate_1K-PNG_Color.png").string(), color);
  image::Write((f.textures / "Plate_1K-PNG_Roughness.png").string(), rough);
  f.brdf = dir / "brdf.yaml";
  WriteFileAtomic(f.brdf, kBrdf);
  f.scene = dir / "scene.yaml";
  WriteFileAtomic(f.scene, SceneYaml("{type: lambert}", 0, 4));

  const fs::path truth = dir / "truth.yaml";
  WriteFileAtomic(truth, SceneYaml("{type: principled, base_color: [0.6, 0.6, 0.6], metallic: 1, "
                                   "roughness: 0.45, textures: {base_color: "
                                   "set/Plate_1K-PNG_Color.png, roughness: "
                                   "set/Plate_1K-PNG_Roughness.png}}",
                                   9, 16));
  const render::SceneOptions scene = render::LoadScene(truth.string());
  const render::BuiltScene built = render::BuildScene(scene);
  ThreadPool pool(2);
  const render::RenderedImages r =
      render::RenderDirect(*built.scene, *built.camera, built.lights, scene.material,
                           render::MakeIntegratorOptions(scene), pool, &built.textures);
  render::SensorOptions sensor;
  sensor.bit_depth = 16;
  sensor.seed = 9;
  for (size_t k = 0; k < r.images.size(); ++k) {
    const std::string p = (dir / ("photo_" + std::to_string(k) + ".png")).string();
    image::Write(p, render::SensorToFixed(render::ApplySensor(r.images[k], sensor, k), 16));
    f.photos.push_back(p);
  }
  return f;
}

TEST(CompareOptics, BothScoresHighestAndThePageRendersInChromium) {
  testing::ScratchDir dir;
  const Fixture f = MakeFixture(dir);
  const fs::path out = dir / "out";
  std::vector<std::string> args = {"compare-optics", f.scene.string()};
  for (const std::string& p : f.photos) {
    args.push_back("--photo");
    args.push_back(p);
  }
  for (const std::string& a : {std::string("--brdf"), f.brdf.string(), std::string("--textures"),
                               f.textures.string(), std::string("-o"), out.string()}) {
    args.push_back(a);
  }
  const testing::CliResult r = testing::RunCli(args, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;

  const nlohmann::json j = nlohmann::json::parse(ReadFile(out / "compare.json"));
  ASSERT_EQ(j["variants"].size(), 3u);
  std::map<std::string, double> ssim;
  for (const auto& v : j["variants"]) {
    ASSERT_EQ(v["ssim"].size(), 2u);
    ASSERT_EQ(v["l1"].size(), 2u);
    ssim[v["name"].get<std::string>()] = v["mean_ssim"].get<double>();
    for (const auto& img : v["images"]) EXPECT_TRUE(fs::exists(out / img.get<std::string>()));
  }
  ASSERT_EQ(ssim.size(), 3u);
  EXPECT_EQ(j["best"], "both");
  EXPECT_GT(ssim["both"], 0.9);
  EXPECT_GT(ssim["both"], ssim["brdf"] + 0.02);
  EXPECT_GT(ssim["both"], ssim["texture"] + 0.02);
  const auto l1_of = [&](const std::string& name) {
    for (const auto& v : j["variants"]) {
      if (v["name"] == name) return v["mean_l1"].get<double>();
    }
    return -1.0;
  };
  EXPECT_LT(l1_of("both"), l1_of("brdf"));
  EXPECT_LT(l1_of("both"), l1_of("texture"));

  // The page: no network references, every image inline, the table present.
  const fs::path html = out / "compare.html";
  const std::string page = ReadFile(html);
  EXPECT_EQ(page.find("http://"), std::string::npos);
  EXPECT_EQ(page.find("https://"), std::string::npos);
  testing::ChromiumPage chromium;
  ASSERT_TRUE(testing::LoadInChromium(html, dir.path(), 1200, 1400, &chromium));
  const std::string& d = chromium.dom;
  EXPECT_NE(d.find("id=\"compare-table\""), std::string::npos);
  for (const char* row : {"row-brdf", "row-texture", "row-both"}) {
    EXPECT_NE(d.find(row), std::string::npos) << row;
  }
  size_t images = 0;
  for (size_t p = d.find("src=\"data:image/png;base64,"); p != std::string::npos;
       p = d.find("src=\"data:image/png;base64,", p + 1)) {
    ++images;
  }
  EXPECT_EQ(images, 8u);  // 2 photos x (photo + 3 renders)
}

TEST(CompareOptics, TexturesFromAMaterialFileAndBadInputs) {
  testing::ScratchDir dir;
  const Fixture f = MakeFixture(dir);
  const fs::path maps = dir / "maps.yaml";
  WriteFileAtomic(maps,
                  "version: 1\nmaterial:\n  type: principled\n  textures:\n    base_color: "
                  "set/Plate_1K-PNG_Color.png\n    roughness: set/Plate_1K-PNG_Roughness.png\n");
  CompareOpticsRequest q;
  q.scene_path = f.scene.string();
  q.photo_paths = f.photos;
  q.brdf_path = f.brdf.string();
  q.textures_path = maps.string();
  q.output_dir = (dir / "out").string();
  q.exposure = true;
  q.mask = "part";
  const CompareOpticsResult r = RunCompareOptics(q);
  ASSERT_EQ(r.variants.size(), 3u);
  EXPECT_EQ(r.best, "both");
  for (const OpticsVariant& v : r.variants) {
    for (double g : v.gain) EXPECT_GT(g, 0.0);
  }
  // The output folder is not empty now.
  EXPECT_THROW(RunCompareOptics(q), Error);
  q.output_dir = (dir / "out2").string();
  q.photo_paths = {f.photos[0], f.photos[1], f.photos[0]};
  EXPECT_THROW(RunCompareOptics(q), Error);
  q.photo_paths = f.photos;
  q.brdf_path = (dir / "missing.yaml").string();
  EXPECT_THROW(RunCompareOptics(q), Error);
  q.brdf_path = f.brdf.string();
  q.textures_path = f.brdf.string();  // a material file without maps
  EXPECT_THROW(RunCompareOptics(q), Error);
  q.textures_path = maps.string();
  q.mask = "edges";
  EXPECT_THROW(RunCompareOptics(q), Error);
}

}  // namespace
}  // namespace flawforge::fit
