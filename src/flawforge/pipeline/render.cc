#include "flawforge/pipeline/render.h"

#include <algorithm>
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "flawforge/image/io.h"
#include "flawforge/ps/normal_io.h"
#include "flawforge/render/aov.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/scene.h"
#include "flawforge/render/sensor.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::pipeline {
namespace {

nlohmann::json ToJson(const Eigen::Vector3f& v) { return {v.x(), v.y(), v.z()}; }

// The per-pixel albedo layer (BGR): the material's base colour (a conductor's
// f0), or its base-colour map, where the camera sees the part.
cv::Mat AlbedoImage(const render::AovImages& aov, const render::Material& material,
                    const render::TextureSet& textures) {
  const render::Rgb c = material.type == render::MaterialType::kConductor ? material.conductor_f0
                                                                          : material.base_color;
  cv::Mat out(aov.mask.size(), CV_32FC3, cv::Scalar::all(0));
  out.setTo(cv::Scalar(c[2], c[1], c[0]), aov.mask);
  if (!textures.Lookup(render::SurfacePoint{}).has_base_color) return out;
  for (int y = 0; y < out.rows; ++y) {
    for (int x = 0; x < out.cols; ++x) {
      if (aov.mask.at<uint8_t>(y, x) == 0) continue;
      render::SurfacePoint p;
      const cv::Vec3f& pos = aov.position_mm.at<cv::Vec3f>(y, x);
      const cv::Vec3f& n = aov.normal_world.at<cv::Vec3f>(y, x);
      const cv::Vec2f& uv = aov.uv.at<cv::Vec2f>(y, x);
      p.position = render::Vec3f(pos[0], pos[1], pos[2]);
      p.uv = render::Vec2f(uv[0], uv[1]);
      p.frame = render::Frame::FromZ(render::Vec3f(n[0], n[1], n[2]));
      const render::ShadingOverrides o = textures.Lookup(p);
      out.at<cv::Vec3f>(y, x) = cv::Vec3f(o.base_color[2], o.base_color[1], o.base_color[0]);
    }
  }
  return out;
}

}  // namespace

void RenderCommandOptions::Check() const {
  FF_CHECK_OPTION(!scene_path.empty(), "scene", "give the scene recipe");
  FF_CHECK_OPTION(!output_dir.empty(), "output", "give the output folder with -o");
}

SceneImages RenderSceneImages(render::SceneOptions scene_options, int threads) {
  if (threads >= 0) scene_options.render.threads = threads;
  render::BuiltScene built = render::BuildScene(scene_options);
  ThreadPool pool(scene_options.render.threads);
  SceneImages s;
  s.num_triangles = built.num_triangles;
  // The geometry pass first: it throws if the camera sees nothing.
  s.aov = render::RenderAov(*built.scene, *built.camera, pool);
  const render::AovImages& aov = s.aov;
  render::WarnUnlitLights(aov, built.lights);
  render::RenderedImages rendered =
      render::RenderDirect(*built.scene, *built.camera, built.lights, scene_options.material,
                           render::MakeIntegratorOptions(scene_options), pool, &built.textures);
  s.linear = std::move(rendered.images);
  for (size_t k = 0; k < s.linear.size(); ++k) {
    const cv::Mat digital = render::ApplySensor(s.linear[k], scene_options.sensor, k);
    s.digital.push_back(render::SensorToFixed(digital, scene_options.sensor.bit_depth));
  }
  s.albedo = AlbedoImage(aov, scene_options.material, built.textures);
  s.defect_mask = cv::Mat(aov.mask.size(), CV_8U, cv::Scalar(0));
  s.defect_id = cv::Mat(aov.mask.size(), CV_16U, cv::Scalar(0));
  std::vector<int64_t> pixel_count(built.defects.size(), 0);
  for (int y = 0; y < aov.defect_id.rows; ++y) {
    for (int x = 0; x < aov.defect_id.cols; ++x) {
      const int32_t id = aov.defect_id.at<int32_t>(y, x);
      if (id < 0) continue;
      s.defect_mask.at<uint8_t>(y, x) = 255;
      s.defect_id.at<uint16_t>(y, x) = static_cast<uint16_t>(std::min(id + 1, 65535));
      if (static_cast<size_t>(id) < pixel_count.size()) ++pixel_count[id];
    }
  }
  for (size_t i = 0; i < built.defects.size(); ++i) {
    const auto& d = built.defects[i];
    s.defects.push_back({{"id", i},
                         {"type", d.type},
                         {"max_depth_um", d.max_depth_um},
                         {"area_mm2", d.area_mm2},
                         {"pixel_count", pixel_count[i]},
                         {"center_mm", {d.center.x(), d.center.y(), d.center.z()}},
                         {"params", d.params}});
  }
  const Eigen::Matrix3f camera_from_world =
      built.camera->camera_from_world().rotation().cast<float>();
  for (size_t k = 0; k < built.lights.size(); ++k) {
    const render::Light& l = built.lights[k];
    nlohmann::json j = {
        {"index", k}, {"name", l.name}, {"power", {l.power[0], l.power[1], l.power[2]}}};
    switch (l.kind) {
      case render::LightKind::kDirectional:
        j["type"] = "directional";
        j["direction_world"] = ToJson(l.direction);
        j["direction_camera"] = ToJson(camera_from_world * l.direction);
        break;
      case render::LightKind::kPoint:
      case render::LightKind::kSpot:
        j["type"] = l.kind == render::LightKind::kPoint ? "point" : "spot";
        j["position_mm"] = ToJson(l.position);
        if (l.kind == render::LightKind::kSpot) j["axis_world"] = ToJson(l.direction);
        break;
      case render::LightKind::kRect:
        j["type"] = "rect";
        j["center_mm"] = ToJson(l.position);
        j["normal_world"] = ToJson(l.direction);
        break;
      case render::LightKind::kDome:
        j["type"] = "dome";
        break;
    }
    s.lights.push_back(j);
  }
  const bool all_directional =
      std::all_of(built.lights.begin(), built.lights.end(),
                  [](const render::Light& l) { return l.kind == render::LightKind::kDirectional; });
  if (all_directional) {
    for (const render::Light& l : built.lights) {
      const Eigen::Vector3f d = (camera_from_world * l.direction).normalized();
      s.light_directions_camera.emplace_back(d.x(), d.y(), d.z());
      s.light_intensities.emplace_back(l.power[0], l.power[1], l.power[2]);
    }
  }
  return s;
}

RenderSummary RunRender(const RenderCommandOptions& opts) {
  opts.Check();
  const fs::path out(opts.output_dir);
  std::error_code ec;
  if (fs::exists(out, ec) && !(fs::is_directory(out, ec) && fs::is_empty(out, ec))) {
    throw Error("the output folder is not empty", out.string(),
                "choose a new or empty folder for -o so that nothing in it is overwritten");
  }
  const SceneImages s = RenderSceneImages(
      opts.load_scene ? opts.load_scene(opts.scene_path) : render::LoadScene(opts.scene_path),
      opts.threads);
  const render::AovImages& aov = s.aov;
  fs::create_directories(out, ec);
  if (ec) throw Error("cannot create the output folder: " + ec.message(), out.string());
  for (size_t k = 0; k < s.linear.size(); ++k) {
    char name[32];
    std::snprintf(name, sizeof(name), "light_%02zu", k);
    image::Write((out / (std::string(name) + ".exr")).string(), s.linear[k]);
    image::Write((out / (std::string(name) + ".png")).string(), s.digital[k]);
  }
  // Normal maps follow the project's file convention (RGB = x, y, z), which
  // ps/normal_io writes; so `flawforge ps --gt OUT/normal.exr` reads them back.
  ps::WriteNormalExr((out / "normal.exr").string(), aov.normal_camera);
  ps::WriteNormalPng((out / "normal.png").string(), aov.normal_camera);
  image::Write((out / "depth.exr").string(), aov.depth_mm);
  image::Write((out / "position.exr").string(), aov.position_mm);
  image::Write((out / "albedo.exr").string(), s.albedo);
  image::Write((out / "defect_depth_um.exr").string(), aov.defect_depth_um);
  image::Write((out / "defect_mask.png").string(), s.defect_mask);
  image::Write((out / "defect_id.png").string(), s.defect_id);
  WriteFileAtomic(out / "defects.json", nlohmann::json{{"defects", s.defects}}.dump(2) + "\n");
  WriteFileAtomic(out / "lights.json", nlohmann::json{{"lights", s.lights}}.dump(2) + "\n");
  // With directional lights only, the folder is also a DiLiGenT-layout capture
  // that `flawforge ps OUT` reads: one direction (toward the light, camera
  // frame) and one RGB intensity per image, the image names, and the part's mask.
  if (!s.light_directions_camera.empty()) {
    std::string directions, intensities, names;
    for (size_t k = 0; k < s.light_directions_camera.size(); ++k) {
      const cv::Vec3d& d = s.light_directions_camera[k];
      const cv::Vec3d& p = s.light_intensities[k];
      char line[160];
      std::snprintf(line, sizeof(line), "%.9g %.9g %.9g\n", d[0], d[1], d[2]);
      directions += line;
      std::snprintf(line, sizeof(line), "%.9g %.9g %.9g\n", p[0], p[1], p[2]);
      intensities += line;
      std::snprintf(line, sizeof(line), "light_%02zu.png\n", k);
      names += line;
    }
    WriteFileAtomic(out / "light_directions.txt", directions);
    WriteFileAtomic(out / "light_intensities.txt", intensities);
    WriteFileAtomic(out / "filenames.txt", names);
    image::Write((out / "mask.png").string(), aov.mask);
  }

  RenderSummary summary;
  summary.num_lights = static_cast<int>(s.linear.size());
  summary.hit_pixels = aov.num_hits;
  summary.num_defects = s.defects.size();
  return summary;
}

}  // namespace flawforge::pipeline
