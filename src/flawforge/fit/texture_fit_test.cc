#include "flawforge/fit/texture_fit.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "flawforge/image/io.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/material_io.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::fit {
namespace {

constexpr int kSize = 64;
// The two regions: left half (x < 32) and right half of the plate.
const cv::Vec3f kColorLeft(0.70f, 0.35f, 0.20f);  // RGB
const cv::Vec3f kColorRight(0.25f, 0.50f, 0.75f);
constexpr float kRoughLeft = 0.3f, kRoughRight = 0.7f;

// A 64 x 64 plate seen straight from above (one pixel per texel), nine
// directional lights at three elevations, an ideal sensor.
std::string SceneYaml(const std::string& material) {
  return "version: 1\n"
         "seed: 3\n"
         "part: {type: plate, width_mm: 20, height_mm: 20, edge_length_mm: 2}\n"
         "material: " +
         material +
         "\n"
         "camera: {type: orthographic, width_px: 64, height_px: 64, field_of_view_mm: 20, "
         "position_mm: [0, 0, 100]}\n"
         "lights:\n"
         "  - {type: ring, count: 4, elevation_deg: 40, irradiance: 2}\n"
         "  - {type: ring, count: 4, elevation_deg: 70, irradiance: 2, start_azimuth_deg: 45}\n"
         "  - {type: directional, elevation_deg: 90, irradiance: 1}\n"
         "render: {spp: 4, threads: 2}\n"
         "sensor: {enabled: false}\n";
}

// Writes the truth maps and renders the nine photos (linear BGR).
std::vector<cv::Mat> RenderTruth(const testing::ScratchDir& dir) {
  cv::Mat color(kSize, kSize, CV_32FC3), rough(kSize, kSize, CV_32F);
  for (int y = 0; y < kSize; ++y) {
    for (int x = 0; x < kSize; ++x) {
      const cv::Vec3f c = x < kSize / 2 ? kColorLeft : kColorRight;
      color.at<cv::Vec3f>(y, x) = cv::Vec3f(c[2], c[1], c[0]);
      rough.at<float>(y, x) = x < kSize / 2 ? kRoughLeft : kRoughRight;
    }
  }
  image::Write((dir / "truth_color.png").string(),
               image::ToFixed(color, 16, image::ColorSpace::kSrgb));
  image::Write((dir / "truth_rough.png").string(),
               image::ToFixed(rough, 16, image::ColorSpace::kLinear));
  const fs::path recipe = dir / "truth.yaml";
  WriteFileAtomic(recipe, SceneYaml("{type: principled, metallic: 0, roughness: 0.5, "
                                    "textures: {base_color: truth_color.png, "
                                    "roughness: truth_rough.png}}"));
  const render::SceneOptions scene = render::LoadScene(recipe.string());
  const render::BuiltScene built = render::BuildScene(scene);
  ThreadPool pool(2);
  return render::RenderDirect(*built.scene, *built.camera, built.lights, scene.material,
                              render::MakeIntegratorOptions(scene), pool, &built.textures)
      .images;
}

// The largest error of a map inside both regions, 4 texels from the
// boundary and from the plate's edges (where the truth map's bilinear lookup
// wraps around).
struct MapErrors {
  double color = 0.0, roughness = 0.0;
};
MapErrors InteriorErrors(const cv::Mat& color_bgr, const cv::Mat& rough) {
  MapErrors e;
  for (int y = 4; y < kSize - 4; ++y) {
    for (int x = 4; x < kSize - 4; ++x) {
      if (x >= kSize / 2 - 4 && x < kSize / 2 + 4) continue;
      const bool left = x < kSize / 2;
      const cv::Vec3f truth = left ? kColorLeft : kColorRight;
      const cv::Vec3f got = color_bgr.at<cv::Vec3f>(y, x);
      for (int c = 0; c < 3; ++c) {
        e.color = std::max(e.color, static_cast<double>(std::abs(got[2 - c] - truth[c])));
      }
      e.roughness = std::max(
          e.roughness,
          static_cast<double>(std::abs(rough.at<float>(y, x) - (left ? kRoughLeft : kRoughRight))));
    }
  }
  return e;
}

TEST(TextureFit, RecoversTwoRegionAlbedoAndRoughnessThroughTheCommand) {
  testing::ScratchDir dir;
  const std::vector<cv::Mat> photos = RenderTruth(dir);
  ASSERT_EQ(photos.size(), 9u);
  FitTexturesRun run;
  // The prior: a uniform grey material, far from both regions.
  const fs::path prior = dir / "prior.yaml";
  WriteFileAtomic(prior, SceneYaml("{type: principled, base_color: [0.5, 0.5, 0.5], metallic: "
                                   "0, roughness: 0.5}"));
  run.scene_path = prior.string();
  for (size_t k = 0; k < photos.size(); ++k) {
    const std::string p = (dir / ("photo_" + std::to_string(k) + ".exr")).string();
    image::Write(p, photos[k]);
    run.photo_paths.push_back(p);
  }
  run.output_dir = (dir / "fit").string();
  run.fit.threads = 2;
  const std::string report_path = RunFitTextures(run);

  // The maps as written (16-bit PNG), read back the way the renderer reads them.
  const cv::Mat color =
      image::ReadLinear((dir / "fit" / "base_color.png").string(), image::ColorSpace::kSrgb);
  const cv::Mat rough =
      image::ReadLinear((dir / "fit" / "roughness.png").string(), image::ColorSpace::kLinear);
  ASSERT_EQ(color.cols, kSize);
  ASSERT_EQ(color.rows, kSize);
  ASSERT_EQ(rough.channels(), 1);
  EXPECT_EQ(image::Read((dir / "fit" / "base_color.png").string()).depth(), CV_16U);
  const MapErrors e = InteriorErrors(color, rough);
  std::printf("interior max error of the written maps: base colour %.4f, roughness %.4f\n", e.color,
              e.roughness);
  EXPECT_LT(e.color, 0.03);
  EXPECT_LT(e.roughness, 0.05);

  // material.yaml refers to the maps by relative paths and loads.
  const std::string yaml = ReadFile(dir / "fit" / "material.yaml");
  EXPECT_NE(yaml.find("base_color.png"), std::string::npos);
  EXPECT_EQ(yaml.find(dir.path().string()), std::string::npos) << yaml;
  const render::MaterialFile mf =
      render::LoadMaterialFile((dir / "fit" / "material.yaml").string());
  EXPECT_TRUE(fs::exists(mf.textures.base_color));
  EXPECT_TRUE(fs::exists(mf.textures.roughness));

  // The re-render with the fitted maps is much closer to every photo.
  const nlohmann::json report = nlohmann::json::parse(ReadFile(report_path));
  ASSERT_EQ(report["photos"].size(), photos.size());
  EXPECT_GT(report["coverage_fraction"].get<double>(), 0.99);
  for (const auto& p : report["photos"]) {
    EXPECT_LT(p["rms_after"].get<double>(), 0.25 * p["rms_before"].get<double>()) << p.dump();
  }
}

TEST(TextureFit, SameMapsOnAnyThreadCountAndMetallicPerTexel) {
  testing::ScratchDir dir;
  const std::vector<cv::Mat> photos = RenderTruth(dir);
  const fs::path prior = dir / "prior.yaml";
  WriteFileAtomic(prior, SceneYaml("{type: principled, base_color: [0.5, 0.5, 0.5], metallic: "
                                   "0.5, roughness: 0.5}"));
  render::SceneOptions scene = render::LoadScene(prior.string());
  const render::BuiltScene built = render::BuildScene(scene);
  TextureFitOptions o;
  o.fit_metallic = true;
  o.metallic_steps = 5;
  o.roughness_steps = 13;
  o.threads = 1;
  const TextureFitResult a = FitTextures(scene, built, photos, o);
  o.threads = 3;
  const TextureFitResult b = FitTextures(scene, built, photos, o);
  ASSERT_FALSE(a.metallic.empty());
  EXPECT_EQ(cv::norm(a.base_color, b.base_color, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.roughness, b.roughness, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.metallic, b.metallic, cv::NORM_INF), 0.0);
  // The truth is a dielectric: metallic comes out near 0 although the prior says 0.5.
  double worst = 0.0;
  for (int y = 4; y < kSize - 4; ++y) {
    for (int x = 4; x < kSize - 4; ++x) {
      if (x >= kSize / 2 - 4 && x < kSize / 2 + 4) continue;
      worst = std::max(worst, static_cast<double>(a.metallic.at<float>(y, x)));
    }
  }
  EXPECT_LT(worst, 0.05);
  const MapErrors e = InteriorErrors(a.base_color, a.roughness);
  EXPECT_LT(e.color, 0.03);
  EXPECT_LT(e.roughness, 0.05);
}

TEST(TextureFit, BadInputsAreUserErrors) {
  testing::ScratchDir dir;
  const fs::path prior = dir / "prior.yaml";
  WriteFileAtomic(prior, SceneYaml("{type: principled}"));
  const render::SceneOptions scene = render::LoadScene(prior.string());
  const render::BuiltScene built = render::BuildScene(scene);
  TextureFitOptions o;
  o.threads = 1;
  // Too few photos.
  std::vector<cv::Mat> photos(2, cv::Mat(kSize, kSize, CV_32FC3, cv::Scalar::all(0.1)));
  EXPECT_THROW(FitTextures(scene, built, photos, o), Error);
  // The wrong size.
  photos.assign(9, cv::Mat(32, 32, CV_32FC3, cv::Scalar::all(0.1)));
  EXPECT_THROW(FitTextures(scene, built, photos, o), Error);
  // Every photo clipped: nothing to fit.
  photos.assign(9, cv::Mat(kSize, kSize, CV_32FC3, cv::Scalar::all(1.0)));
  EXPECT_THROW(FitTextures(scene, built, photos, o), Error);
  o.roughness_steps = 1;
  photos.assign(9, cv::Mat(kSize, kSize, CV_32FC3, cv::Scalar::all(0.1)));
  EXPECT_THROW(FitTextures(scene, built, photos, o), Error);
  // A non-empty output folder.
  FitTexturesRun run;
  run.scene_path = prior.string();
  run.photo_paths = {"missing.png"};
  run.output_dir = dir.path().string();
  EXPECT_THROW(RunFitTextures(run), Error);
}

}  // namespace
}  // namespace flawforge::fit
