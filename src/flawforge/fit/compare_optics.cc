#include "flawforge/fit/compare_optics.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>

#include "flawforge/fit/material_fit.h"
#include "flawforge/fit/photo.h"
#include "flawforge/fit/texture_fit.h"
#include "flawforge/fit/texture_folder.h"
#include "flawforge/image/io.h"
#include "flawforge/render/aov.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/material_io.h"
#include "flawforge/render/scene.h"
#include "flawforge/report/report.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/thread_pool.h"
#include "flawforge/version.h"

namespace flawforge::fit {
namespace {

namespace fs = std::filesystem;

bool HasMaps(const render::TextureOptions& t) {
  return !t.base_color.empty() || !t.roughness.empty() || !t.metallic.empty() || !t.normal.empty();
}

// The texture set of --textures: a folder of maps or a material file's maps.
render::TextureOptions LoadTextureArgument(const std::string& path) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) {
    TextureMaterialOptions o;
    o.folder = path;
    TextureFolder found = FindTextureFolder(o);
    for (const std::string& w : found.warnings) FF_LOG(Warning) << w;
    for (const std::string& n : found.notes) FF_LOG(Info) << n;
    return found.textures;
  }
  const render::MaterialFile file = render::LoadMaterialFile(path);
  if (!HasMaps(file.textures)) {
    throw Error("the --textures material file has no texture maps", path,
                "give a material file with a 'textures:' section, or a folder of maps");
  }
  return file.textures;
}

// An image for the page and the files: 3 channels, clipped, sRGB, 8-bit.
cv::Mat Display(const cv::Mat& linear) {
  cv::Mat c = MatchChannels(linear, 3);
  cv::Mat clipped;
  cv::min(cv::max(c, 0.0), 1.0, clipped);
  return image::ToFixed(clipped, 8, image::ColorSpace::kSrgb);
}

std::string Fixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

std::string ImageName(const std::string& what, size_t k) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%s_%02zu.png", what.c_str(), k);
  return buf;
}

const char* VariantText(const std::string& name) {
  if (name == "brdf") return "BRDF only";
  if (name == "texture") return "texture only";
  return "BRDF + texture";
}

}  // namespace

void CompareOpticsRequest::Check() const {
  FF_CHECK_OPTION(!scene_path.empty(), "scene", "give the scene recipe");
  FF_CHECK_OPTION(!photo_paths.empty(), "photo", "give the real photo with --photo");
  FF_CHECK_OPTION(!brdf_path.empty(), "brdf", "give the BRDF's material file with --brdf");
  FF_CHECK_OPTION(!textures_path.empty(), "textures",
                  "give a texture folder or a material file with maps with --textures");
  FF_CHECK_OPTION(!output_dir.empty(), "output", "give the output folder with -o");
  FF_CHECK_OPTION(std::isfinite(max_shift_px) && max_shift_px > 0.0, "max-shift-px",
                  "give the largest shift to correct, pixels (> 0)");
  FF_CHECK_OPTION(mask == "all" || mask == "part", "mask", "use all or part");
  FF_CHECK_OPTION(spp >= 0 && spp <= 65536, "spp", "use 0 (the scene's) or 1 to 65536");
}

CompareOpticsResult RunCompareOptics(const CompareOpticsRequest& request) {
  request.Check();
  const fs::path out(request.output_dir);
  std::error_code ec;
  if (fs::exists(out, ec) && !(fs::is_directory(out, ec) && fs::is_empty(out, ec))) {
    throw Error("the output folder is not empty", out.string(),
                "choose a new or empty folder for -o so that nothing in it is overwritten");
  }
  render::SceneOptions scene = fit::LoadSceneAllowingFit(request.scene_path);
  if (request.threads >= 0) scene.render.threads = request.threads;
  const render::MaterialFile brdf = render::LoadMaterialFile(request.brdf_path);
  if (HasMaps(brdf.textures)) {
    FF_LOG(Warning) << "compare-optics: the --brdf material's own texture maps are left out ("
                    << request.brdf_path << ")";
  }
  const render::TextureOptions maps = LoadTextureArgument(request.textures_path);
  std::vector<cv::Mat> photos;
  for (const std::string& p : request.photo_paths) photos.push_back(LoadPhoto(p));

  const render::BuiltScene built = render::BuildScene(scene);
  const size_t num_lights = built.lights.size();
  const bool per_light = photos.size() == num_lights;
  if (!per_light && photos.size() != 1) {
    throw Error("the scene has " + std::to_string(num_lights) + " light(s) but " +
                    std::to_string(photos.size()) + " photos were given",
                request.scene_path,
                "give one photo per light (photo k under light k), or one photo lit by all");
  }
  ThreadPool pool(scene.render.threads);
  const render::AovImages aov = render::RenderAov(*built.scene, *built.camera, pool);
  for (size_t k = 0; k < photos.size(); ++k) {
    if (photos[k].cols != aov.mask.cols || photos[k].rows != aov.mask.rows) {
      throw Error("the photo is " + std::to_string(photos[k].cols) + "x" +
                      std::to_string(photos[k].rows) + " but the scene renders " +
                      std::to_string(aov.mask.cols) + "x" + std::to_string(aov.mask.rows),
                  request.photo_paths[k],
                  "set the scene's render.width / render.height (or camera size) to the photo's");
    }
  }
  render::IntegratorOptions integrator = render::MakeIntegratorOptions(scene);
  if (request.spp > 0) integrator.spp = request.spp;

  CompareOpticsResult result;
  result.variants.resize(3);
  result.variants[0].name = "brdf";
  result.variants[0].material = brdf.material;
  result.variants[1].name = "texture";
  result.variants[1].material = render::Material{};
  result.variants[1].textures = maps;
  result.variants[2].name = "both";
  result.variants[2].material = brdf.material;
  result.variants[2].textures = maps;
  for (OpticsVariant& v : result.variants) {
    const render::TextureSet set = render::TextureSet::Load(v.textures);
    const render::RenderedImages r = render::RenderDirect(*built.scene, *built.camera, built.lights,
                                                          v.material, integrator, pool, &set);
    std::vector<cv::Mat> images;
    if (per_light) {
      images = r.images;
    } else {
      cv::Mat sum = r.images[0].clone();
      for (size_t k = 1; k < r.images.size(); ++k) sum += r.images[k];
      images.push_back(sum);
    }
    for (size_t k = 0; k < images.size(); ++k) {
      v.images.push_back(
          MatchChannels(SensorScaled(images[k], scene.sensor), photos[k].channels()));
    }
  }

  const cv::Mat part_mask = request.mask == "part" ? aov.mask : cv::Mat();
  std::vector<cv::Mat> masks(photos.size(), part_mask);
  result.shifts.assign(photos.size(), cv::Point2d(0, 0));
  result.photos = photos;
  if (request.align) {
    for (size_t k = 0; k < photos.size(); ++k) {
      const Alignment a = EstimateShift(result.variants[2].images[k], photos[k],
                                        request.max_shift_px, request.photo_paths[k]);
      cv::Mat valid;
      result.photos[k] = ApplyAlignment(photos[k], a, &valid);
      masks[k] = part_mask.empty() ? valid : (valid & part_mask);
      result.shifts[k] = a.shift_px;
    }
  }
  for (OpticsVariant& v : result.variants) {
    for (size_t k = 0; k < photos.size(); ++k) {
      cv::Mat& im = v.images[k];
      const double g = request.exposure ? ExposureGain(im, result.photos[k], masks[k]) : 1.0;
      if (g != 1.0) im *= g;
      v.gain.push_back(g);
      v.ssim.push_back(1.0 - ImageLoss(Loss::kSsim, im, result.photos[k], masks[k], &pool));
      v.l1.push_back(ImageLoss(Loss::kL1, im, result.photos[k], masks[k], &pool));
    }
    for (size_t k = 0; k < photos.size(); ++k) {
      v.mean_ssim += v.ssim[k] / static_cast<double>(photos.size());
      v.mean_l1 += v.l1[k] / static_cast<double>(photos.size());
    }
  }
  result.best = result.variants[0].name;
  double best = result.variants[0].mean_ssim;
  for (const OpticsVariant& v : result.variants) {
    if (v.mean_ssim > best) {
      best = v.mean_ssim;
      result.best = v.name;
    }
  }

  fs::create_directories(out, ec);
  if (ec) throw Error("cannot create the output folder: " + ec.message(), out.string());
  nlohmann::json variants = nlohmann::json::array();
  for (const OpticsVariant& v : result.variants) {
    nlohmann::json images = nlohmann::json::array();
    for (size_t k = 0; k < v.images.size(); ++k) {
      image::Write((out / ImageName(v.name, k)).string(), Display(v.images[k]));
      images.push_back(ImageName(v.name, k));
    }
    variants.push_back({{"name", v.name},
                        {"description", VariantText(v.name)},
                        {"ssim", v.ssim},
                        {"l1", v.l1},
                        {"gain", v.gain},
                        {"mean_ssim", v.mean_ssim},
                        {"mean_l1", v.mean_l1},
                        {"images", images}});
  }
  nlohmann::json photo_json = nlohmann::json::array();
  for (size_t k = 0; k < result.photos.size(); ++k) {
    image::Write((out / ImageName("photo", k)).string(), Display(result.photos[k]));
    photo_json.push_back({{"path", request.photo_paths[k]},
                          {"image", ImageName("photo", k)},
                          {"shift_px", {result.shifts[k].x, result.shifts[k].y}}});
  }
  const nlohmann::json report = {{"scene", request.scene_path},
                                 {"brdf", request.brdf_path},
                                 {"textures", request.textures_path},
                                 {"options",
                                  {{"exposure", request.exposure},
                                   {"align", request.align},
                                   {"max_shift_px", request.max_shift_px},
                                   {"mask", request.mask},
                                   {"spp", integrator.spp}}},
                                 {"photos", photo_json},
                                 {"variants", variants},
                                 {"best", result.best}};
  WriteFileAtomic(out / "compare.json", report.dump(2) + "\n");
  WriteFileAtomic(out / "compare.html", CompareOpticsHtml(request, result));
  return result;
}

std::string CompareOpticsHtml(const CompareOpticsRequest& request,
                              const CompareOpticsResult& result) {
  using report::HtmlEscape;
  std::ostringstream s;
  const std::string title = "Surface optics against the photo: BRDF, texture, both";
  s << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"/>"
    << "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"/>"
    << "<title>" << HtmlEscape(title) << "</title><style>" << report::ReportStyle()
    << ".views{display:grid;grid-template-columns:repeat(4,minmax(160px,1fr));gap:12px}"
       ".views figure{margin:0;font-size:12px;color:#444}"
       ".views img{width:100%;height:auto;background:#222;border-radius:4px;"
       "image-rendering:pixelated}"
       "tr.best td{font-weight:600;background:#eef5fb}"
    << "</style></head><body><header><h1 id=\"title\">" << HtmlEscape(title) << "</h1><p>flawforge "
    << FLAWFORGE_VERSION
    << " · one specimen rendered with three surface-optics models and scored against the "
       "real photo (as the paper's Fig. 11)</p></header><main>";

  s << "<section id=\"scores\"><h2>Scores</h2><p class=\"note\">SSIM: 1 is identical (higher "
       "is better); L1: mean absolute difference of linear values (lower is better). Means over "
    << result.photos.size() << " photo(s); the best SSIM is highlighted.</p>"
    << "<table id=\"compare-table\"><tr><th>Model</th><th>SSIM</th><th>L1</th>";
  if (result.photos.size() > 1) {
    for (size_t k = 0; k < result.photos.size(); ++k) s << "<th>SSIM photo " << k << "</th>";
  }
  s << "<th>Material</th></tr>";
  for (const OpticsVariant& v : result.variants) {
    s << "<tr class=\"" << (v.name == result.best ? "best" : "") << "\" id=\"row-" << v.name
      << "\"><td>" << VariantText(v.name) << "</td><td class=\"num\">" << Fixed(v.mean_ssim, 4)
      << "</td><td class=\"num\">" << Fixed(v.mean_l1, 5) << "</td>";
    if (result.photos.size() > 1) {
      for (double x : v.ssim) s << "<td class=\"num\">" << Fixed(x, 4) << "</td>";
    }
    const std::string what = v.name == "brdf" ? request.brdf_path + " (no maps)"
                             : v.name == "texture"
                                 ? "default principled + " + request.textures_path
                                 : request.brdf_path + " + " + request.textures_path;
    s << "<td>" << HtmlEscape(what) << "</td></tr>";
  }
  s << "</table></section>";

  for (size_t k = 0; k < result.photos.size(); ++k) {
    s << "<section class=\"photo\"><h2>Photo " << k << ": "
      << HtmlEscape(fs::path(request.photo_paths[k]).filename().string()) << "</h2>";
    if (result.shifts[k] != cv::Point2d(0, 0)) {
      s << "<p class=\"note\">Aligned by (" << Fixed(result.shifts[k].x, 2) << ", "
        << Fixed(result.shifts[k].y, 2) << ") px.</p>";
    }
    s << "<div class=\"views\"><figure><img alt=\"photo\" src=\""
      << report::PngDataUri(Display(result.photos[k])) << "\"/><figcaption>Real photo"
      << "</figcaption></figure>";
    for (const OpticsVariant& v : result.variants) {
      s << "<figure><img alt=\"" << v.name << "\" src=\""
        << report::PngDataUri(Display(v.images[k])) << "\"/><figcaption>" << VariantText(v.name)
        << " · SSIM " << Fixed(v.ssim[k], 4) << " · L1 " << Fixed(v.l1[k], 5);
      if (v.gain[k] != 1.0) s << " · gain " << Fixed(v.gain[k], 3);
      s << "</figcaption></figure>";
    }
    s << "</div></section>";
  }
  s << "<section id=\"provenance\"><h2>Provenance</h2><table>"
    << "<tr><th>Scene</th><td>" << HtmlEscape(request.scene_path) << "</td></tr>"
    << "<tr><th>BRDF</th><td>" << HtmlEscape(request.brdf_path) << "</td></tr>"
    << "<tr><th>Textures</th><td>" << HtmlEscape(request.textures_path) << "</td></tr>"
    << "<tr><th>Photo handling</th><td>exposure gain " << (request.exposure ? "on" : "off")
    << ", alignment " << (request.align ? "on" : "off") << ", mask " << HtmlEscape(request.mask)
    << "</td></tr></table></section>";
  s << "<footer>Generated by flawforge " << FLAWFORGE_VERSION
    << ". Self-contained page: no scripts, no network.</footer></main></body></html>\n";
  return s.str();
}

}  // namespace flawforge::fit
