#include "flawforge/fit/texture_fit.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "flawforge/fit/material_fit.h"
#include "flawforge/fit/photo.h"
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
namespace {

namespace fs = std::filesystem;
using render::Frame;
using render::Rgb;
using render::Vec2f;
using render::Vec3f;

// One light sample at a pixel: the local direction toward the light and
// Li · cosθ / pdf (zero when shadowed).
struct LightTerm {
  Vec3f wi = Vec3f::UnitZ();
  Rgb weight = Rgb::Zero();
};

// The per-pixel problem: what the photos say and how light arrives.
struct PixelProblem {
  Vec3f wo = Vec3f::UnitZ();
  // Per photo: its light's samples, the photo value divided by the sensor
  // scale (RGB), and which channels are usable (not clipped).
  std::vector<std::vector<LightTerm>> terms;
  std::vector<Rgb> target;
  std::vector<Rgb> use;
  // The prior (the scene's material, or its maps, at this point).
  Rgb prior_color = Rgb::Zero();
  float prior_roughness = 0.5f;
  float prior_metallic = 0.0f;
};

// The solved values at one pixel and the cost.
struct PixelFit {
  Rgb color = Rgb::Zero();
  float roughness = 0.5f;
  float metallic = 0.0f;
  double cost = 0.0;
};

class PixelSolver {
 public:
  PixelSolver(const render::Material& material, const PixelProblem& problem, double lambda)
      : material_(material), p_(problem), lambda_(lambda) {}

  // The best base colour for a given roughness and metallic, and its cost.
  PixelFit Solve(float roughness, float metallic) const {
    const size_t n = p_.terms.size();
    Rgb num = static_cast<float>(lambda_) * p_.prior_color;
    Rgb den = Rgb::Constant(static_cast<float>(lambda_));
    a_.resize(n);
    b_.resize(n);
    render::ShadingOverrides o;
    o.has_base_color = o.has_roughness = o.has_metallic = true;
    o.roughness = roughness;
    o.metallic = metallic;
    o.base_color = Rgb::Zero();
    const render::Bsdf black = render::MakeBsdf(material_, &o);
    o.base_color = Rgb::Ones();
    const render::Bsdf white = render::MakeBsdf(material_, &o);
    for (size_t k = 0; k < n; ++k) {
      Rgb a = Rgb::Zero(), one = Rgb::Zero();
      for (const LightTerm& t : p_.terms[k]) {
        a += black.Eval(p_.wo, t.wi) * t.weight;
        one += white.Eval(p_.wo, t.wi) * t.weight;
      }
      a_[k] = a;
      b_[k] = one - a;
      num += p_.use[k] * b_[k] * (p_.target[k] - a);
      den += p_.use[k] * b_[k] * b_[k];
    }
    PixelFit fit;
    fit.roughness = roughness;
    fit.metallic = metallic;
    fit.color = (num / den).cwiseMax(0.0f).cwiseMin(1.0f);
    double cost = 0.0;
    for (size_t k = 0; k < n; ++k) {
      const Rgb r = a_[k] + b_[k] * fit.color - p_.target[k];
      cost += static_cast<double>((p_.use[k] * r * r).sum());
    }
    cost += lambda_ * static_cast<double>((fit.color - p_.prior_color).square().sum());
    cost += lambda_ * (Sqr(roughness - p_.prior_roughness) + Sqr(metallic - p_.prior_metallic));
    fit.cost = cost;
    return fit;
  }

 private:
  static double Sqr(double x) { return x * x; }
  const render::Material& material_;
  const PixelProblem& p_;
  double lambda_;
  mutable std::vector<Rgb> a_, b_;
};

// Golden-section search of f over [lo, hi]; returns the best evaluated fit.
template <typename F>
PixelFit Golden(F f, float lo, float hi, int iterations, PixelFit best) {
  constexpr float kInvPhi = 0.6180339887f;
  float a = lo, b = hi;
  float c = b - kInvPhi * (b - a), d = a + kInvPhi * (b - a);
  PixelFit fc = f(c), fd = f(d);
  for (int i = 0; i < iterations; ++i) {
    if (fc.cost < fd.cost) {
      b = d;
      d = c;
      fd = fc;
      c = b - kInvPhi * (b - a);
      fc = f(c);
    } else {
      a = c;
      c = d;
      fc = fd;
      d = a + kInvPhi * (b - a);
      fd = f(d);
    }
  }
  for (const PixelFit& x : {fc, fd}) {
    if (x.cost < best.cost) best = x;
  }
  return best;
}

PixelFit SolvePixel(const render::Material& material, const PixelProblem& problem,
                    const TextureFitOptions& options) {
  const PixelSolver solver(material, problem, options.prior_weight);
  const bool has_roughness = material.type != render::MaterialType::kLambert;
  const bool fit_metallic =
      options.fit_metallic && material.type == render::MaterialType::kPrincipled;
  if (!has_roughness) return solver.Solve(problem.prior_roughness, problem.prior_metallic);

  const int nr = options.roughness_steps;
  const float r_lo = options.roughness_min;
  const float r_step = (1.0f - r_lo) / static_cast<float>(nr - 1);
  const int nm = fit_metallic ? options.metallic_steps : 1;
  PixelFit best;
  best.cost = std::numeric_limits<double>::infinity();
  for (int im = 0; im < nm; ++im) {
    const float m =
        fit_metallic ? static_cast<float>(im) / static_cast<float>(nm - 1) : problem.prior_metallic;
    for (int ir = 0; ir < nr; ++ir) {
      const PixelFit f = solver.Solve(r_lo + r_step * static_cast<float>(ir), m);
      if (f.cost < best.cost) best = f;
    }
  }
  // Refine roughness around the best grid point, then metallic at that roughness.
  const float m_best = best.metallic;
  best = Golden([&](float r) { return solver.Solve(r, m_best); },
                std::max(r_lo, best.roughness - r_step), std::min(1.0f, best.roughness + r_step),
                options.refine_iterations, best);
  if (fit_metallic) {
    const float m_step = 1.0f / static_cast<float>(nm - 1);
    const float r_best = best.roughness;
    best = Golden([&](float m) { return solver.Solve(r_best, m); },
                  std::max(0.0f, best.metallic - m_step), std::min(1.0f, best.metallic + m_step),
                  options.refine_iterations, best);
  }
  return best;
}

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

float MedianOf(std::vector<float> v) {
  if (v.empty()) return 0.0f;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  return v[mid];
}

// Wrapped fractional part in [0, 1).
float Wrap(float t) {
  const float f = t - std::floor(t);
  return f >= 1.0f ? 0.0f : f;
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
  const render::Camera& camera = *built.camera;
  const int w = camera.width(), h = camera.height();
  for (size_t k = 0; k < photos.size(); ++k) {
    if (photos[k].cols != w || photos[k].rows != h ||
        (photos[k].type() != CV_32FC3 && photos[k].type() != CV_32FC1)) {
      throw Error("photo " + std::to_string(k) + " is " + std::to_string(photos[k].cols) + "x" +
                      std::to_string(photos[k].rows) + ", the scene's camera " + std::to_string(w) +
                      "x" + std::to_string(h),
                  {}, "render the scene at the photo's size (render.width / render.height)");
    }
  }
  ThreadPool pool(options.threads);
  const render::AovImages aov = render::RenderAov(*built.scene, camera, pool);
  render::WarnUnlitLights(aov, built.lights);
  const float offset = std::max(1e-6f, 1e-5f * built.scene->bounds().diagonal());
  const int n_side = std::max(
      1, static_cast<int>(std::lround(std::sqrt(static_cast<double>(options.area_light_samples)))));
  const int n_area = n_side * n_side;
  const bool textured = !built.textures.empty();
  const float uv_scale = scene.textures.uv_scale;

  // Per pixel results (index y * w + x), written by one task each.
  const size_t num_px = static_cast<size_t>(w) * static_cast<size_t>(h);
  std::vector<PixelFit> fits(num_px);
  std::vector<float> sq_before(num_px * num_lights, 0.0f), sq_after(num_px * num_lights, 0.0f);
  std::vector<float> n_used(num_px * num_lights, 0.0f);
  std::vector<uint8_t> fitted(num_px, 0);

  ParallelFor(pool, 0, h, [&](int64_t row) {
    const int y = static_cast<int>(row);
    PixelProblem prob;
    prob.terms.resize(num_lights);
    prob.target.resize(num_lights);
    prob.use.resize(num_lights);
    for (int x = 0; x < w; ++x) {
      if (aov.mask.at<uint8_t>(y, x) == 0) continue;
      const size_t px = static_cast<size_t>(y) * static_cast<size_t>(w) + static_cast<size_t>(x);
      const render::Ray cam = camera.GenerateRay(x, y);
      const cv::Vec3f pv = aov.position_mm.at<cv::Vec3f>(y, x);
      const cv::Vec3f gv = aov.geometric_normal_world.at<cv::Vec3f>(y, x);
      const Vec3f pos(pv[0], pv[1], pv[2]);
      Vec3f ng(gv[0], gv[1], gv[2]);
      if (ng.dot(cam.direction) > 0.0f) ng = -ng;
      Frame frame = PixelFrame(*built.scene, aov, x, y, cam.direction);
      prob.prior_color = material.type == render::MaterialType::kConductor ? material.conductor_f0
                                                                           : material.base_color;
      prob.prior_roughness = material.roughness;
      prob.prior_metallic = material.metallic;
      if (textured) {
        render::SurfacePoint sp;
        sp.position = pos;
        const cv::Vec2f uv = aov.uv.at<cv::Vec2f>(y, x);
        sp.uv = Vec2f(uv[0], uv[1]);
        sp.frame = frame;
        const render::ShadingOverrides o = built.textures.Lookup(sp);
        if (o.has_base_color) prob.prior_color = o.base_color;
        if (o.has_roughness) prob.prior_roughness = o.roughness;
        if (o.has_metallic) prob.prior_metallic = o.metallic;
        frame = built.textures.PerturbFrame(sp);
      }
      prob.wo = frame.ToLocal(-cam.direction);
      if (prob.wo.z() <= 0.0f) continue;
      const float scale =
          scene.sensor.enabled
              ? static_cast<float>(scene.sensor.exposure * scene.sensor.gain *
                                   render::VignettingFactor(scene.sensor, x, y, w, h))
              : 1.0f;
      bool any = false;
      for (size_t k = 0; k < num_lights; ++k) {
        const render::Light& light = built.lights[k];
        std::vector<LightTerm>& terms = prob.terms[k];
        terms.clear();
        const int ns = light.is_delta() ? 1 : n_area;
        for (int s = 0; s < ns; ++s) {
          const Eigen::Vector2f u((static_cast<float>(s % n_side) + 0.5f) / n_side,
                                  (static_cast<float>(s / n_side) + 0.5f) / n_side);
          const render::LightSample ls =
              light.SampleLi(pos, frame.z, light.is_delta() ? Eigen::Vector2f(0.5f, 0.5f) : u);
          if (!(ls.pdf > 0.0f) || (ls.radiance <= 0.0f).all()) continue;
          const Vec3f wi = frame.ToLocal(ls.wi);
          if (wi.z() <= 0.0f) continue;
          render::Ray shadow;
          const float side = ng.dot(ls.wi) >= 0.0f ? 1.0f : -1.0f;
          shadow.origin = pos + side * offset * ng;
          shadow.direction = ls.wi;
          shadow.t_far = std::isfinite(ls.distance) ? std::max(0.0f, ls.distance - 2.0f * offset)
                                                    : std::numeric_limits<float>::infinity();
          if (built.scene->Occluded(shadow)) continue;
          LightTerm t;
          t.wi = wi;
          t.weight = ls.radiance * (wi.z() / ls.pdf / static_cast<float>(ns));
          terms.push_back(t);
        }
        const cv::Mat& photo = photos[k];
        Rgb v;
        if (photo.channels() == 3) {
          const cv::Vec3f b = photo.at<cv::Vec3f>(y, x);
          v = Rgb(b[2], b[1], b[0]);
        } else {
          v = Rgb::Constant(photo.at<float>(y, x));
        }
        // Clipped or non-finite photo values say nothing about the surface.
        for (int c = 0; c < 3; ++c) {
          prob.use[k][c] = std::isfinite(v[c]) && v[c] < 0.999f ? 1.0f : 0.0f;
          if (prob.use[k][c] > 0.0f) any = true;
        }
        prob.target[k] = (v / scale).unaryExpr([](float t) { return std::isfinite(t) ? t : 0.0f; });
      }
      if (!any) continue;
      PixelFit fit = SolvePixel(material, prob, options);
      fits[px] = fit;
      fitted[px] = 1;
      // Residuals of the model with the prior and with the fit, per photo.
      for (const auto& [values, out] :
           {std::pair{PixelFit{prob.prior_color, prob.prior_roughness, prob.prior_metallic, 0.0},
                      &sq_before},
            std::pair{fit, &sq_after}}) {
        for (size_t k = 0; k < num_lights; ++k) {
          render::ShadingOverrides o;
          o.has_base_color = o.has_roughness = o.has_metallic = true;
          o.base_color = values.color;
          o.roughness = values.roughness;
          o.metallic = values.metallic;
          const render::Bsdf bsdf = render::MakeBsdf(material, &o);
          Rgb m = Rgb::Zero();
          for (const LightTerm& t : prob.terms[k]) m += bsdf.Eval(prob.wo, t.wi) * t.weight;
          const Rgb r = (m - prob.target[k]) * scale;
          (*out)[px * num_lights + k] = (prob.use[k] * r * r).sum();
          n_used[px * num_lights + k] = prob.use[k].sum();
        }
      }
    }
  });

  TextureFitResult result;
  result.model_rms_before.assign(num_lights, 0.0);
  result.model_rms_after.assign(num_lights, 0.0);
  std::vector<double> count(num_lights, 0.0);
  std::vector<float> du, dv;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const size_t px = static_cast<size_t>(y) * static_cast<size_t>(w) + static_cast<size_t>(x);
      if (!fitted[px]) continue;
      ++result.pixels_fitted;
      for (size_t k = 0; k < num_lights; ++k) {
        result.model_rms_before[k] += sq_before[px * num_lights + k];
        result.model_rms_after[k] += sq_after[px * num_lights + k];
        count[k] += n_used[px * num_lights + k];
      }
      // The UV density between neighbouring part pixels sets the default texture size.
      const cv::Vec2f uv = aov.uv.at<cv::Vec2f>(y, x);
      if (x + 1 < w && aov.mask.at<uint8_t>(y, x + 1) != 0) {
        const cv::Vec2f n = aov.uv.at<cv::Vec2f>(y, x + 1);
        du.push_back(std::hypot(n[0] - uv[0], n[1] - uv[1]) * uv_scale);
      }
      if (y + 1 < h && aov.mask.at<uint8_t>(y + 1, x) != 0) {
        const cv::Vec2f n = aov.uv.at<cv::Vec2f>(y + 1, x);
        dv.push_back(std::hypot(n[0] - uv[0], n[1] - uv[1]) * uv_scale);
      }
    }
  }
  if (result.pixels_fitted == 0) {
    throw Error("no part pixel could be fitted: every photo is clipped (>= 0.999) or unlit there",
                {},
                "lower the exposure of the photos, or check that photo k was taken under light k");
  }
  for (size_t k = 0; k < num_lights; ++k) {
    result.model_rms_before[k] = std::sqrt(result.model_rms_before[k] / std::max(count[k], 1.0));
    result.model_rms_after[k] = std::sqrt(result.model_rms_after[k] / std::max(count[k], 1.0));
  }

  int tw = options.texture_width, th = options.texture_height;
  const auto auto_size = [](const std::vector<float>& d) {
    const float m = MedianOf(d);
    return m > 0.0f ? std::clamp(static_cast<int>(std::lround(1.0 / m)), 1, 8192) : 256;
  };
  if (tw == 0) tw = auto_size(du);
  if (th == 0) th = auto_size(dv);

  // Splat pixels onto texels in a fixed order (deterministic sums).
  cv::Mat sum_c(th, tw, CV_64FC3, cv::Scalar::all(0)), sum_r(th, tw, CV_64F, cv::Scalar(0)),
      sum_m(th, tw, CV_64F, cv::Scalar(0)), cnt(th, tw, CV_64F, cv::Scalar(0));
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const size_t px = static_cast<size_t>(y) * static_cast<size_t>(w) + static_cast<size_t>(x);
      if (!fitted[px]) continue;
      const cv::Vec2f uv = aov.uv.at<cv::Vec2f>(y, x);
      const float u = Wrap(uv[0] * uv_scale), v = Wrap(uv[1] * uv_scale);
      const int tx = std::clamp(static_cast<int>(u * static_cast<float>(tw)), 0, tw - 1);
      const int ty = std::clamp(static_cast<int>((1.0f - v) * static_cast<float>(th)), 0, th - 1);
      const PixelFit& f = fits[px];
      sum_c.at<cv::Vec3d>(ty, tx) += cv::Vec3d(f.color[2], f.color[1], f.color[0]);
      sum_r.at<double>(ty, tx) += f.roughness;
      sum_m.at<double>(ty, tx) += f.metallic;
      cnt.at<double>(ty, tx) += 1.0;
    }
  }
  result.coverage = cv::Mat(th, tw, CV_8U, cv::Scalar(0));
  int64_t covered = 0;
  for (int y = 0; y < th; ++y) {
    for (int x = 0; x < tw; ++x) {
      if (cnt.at<double>(y, x) > 0.0) {
        result.coverage.at<uint8_t>(y, x) = 255;
        ++covered;
      }
    }
  }
  result.coverage_fraction = static_cast<double>(covered) / (static_cast<double>(tw) * th);
  // Two passes of hole filling: an empty texel with observed (or filled)
  // neighbours takes their mean.
  for (int pass = 0; pass < 2; ++pass) {
    const cv::Mat c0 = sum_c.clone(), r0 = sum_r.clone(), m0 = sum_m.clone(), n0 = cnt.clone();
    for (int y = 0; y < th; ++y) {
      for (int x = 0; x < tw; ++x) {
        if (n0.at<double>(y, x) > 0.0) continue;
        cv::Vec3d c(0, 0, 0);
        double r = 0, m = 0, n = 0;
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dx = -1; dx <= 1; ++dx) {
            const int yy = y + dy, xx = x + dx;
            if (yy < 0 || yy >= th || xx < 0 || xx >= tw) continue;
            const double nn = n0.at<double>(yy, xx);
            if (nn <= 0.0) continue;
            c += c0.at<cv::Vec3d>(yy, xx) / nn;
            r += r0.at<double>(yy, xx) / nn;
            m += m0.at<double>(yy, xx) / nn;
            n += 1.0;
          }
        }
        // At least two neighbours: a hole between observed texels, not the
        // edge of the observed region growing outward.
        if (n < 2.0) continue;
        sum_c.at<cv::Vec3d>(y, x) = c / n;
        sum_r.at<double>(y, x) = r / n;
        sum_m.at<double>(y, x) = m / n;
        cnt.at<double>(y, x) = 1.0;
        result.coverage.at<uint8_t>(y, x) = 128;
      }
    }
  }
  const Rgb prior_c = material.type == render::MaterialType::kConductor ? material.conductor_f0
                                                                        : material.base_color;
  result.base_color = cv::Mat(th, tw, CV_32FC3);
  result.roughness = cv::Mat(th, tw, CV_32F);
  if (options.fit_metallic && material.type == render::MaterialType::kPrincipled) {
    result.metallic = cv::Mat(th, tw, CV_32F);
  }
  for (int y = 0; y < th; ++y) {
    for (int x = 0; x < tw; ++x) {
      const double n = cnt.at<double>(y, x);
      if (n > 0.0) {
        const cv::Vec3d c = sum_c.at<cv::Vec3d>(y, x) / n;
        result.base_color.at<cv::Vec3f>(y, x) =
            cv::Vec3f(static_cast<float>(c[0]), static_cast<float>(c[1]), static_cast<float>(c[2]));
        result.roughness.at<float>(y, x) = static_cast<float>(sum_r.at<double>(y, x) / n);
        if (!result.metallic.empty()) {
          result.metallic.at<float>(y, x) = static_cast<float>(sum_m.at<double>(y, x) / n);
        }
      } else {
        result.base_color.at<cv::Vec3f>(y, x) = cv::Vec3f(prior_c[2], prior_c[1], prior_c[0]);
        result.roughness.at<float>(y, x) = material.roughness;
        if (!result.metallic.empty()) result.metallic.at<float>(y, x) = material.metallic;
      }
    }
  }
  return result;
}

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
  const std::string material_path = (out / "material.yaml").string();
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
  const std::string report_path = (out / "fit_report.json").string();
  WriteFileAtomic(report_path, report.dump(2) + "\n");
  return report_path;
}

}  // namespace flawforge::fit
