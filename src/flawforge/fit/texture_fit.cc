// fit-textures' driver (texture_fit.h): checks the inputs, builds each
// pixel's problem from one geometry pass, the lights' samples with their
// shadow rays, and the photos, solves the pixels in parallel
// (texture_fit_solver.cc), measures the model's residuals with the prior and
// with the fit, and turns the pixels into maps (texture_fit_texels.cc).
#include "flawforge/fit/texture_fit.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "flawforge/fit/texture_fit_internal.h"
#include "flawforge/render/aov.h"
#include "flawforge/render/sensor.h"
#include "flawforge/util/error.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::fit {
namespace {

using render::Frame;
using render::Rgb;
using render::Vec2f;
using render::Vec3f;
using texture_fit_internal::LightTerm;
using texture_fit_internal::PixelFit;
using texture_fit_internal::PixelProblem;

// The shading frame at an AOV pixel as the integrator builds it: the
// interpolated normal, the tangent along dP/du of the hit triangle.
Frame PixelFrame(const render::Scene& scene, const render::AovImages& aov, int x, int y,
                 const Vec3f& ray_dir) {
  const cv::Vec3f nv = aov.normal_world.at<cv::Vec3f>(y, x);
  const cv::Vec3f gv = aov.geometric_normal_world.at<cv::Vec3f>(y, x);
  Vec3f ns(nv[0], nv[1], nv[2]);
  const Vec3f ng(gv[0], gv[1], gv[2]);
  if (ng.dot(ray_dir) > 0.0f) ns = -ns;  // a back face: the frame flips, as the integrator's
  Vec3f tangent = Vec3f::UnitX();
  const geometry::TriangleMesh& mesh =
      scene.mesh(static_cast<uint32_t>(aov.mesh_id.at<int32_t>(y, x)));
  if (!mesh.uvs.empty()) {
    const geometry::Triangle& tri = mesh.triangles[aov.triangle_id.at<int32_t>(y, x)];
    const Vec3f e1 = mesh.positions[tri[1]] - mesh.positions[tri[0]];
    const Vec3f e2 = mesh.positions[tri[2]] - mesh.positions[tri[0]];
    const Vec2f d1 = mesh.uvs[tri[1]] - mesh.uvs[tri[0]];
    const Vec2f d2 = mesh.uvs[tri[2]] - mesh.uvs[tri[0]];
    const float det = d1.x() * d2.y() - d1.y() * d2.x();
    if (std::abs(det) > 1e-20f) {
      const Vec3f dpdu = (d2.y() * e1 - d1.y() * e2) / det;
      if (dpdu.squaredNorm() > 0.0f) tangent = dpdu;
    }
  }
  return Frame::FromXZ(tangent, ns);
}

// Throws for what the fit cannot do: a material not affine in its base
// colour, a conductor without one, triplanar textures, photos of the wrong
// number, size or type.
void CheckFitInputs(const render::SceneOptions& scene, const render::BuiltScene& built,
                    const std::vector<cv::Mat>& photos) {
  const render::Material& material = scene.material;
  // The closed-form colour step needs a model affine in the base colour.
  if (material.type != render::MaterialType::kLambert &&
      material.type != render::MaterialType::kConductor &&
      material.type != render::MaterialType::kPrincipled) {
    throw Error("fit-textures fits maps for lambert, conductor and principled materials only",
                "material.type", "give the scene a principled material as the prior");
  }
  if (material.type == render::MaterialType::kConductor && material.conductor_use_ior) {
    throw Error("a conductor given by its complex IOR has no base colour to fit", "material",
                "use f0 instead of eta/k, or type principled with metallic: 1");
  }
  if (!scene.textures.base_color.empty() || !scene.textures.roughness.empty() ||
      !scene.textures.metallic.empty() || !scene.textures.normal.empty()) {
    if (scene.textures.mapping != render::TextureMapping::kUv) {
      throw Error("fit-textures writes UV-mapped maps, but the scene's textures are triplanar",
                  "material.textures.mapping",
                  "use mapping: uv in the scene (the part's UVs), or leave out its textures");
    }
  }
  const size_t num_lights = built.lights.size();
  if (photos.size() != num_lights) {
    throw Error(
        "fit-textures needs one photo per light of the rig (photo k under light k): "
        "the scene has " +
            std::to_string(num_lights) + " light(s), " + std::to_string(photos.size()) +
            " photo(s) were given",
        {}, "give --photo once per light, in the order of the scene's lights");
  }
  const int w = built.camera->width(), h = built.camera->height();
  for (size_t k = 0; k < photos.size(); ++k) {
    if (photos[k].cols != w || photos[k].rows != h ||
        (photos[k].type() != CV_32FC3 && photos[k].type() != CV_32FC1)) {
      throw Error("photo " + std::to_string(k) + " is " + std::to_string(photos[k].cols) + "x" +
                      std::to_string(photos[k].rows) + ", the scene's camera " + std::to_string(w) +
                      "x" + std::to_string(h),
                  {}, "render the scene at the photo's size (render.width / render.height)");
    }
  }
}

// What every pixel's problem is built from.
struct PixelSetup {
  const render::SceneOptions& scene;
  const render::BuiltScene& built;
  const std::vector<cv::Mat>& photos;
  const render::AovImages& aov;
  // Shadow rays start this far off the surface, mm.
  float offset = 0.0f;
  // Area lights: n_side x n_side stratified samples.
  int n_side = 1;
};

// Builds pixel (x, y)'s problem in `prob` (reused along a row: its vectors
// hold one entry per light) and the sensor's scale there. False when the
// pixel cannot be fitted: seen from behind its shading frame, or no usable
// (unclipped, finite) photo value.
bool SetUpPixel(const PixelSetup& s, int x, int y, PixelProblem* prob, float* scale) {
  const render::Material& material = s.scene.material;
  const render::Camera& camera = *s.built.camera;
  const render::AovImages& aov = s.aov;
  const int w = camera.width(), h = camera.height();
  const size_t num_lights = s.built.lights.size();
  const int n_area = s.n_side * s.n_side;
  const render::Ray cam = camera.GenerateRay(x, y);
  const cv::Vec3f pv = aov.position_mm.at<cv::Vec3f>(y, x);
  const cv::Vec3f gv = aov.geometric_normal_world.at<cv::Vec3f>(y, x);
  const Vec3f pos(pv[0], pv[1], pv[2]);
  Vec3f ng(gv[0], gv[1], gv[2]);
  if (ng.dot(cam.direction) > 0.0f) ng = -ng;
  Frame frame = PixelFrame(*s.built.scene, aov, x, y, cam.direction);
  prob->prior_color = material.type == render::MaterialType::kConductor ? material.conductor_f0
                                                                        : material.base_color;
  prob->prior_roughness = material.roughness;
  prob->prior_metallic = material.metallic;
  if (!s.built.textures.empty()) {
    render::SurfacePoint sp;
    sp.position = pos;
    const cv::Vec2f uv = aov.uv.at<cv::Vec2f>(y, x);
    sp.uv = Vec2f(uv[0], uv[1]);
    sp.frame = frame;
    const render::ShadingOverrides o = s.built.textures.Lookup(sp);
    if (o.has_base_color) prob->prior_color = o.base_color;
    if (o.has_roughness) prob->prior_roughness = o.roughness;
    if (o.has_metallic) prob->prior_metallic = o.metallic;
    frame = s.built.textures.PerturbFrame(sp);
  }
  prob->wo = frame.ToLocal(-cam.direction);
  if (prob->wo.z() <= 0.0f) return false;
  const render::SensorOptions& sensor = s.scene.sensor;
  const float sensor_scale = sensor.enabled
                                 ? static_cast<float>(sensor.exposure * sensor.gain *
                                                      render::VignettingFactor(sensor, x, y, w, h))
                                 : 1.0f;
  *scale = sensor_scale;
  const int n_side = s.n_side;
  bool any = false;
  for (size_t k = 0; k < num_lights; ++k) {
    const render::Light& light = s.built.lights[k];
    std::vector<LightTerm>& terms = prob->terms[k];
    terms.clear();
    const int ns = light.is_delta() ? 1 : n_area;
    for (int i = 0; i < ns; ++i) {
      const int row = i / n_side;  // the sample's row in the n_side x n_side grid
      const Eigen::Vector2f u((static_cast<float>(i % n_side) + 0.5f) / n_side,
                              (static_cast<float>(row) + 0.5f) / n_side);
      const render::LightSample ls =
          light.SampleLi(pos, frame.z, light.is_delta() ? Eigen::Vector2f(0.5f, 0.5f) : u);
      if (!(ls.pdf > 0.0f) || (ls.radiance <= 0.0f).all()) continue;
      const Vec3f wi = frame.ToLocal(ls.wi);
      if (wi.z() <= 0.0f) continue;
      render::Ray shadow;
      const float side = ng.dot(ls.wi) >= 0.0f ? 1.0f : -1.0f;
      shadow.origin = pos + side * s.offset * ng;
      shadow.direction = ls.wi;
      shadow.t_far = std::isfinite(ls.distance) ? std::max(0.0f, ls.distance - 2.0f * s.offset)
                                                : std::numeric_limits<float>::infinity();
      if (s.built.scene->Occluded(shadow)) continue;
      LightTerm t;
      t.wi = wi;
      t.weight = ls.radiance * (wi.z() / ls.pdf / static_cast<float>(ns));
      terms.push_back(t);
    }
    const cv::Mat& photo = s.photos[k];
    Rgb v;
    if (photo.channels() == 3) {
      const cv::Vec3f& b = photo.at<cv::Vec3f>(y, x);
      v = Rgb(b[2], b[1], b[0]);
    } else {
      v = Rgb::Constant(photo.at<float>(y, x));
    }
    // Clipped or non-finite photo values say nothing about the surface.
    for (int c = 0; c < 3; ++c) {
      prob->use[k][c] = std::isfinite(v[c]) && v[c] < 0.999f ? 1.0f : 0.0f;
      if (prob->use[k][c] > 0.0f) any = true;
    }
    prob->target[k] =
        (v / sensor_scale).unaryExpr([](float t) { return std::isfinite(t) ? t : 0.0f; });
  }
  return any;
}

// Per photo k: the squared residual of the model with `values` against the
// photo over the usable channels, in the photo's units, at sq[k], and the
// number of those channels at n_used[k].
void ModelResiduals(const render::Material& material, const PixelProblem& prob,
                    const PixelFit& values, float scale, float* sq, float* n_used) {
  for (size_t k = 0; k < prob.terms.size(); ++k) {
    render::ShadingOverrides o;
    o.has_base_color = o.has_roughness = o.has_metallic = true;
    o.base_color = values.color;
    o.roughness = values.roughness;
    o.metallic = values.metallic;
    const render::Bsdf bsdf = render::MakeBsdf(material, &o);
    Rgb m = Rgb::Zero();
    for (const LightTerm& t : prob.terms[k]) m += bsdf.Eval(prob.wo, t.wi) * t.weight;
    const Rgb r = (m - prob.target[k]) * scale;
    sq[k] = (prob.use[k] * r * r).sum();
    n_used[k] = prob.use[k].sum();
  }
}

// The solved pixels (index y * w + x), each written by its row's task only.
struct PixelResults {
  std::vector<PixelFit> fits;
  std::vector<uint8_t> fitted;
  // Per pixel and photo (index px * num_lights + k): the squared residuals
  // of the model with the prior and with the fit, and the channels used.
  std::vector<float> sq_before, sq_after, n_used;
};

// Sets up and solves every part pixel, rows in parallel.
PixelResults FitPixels(const PixelSetup& s, const TextureFitOptions& options, ThreadPool& pool) {
  const render::Material& material = s.scene.material;
  const int w = s.built.camera->width(), h = s.built.camera->height();
  const size_t num_lights = s.built.lights.size();
  const size_t num_px = static_cast<size_t>(w) * static_cast<size_t>(h);
  PixelResults r;
  r.fits.resize(num_px);
  r.sq_before.assign(num_px * num_lights, 0.0f);
  r.sq_after.assign(num_px * num_lights, 0.0f);
  r.n_used.assign(num_px * num_lights, 0.0f);
  r.fitted.assign(num_px, 0);
  ParallelFor(pool, 0, h, [&](int64_t row) {
    const int y = static_cast<int>(row);
    PixelProblem prob;
    prob.terms.resize(num_lights);
    prob.target.resize(num_lights);
    prob.use.resize(num_lights);
    for (int x = 0; x < w; ++x) {
      if (s.aov.mask.at<uint8_t>(y, x) == 0) continue;
      const size_t px = static_cast<size_t>(y) * static_cast<size_t>(w) + static_cast<size_t>(x);
      float scale = 1.0f;
      if (!SetUpPixel(s, x, y, &prob, &scale)) continue;
      const PixelFit fit = texture_fit_internal::SolvePixel(material, prob, options);
      r.fits[px] = fit;
      r.fitted[px] = 1;
      // Residuals of the model with the prior and with the fit, per photo.
      const PixelFit prior{prob.prior_color, prob.prior_roughness, prob.prior_metallic, 0.0};
      ModelResiduals(material, prob, prior, scale, &r.sq_before[px * num_lights],
                     &r.n_used[px * num_lights]);
      ModelResiduals(material, prob, fit, scale, &r.sq_after[px * num_lights],
                     &r.n_used[px * num_lights]);
    }
  });
  return r;
}

// The fitted pixel count and, per photo, the model's RMS residual with the
// prior and with the fit over the channels used.
void SummarisePixels(const PixelResults& r, size_t num_lights, TextureFitResult* result) {
  result->model_rms_before.assign(num_lights, 0.0);
  result->model_rms_after.assign(num_lights, 0.0);
  std::vector<double> count(num_lights, 0.0);
  for (size_t px = 0; px < r.fitted.size(); ++px) {
    if (!r.fitted[px]) continue;
    ++result->pixels_fitted;
    for (size_t k = 0; k < num_lights; ++k) {
      result->model_rms_before[k] += r.sq_before[px * num_lights + k];
      result->model_rms_after[k] += r.sq_after[px * num_lights + k];
      count[k] += r.n_used[px * num_lights + k];
    }
  }
  if (result->pixels_fitted == 0) {
    throw Error("no part pixel could be fitted: every photo is clipped (>= 0.999) or unlit there",
                {},
                "lower the exposure of the photos, or check that photo k was taken under light k");
  }
  for (size_t k = 0; k < num_lights; ++k) {
    result->model_rms_before[k] = std::sqrt(result->model_rms_before[k] / std::max(count[k], 1.0));
    result->model_rms_after[k] = std::sqrt(result->model_rms_after[k] / std::max(count[k], 1.0));
  }
}

}  // namespace

void TextureFitOptions::Check() const {
  FF_CHECK_OPTION(std::isfinite(prior_weight) && prior_weight > 0.0, "prior_weight",
                  "use a small positive weight, e.g. 1e-4");
  FF_CHECK_OPTION(roughness_steps >= 2 && roughness_steps <= 1000, "roughness_steps",
                  "use 2 to 1000 grid points");
  FF_CHECK_OPTION(roughness_min >= 0.0f && roughness_min < 1.0f, "roughness_min",
                  "use a roughness in [0, 1)");
  FF_CHECK_OPTION(metallic_steps >= 2 && metallic_steps <= 1000, "metallic_steps",
                  "use 2 to 1000 grid points");
  FF_CHECK_OPTION(refine_iterations >= 0 && refine_iterations <= 100, "refine_iterations",
                  "use 0 to 100 iterations");
  FF_CHECK_OPTION(texture_width >= 0 && texture_width <= 16384, "texture_width",
                  "use 0 (automatic) or 1 to 16384 texels");
  FF_CHECK_OPTION(texture_height >= 0 && texture_height <= 16384, "texture_height",
                  "use 0 (automatic) or 1 to 16384 texels");
  FF_CHECK_OPTION(area_light_samples >= 1 && area_light_samples <= 4096, "area_light_samples",
                  "use 1 to 4096 samples");
  FF_CHECK_OPTION(threads >= 0, "threads", "use 0 (all cores) or a thread count");
}

TextureFitResult FitTextures(const render::SceneOptions& scene, const render::BuiltScene& built,
                             const std::vector<cv::Mat>& photos, const TextureFitOptions& options) {
  options.Check();
  CheckFitInputs(scene, built, photos);
  ThreadPool pool(options.threads);
  const render::AovImages aov = render::RenderAov(*built.scene, *built.camera, pool);
  render::WarnUnlitLights(aov, built.lights);
  PixelSetup setup{scene, built, photos, aov};
  setup.offset = std::max(1e-6f, 1e-5f * built.scene->bounds().diagonal());
  setup.n_side = std::max(
      1, static_cast<int>(std::lround(std::sqrt(static_cast<double>(options.area_light_samples)))));
  const PixelResults pixels = FitPixels(setup, options, pool);

  TextureFitResult result;
  SummarisePixels(pixels, built.lights.size(), &result);
  texture_fit_internal::MapsFromPixels(pixels.fits, pixels.fitted, aov, scene.material, options,
                                       scene.textures.uv_scale, &result);
  return result;
}

}  // namespace flawforge::fit
