// fit-textures' outputs and command (texture_fit.h): the maps and the
// material file that references them, and RunFitTextures (photos in, aligned
// if asked; maps, material.yaml and fit_report.json out).
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "flawforge/fit/material_fit.h"
#include "flawforge/fit/photo.h"
#include "flawforge/fit/texture_fit.h"
#include "flawforge/image/io.h"
#include "flawforge/render/aov.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/material_io.h"
#include "flawforge/render/sensor.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::fit {

render::TextureOptions FittedTextureOptions(const render::SceneOptions& scene,
                                            const std::string& base_color_path,
                                            const std::string& roughness_path,
                                            const std::string& metallic_path) {
  render::TextureOptions t = scene.textures;
  t.mapping = render::TextureMapping::kUv;
  t.base_color = base_color_path;
  if (scene.material.type != render::MaterialType::kLambert) t.roughness = roughness_path;
  if (!metallic_path.empty()) t.metallic = metallic_path;
  return t;
}

std::string WriteTextureFit(const render::SceneOptions& scene, const TextureFitResult& result,
                            const std::string& dir) {
  const fs::path out(dir);
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) throw Error("cannot create the output folder: " + ec.message(), out.string());
  const std::string bc = fs::absolute(out / "base_color.png").string();
  const std::string rough = fs::absolute(out / "roughness.png").string();
  std::string metal;
  image::Write(bc, image::ToFixed(result.base_color, 16, image::ColorSpace::kSrgb));
  image::Write(rough, image::ToFixed(result.roughness, 16, image::ColorSpace::kLinear));
  if (!result.metallic.empty()) {
    metal = fs::absolute(out / "metallic.png").string();
    image::Write(metal, image::ToFixed(result.metallic, 16, image::ColorSpace::kLinear));
  }
  std::string material_path = (out / "material.yaml").string();
  render::WriteMaterialFile(
      material_path, scene.material, FittedTextureOptions(scene, bc, rough, metal),
      "written by flawforge fit-textures: per-texel maps fitted to photos; texels no pixel saw "
      "keep the scene's material");
  return material_path;
}

cv::Mat SensorScaled(const cv::Mat& linear, const render::SensorOptions& sensor) {
  if (!sensor.enabled) return linear.clone();
  cv::Mat out = linear.clone();
  const int w = out.cols, h = out.rows;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const float s = static_cast<float>(sensor.exposure * sensor.gain *
                                         render::VignettingFactor(sensor, x, y, w, h));
      out.at<cv::Vec3f>(y, x) *= s;
    }
  }
  // A photo cannot hold more than full scale.
  cv::min(out, 1.0, out);
  return out;
}

std::string RunFitTextures(const FitTexturesRun& run) {
  FF_CHECK_OPTION(!run.scene_path.empty(), "scene", "give the scene recipe");
  FF_CHECK_OPTION(!run.photo_paths.empty(), "photo", "give one --photo per light of the scene");
  FF_CHECK_OPTION(!run.output_dir.empty(), "output", "give the output folder with -o");
  FF_CHECK_OPTION(std::isfinite(run.align_max_px) && run.align_max_px >= 0.0, "align",
                  "use 0 (no alignment) or the largest shift to correct, in pixels");
  run.fit.Check();
  const fs::path out(run.output_dir);
  std::error_code ec;
  if (fs::exists(out, ec) && !(fs::is_directory(out, ec) && fs::is_empty(out, ec))) {
    throw Error("the output folder is not empty", out.string(),
                "choose a new or empty folder for -o so that nothing in it is overwritten");
  }
  render::SceneOptions scene = fit::LoadSceneAllowingFit(run.scene_path);
  if (run.fit.threads > 0) scene.render.threads = run.fit.threads;
  const render::BuiltScene built = render::BuildScene(scene);
  if (run.photo_paths.size() != built.lights.size()) {
    throw Error(
        "fit-textures needs one photo per light of the rig (photo k under light k): "
        "the scene has " +
            std::to_string(built.lights.size()) + " light(s), " +
            std::to_string(run.photo_paths.size()) + " photo(s) were given",
        run.scene_path, "give --photo once per light, in the order of the scene's lights");
  }
  std::vector<cv::Mat> photos;
  for (const std::string& p : run.photo_paths) photos.push_back(LoadPhoto(p));
  ThreadPool pool(run.fit.threads);
  const render::AovImages aov = render::RenderAov(*built.scene, *built.camera, pool);
  const render::IntegratorOptions integrator = render::MakeIntegratorOptions(scene);
  const render::RenderedImages before = render::RenderDirect(
      *built.scene, *built.camera, built.lights, scene.material, integrator, pool, &built.textures);
  std::vector<cv::Mat> predicted_before;
  for (const cv::Mat& img : before.images)
    predicted_before.push_back(SensorScaled(img, scene.sensor));

  nlohmann::json photo_json = nlohmann::json::array();
  std::vector<cv::Mat> masks(photos.size());
  for (size_t k = 0; k < photos.size(); ++k) {
    if (photos[k].cols != aov.mask.cols || photos[k].rows != aov.mask.rows) {
      throw Error("the photo is " + std::to_string(photos[k].cols) + "x" +
                      std::to_string(photos[k].rows) + " but the scene renders " +
                      std::to_string(aov.mask.cols) + "x" + std::to_string(aov.mask.rows),
                  run.photo_paths[k],
                  "set the scene's render.width / render.height (or camera size) to the photo's");
    }
    nlohmann::json j = {{"photo", run.photo_paths[k]}, {"light", built.lights[k].name}};
    masks[k] = aov.mask.clone();
    if (run.align_max_px > 0.0) {
      const Alignment a = EstimateShift(MatchChannels(predicted_before[k], photos[k].channels()),
                                        photos[k], run.align_max_px, run.photo_paths[k]);
      cv::Mat valid;
      photos[k] = ApplyAlignment(photos[k], a, &valid);
      // Pixels shifted in from beyond the photo's border are not evidence.
      cv::Mat invalid;
      cv::bitwise_not(valid, invalid);
      photos[k].setTo(cv::Scalar::all(std::numeric_limits<double>::quiet_NaN()), invalid);
      cv::bitwise_and(masks[k], valid, masks[k]);
      j["shift_px"] = {a.shift_px.x, a.shift_px.y};
      j["alignment_response"] = a.response;
    }
    photo_json.push_back(j);
  }

  const TextureFitResult result = FitTextures(scene, built, photos, run.fit);
  const std::string material_path = WriteTextureFit(scene, result, run.output_dir);
  const render::MaterialFile fitted = render::LoadMaterialFile(material_path);
  const render::TextureSet fitted_maps = render::TextureSet::Load(fitted.textures);
  const render::RenderedImages after = render::RenderDirect(
      *built.scene, *built.camera, built.lights, fitted.material, integrator, pool, &fitted_maps);

  const auto residuals = [&](const cv::Mat& render, const cv::Mat& photo, const cv::Mat& mask) {
    const cv::Mat r = MatchChannels(render, photo.channels());
    double sq = 0.0, ab = 0.0, n = 0.0;
    const int ch = photo.channels();
    for (int y = 0; y < photo.rows; ++y) {
      const float* pr = r.ptr<float>(y);
      const float* pp = photo.ptr<float>(y);
      for (int x = 0; x < photo.cols; ++x) {
        if (mask.at<uint8_t>(y, x) == 0) continue;
        for (int c = 0; c < ch; ++c) {
          const double d = static_cast<double>(pr[x * ch + c]) - pp[x * ch + c];
          if (!std::isfinite(d)) continue;
          sq += d * d;
          ab += std::abs(d);
          n += 1.0;
        }
      }
    }
    return std::pair{std::sqrt(sq / std::max(n, 1.0)), ab / std::max(n, 1.0)};
  };
  for (size_t k = 0; k < photos.size(); ++k) {
    const auto [rms0, l10] = residuals(predicted_before[k], photos[k], masks[k]);
    const auto [rms1, l11] =
        residuals(SensorScaled(after.images[k], scene.sensor), photos[k], masks[k]);
    nlohmann::json& j = photo_json[k];
    j["rms_before"] = rms0;
    j["rms_after"] = rms1;
    j["l1_before"] = l10;
    j["l1_after"] = l11;
    j["model_rms_before"] = result.model_rms_before[k];
    j["model_rms_after"] = result.model_rms_after[k];
    FF_LOG(Info) << "photo " << k << " (" << built.lights[k].name << "): RMS residual " << rms0
                 << " -> " << rms1;
  }
  nlohmann::json report = {
      {"scene", run.scene_path},
      {"material", "material.yaml"},
      {"maps", result.metallic.empty() ? nlohmann::json{{"base_color", "base_color.png"},
                                                        {"roughness", "roughness.png"}}
                                       : nlohmann::json{{"base_color", "base_color.png"},
                                                        {"roughness", "roughness.png"},
                                                        {"metallic", "metallic.png"}}},
      {"texture_size", {result.base_color.cols, result.base_color.rows}},
      {"coverage_fraction", result.coverage_fraction},
      {"pixels_fitted", result.pixels_fitted},
      {"options",
       {{"fit_metallic", run.fit.fit_metallic},
        {"prior_weight", run.fit.prior_weight},
        {"roughness_steps", run.fit.roughness_steps},
        {"area_light_samples", run.fit.area_light_samples},
        {"align_max_px", run.align_max_px}}},
      {"photos", photo_json}};
  std::string report_path = (out / "fit_report.json").string();
  WriteFileAtomic(report_path, report.dump(2) + "\n");
  return report_path;
}

}  // namespace flawforge::fit
