#include "flawforge/render/integrator.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <optional>

#include "flawforge/render/bsdf_lanes.h"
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

// The shaded first hits of a block as lanes (structure of arrays) for the
// SIMD path of DirectionalF82x8; a lane that does no next-event estimation
// has shaded 0 (its other values are stale).
struct alignas(64) HitLanes {
  float frame[9][kBlock];  // x, y, z axes of the shading frame, xyz each
  float wo[3][kBlock];
  float lambda_o[kBlock];  // Smith's Λ(wo) of the F82 lobe
  float position[3][kBlock];
  float normal[3][kBlock];  // ShadingPoint::geometric_normal
  int32_t shaded[kBlock];   // -1: shaded
};

// What ShadeHits8 reads of a block's camera hits, gathered lane by lane.
struct alignas(64) HitGather {
  float normals[9][kBlock];  // the triangle's vertex normals, xyz each (unused without)
  float tangent[3][kBlock];  // Scene::tangent
  float geometric_normal[3][kBlock];
  float origin[3][kBlock], direction[3][kBlock];  // the camera ray
  float t[kBlock], u[kBlock], v[kBlock];
  int32_t valid[kBlock];        // -1: a hit
  int32_t has_normals[kBlock];  // -1: the mesh has vertex normals
};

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
  HitLanes lanes{};
  HitGather gather{};
  // Ray packets reused by every query of the thread (RayPacket's constants set once).
  Packet camera_packet, shadow_packet;
  std::vector<cv::Vec3f*> direct_rows;  // per light: the block's first pixel
  std::vector<Rgb> sums;                // lane-major: sums[lane * num_lights + k]
};

// Lane i of `lanes` from a shaded hit (Λ(wo) of `ggx`, as GgxDistribution::Lambda).
void SetLane(const ShadingPoint& sp, const Vec3f& wo, const GgxDistribution& ggx, int i,
             HitLanes* lanes) {
  const Vec3f* axes[3] = {&sp.frame.x, &sp.frame.y, &sp.frame.z};
  for (int a = 0; a < 3; ++a) {
    for (int d = 0; d < 3; ++d) lanes->frame[3 * a + d][i] = (*axes[a])[d];
    lanes->wo[a][i] = wo[a];
    lanes->position[a][i] = sp.position[a];
    lanes->normal[a][i] = sp.geometric_normal[a];
  }
  lanes->lambda_o[i] = ggx.Lambda(wo);
  lanes->shaded[i] = -1;
}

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
  // The untextured Bsdf is a single F82-tint lobe (Bsdf::F82Lobe): this one.
  std::optional<lanes::GgxF82Lobe> f82;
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

#if defined(__x86_64__)
// MakeShadingPoint, the view direction and Λ(wo) of `ggx` at the camera hits
// of lanes [8·half, 8·half + 8), lane-wise with the same operations in the
// same order (the same bits), into h (shaded: a hit with wo.z > 0). Lanes
// whose tangent is (nearly) parallel to the normal get fallback[i] = -1 and
// are left to the scalar code (Frame::FromXZ falls back to FromZ there).
__attribute__((target_clones("avx2", "default"))) void ShadeHits8(const HitGather& g, int half,
                                                                  const GgxDistribution& ggx,
                                                                  HitLanes* h, int32_t* fallback) {
  using lanes::Broadcast8;
  using lanes::F8;
  using lanes::I8;
  using lanes::Load8;
  using lanes::Sqrt8;
  using lanes::Store8;
  const int o = 8 * half;
  const F8 zero = Broadcast8(0.0f);
  const F8 t = Load8(g.t + o), u = Load8(g.u + o), v = Load8(g.v + o);
  const F8 w0 = (1.0f - u) - v;
  F8 d[3], ng[3], ns[3], n[3];
  for (int a = 0; a < 3; ++a) {
    d[a] = Load8(g.direction[a] + o);
    Store8(h->position[a] + o, Load8(g.origin[a] + o) + t * d[a]);
    ng[a] = Load8(g.geometric_normal[a] + o);
    n[a] = (w0 * Load8(g.normals[a] + o) + u * Load8(g.normals[3 + a] + o)) +
           v * Load8(g.normals[6 + a] + o);
  }
  // ns: the interpolated normal, normalised, where there is one of some length.
  const F8 n2 = n[0] * n[0] + (n[1] * n[1] + n[2] * n[2]);
  const I8 use_n = Load8(g.has_normals + o) & (n2 > Broadcast8(1e-12f));
  const F8 n_len = Sqrt8(use_n ? n2 : Broadcast8(1.0f));
  for (int a = 0; a < 3; ++a) ns[a] = use_n ? n[a] / n_len : ng[a];
  // Parts are opaque: a back-face hit flips the frame.
  const I8 back = (ng[0] * d[0] + (ng[1] * d[1] + ng[2] * d[2])) > zero;
  for (int a = 0; a < 3; ++a) {
    ng[a] = back ? -ng[a] : ng[a];
    ns[a] = back ? -ns[a] : ns[a];
    Store8(h->normal[a] + o, ng[a]);
  }
  // Frame::FromXZ(tangent, ns).
  F8 tan[3];
  for (int a = 0; a < 3; ++a) tan[a] = Load8(g.tangent[a] + o);
  const F8 n_dot_t = ns[0] * tan[0] + (ns[1] * tan[1] + ns[2] * tan[2]);
  F8 x[3];
  for (int a = 0; a < 3; ++a) x[a] = tan[a] - ns[a] * n_dot_t;
  const F8 x_len = Sqrt8(x[0] * x[0] + (x[1] * x[1] + x[2] * x[2]));
  const I8 valid = Load8(g.valid + o);
  const I8 degenerate = valid & ~(x_len > Broadcast8(1e-6f));
  const F8 safe_len = degenerate ? Broadcast8(1.0f) : x_len;
  for (int a = 0; a < 3; ++a) x[a] = x[a] / safe_len;
  const F8 y[3] = {ns[1] * x[2] - ns[2] * x[1], ns[2] * x[0] - ns[0] * x[2],
                   ns[0] * x[1] - ns[1] * x[0]};
  for (int a = 0; a < 3; ++a) {
    Store8(h->frame[a] + o, x[a]);
    Store8(h->frame[3 + a] + o, y[a]);
    Store8(h->frame[6 + a] + o, ns[a]);
  }
  // wo = frame.ToLocal(-direction).
  const F8 e[3] = {-d[0], -d[1], -d[2]};
  const F8 wo[3] = {e[0] * x[0] + (e[1] * x[1] + e[2] * x[2]),
                    e[0] * y[0] + (e[1] * y[1] + e[2] * y[2]),
                    e[0] * ns[0] + (e[1] * ns[1] + e[2] * ns[2])};
  for (int a = 0; a < 3; ++a) Store8(h->wo[a] + o, wo[a]);
  Store8(h->lambda_o + o, lanes::Lambda8(ggx, wo[0], wo[1], wo[2]));
  Store8(h->shaded + o, valid & ~degenerate & (wo[2] > zero));
  Store8(fallback + o, degenerate);
}

// Next-event estimation of a directional light (its fixed sample `ls`) at
// the lanes [8·half, 8·half + 8) of a block with an untextured F82 lobe,
// lane-wise: the operations of ShadeBlockLight, with the lobe's value from
// GgxF82LanesFast (within a few ulps of Bsdf::Eval), the shadow rays written
// into `packet` and the contributions into contrib[channel][lane] (0 where
// no shadow ray is traced).
__attribute__((target_clones("avx2", "default"))) void DirectionalF82x8(
    const lanes::GgxF82Lobe& lobe, const HitLanes& h, int half, const LightSample& ls, float offset,
    Packet* packet, float (*contrib)[kBlock]) {
  using lanes::Broadcast8;
  using lanes::F8;
  using lanes::I8;
  using lanes::Load8;
  using lanes::Store8;
  const int o = 8 * half;
  const float lx = ls.wi.x(), ly = ls.wi.y(), lz = ls.wi.z();
  // Frame::ToLocal(ls.wi): each dot product as Eigen sums it, a0 + (a1 + a2).
  F8 axis[9];
  for (int a = 0; a < 9; ++a) axis[a] = Load8(h.frame[a] + o);
  const F8 wix = lx * axis[0] + (ly * axis[1] + lz * axis[2]);
  const F8 wiy = lx * axis[3] + (ly * axis[4] + lz * axis[5]);
  const F8 wiz = lx * axis[6] + (ly * axis[7] + lz * axis[8]);
  const F8 zero = Broadcast8(0.0f);
  // Below the horizon: no Bsdf value and no shadow ray.
  const I8 up = Load8(h.shaded + o) & (wiz > zero);
  F8 f[3];
  lanes::GgxF82LanesFast(lobe, Load8(h.wo[0] + o), Load8(h.wo[1] + o), Load8(h.wo[2] + o),
                         Load8(h.lambda_o + o), wix, wiy, wiz, f);
  const I8 valid = up & ~((f[0] <= zero) & (f[1] <= zero) & (f[2] <= zero));
  // f · (w · cosθi · Li / pdf), w = 1 for a delta light.
  const F8 w_cos = 1.0f * wiz;
  for (int ch = 0; ch < 3; ++ch) {
    const F8 v = f[ch] * ((w_cos * ls.radiance[ch]) / ls.pdf);
    Store8(contrib[ch] + o, valid ? v : zero);
  }
  // SpawnRay: off the surface along the geometric normal, to the side of wi.
  const F8 nx = Load8(h.normal[0] + o), ny = Load8(h.normal[1] + o), nz = Load8(h.normal[2] + o);
  const F8 n_dot_l = nx * lx + (ny * ly + nz * lz);
  const F8 shift = (n_dot_l >= zero ? Broadcast8(1.0f) : Broadcast8(-1.0f)) * offset;
  Store8(packet->org_x + o, Load8(h.position[0] + o) + shift * nx);
  Store8(packet->org_y + o, Load8(h.position[1] + o) + shift * ny);
  Store8(packet->org_z + o, Load8(h.position[2] + o) + shift * nz);
  Store8(packet->dir_x + o, Broadcast8(lx));
  Store8(packet->dir_y + o, Broadcast8(ly));
  Store8(packet->dir_z + o, Broadcast8(lz));
  Store8(packet->t_near + o, zero);
  const float t_far = std::isfinite(ls.distance) ? std::max(0.0f, ls.distance - 2.0f * offset)
                                                 : std::numeric_limits<float>::infinity();
  Store8(packet->t_far + o, Broadcast8(t_far));
  Store8(packet->valid + o, valid);
}

// ShadeBlockLight for a directional light and an untextured F82 lobe, 8
// lanes per SIMD pass (DirectionalF82x8).
int64_t ShadeBlockDirectionalF82(const RenderContext& c, BlockScratch& b, int n, size_t k,
                                 size_t num_lights, cv::Vec3f* direct) {
  const LightSample& ls = *c.fixed_samples[k];
  Packet& packet = b.shadow_packet;
  alignas(32) float contrib[3][kBlock];
  for (int half = 0; half < kBlock / 8; ++half) {
    if (8 * half < n) {
      DirectionalF82x8(*c.f82, b.lanes, half, ls, c.offset, &packet, contrib);
    } else {
      std::fill_n(packet.valid + static_cast<ptrdiff_t>(half) * 8, 8, 0);
    }
  }
  int64_t traced = 0;
  for (int lane = 0; lane < kBlock; ++lane) traced += packet.valid[lane] != 0;
  bool occluded[kBlock] = {};
  if (traced > 0) c.scene->OccludedPacket(&packet, occluded, /*coherent=*/true);
  if (direct != nullptr) {
    // One sample per pixel: its value is 0 + the contribution (BGR).
    for (int lane = 0; lane < n; ++lane) {
      const bool lit = packet.valid[lane] != 0 && !occluded[lane];
      direct[lane] = lit ? cv::Vec3f(contrib[2][lane], contrib[1][lane], contrib[0][lane])
                         : cv::Vec3f(0.0f, 0.0f, 0.0f);
    }
    return traced;
  }
  for (int lane = 0; lane < kBlock; ++lane) {
    if (packet.valid[lane] == 0 || occluded[lane]) continue;
    b.sums[static_cast<size_t>(lane) * num_lights + k] +=
        Rgb(contrib[0][lane], contrib[1][lane], contrib[2][lane]);
  }
  return traced;
}

// One sample of a block with directional lights alone on an untextured F82
// lobe: the camera hits (b.hits) shaded by ShadeHits8, then every light by
// ShadeBlockDirectionalF82; the same values as the general loop. With
// `direct` (one sample per pixel), light k's values go straight to direct[k].
void ShadeBlockF82Directional(const RenderContext& c, BlockScratch& b, int n, size_t num_lights,
                              cv::Vec3f* const* direct, int64_t* hits, int64_t* shadow_rays) {
  HitGather& g = b.gather;
  for (int i = 0; i < kBlock; ++i) {
    const Hit& hit = b.hits[i];
    if (i >= n || !hit.valid) {
      g.valid[i] = 0;
      continue;
    }
    ++*hits;
    g.valid[i] = -1;
    const geometry::TriangleMesh& mesh = c.scene->mesh(hit.mesh_id);
    const geometry::Triangle& tri = mesh.triangles[hit.triangle];
    g.has_normals[i] = mesh.normals.empty() ? 0 : -1;
    if (!mesh.normals.empty()) {
      for (int k = 0; k < 3; ++k) {
        const Vec3f& nk = mesh.normals[tri[k]];
        for (int a = 0; a < 3; ++a) g.normals[3 * k + a][i] = nk[a];
      }
    }
    const Vec3f& tangent = c.scene->tangent(hit.mesh_id, hit.triangle);
    const Ray& ray = b.camera_rays[i];
    for (int a = 0; a < 3; ++a) {
      g.tangent[a][i] = tangent[a];
      g.geometric_normal[a][i] = hit.geometric_normal[a];
      g.origin[a][i] = ray.origin[a];
      g.direction[a][i] = ray.direction[a];
    }
    g.t[i] = hit.t;
    g.u[i] = hit.u;
    g.v[i] = hit.v;
  }
  alignas(32) int32_t fallback[kBlock] = {};
  for (int half = 0; half < kBlock / 8; ++half) {
    if (8 * half < n) {
      ShadeHits8(g, half, c.f82->ggx, &b.lanes, fallback);
    } else {
      std::fill_n(b.lanes.shaded + static_cast<ptrdiff_t>(half) * 8, 8, 0);
    }
  }
  for (int i = 0; i < n; ++i) {
    if (fallback[i] == 0) continue;
    const Ray& ray = b.camera_rays[i];
    const ShadingPoint sp = MakeShadingPoint(*c.scene, ray, b.hits[i]);
    const Vec3f wo = sp.frame.ToLocal(-ray.direction);
    b.lanes.shaded[i] = 0;
    if (wo.z() > 0.0f) SetLane(sp, wo, c.f82->ggx, i, &b.lanes);
  }
  for (size_t k = 0; k < num_lights; ++k) {
    *shadow_rays +=
        ShadeBlockDirectionalF82(c, b, n, k, num_lights, direct != nullptr ? direct[k] : nullptr);
  }
}
#endif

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
  Packet& packet = b.shadow_packet;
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
  if (GgxDistribution ggx; !c.textured && constant_bsdf.F82Lobe(&ggx, nullptr, nullptr)) {
    Rgb f0, f82;
    constant_bsdf.F82Lobe(nullptr, &f0, &f82);
    c.f82.emplace(Vec3f::UnitZ(), ggx, f0, f82);
  }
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
  // Directional lights alone on an untextured F82 lobe: the first hits too
  // are shaded 8 lanes per SIMD pass (ShadeBlockF82Directional).
  bool all_f82_directional = c.f82.has_value() && !continue_paths && !SpecularOnly(constant_bsdf);
  for (const std::optional<LightSample>& fixed : c.fixed_samples) {
    all_f82_directional = all_f82_directional && fixed.has_value();
  }

  RenderedImages out;
  out.images.resize(num_lights);
  // Every pixel is written below, so no zero fill (it cost ~4% of a 1-spp
  // capture); huge pages, because first-touch page faults on 4 KiB pages cost
  // ~13% of a 1-spp capture, and the allocator hands the same buffers to the
  // next capture (util/huge_pages.h).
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
      // One sample per pixel on the SIMD path: values go straight to the images.
      const bool direct = all_f82_directional && options.spp == 1;
      if (direct) {
        b.direct_rows.resize(num_lights);
        for (size_t k = 0; k < num_lights; ++k) {
          b.direct_rows[k] = out.images[k].ptr<cv::Vec3f>(static_cast<int>(row)) + b0;
        }
      } else {
        b.sums.assign(static_cast<size_t>(kBlock) * num_lights, Rgb::Zero());
      }
      for (int s = 0; s < options.spp; ++s) {
        // Pixel p's stream is Rng(seed, p, kRenderStream).Fork(s).
        const Rng stream = Rng(options.seed, 0, kRenderStream).Fork(static_cast<uint64_t>(s));
        // Delta lights alone: the jitter is all a sample draws, 8 pixels per Philox pass.
        if (!continue_paths) stream.BlocksForIndices(index0, static_cast<size_t>(n), 0, words);
        Packet& camera_packet = b.camera_packet;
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
#if defined(__x86_64__)
        if (all_f82_directional) {
          ShadeBlockF82Directional(c, b, n, num_lights, direct ? b.direct_rows.data() : nullptr,
                                   &row_hits, &row_shadow);
          continue;
        }
#endif
        int m = 0;
        std::fill(std::begin(b.lanes.shaded), std::end(b.lanes.shaded), 0);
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
          if (!SpecularOnly(bsdf)) {
            b.shaded[m++] = i;
            if (c.f82) SetLane(sp, wo, c.f82->ggx, i, &b.lanes);
          }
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
          for (size_t k = 0; k < num_lights; ++k) {
#if defined(__x86_64__)
            if (c.f82 && c.fixed_samples[k]) {
              row_shadow += ShadeBlockDirectionalF82(c, b, n, k, num_lights, nullptr);
              continue;
            }
#endif
            row_shadow += ShadeBlockLight(c, b, m, k, num_lights);
          }
        }
        if (continue_paths) {
          for (int i = 0; i < n; ++i) {
            if (!b.paths[i].alive) continue;
            ContinuePath(c, b.paths[i], b.rngs[i], &b.sums[static_cast<size_t>(i) * num_lights],
                         &row_shadow);
          }
        }
      }
      for (size_t k = 0; k < num_lights && !direct; ++k) {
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
