#include "flawforge/routes/surface/shading.h"

#include <algorithm>
#include <cmath>

#include "flawforge/image/value_noise.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

// A light prepared for shading: direction toward it and its flat-surface terms.
struct PreparedLight {
  Light light;
  cv::Vec3f l, h;  // unit direction to the light, Blinn-Phong half vector
};

cv::Vec3f Normalized(const cv::Vec3f& v) { return v / static_cast<float>(cv::norm(v)); }

PreparedLight Prepare(const Light& light) {
  const double az = light.azimuth_deg * kDegToRad, el = light.elevation_deg * kDegToRad;
  PreparedLight p{light, {}, {}};
  p.l =
      cv::Vec3f(static_cast<float>(std::cos(el) * std::cos(az)),
                static_cast<float>(std::cos(el) * std::sin(az)), static_cast<float>(std::sin(el)));
  p.h = Normalized(p.l + cv::Vec3f(0, 0, 1));
  return p;
}

// Radiance factor of a surface with normal n under the prepared lights, each
// with visibility vis[i] (1 = unshadowed).
float Radiance(const ShadingOptions& o, const std::vector<PreparedLight>& lights,
               const cv::Vec3f& n, const float* vis) {
  double s = o.ambient;
  for (size_t i = 0; i < lights.size(); ++i) {
    const double nl = n.dot(lights[i].l);
    if (nl <= 0.0 || vis[i] <= 0.0f) continue;
    const double nh = std::max(0.0f, n.dot(lights[i].h));
    s += lights[i].light.intensity * vis[i] *
         (o.diffuse * nl + o.specular * std::pow(nh, o.shininess));
  }
  return static_cast<float>(s);
}

// Bilinear height at a continuous position (pixel centres at +0.5). Outside
// the image the border value continues: a defect cut by the frame goes on
// beyond it rather than ending in a wall that would cast a false shadow.
float HeightAt(const cv::Mat& height_um, double px, double py) {
  const double fx = px - 0.5, fy = py - 0.5;
  const int x0 = static_cast<int>(std::floor(fx)), y0 = static_cast<int>(std::floor(fy));
  const float tx = static_cast<float>(fx - x0), ty = static_cast<float>(fy - y0);
  auto at = [&](int x, int y) {
    return height_um.at<float>(std::clamp(y, 0, height_um.rows - 1),
                               std::clamp(x, 0, height_um.cols - 1));
  };
  const float a = at(x0, y0) + tx * (at(x0 + 1, y0) - at(x0, y0));
  const float b = at(x0, y0 + 1) + tx * (at(x0 + 1, y0 + 1) - at(x0, y0 + 1));
  return a + ty * (b - a);
}

}  // namespace

void Light::Check() const {
  FF_CHECK_OPTION(elevation_deg > 0 && elevation_deg <= 90, "elevation_deg",
                  "use an angle above the surface in (0, 90] degrees");
  FF_CHECK_OPTION(intensity >= 0, "intensity", "use a relative strength >= 0");
}

void ShadingOptions::Check() const {
  FF_CHECK_OPTION(!lights.empty() && lights.size() <= 16, "lights", "give 1..16 lights");
  for (const auto& l : lights) l.Check();
  FF_CHECK_OPTION(ambient >= 0, "ambient", "use a value >= 0, e.g. 0.15");
  FF_CHECK_OPTION(diffuse >= 0, "diffuse", "use a value >= 0, e.g. 0.75");
  FF_CHECK_OPTION(specular >= 0, "specular", "use a value >= 0, e.g. 0.25");
  FF_CHECK_OPTION(shininess > 0 && shininess <= 10000, "shininess",
                  "use an exponent in (0, 10000]");
  FF_CHECK_OPTION(shadow_softness_um >= 0, "shadow_softness_um", "use 0 (hard) or a height in µm");
  FF_CHECK_OPTION(ambient + diffuse + specular > 0, "ambient",
                  "give at least one of ambient, diffuse, specular > 0");
}

ShadingOptions ParseShadingOptions(const recipe::Dict& section) {
  ShadingOptions o;
  if (section.Has("lights")) {
    o.lights.clear();
    for (const recipe::Dict& d : section.ChildList("lights")) {
      Light l;
      l.azimuth_deg = d.GetDouble("azimuth_deg", l.azimuth_deg);
      l.elevation_deg = d.GetDouble("elevation_deg", l.elevation_deg);
      l.intensity = d.GetDouble("intensity", l.intensity);
      d.Checked([&] { l.Check(); });
      o.lights.push_back(l);
    }
  }
  o.ambient = section.GetDouble("ambient", o.ambient);
  o.diffuse = section.GetDouble("diffuse", o.diffuse);
  o.specular = section.GetDouble("specular", o.specular);
  o.shininess = section.GetDouble("shininess", o.shininess);
  o.shadows = section.GetBool("shadows", o.shadows);
  o.shadow_softness_um = section.GetDouble("shadow_softness_um", o.shadow_softness_um);
  section.Checked([&] { o.Check(); });
  return o;
}

nlohmann::json LightsToJson(const std::vector<Light>& lights) {
  nlohmann::json j = nlohmann::json::array();
  for (const auto& l : lights) {
    j.push_back({{"azimuth_deg", l.azimuth_deg},
                 {"elevation_deg", l.elevation_deg},
                 {"intensity", l.intensity}});
  }
  return j;
}

cv::Vec3f HeightNormal(const cv::Mat& height_um, int x, int y, double pixel_size_um) {
  const int xl = std::max(0, x - 1), xr = std::min(height_um.cols - 1, x + 1);
  const int yt = std::max(0, y - 1), yb = std::min(height_um.rows - 1, y + 1);
  const double dhdx = (height_um.at<float>(y, xr) - height_um.at<float>(y, xl)) /
                      (std::max(1, xr - xl) * pixel_size_um);
  // Camera y points up, image rows go down: the upper row is +y.
  const double dhdy = (height_um.at<float>(yt, x) - height_um.at<float>(yb, x)) /
                      (std::max(1, yb - yt) * pixel_size_um);
  return Normalized(cv::Vec3f(static_cast<float>(-dhdx), static_cast<float>(-dhdy), 1.0f));
}

namespace {

// A light's marching geometry, computed once per light rather than per pixel.
struct March {
  double dx, dy;       // image-plane step toward the light, pixels (rows go down)
  double rise_per_px;  // height gained by the ray per pixel, µm
  bool overhead;       // light on the view axis: nothing can shadow
};

March MakeMarch(const Light& light, double pixel_size_um) {
  const double az = light.azimuth_deg * kDegToRad, el = light.elevation_deg * kDegToRad;
  const bool overhead = el >= M_PI / 2 - 1e-6;
  return {std::cos(az), -std::sin(az), overhead ? 0.0 : pixel_size_um * std::tan(el), overhead};
}

float Visibility(const cv::Mat& height_um, int x, int y, const March& m, double softness_um) {
  const float h0 = height_um.at<float>(y, x);
  if (h0 >= 0.0f || m.overhead) return 1.0f;  // nothing rises above the undamaged surface
  constexpr double kStepPx = 0.5;
  const double max_t = std::min<double>(-h0 / m.rise_per_px, height_um.cols + height_um.rows);
  float vis = 1.0f;
  for (double t = kStepPx; t < max_t; t += kStepPx) {
    const double ray = h0 + t * m.rise_per_px;
    const float hs = HeightAt(height_um, x + 0.5 + t * m.dx, y + 0.5 + t * m.dy);
    const double above = hs - ray;  // > 0: the surface blocks the ray
    if (above <= 0.0) continue;
    if (softness_um <= 0.0) return 0.0f;
    vis = std::min(vis, static_cast<float>(std::max(0.0, 1.0 - above / softness_um)));
    if (vis <= 0.0f) return 0.0f;
  }
  return vis;
}

}  // namespace

float LightVisibility(const cv::Mat& height_um, int x, int y, double pixel_size_um,
                      const Light& light, double softness_um) {
  return Visibility(height_um, x, y, MakeMarch(light, pixel_size_um), softness_um);
}

void ShadeDefects(cv::Mat& image, const cv::Mat& depth_um, double pixel_size_um,
                  const ShadingOptions& o) {
  FF_CHECK(depth_um.type() == CV_32FC1 && depth_um.size() == image.size());
  FF_CHECK(image.type() == CV_32FC1 || image.type() == CV_32FC3);
  std::vector<PreparedLight> lights;
  std::vector<March> marches;
  for (const auto& l : o.lights) {
    lights.push_back(Prepare(l));
    marches.push_back(MakeMarch(l, pixel_size_um));
  }
  const std::vector<float> all_lit(lights.size(), 1.0f);
  const float flat = Radiance(o, lights, cv::Vec3f(0, 0, 1), all_lit.data());
  if (flat <= 0.0f) return;
  const cv::Mat height = -depth_um;
  std::vector<float> vis(lights.size(), 1.0f);
  const int channels = image.channels();
  for (int y = 0; y < depth_um.rows; ++y) {
    const float* d = depth_um.ptr<float>(y);
    float* px = image.ptr<float>(y);
    for (int x = 0; x < depth_um.cols; ++x) {
      if (d[x] <= 0.0f) continue;
      const cv::Vec3f n = HeightNormal(height, x, y, pixel_size_um);
      for (size_t i = 0; i < lights.size(); ++i) {
        vis[i] = o.shadows ? Visibility(height, x, y, marches[i], o.shadow_softness_um) : 1.0f;
      }
      const float factor = Radiance(o, lights, n, vis.data()) / flat;
      for (int c = 0; c < channels; ++c) {
        float& v = px[x * channels + c];
        v = std::clamp(v * factor, 0.0f, 1.0f);
      }
    }
  }
}

void ApplyTint(cv::Mat& image, const cv::Rect& window, const cv::Mat& depth_um,
               double pixel_size_um, const TintOptions& tint, const Rng& rng) {
  FF_CHECK(depth_um.type() == CV_32FC1 && depth_um.size() == window.size());
  FF_CHECK((window & cv::Rect(0, 0, image.cols, image.rows)) == window);
  double max_depth = 0.0;
  cv::minMaxLoc(depth_um, nullptr, &max_depth);
  if (max_depth <= 0.0 || tint.strength <= 0.0) return;
  // Blotchy deposit: coverage and darkness vary on the scale of noise_scale_mm.
  const double cell_px = std::max(1.0, tint.noise_scale_mm * 1000.0 / pixel_size_um);
  cv::Mat cover(window.size(), CV_32FC1, cv::Scalar(0)),
      shade(window.size(), CV_32FC1, cv::Scalar(0));
  image::AddValueNoise(cover, 0.0, cell_px, cell_px, 1.0f, rng, 1, window.tl());
  image::AddValueNoise(shade, 0.0, 0.5 * cell_px, 0.5 * cell_px, 1.0f, rng, 2, window.tl());
  const float amount = static_cast<float>(tint.noise_amount);
  const float strength = static_cast<float>(tint.strength);
  const float inv_max = static_cast<float>(1.0 / max_depth);
  const cv::Vec3f color(static_cast<float>(tint.color_bgr[0]),
                        static_cast<float>(tint.color_bgr[1]),
                        static_cast<float>(tint.color_bgr[2]));
  const float gray = 0.0722f * color[0] + 0.7152f * color[1] + 0.2126f * color[2];
  const int channels = image.channels();
  for (int y = 0; y < window.height; ++y) {
    const float* d = depth_um.ptr<float>(y);
    const float* cv_row = cover.ptr<float>(y);
    const float* sh_row = shade.ptr<float>(y);
    float* px = image.ptr<float>(window.y + y) + window.x * channels;
    for (int x = 0; x < window.width; ++x) {
      if (d[x] <= 0.0f) continue;
      const float w =
          std::clamp(strength * d[x] * inv_max * (1.0f + amount * cv_row[x]), 0.0f, 1.0f);
      const float tone = std::max(0.0f, 1.0f + 0.5f * amount * sh_row[x]);
      for (int c = 0; c < channels; ++c) {
        const float target = (channels == 3 ? color[c] : gray) * tone;
        float& v = px[x * channels + c];
        v = std::clamp(v + w * (target - v), 0.0f, 1.0f);
      }
    }
  }
}

}  // namespace flawforge::surface
