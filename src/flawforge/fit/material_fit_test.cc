// Tests of the photo comparison helpers (photo.h) and of material fitting
// (material_fit.h): losses on fixed inputs, photo decoding, alignment,
// parameter recovery from renders of known materials, errors, and the CLI.
#include "flawforge/fit/material_fit.h"

#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <thread>

#include "flawforge/fit/photo.h"
#include "flawforge/image/io.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/material_io.h"
#include "flawforge/render/scene.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::fit {
namespace {

namespace fs = std::filesystem;
using testing::ErrorOf;
using testing::ScratchDir;

// A half cylinder seen side-on by a telecentric camera (normals sweep across
// the image) under four directional lights: enough variety of half-vectors
// to tell metallic, roughness and base colour apart. `extra` is appended.
std::string SceneText(int size, const std::string& extra = "") {
  return "version: 1\n"
         "seed: 3\n"
         "part: {type: cylinder, radius_mm: 8, length_mm: 16, angle_deg: 180, wall: outer,\n"
         "       edge_length_mm: 0.5}\n"
         "material: {type: principled, base_color: [0.4, 0.4, 0.4], metallic: 0.3,\n"
         "           roughness: 0.7}\n"
         "camera: {type: orthographic, width_px: " +
         std::to_string(size) + ", height_px: " + std::to_string(size) +
         ", field_of_view_mm: 18,\n"
         "         position_mm: [0, 100, 0], look_at_mm: [0, 0, 0], up: [0, 0, 1]}\n"
         "lights:\n"
         "  - {type: directional, azimuth_deg: 0, elevation_deg: 40, irradiance: 2}\n"
         "  - {type: directional, azimuth_deg: 180, elevation_deg: 65, irradiance: 2}\n"
         "  - {type: directional, azimuth_deg: 90, elevation_deg: 50, irradiance: 2}\n"
         "  - {type: directional, azimuth_deg: 0, elevation_deg: 90, irradiance: 1}\n"
         "render: {spp: 4, threads: 2}\n" +
         extra;
}

render::SceneOptions Scene(int size) {
  return render::ParseScene(recipe::Dict::Parse(SceneText(size), "test.yaml"));
}

// The reference material of the recovery tests.
render::Material Truth() {
  render::Material m;
  m.base_color = render::Rgb(0.7f, 0.5f, 0.3f);
  m.metallic = 0.7f;
  m.roughness = 0.4f;
  return m;
}

// One image per light of `scene` rendered with `material` (the "photos"),
// clipped at full scale as the scene's default sensor would.
std::vector<cv::Mat> RenderPhotos(const render::SceneOptions& scene,
                                  const render::Material& material, bool clip = true) {
  const render::BuiltScene built = render::BuildScene(scene);
  ThreadPool pool(2);
  std::vector<cv::Mat> images =
      render::RenderDirect(*built.scene, *built.camera, built.lights, material,
                           render::MakeIntegratorOptions(scene), pool, &built.textures)
          .images;
  if (clip) {
    for (cv::Mat& im : images) im = cv::min(im, 1.0);
  }
  return images;
}

// A smooth, non-periodic test pattern (a few Gaussian blobs).
cv::Mat Blobs(int w, int h) {
  cv::Mat m(h, w, CV_32FC1, cv::Scalar(0.1));
  const float cx[] = {0.3f, 0.62f, 0.45f, 0.8f}, cy[] = {0.35f, 0.3f, 0.7f, 0.75f};
  const float s[] = {0.08f, 0.05f, 0.1f, 0.04f};
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      float v = 0.1f;
      for (int i = 0; i < 4; ++i) {
        const float dx = x / static_cast<float>(w) - cx[i], dy = y / static_cast<float>(h) - cy[i];
        v += 0.6f * std::exp(-(dx * dx + dy * dy) / (2 * s[i] * s[i]));
      }
      m.at<float>(y, x) = v;
    }
  }
  return m;
}

// ---- photo.h ----

TEST(Photo, LossesOnFixedInputs) {
  const cv::Mat a(16, 16, CV_32FC3, cv::Scalar::all(0.2)),
      b(16, 16, CV_32FC3, cv::Scalar::all(0.5));
  EXPECT_NEAR(ImageLoss(Loss::kL1, a, b), 0.3, 1e-6);
  EXPECT_NEAR(ImageLoss(Loss::kL2, a, b), 0.09, 1e-6);
  EXPECT_NEAR(ImageLoss(Loss::kL1, a, a), 0.0, 1e-12);
  EXPECT_NEAR(ImageLoss(Loss::kSsim, a, a), 0.0, 1e-9);
  EXPECT_GT(ImageLoss(Loss::kSsim, a, b), 0.1);

  // Differences only outside the mask do not count; inside they do, averaged
  // over the masked pixels alone.
  cv::Mat mask(16, 16, CV_8UC1, cv::Scalar(0));
  mask(cv::Rect(0, 0, 8, 16)).setTo(255);
  cv::Mat c = a.clone();
  c(cv::Rect(8, 0, 8, 16)).setTo(cv::Scalar::all(0.9));
  EXPECT_NEAR(ImageLoss(Loss::kL1, a, c, mask), 0.0, 1e-12);
  EXPECT_NEAR(ImageLoss(Loss::kL1, a, c), 0.35, 1e-6);
  EXPECT_NEAR(ImageLoss(Loss::kSsim, a, c, mask), 0.0, 1e-9);
  EXPECT_GT(ImageLoss(Loss::kSsim, a, c), 0.05);
  cv::Mat d = a.clone();
  d(cv::Rect(0, 0, 8, 16)).setTo(cv::Scalar::all(0.6));
  EXPECT_NEAR(ImageLoss(Loss::kL2, a, d, mask), 0.16, 1e-6);

  // MS-SSIM needs 176 px a side; it is 0 for identical images.
  EXPECT_THROW(ImageLoss(Loss::kMsSsim, a, b), Error);
  const cv::Mat big = Blobs(192, 192);
  EXPECT_NEAR(ImageLoss(Loss::kMsSsim, big, big), 0.0, 1e-9);
  EXPECT_GT(ImageLoss(Loss::kMsSsim, big, big * 0.5), 0.01);

  EXPECT_THROW(ImageLoss(Loss::kL1, a, cv::Mat(8, 8, CV_32FC3, cv::Scalar::all(0))), Error);
  EXPECT_THROW(ImageLoss(Loss::kL1, a, b, cv::Mat(16, 16, CV_8UC1, cv::Scalar(0))), Error);
}

TEST(Photo, LossNames) {
  for (Loss l : {Loss::kSsim, Loss::kL1, Loss::kL2, Loss::kMsSsim}) {
    EXPECT_EQ(ParseLoss(LossName(l)), l);
  }
  EXPECT_THROW(ParseLoss("l3"), Error);
}

TEST(Photo, ExposureGainIsLeastSquares) {
  const cv::Mat r = Blobs(32, 24);
  EXPECT_NEAR(ExposureGain(r, r * 2.5), 2.5, 1e-5);
  EXPECT_NEAR(ExposureGain(cv::Mat(4, 4, CV_32FC1, cv::Scalar(0)), r(cv::Rect(0, 0, 4, 4))), 1.0,
              0.0);
  // The masked pixels alone decide it.
  cv::Mat p = r * 0.5;
  cv::Mat mask(r.size(), CV_8UC1, cv::Scalar(0));
  mask(cv::Rect(0, 0, 16, 24)).setTo(255);
  p(cv::Rect(16, 0, 16, 24)) *= 9.0;
  EXPECT_NEAR(ExposureGain(r, p, mask), 0.5, 1e-5);
}

TEST(Photo, LoadDecodesSrgb8AndKeeps16BitAndFloatLinear) {
  ScratchDir dir;
  image::Write((dir / "p8.png").string(), cv::Mat(4, 5, CV_8UC3, cv::Scalar(128, 128, 128)));
  image::Write((dir / "p16.png").string(), cv::Mat(4, 5, CV_16UC1, cv::Scalar(32768)));
  image::Write((dir / "pf.exr").string(), cv::Mat(4, 5, CV_32FC3, cv::Scalar(0.25, 0.5, 2.0)));
  const cv::Mat p8 = LoadPhoto((dir / "p8.png").string());
  ASSERT_EQ(p8.type(), CV_32FC3);
  EXPECT_NEAR(p8.at<cv::Vec3f>(1, 1)[0], image::SrgbToLinear(128 / 255.0f), 1e-5);
  EXPECT_NEAR(p8.at<cv::Vec3f>(1, 1)[0], 0.2158, 1e-3);
  const cv::Mat p16 = LoadPhoto((dir / "p16.png").string());
  ASSERT_EQ(p16.type(), CV_32FC1);
  EXPECT_NEAR(p16.at<float>(2, 3), 32768 / 65535.0, 1e-6);
  const cv::Mat pf = LoadPhoto((dir / "pf.exr").string());
  ASSERT_EQ(pf.type(), CV_32FC3);
  EXPECT_FLOAT_EQ(pf.at<cv::Vec3f>(0, 0)[2], 2.0f);
  EXPECT_THROW(LoadPhoto((dir / "missing.png").string()), Error);
  std::ofstream(dir / "junk.png") << "not a png";
  EXPECT_THROW(LoadPhoto((dir / "junk.png").string()), Error);
}

TEST(Photo, MatchChannelsUsesRec709Luminance) {
  const cv::Mat bgr(2, 2, CV_32FC3, cv::Scalar(1.0, 0.5, 0.25));
  const cv::Mat grey = MatchChannels(bgr, 1);
  ASSERT_EQ(grey.type(), CV_32FC1);
  EXPECT_NEAR(grey.at<float>(0, 0), 0.0722 * 1.0 + 0.7152 * 0.5 + 0.2126 * 0.25, 1e-6);
  const cv::Mat back = MatchChannels(grey, 3);
  ASSERT_EQ(back.type(), CV_32FC3);
  EXPECT_FLOAT_EQ(back.at<cv::Vec3f>(1, 1)[2], grey.at<float>(1, 1));
}

TEST(Photo, AlignmentRecoversAKnownShift) {
  const cv::Mat ref = Blobs(64, 64);
  // The photo's content 3 px right and 2 px up of the reference's.
  cv::Mat photo;
  cv::warpAffine(ref, photo, cv::Matx23d(1, 0, 3, 0, 1, -2), ref.size(), cv::INTER_LINEAR,
                 cv::BORDER_REPLICATE);
  const Alignment a = EstimateShift(ref, photo, 8.0);
  EXPECT_NEAR(a.shift_px.x, 3.0, 0.1);
  EXPECT_NEAR(a.shift_px.y, -2.0, 0.1);
  EXPECT_GT(a.response, 0.1);
  cv::Mat valid;
  const cv::Mat back = ApplyAlignment(photo, a, &valid);
  ASSERT_EQ(valid.type(), CV_8UC1);
  EXPECT_EQ(valid.at<uint8_t>(10, 62), 0);  // came from beyond the right border
  EXPECT_EQ(valid.at<uint8_t>(30, 30), 255);
  EXPECT_LT(ImageLoss(Loss::kL1, back, ref, valid), 2e-3);
  EXPECT_GT(ImageLoss(Loss::kL1, photo, ref, valid), 2e-2);
  // Beyond the allowed shift: an error that says the shift.
  try {
    EstimateShift(ref, photo, 2.0);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(e.what_text().find("beyond the 2 px"), std::string::npos) << e.what_text();
  }
}

// ---- material_fit.h ----

TEST(MaterialFit, RecoversMetallicRoughnessAndBaseColour) {
  const render::SceneOptions scene = Scene(48);
  const render::Material truth = Truth();
  const std::vector<cv::Mat> photos = RenderPhotos(scene, truth);
  ASSERT_EQ(photos.size(), 4u);
  MaterialFitOptions o;
  o.progress_interval_s = 0;
  const MaterialFitResult r = FitMaterial(scene, photos, o);
  EXPECT_NEAR(r.fitted.metallic, truth.metallic, 0.05);
  EXPECT_NEAR(r.fitted.roughness, truth.roughness, 0.05);
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(r.fitted.base_color[c], truth.base_color[c], 0.03) << c;
  std::printf(
      "recovered metallic %.4f roughness %.4f base colour (%.4f, %.4f, %.4f), loss %.3g "
      "-> %.3g in %d evaluations\n",
      r.fitted.metallic, r.fitted.roughness, r.fitted.base_color[0], r.fitted.base_color[1],
      r.fitted.base_color[2], r.total_start, r.total_fitted, r.evaluations);
  // What is not fitted stays as the scene had it.
  EXPECT_EQ(r.fitted.specular_ior_level, scene.material.specular_ior_level);
  EXPECT_LT(r.total_fitted, r.total_start * 0.05);
  ASSERT_EQ(r.loss_fitted.size(), 4u);
  EXPECT_EQ(r.evaluations, r.global_evals + r.local_evals + 2);
  EXPECT_GT(r.renders_per_second, 0.0);
  EXPECT_EQ(r.value_names.size(), 5u);
  EXPECT_EQ(r.value_names[0], "base_color.r");
}

TEST(MaterialFit, OnePhotoWithEveryLightAndExposure) {
  const render::SceneOptions scene = Scene(32);
  std::vector<cv::Mat> lights = RenderPhotos(scene, Truth(), /*clip=*/false);
  // A photo 1.7x brighter than the render: the gain absorbs it.
  const cv::Mat all = cv::min((lights[0] + lights[1] + lights[2] + lights[3]) * 1.7, 1.0);
  MaterialFitOptions o;
  o.params = {"roughness"};
  o.loss = "l2";
  o.exposure = true;
  o.global_method = "none";
  o.local_max_evals = 40;
  o.progress_interval_s = 0;
  render::SceneOptions s = scene;
  s.material = Truth();
  s.material.roughness = 0.6f;
  const MaterialFitResult r = FitMaterial(s, {all}, o);
  EXPECT_NEAR(r.fitted.roughness, 0.4, 0.02);
  ASSERT_EQ(r.gain_fitted.size(), 1u);
  EXPECT_NEAR(r.gain_fitted[0], 1.7, 0.02);
}

TEST(MaterialFit, AlignsAShiftedPhoto) {
  const render::SceneOptions scene = Scene(48);
  std::vector<cv::Mat> photos = RenderPhotos(scene, Truth());
  for (cv::Mat& p : photos) {
    cv::Mat moved;
    cv::warpAffine(p, moved, cv::Matx23d(1, 0, 3, 0, 1, 0), p.size());
    p = moved;
  }
  MaterialFitOptions o;
  o.params = {"roughness"};
  o.align = true;
  o.global_method = "none";
  o.local_max_evals = 5;
  o.progress_interval_s = 0;
  const MaterialFitResult r = FitMaterial(scene, photos, o);
  ASSERT_EQ(r.alignment.size(), 4u);
  for (const Alignment& a : r.alignment) {
    EXPECT_NEAR(a.shift_px.x, 3.0, 0.15);
    EXPECT_NEAR(a.shift_px.y, 0.0, 0.15);
  }
}

TEST(MaterialFit, SameResultOnAnyThreadCount) {
  const render::SceneOptions scene = Scene(32);
  const std::vector<cv::Mat> photos = RenderPhotos(scene, Truth());
  MaterialFitOptions o;
  o.global_max_evals = 30;
  o.local_max_evals = 20;
  o.progress_interval_s = 0;
  render::SceneOptions one = scene, two = scene;
  one.render.threads = 1;
  two.render.threads = 2;
  const MaterialFitResult a = FitMaterial(one, photos, o), b = FitMaterial(two, photos, o);
  EXPECT_EQ(a.values_fitted, b.values_fitted);
  EXPECT_EQ(a.total_fitted, b.total_fitted);
}

TEST(MaterialFit, Errors) {
  const render::SceneOptions scene = Scene(32);
  const std::vector<cv::Mat> photos = RenderPhotos(scene, Truth());
  MaterialFitOptions o;
  o.progress_interval_s = 0;
  EXPECT_NE(ErrorOf([&] {
              FitMaterial(scene, {photos[0], photos[1]}, o);
            }).find("got 2 photos for a rig of 4 lights"),
            std::string::npos);
  const cv::Mat small(24, 20, CV_32FC3, cv::Scalar::all(0.1));
  const std::string size = ErrorOf([&] { FitMaterial(scene, {small}, o); });
  EXPECT_NE(size.find("20x24 px but the scene renders 32x32 px"), std::string::npos) << size;

  const render::Material m = scene.material;
  MaterialFitOptions bad = o;
  bad.bounds["roughness"] = {0.0, 2.0};
  EXPECT_NE(ErrorOf([&] { bad.Check(m); })
                .find("bounds [0, 2] of 'roughness' lie outside its "
                      "range [0, 1]"),
            std::string::npos);
  bad = o;
  bad.bounds["roughness"] = {0.5, 0.5};
  EXPECT_NE(ErrorOf([&] { bad.Check(m); }).find("are empty"), std::string::npos);
  bad = o;
  bad.bounds["anisotropic"] = {0.0, 0.5};
  EXPECT_NE(ErrorOf([&] { bad.Check(m); }).find("not fitted"), std::string::npos);
  bad = o;
  bad.params = {"metallic", "shininess"};
  const std::string unknown = ErrorOf([&] { bad.Check(m); });
  EXPECT_NE(unknown.find("unknown fit parameter 'shininess'"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find("specular_ior_level"), std::string::npos) << unknown;
  bad = o;
  bad.params = {"metallic", "metallic"};
  EXPECT_NE(ErrorOf([&] { bad.Check(m); }).find("twice"), std::string::npos);
  bad = o;
  bad.loss = "l3";
  EXPECT_NE(ErrorOf([&] { bad.Check(m); }).find("unknown loss 'l3'"), std::string::npos);
  bad = o;
  bad.global_method = "none";
  bad.local_method = "none";
  EXPECT_NE(ErrorOf([&] { bad.Check(m); }).find("no evaluations"), std::string::npos);
  bad = o;
  bad.params.clear();
  EXPECT_NE(ErrorOf([&] { bad.Check(m); }).find("no parameters"), std::string::npos);
}

TEST(MaterialFit, RecipeSectionIsParsedAndChecked) {
  const recipe::Dict root =
      recipe::Dict::Parse(SceneText(32,
                                    "fit:\n"
                                    "  params: [metallic, roughness, anisotropic]\n"
                                    "  bounds: {roughness: [0.1, 0.8]}\n"
                                    "  loss: l1\n"
                                    "  global: {method: direct_l, max_evals: 50}\n"
                                    "  local: {method: neldermead, max_evals: 20, xtol: 0.001}\n"
                                    "  spp: 2\n"
                                    "  exposure: true\n"
                                    "  align: true\n"
                                    "  max_shift_px: 4\n"
                                    "  mask: part\n"
                                    "  seed: 9\n"),
                          "fit.yaml");
  const MaterialFitOptions o = ParseMaterialFitOptions(root.Child("fit"));
  const render::SceneOptions scene = render::ParseScene(root);  // no unused key
  EXPECT_NO_THROW(o.Check(scene.material));
  EXPECT_EQ(o.params, (std::vector<std::string>{"metallic", "roughness", "anisotropic"}));
  EXPECT_EQ(o.bounds.at("roughness"), std::make_pair(0.1, 0.8));
  EXPECT_EQ(o.loss, "l1");
  EXPECT_EQ(o.global_method, "direct_l");
  EXPECT_EQ(o.global_max_evals, 50);
  EXPECT_EQ(o.local_method, "neldermead");
  EXPECT_EQ(o.local_max_evals, 20);
  EXPECT_DOUBLE_EQ(o.local_xtol, 0.001);
  EXPECT_EQ(o.spp, 2);
  EXPECT_TRUE(o.exposure);
  EXPECT_TRUE(o.align);
  EXPECT_DOUBLE_EQ(o.max_shift_px, 4.0);
  EXPECT_EQ(o.mask, "part");
  EXPECT_EQ(o.seed, 9u);

  // A misspelt key is an unused-key error at its line; a bad value names its place.
  const recipe::Dict typo =
      recipe::Dict::Parse(SceneText(32, "fit: {loss: l1, los: l2}\n"), "typo.yaml");
  (void)ParseMaterialFitOptions(typo.Child("fit"));
  const std::string unused = ErrorOf([&] { render::ParseScene(typo); });
  EXPECT_NE(unused.find("los"), std::string::npos) << unused;
  EXPECT_NE(unused.find("typo.yaml:"), std::string::npos) << unused;
  const std::string bad_loss = ErrorOf([&] {
    ParseMaterialFitOptions(
        recipe::Dict::Parse(SceneText(32, "fit: {loss: l3}\n"), "l.yaml").Child("fit"));
  });
  EXPECT_NE(bad_loss.find("l3"), std::string::npos) << bad_loss;
  EXPECT_NE(
      ErrorOf([&] {
        ParseMaterialFitOptions(
            recipe::Dict::Parse(SceneText(32, "fit: {bounds: {roughness: [0.1]}}\n"), "b.yaml")
                .Child("fit"));
      }).find("[min, max]"),
      std::string::npos);
}

// ---- the command ----

// Writes the scene (with a small fit budget) and one EXR photo per light.
std::vector<std::string> WriteInputs(const ScratchDir& dir, const std::string& scene_path) {
  std::ofstream(scene_path) << SceneText(32,
                                         "fit:\n"
                                         "  params: [base_color, metallic, roughness]\n"
                                         "  global: {max_evals: 40}\n"
                                         "  local: {max_evals: 30}\n");
  const std::vector<cv::Mat> photos = RenderPhotos(Scene(32), Truth());
  std::vector<std::string> args;
  for (size_t k = 0; k < photos.size(); ++k) {
    const std::string p = (dir / ("photo_" + std::to_string(k) + ".exr")).string();
    image::Write(p, photos[k]);
    args.push_back("--photo");
    args.push_back(p);
  }
  return args;
}

TEST(MaterialFit, SceneWithAFitSectionLoadsForOtherCommands) {
  // The example recipe renders, compares and fits: its `fit:` is checked, then set aside.
  const render::SceneOptions scene = LoadSceneAllowingFit(
      (flawforge::testing::SourceDir() / "examples" / "fit_material_cylinder.yaml").string());
  EXPECT_EQ(scene.lights.size(), 4u);
  EXPECT_THROW(
      render::LoadScene(
          (flawforge::testing::SourceDir() / "examples" / "fit_material_cylinder.yaml").string()),
      Error);
  // A typo inside `fit:` is still an error.
  const flawforge::testing::ScratchDir dir;
  const fs::path bad = dir / "bad.yaml";
  {
    std::ofstream f(bad);
    f << SceneText(16, "fit:\n  params: [roughness]\n  los: l1\n");
  }
  try {
    LoadSceneAllowingFit(bad.string());
    ADD_FAILURE() << "no error for fit.los";
  } catch (const Error& e) {
    EXPECT_NE(e.Format().find("los"), std::string::npos) << e.Format();
  }
}

TEST(FitMaterialCommand, WritesMaterialReportAndImages) {
  ScratchDir dir;
  const std::string scene = (dir / "scene.yaml").string();
  std::vector<std::string> args = {"fit-material", scene};
  for (const auto& a : WriteInputs(dir, scene)) args.push_back(a);
  const std::string out = (dir / "out" / "material.yaml").string();
  args.insert(args.end(), {"-o", out, "--threads", "2", "--local-evals", "25"});
  const auto r = testing::RunCli(args, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("fitted 5 value(s) to 4 photo(s)"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("fit-material: local"), std::string::npos) << r.err;

  const render::MaterialFile mf = render::LoadMaterialFile(out);
  const auto report = nlohmann::json::parse(ReadFile(dir / "out" / "fit_report.json"));
  EXPECT_FLOAT_EQ(mf.material.metallic, report["params_fitted"]["metallic"].get<float>());
  EXPECT_FLOAT_EQ(mf.material.roughness, report["params_fitted"]["roughness"].get<float>());
  EXPECT_FLOAT_EQ(mf.material.base_color[1], report["params_fitted"]["base_color.g"].get<float>());
  EXPECT_DOUBLE_EQ(report["params_start"]["metallic"].get<double>(), 0.30000001192092896);
  EXPECT_LT(report["total_loss_fitted"].get<double>(), report["total_loss_start"].get<double>());
  EXPECT_EQ(report["local"]["evaluations"].get<int>(), 25);  // the flag won over the recipe
  EXPECT_EQ(report["global"]["evaluations"].get<int>(), 40);
  ASSERT_EQ(report["photos"].size(), 4u);
  for (int k = 0; k < 4; ++k) {
    const auto& p = report["photos"][k];
    EXPECT_LE(p["loss_fitted"].get<double>(), p["loss_start"].get<double>() + 1e-12) << k;
    EXPECT_EQ(p["exposure_gain_fitted"].get<double>(), 1.0);
    const cv::Mat im = image::Read((dir / "out" / p["image"].get<std::string>()).string());
    EXPECT_EQ(im.size(), cv::Size(3 * 32, 32)) << k;
  }
  EXPECT_GT(report["renders_per_second"].get<double>(), 0.0);
}

// kill -9 at points spread over a fit, then the same command again (the
// documented way on: every file is written atomically at the end, so a
// killed fit leaves nothing half-written): the material of an uninterrupted
// fit, to the byte.
TEST(FitMaterialCommand, KilledAnywhereRerunsToTheSameMaterial) {
  ScratchDir dir;
  const std::string scene = (dir / "scene.yaml").string();
  const std::vector<std::string> photos = WriteInputs(dir, scene);
  auto args = [&](const std::string& name) {
    std::vector<std::string> a = {"fit-material", scene};
    a.insert(a.end(), photos.begin(), photos.end());
    a.insert(a.end(), {"-o", (dir / name / "material.yaml").string(), "--threads", "1"});
    return a;
  };
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_EQ(testing::RunCli(args("clean"), dir.path()).exit_code, 0);
  const auto clean_ms =
      std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - t0)
          .count();
  const std::string clean = ReadFile(dir / "clean" / "material.yaml");
  int killed = 0;
  for (const double at : {0.25, 0.5, 0.75, 0.95}) {
    const std::string name = "k" + std::to_string(static_cast<int>(at * 100));
    const pid_t pid = testing::SpawnCli(args(name), dir.path());
    std::this_thread::sleep_for(
        std::chrono::milliseconds(static_cast<int64_t>(at * static_cast<double>(clean_ms))));
    kill(pid, SIGKILL);  // a no-op when the fit has ended: its status then says so
    killed += testing::WaitForExit(pid) == 128 + SIGKILL ? 1 : 0;
    EXPECT_TRUE(!fs::exists(dir / name / "material.yaml") ||
                ReadFile(dir / name / "material.yaml") == clean)
        << "a killed fit left a material that is not the fit's, at " << at;
    ASSERT_EQ(testing::RunCli(args(name), dir.path()).exit_code, 0) << at;
    EXPECT_EQ(ReadFile(dir / name / "material.yaml"), clean) << at;
  }
  EXPECT_GE(killed, 2) << "the fits ended before the kills (clean fit " << clean_ms << " ms)";
}

TEST(FitMaterialCommand, UserErrorsExitWithTwo) {
  ScratchDir dir;
  const std::string scene = (dir / "scene.yaml").string();
  const std::vector<std::string> photos = WriteInputs(dir, scene);
  const std::string out = (dir / "m.yaml").string();
  auto run = [&](std::vector<std::string> extra) {
    std::vector<std::string> args = {"fit-material", scene, "-o", out};
    args.insert(args.end(), extra.begin(), extra.end());
    return testing::RunCli(args, dir.path());
  };
  auto r = run({photos[0], photos[1], photos[2], photos[3]});  // "--photo" "p0" "--photo" "p1"
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("got 2 photos for a rig of 4 lights"), std::string::npos) << r.err;
  r = run({"--photo", (dir / "missing.png").string()});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("missing.png"), std::string::npos) << r.err;
  r = run({"--photo", photos[1], "--bound", "roughness=0,3"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("outside its range"), std::string::npos) << r.err;
  // (Unknown parameters and losses: MaterialFit.Errors, through the same Check().)
  EXPECT_FALSE(fs::exists(out));
}

}  // namespace
}  // namespace flawforge::fit
