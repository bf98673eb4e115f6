#include "flawforge/render/integrator.h"

#include <algorithm>
#include <atomic>
#include <cmath>

#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::render {
namespace {

// nx · ny == spp with nx the largest divisor not above sqrt(spp).
void StrataGrid(int spp, int* nx, int* ny) {
  int best = 1;
  for (int d = 1; d * d <= spp; ++d) {
    if (spp % d == 0) best = d;
  }
  *nx = best;
  *ny = spp / best;
}

// Everything shading needs at one hit.
struct ShadingPoint {
  Vec3f position = Vec3f::Zero();
  // Geometric normal on the side the ray came from.
  Vec3f geometric_normal = Vec3f::UnitZ();
  Frame frame;
};

ShadingPoint MakeShadingPoint(const Scene& scene, const Ray& ray, const Hit& hit) {
  const geometry::TriangleMesh& mesh = scene.mesh(hit.mesh_id);
  const geometry::Triangle& tri = mesh.triangles[hit.triangle];
  const float w0 = 1.0f - hit.u - hit.v;
  ShadingPoint sp;
  sp.position = ray.origin + hit.t * ray.direction;
  Vec3f ng = hit.geometric_normal;
  Vec3f ns = ng;
  if (!mesh.normals.empty()) {
    const Vec3f n =
        w0 * mesh.normals[tri[0]] + hit.u * mesh.normals[tri[1]] + hit.v * mesh.normals[tri[2]];
    if (n.squaredNorm() > 1e-12f) ns = n.normalized();
  }
  // Parts are opaque: a back-face hit flips the frame (bsdf.h).
  if (ng.dot(ray.direction) > 0.0f) {
    ng = -ng;
    ns = -ns;
  }
  sp.geometric_normal = ng;
  Vec3f tangent = Vec3f::UnitX();
  if (!mesh.uvs.empty()) {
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
  sp.frame = Frame::FromXZ(tangent, ns);
  return sp;
}

// A ray leaving `sp` toward `dir`, offset to the side `dir` points to.
Ray SpawnRay(const ShadingPoint& sp, const Vec3f& dir, float offset, float distance) {
  Ray r;
  const float side = sp.geometric_normal.dot(dir) >= 0.0f ? 1.0f : -1.0f;
  r.origin = sp.position + side * offset * sp.geometric_normal;
  r.direction = dir;
  r.t_near = 0.0f;
  r.t_far = std::isfinite(distance) ? std::max(0.0f, distance - 2.0f * offset)
                                    : std::numeric_limits<float>::infinity();
  return r;
}

}  // namespace

void IntegratorOptions::Check() const {
  FF_CHECK_OPTION(spp >= 1 && spp <= 65536, "spp", "use 1 to 65536 samples per pixel");
  FF_CHECK_OPTION(bounces >= 0 && bounces <= 16, "bounces", "use 0 to 16 indirect bounces");
  FF_CHECK_OPTION(std::isfinite(ray_offset_mm) && ray_offset_mm >= 0.0, "ray_offset_mm",
                  "use 0 (automatic) or a small positive offset in mm");
}

RenderedImages RenderDirect(const Scene& scene, const Camera& camera,
                            const std::vector<Light>& lights, const Material& material,
                            const IntegratorOptions& options, ThreadPool& pool) {
  options.Check();
  if (lights.empty()) {
    throw Error("the scene has no lights", {}, "add at least one item to 'lights:'");
  }
  const int width = camera.width(), height = camera.height();
  const size_t num_lights = lights.size();
  int nx = 1, ny = 1;
  StrataGrid(options.spp, &nx, &ny);
  const float offset = options.ray_offset_mm > 0.0
                           ? static_cast<float>(options.ray_offset_mm)
                           : std::max(1e-6f, 1e-5f * scene.bounds().diagonal());
  const Bsdf bsdf = MakeBsdf(material);
  const bool specular_only = (bsdf.Flags() & (kBsdfDiffuse | kBsdfGlossy)) == 0;

  RenderedImages out;
  out.images.resize(num_lights);
  for (auto& img : out.images) img = cv::Mat(height, width, CV_32FC3, cv::Scalar::all(0));
  std::atomic<int64_t> hits{0}, shadow_rays{0};
  const float inv_spp = 1.0f / static_cast<float>(options.spp);

  ParallelFor(pool, 0, height, [&](int64_t row) {
    std::vector<Rgb> sum(num_lights);
    int64_t row_hits = 0, row_shadow = 0;
    for (int col = 0; col < width; ++col) {
      std::fill(sum.begin(), sum.end(), Rgb::Zero());
      const Rng pixel_rng(options.seed, static_cast<uint64_t>(row) * width + col, kRenderStream);
      for (int s = 0; s < options.spp; ++s) {
        Rng rng = pixel_rng.Fork(static_cast<uint64_t>(s));
        const float jx = rng.UniformF(), jy = rng.UniformF();
        const Vec2f cell = StratifiedSample2D(s, nx, ny, Vec2f(jx, jy));
        Ray ray =
            camera.GenerateRay(col - 0.5 + cell.x(), static_cast<double>(row) - 0.5 + cell.y());
        Rgb throughput = Rgb::Ones();
        for (int depth = 0; depth <= options.bounces; ++depth) {
          const Hit hit = scene.Intersect(ray);
          if (!hit.valid) break;
          if (depth == 0) ++row_hits;
          const ShadingPoint sp = MakeShadingPoint(scene, ray, hit);
          const Vec3f wo = sp.frame.ToLocal(-ray.direction);
          // Drawn whether used or not, so that the stream never depends on the lights.
          const Vec2f u_light(rng.UniformF(), rng.UniformF());
          const Vec2f u_bsdf(rng.UniformF(), rng.UniformF());
          const float u_lobe = rng.UniformF();
          if (wo.z() <= 0.0f) break;
          if (!specular_only) {
            for (size_t k = 0; k < num_lights; ++k) {
              const LightSample ls = lights[k].SampleLi(sp.position, sp.frame.z, u_light);
              if (!(ls.pdf > 0.0f) || (ls.radiance <= 0.0f).all()) continue;
              const Vec3f wi = sp.frame.ToLocal(ls.wi);
              if (wi.z() <= 0.0f) continue;
              const Rgb f = bsdf.Eval(wo, wi);
              if ((f <= 0.0f).all()) continue;
              ++row_shadow;
              if (scene.Occluded(SpawnRay(sp, ls.wi, offset, ls.distance))) continue;
              sum[k] += throughput * f * (wi.z() * ls.radiance / ls.pdf);
            }
          }
          if (depth == options.bounces) break;
          const BsdfSample bs = bsdf.Sample(wo, u_bsdf, u_lobe);
          if (!bs.valid()) break;
          throughput *= bs.f * (std::abs(bs.wi.z()) / bs.pdf);
          if (!(throughput > 0.0f).any() || !throughput.allFinite()) break;
          const Vec3f wi_world = sp.frame.FromLocal(bs.wi);
          ray = SpawnRay(sp, wi_world, offset, std::numeric_limits<float>::infinity());
        }
      }
      for (size_t k = 0; k < num_lights; ++k) {
        const Rgb v = sum[k] * inv_spp;
        // BGR, as OpenCV and image/io.h.
        out.images[k].at<cv::Vec3f>(static_cast<int>(row), col) = cv::Vec3f(v[2], v[1], v[0]);
      }
    }
    hits += row_hits;
    shadow_rays += row_shadow;
  });
  out.camera_hits = hits.load();
  out.shadow_rays = shadow_rays.load();
  return out;
}

}  // namespace flawforge::render
