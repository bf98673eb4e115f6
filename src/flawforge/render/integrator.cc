#include "flawforge/render/integrator.h"

#include <algorithm>
#include <atomic>
#include <cmath>

#include "flawforge/render/texture.h"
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
  // Interpolated texture coordinates (0 without mesh UVs).
  Vec2f uv = Vec2f::Zero();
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
    sp.uv = w0 * mesh.uvs[tri[0]] + hit.u * mesh.uvs[tri[1]] + hit.v * mesh.uvs[tri[2]];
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

// The power heuristic (β = 2) weight of a sample drawn with density `pdf_a`
// when `pdf_b` is the other technique's density for the same direction.
float PowerHeuristic(float pdf_a, float pdf_b) {
  const float a = pdf_a * pdf_a, b = pdf_b * pdf_b;
  if (!(a > 0.0f)) return 0.0f;
  // Guards overflow for the huge densities of near-mirror lobes.
  if (!std::isfinite(a)) return 1.0f;
  return a / (a + b);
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
                            const IntegratorOptions& options, ThreadPool& pool,
                            const TextureSet* textures) {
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
  const bool textured = textures != nullptr && !textures->empty();
  const Bsdf constant_bsdf = MakeBsdf(material);
  // Area lights and the dome can be reached by BSDF rays (MIS); delta lights cannot.
  std::vector<size_t> area_lights;
  for (size_t k = 0; k < num_lights; ++k) {
    if (!lights[k].is_delta()) area_lights.push_back(k);
  }

  RenderedImages out;
  out.images.resize(num_lights);
  // Every pixel is written below, so no zero fill (it cost ~4% of a 1-spp capture).
  for (auto& img : out.images) img = cv::Mat(height, width, CV_32FC3);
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
        Hit hit = scene.Intersect(ray);
        for (int depth = 0; depth <= options.bounces; ++depth) {
          if (!hit.valid) break;
          if (depth == 0) ++row_hits;
          ShadingPoint sp = MakeShadingPoint(scene, ray, hit);
          // Untextured: the one constant Bsdf, not copied per hit.
          Bsdf textured_bsdf;
          if (textured) {
            SurfacePoint p;
            p.position = sp.position;
            p.uv = sp.uv;
            p.frame = sp.frame;
            const ShadingOverrides overrides = textures->Lookup(p);
            textured_bsdf = MakeBsdf(material, &overrides);
            sp.frame = textures->PerturbFrame(p);
          }
          const Bsdf& bsdf = textured ? textured_bsdf : constant_bsdf;
          const Vec3f wo = sp.frame.ToLocal(-ray.direction);
          // Drawn whether used or not, so that the stream never depends on the lights.
          const Vec2f u_light(rng.UniformF(), rng.UniformF());
          const Vec2f u_bsdf(rng.UniformF(), rng.UniformF());
          const float u_lobe = rng.UniformF();
          if (wo.z() <= 0.0f) break;
          // Near-mirror lobes only: light samples would (almost) never land in
          // the lobe, so BSDF sampling alone carries area lights and the dome.
          const bool specular_only = (bsdf.Flags() & (kBsdfDiffuse | kBsdfGlossy)) == 0;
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
              // MIS with the BSDF sample below (power heuristic); delta lights
              // are found by light sampling only.
              const float w = ls.delta ? 1.0f : PowerHeuristic(ls.pdf, bsdf.Pdf(wo, wi));
              sum[k] += throughput * f * (w * wi.z() * ls.radiance / ls.pdf);
            }
          }
          if (depth == options.bounces && area_lights.empty()) break;
          const BsdfSample bs = bsdf.Sample(wo, u_bsdf, u_lobe);
          if (!bs.valid()) break;
          const Rgb weight = throughput * bs.f * (std::abs(bs.wi.z()) / bs.pdf);
          if (!(weight > 0.0f).any() || !weight.allFinite()) break;
          const Vec3f wi_world = sp.frame.FromLocal(bs.wi);
          ray = SpawnRay(sp, wi_world, offset, std::numeric_limits<float>::infinity());
          // One ray serves the next vertex and the emission of every area light.
          hit = scene.Intersect(ray);
          for (const size_t k : area_lights) {
            float distance = 0.0f;
            const Eigen::Array3f le = lights[k].Le(sp.position, wi_world, &distance);
            if ((le <= 0.0f).all()) continue;
            if (hit.valid && hit.t < distance) continue;  // the part is in the way
            const float w =
                specular_only
                    ? 1.0f
                    : PowerHeuristic(bs.pdf, lights[k].PdfLi(sp.position, sp.frame.z, wi_world));
            sum[k] += weight * le * w;
          }
          throughput = weight;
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
