#include "flawforge/render/integrator.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <optional>

#include "flawforge/render/texture.h"
#include "flawforge/util/error.h"
#include "flawforge/util/huge_pages.h"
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
  if (!mesh.uvs.empty()) {
    sp.uv = w0 * mesh.uvs[tri[0]] + hit.u * mesh.uvs[tri[1]] + hit.v * mesh.uvs[tri[2]];
  }
  sp.frame = Frame::FromXZ(scene.tangent(hit.mesh_id, hit.triangle), ns);
  return sp;
}

// Sets *r to a ray leaving `sp` toward `dir`, offset to the side `dir` points
// to (in place: shadow rays go straight into their batch). Always inlined:
// GCC leaves it a call in the large row loop, once per light and hit.
inline __attribute__((always_inline)) void SpawnRay(const ShadingPoint& sp, const Vec3f& dir,
                                                    float offset, float distance, Ray* r) {
  const float side = sp.geometric_normal.dot(dir) >= 0.0f ? 1.0f : -1.0f;
  r->origin = sp.position + side * offset * sp.geometric_normal;
  r->direction = dir;
  r->t_near = 0.0f;
  r->t_far = std::isfinite(distance) ? std::max(0.0f, distance - 2.0f * offset)
                                     : std::numeric_limits<float>::infinity();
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

namespace {

// What a camera sample carries from its first hit into the rest of its path.
struct PathState {
  ShadingPoint sp;
  Bsdf bsdf;  // the textured Bsdf (untextured renders use the shared constant one)
  Vec3f wo = Vec3f::UnitZ();
  Vec2f u_bsdf = Vec2f::Zero();
  float u_lobe = 0.0f;
  bool alive = false;  // the path continues past its first vertex
};

// The pixels of a row traced together: their camera rays in one Embree
// packet, then for each light their shadow rays in one packet.
constexpr int kBlock = 16;
using Packet = RayPacket<kBlock>;

// Per-thread scratch of one block, reused by every block.
struct BlockScratch {
  std::vector<Rng> rngs;  // kBlock, with bounces or area lights
  Ray camera_rays[kBlock];
  Hit hits[kBlock];
  ShadingPoint sps[kBlock];
  Vec3f wos[kBlock];
  Vec2f u_lights[kBlock];
  // The Bsdf of each lane (textured renders: its own, in textured_bsdfs).
  const Bsdf* bsdfs[kBlock] = {};
  Bsdf textured_bsdfs[kBlock];
  // Lanes whose hit does next-event estimation.
  int shaded[kBlock] = {};
  PathState paths[kBlock];
  std::vector<Rgb> sums;  // lane-major: sums[lane * num_lights + k]
};

// Everything fixed for one RenderDirect call.
struct RenderContext {
  const Scene* scene = nullptr;
  const std::vector<Light>* lights = nullptr;
  const Material* material = nullptr;
  const TextureSet* textures = nullptr;
  const Bsdf* constant_bsdf = nullptr;
  std::vector<size_t> area_lights;
  // Per light: its sample where that is the same at every point (a
  // directional light's: light.h), so that it is drawn once, not per hit.
  std::vector<std::optional<LightSample>> fixed_samples;
  bool textured = false;
  float offset = 0.0f;
  int bounces = 0;
};

// Fills `sp`'s texture-dependent parts and returns the Bsdf to shade it with
// (`textured_bsdf` holds it when textured).
const Bsdf& ShadeBsdf(const RenderContext& c, ShadingPoint* sp, Bsdf* textured_bsdf) {
  if (!c.textured) return *c.constant_bsdf;
  SurfacePoint p;
  p.position = sp->position;
  p.uv = sp->uv;
  p.frame = sp->frame;
  const ShadingOverrides overrides = c.textures->Lookup(p);
  *textured_bsdf = MakeBsdf(*c.material, &overrides);
  sp->frame = c.textures->PerturbFrame(p);
  return *textured_bsdf;
}

// Next-event estimation at one path vertex: for each light k with a sample
// above the horizon and f > 0, calls emit(k, light_sample, contribution), the
// contribution counting only if the shadow ray toward the sample (SpawnRay)
// is unblocked. The Bsdf is evaluated for up to kChunk lights at once
// (Bsdf::EvalMany).
template <typename Emit>
void SampleLights(const RenderContext& c, const ShadingPoint& sp, const Bsdf& bsdf, const Vec3f& wo,
                  const Vec2f& u_light, const Rgb& throughput, Emit&& emit) {
  constexpr int kChunk = 16;
  const std::vector<Light>& lights = *c.lights;
  LightSample drawn[kChunk];
  const LightSample* samples[kChunk];
  Vec3f wis[kChunk];
  Rgb fs[kChunk];
  size_t ks[kChunk];
  for (size_t k0 = 0; k0 < lights.size(); k0 += kChunk) {
    const size_t k1 = std::min(lights.size(), k0 + kChunk);
    int n = 0;
    for (size_t k = k0; k < k1; ++k) {
      const LightSample* ls = c.fixed_samples[k] ? &*c.fixed_samples[k] : nullptr;
      if (ls == nullptr) {
        drawn[n] = lights[k].SampleLi(sp.position, sp.frame.z, u_light);
        ls = &drawn[n];
      }
      if (!(ls->pdf > 0.0f) || (ls->radiance <= 0.0f).all()) continue;
      const Vec3f wi = sp.frame.ToLocal(ls->wi);
      // Below the horizon: no Bsdf value and no shadow ray.
      if (wi.z() <= 0.0f) continue;
      samples[n] = ls;
      wis[n] = wi;
      ks[n] = k;
      ++n;
    }
    bsdf.EvalMany(wo, wis, n, fs);
    for (int i = 0; i < n; ++i) {
      const Rgb& f = fs[i];
      if ((f <= 0.0f).all()) continue;
      const LightSample& ls = *samples[i];
      const Vec3f& wi = wis[i];
      // MIS with the BSDF sample (power heuristic); delta lights are found by
      // light sampling only.
      const float w = ls.delta ? 1.0f : PowerHeuristic(ls.pdf, bsdf.Pdf(wo, wi));
      emit(ks[i], ls, throughput * f * (w * wi.z() * ls.radiance / ls.pdf));
    }
  }
}

bool SpecularOnly(const Bsdf& bsdf) {
  // Near-mirror lobes only: light samples would (almost) never land in the
  // lobe, so BSDF sampling alone carries area lights and the dome.
  return (bsdf.Flags() & (kBsdfDiffuse | kBsdfGlossy)) == 0;
}

// The rest of a path after its first vertex's light samples: the BSDF ray
// (emission of area lights, MIS) and, with bounces, further vertices with
// scalar shadow rays. Adds into sum[0, num_lights).
void ContinuePath(const RenderContext& c, PathState& path, Rng& rng, Rgb* sum,
                  int64_t* shadow_count) {
  const std::vector<Light>& lights = *c.lights;
  Rgb throughput = Rgb::Ones();
  ShadingPoint sp = path.sp;
  Bsdf textured_bsdf = path.bsdf;
  const Bsdf* bsdf = c.textured ? &textured_bsdf : c.constant_bsdf;
  Vec3f wo = path.wo;
  Vec2f u_bsdf = path.u_bsdf;
  float u_lobe = path.u_lobe;
  for (int depth = 0;; ++depth) {
    const bool specular_only = SpecularOnly(*bsdf);
    if (depth == c.bounces && c.area_lights.empty()) break;
    const BsdfSample bs = bsdf->Sample(wo, u_bsdf, u_lobe);
    if (!bs.valid()) break;
    const Rgb weight = throughput * bs.f * (std::abs(bs.wi.z()) / bs.pdf);
    if (!(weight > 0.0f).any() || !weight.allFinite()) break;
    const Vec3f wi_world = sp.frame.FromLocal(bs.wi);
    Ray ray;
    SpawnRay(sp, wi_world, c.offset, std::numeric_limits<float>::infinity(), &ray);
    // One ray serves the next vertex and the emission of every area light.
    const Hit hit = c.scene->Intersect(ray);
    for (const size_t k : c.area_lights) {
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
    if (depth + 1 > c.bounces || !hit.valid) break;
    // The next vertex, as the first (same draw order).
    sp = MakeShadingPoint(*c.scene, ray, hit);
    bsdf = &ShadeBsdf(c, &sp, &textured_bsdf);
    wo = sp.frame.ToLocal(-ray.direction);
    const Vec2f u_light(rng.UniformF(), rng.UniformF());
    u_bsdf = Vec2f(rng.UniformF(), rng.UniformF());
    u_lobe = rng.UniformF();
    if (wo.z() <= 0.0f) break;
    if (!SpecularOnly(*bsdf)) {
      SampleLights(c, sp, *bsdf, wo, u_light, throughput,
                   [&](size_t k, const LightSample& ls, const Rgb& contribution) {
                     ++*shadow_count;
                     Ray shadow;
                     SpawnRay(sp, ls.wi, c.offset, ls.distance, &shadow);
                     if (!c.scene->Occluded(shadow)) sum[k] += contribution;
                   });
    }
  }
}

// Next-event estimation of light k at the first hits of a block (lanes[0, m)):
// the same samples, Bsdf values and contributions as SampleLights at each of
// them, one packet of shadow rays, and the unoccluded contributions added
// into b.sums[lane * num_lights + k]. Returns the number of shadow rays.
int64_t ShadeBlockLight(const RenderContext& c, BlockScratch& b, int m, size_t k,
                        size_t num_lights) {
  const Light& light = (*c.lights)[k];
  LightSample drawn[kBlock];
  const LightSample* samples[kBlock];
  Vec3f wos[kBlock], wis[kBlock];
  Rgb fs[kBlock];
  int lanes[kBlock];
  int n = 0;
  for (int j = 0; j < m; ++j) {
    const int lane = b.shaded[j];
    const ShadingPoint& sp = b.sps[lane];
    const LightSample* ls = c.fixed_samples[k] ? &*c.fixed_samples[k] : nullptr;
    if (ls == nullptr) {
      drawn[n] = light.SampleLi(sp.position, sp.frame.z, b.u_lights[lane]);
      ls = &drawn[n];
    }
    if (!(ls->pdf > 0.0f) || (ls->radiance <= 0.0f).all()) continue;
    const Vec3f wi = sp.frame.ToLocal(ls->wi);
    // Below the horizon: no Bsdf value and no shadow ray.
    if (wi.z() <= 0.0f) continue;
    samples[n] = ls;
    wos[n] = b.wos[lane];
    wis[n] = wi;
    lanes[n] = lane;
    ++n;
  }
  if (n == 0) return 0;
  if (c.textured) {
    for (int j = 0; j < n; ++j) fs[j] = b.bsdfs[lanes[j]]->Eval(wos[j], wis[j]);
  } else {
    c.constant_bsdf->EvalPairs(wos, wis, n, fs);
  }
  Packet packet;
  std::fill(std::begin(packet.valid), std::end(packet.valid), 0);
  Rgb contributions[kBlock];
  int64_t traced = 0;
  for (int j = 0; j < n; ++j) {
    const Rgb& f = fs[j];
    if ((f <= 0.0f).all()) continue;
    const LightSample& ls = *samples[j];
    const Vec3f& wi = wis[j];
    const int lane = lanes[j];
    // MIS with the BSDF sample (power heuristic); delta lights are found by
    // light sampling only.
    const float w = ls.delta ? 1.0f : PowerHeuristic(ls.pdf, b.bsdfs[lane]->Pdf(wos[j], wi));
    contributions[lane] = f * (w * wi.z() * ls.radiance / ls.pdf);
    Ray shadow;
    SpawnRay(b.sps[lane], ls.wi, c.offset, ls.distance, &shadow);
    packet.Set(lane, shadow);
    ++traced;
  }
  if (traced == 0) return 0;
  bool occluded[kBlock];
  // Parallel rays from neighbouring points: coherent for a directional light.
  c.scene->OccludedPacket(&packet, occluded, light.kind == LightKind::kDirectional);
  for (int lane = 0; lane < kBlock; ++lane) {
    if (packet.valid[lane] == 0 || occluded[lane]) continue;
    b.sums[static_cast<size_t>(lane) * num_lights + k] += contributions[lane];
  }
  return traced;
}

}  // namespace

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
  const Bsdf constant_bsdf = MakeBsdf(material);
  RenderContext c;
  c.scene = &scene;
  c.lights = &lights;
  c.material = &material;
  c.textures = textures;
  c.constant_bsdf = &constant_bsdf;
  c.textured = textures != nullptr && !textures->empty();
  c.offset = options.ray_offset_mm > 0.0 ? static_cast<float>(options.ray_offset_mm)
                                         : std::max(1e-6f, 1e-5f * scene.bounds().diagonal());
  c.bounces = options.bounces;
  // Area lights and the dome can be reached by BSDF rays (MIS); delta lights cannot.
  c.fixed_samples.resize(num_lights);
  for (size_t k = 0; k < num_lights; ++k) {
    if (!lights[k].is_delta()) c.area_lights.push_back(k);
    if (lights[k].kind == LightKind::kDirectional) {
      c.fixed_samples[k] = lights[k].SampleLi(Vec3f::Zero(), Vec3f::UnitZ(), Vec2f::Zero());
    }
  }
  // Whether paths go on past their first vertex's light samples.
  const bool continue_paths = options.bounces > 0 || !c.area_lights.empty();

  RenderedImages out;
  out.images.resize(num_lights);
  // Every pixel is written below, so no zero fill (it cost ~4% of a 1-spp
  // capture); huge pages, because first-touch page faults on 4 KiB pages cost
  // ~13% of a 1-spp capture (util/huge_pages.h).
  for (auto& img : out.images) img = MakeHugePageMat(height, width, CV_32FC3);
  std::atomic<int64_t> hits{0}, shadow_rays{0};
  const float inv_spp = 1.0f / static_cast<float>(options.spp);

  // A row at a time, kBlock pixels at a time: their camera rays in one
  // coherent Embree packet, then the shadow rays of each light in one packet
  // (parallel rays for a directional light). Each pixel's sums see the same
  // terms in the same order as a pixel-by-pixel loop, and rows never depend
  // on the thread count.
  ParallelFor(pool, 0, height, [&](int64_t row) {
    thread_local BlockScratch scratch;
    BlockScratch& b = scratch;
    if (continue_paths && b.rngs.empty()) b.rngs.assign(kBlock, Rng(0, 0, kRenderStream));
    int64_t row_hits = 0, row_shadow = 0;
    std::array<uint32_t, 4> words[kBlock];
    for (int b0 = 0; b0 < width; b0 += kBlock) {
      const int n = std::min(kBlock, width - b0);
      const uint64_t index0 =
          static_cast<uint64_t>(row) * static_cast<uint64_t>(width) + static_cast<uint64_t>(b0);
      b.sums.assign(static_cast<size_t>(kBlock) * num_lights, Rgb::Zero());
      for (int s = 0; s < options.spp; ++s) {
        // Pixel p's stream is Rng(seed, p, kRenderStream).Fork(s).
        const Rng stream = Rng(options.seed, 0, kRenderStream).Fork(static_cast<uint64_t>(s));
        // Delta lights alone: the jitter is all a sample draws, 8 pixels per Philox pass.
        if (!continue_paths) stream.BlocksForIndices(index0, static_cast<size_t>(n), 0, words);
        Packet camera_packet;
        for (int i = 0; i < kBlock; ++i) {
          if (i >= n) {
            camera_packet.valid[i] = 0;
            continue;
          }
          float jx, jy;
          if (continue_paths) {
            Rng& rng = b.rngs[i];
            rng = stream.WithIndex(index0 + static_cast<uint64_t>(i));
            jx = rng.UniformF();
            jy = rng.UniformF();
          } else {
            jx = Rng::ToUniformF(words[i][0]);
            jy = Rng::ToUniformF(words[i][1]);
          }
          const Vec2f cell = StratifiedSample2D(s, nx, ny, Vec2f(jx, jy));
          b.camera_rays[i] = camera.GenerateRay(b0 + i - 0.5 + cell.x(),
                                                static_cast<double>(row) - 0.5 + cell.y());
          camera_packet.Set(i, b.camera_rays[i]);
        }
        scene.IntersectPacket(&camera_packet, b.hits, /*coherent=*/true);
        int m = 0;
        for (int i = 0; i < n; ++i) {
          if (continue_paths) b.paths[i].alive = false;
          const Hit& hit = b.hits[i];
          if (!hit.valid) continue;
          ++row_hits;
          const Ray& ray = b.camera_rays[i];
          ShadingPoint& sp = b.sps[i];
          sp = MakeShadingPoint(scene, ray, hit);
          const Bsdf& bsdf = ShadeBsdf(c, &sp, &b.textured_bsdfs[i]);
          b.bsdfs[i] = &bsdf;
          const Vec3f wo = sp.frame.ToLocal(-ray.direction);
          b.wos[i] = wo;
          // Drawn whether used or not by this hit, so that the stream never
          // depends on the hit; delta lights alone (no area light, no bounce)
          // use none of them, and leaving the stream's tail undrawn changes no
          // value drawn before it.
          Vec2f u_light = Vec2f::Zero(), u_bsdf = Vec2f::Zero();
          float u_lobe = 0.0f;
          if (continue_paths) {
            Rng& rng = b.rngs[i];
            u_light = Vec2f(rng.UniformF(), rng.UniformF());
            u_bsdf = Vec2f(rng.UniformF(), rng.UniformF());
            u_lobe = rng.UniformF();
          }
          b.u_lights[i] = u_light;
          if (wo.z() <= 0.0f) continue;
          if (!SpecularOnly(bsdf)) b.shaded[m++] = i;
          if (continue_paths) {
            PathState& path = b.paths[i];
            path.sp = sp;
            if (c.textured) path.bsdf = b.textured_bsdfs[i];
            path.wo = wo;
            path.u_bsdf = u_bsdf;
            path.u_lobe = u_lobe;
            path.alive = true;
          }
        }
        if (m > 0) {
          for (size_t k = 0; k < num_lights; ++k)
            row_shadow += ShadeBlockLight(c, b, m, k, num_lights);
        }
        if (continue_paths) {
          for (int i = 0; i < n; ++i) {
            if (!b.paths[i].alive) continue;
            ContinuePath(c, b.paths[i], b.rngs[i], &b.sums[static_cast<size_t>(i) * num_lights],
                         &row_shadow);
          }
        }
      }
      for (size_t k = 0; k < num_lights; ++k) {
        // BGR, as OpenCV and image/io.h.
        cv::Vec3f* dst = out.images[k].ptr<cv::Vec3f>(static_cast<int>(row)) + b0;
        for (int i = 0; i < n; ++i) {
          const Rgb v = b.sums[static_cast<size_t>(i) * num_lights + k] * inv_spp;
          dst[i] = cv::Vec3f(v[2], v[1], v[0]);
        }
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
