#include "flawforge/render/integrator.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <new>
#include <optional>

#include "flawforge/render/bsdf_lanes.h"
#include "flawforge/render/texture.h"
#include "flawforge/util/cpu_features.h"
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
FF_ALWAYS_INLINE void SpawnRay(const ShadingPoint& sp, const Vec3f& dir, float offset,
                               float distance, Ray* r) {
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

SimdWidth CpuSimdWidth() {
  // The 16-lane kernels are built for arch=x86-64-v4.
  if (cpu::HasX86_64V4()) return SimdWidth::kAvx512;
  return cpu::HasAvx2() ? SimdWidth::kAvx2 : SimdWidth::kBaseline;
}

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
// SIMD kernels (DirectionalF82x16 / x8); a lane that does no next-event estimation
// has shaded 0 (its other values are stale).
struct alignas(64) HitLanes {
  float frame[9][kBlock];  // x, y, z axes of the shading frame, xyz each
  float wo[3][kBlock];
  float lambda_o[kBlock];  // Smith's Λ(wo) of the F82 lobe
  float position[3][kBlock];
  float normal[3][kBlock];  // ShadingPoint::geometric_normal
  int32_t shaded[kBlock];   // -1: shaded
};

// What ShadeHits16 / 8 read of a block's camera hits, gathered lane by lane.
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
  Ray camera_ray_slots[2][kBlock];
  const Ray* camera_rays = camera_ray_slots[0];  // the slot being shaded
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
  Packet camera_packets[2], shadow_packets[2];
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
  // A shadow ray from beyond escape_hi[a] with direction[a] >= 0, or from
  // below escape_lo[a] with direction[a] <= 0, on some axis a, leaves the
  // scene's bounds and meets nothing (IntegratorOptions::escape_test; with
  // it off, the box is infinite).
  float escape_lo[3] = {}, escape_hi[3] = {};
  SimdWidth simd = SimdWidth::kBaseline;  // the kernels' width
  // Per light, where the F82 lobe is isotropic and rough (α ≥ 0.1) and the
  // camera orthographic: the directional lights' lobe from the cosines
  // alone (GgxF82LanesIso; empty otherwise).
  std::vector<lanes::IsoF82View> iso_views;
};

// Whether a shadow ray from `origin` along `dir` surely misses the scene;
// if not, *t_far is cut to where the ray leaves the escape box (beyond it the
// ray meets nothing either, and Embree prunes more with a shorter ray).
inline bool Escapes(const RenderContext& c, const Vec3f& origin, const Vec3f& dir, float* t_far) {
  for (int a = 0; a < 3; ++a) {
    if ((origin[a] > c.escape_hi[a] && dir[a] >= 0.0f) ||
        (origin[a] < c.escape_lo[a] && dir[a] <= 0.0f)) {
      return true;
    }
    if (dir[a] > 0.0f) *t_far = std::min(*t_far, (c.escape_hi[a] - origin[a]) / dir[a]);
    if (dir[a] < 0.0f) *t_far = std::min(*t_far, (c.escape_lo[a] - origin[a]) / dir[a]);
  }
  return false;
}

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
// The contributions of one directional light at a block (DirectionalF82Lanes).
struct DirectionalLanes {
  alignas(64) float contrib[3][kBlock];
  alignas(64) int32_t lit[kBlock];  // -1: a shadow ray is cast
};

namespace simd8 {
namespace L = lanes;
#include "flawforge/render/integrator_lanes.inc"
}  // namespace simd8

// The kernels 8 lanes per pass for baseline x86-64 (SSE2)...
void ShadeHits8(const HitGather& g, int half, const GgxDistribution& ggx, HitLanes* h,
                int32_t* fallback) {
  // As two SSE vectors of 4: GCC splits the masks of 8-lane vectors lane by
  // lane for SSE2 (3.3x slower in all).
  simd8::ShadeHitsLanes<lanes::F4>(g, 8 * half, ggx, h, fallback);
  simd8::ShadeHitsLanes<lanes::F4>(g, 8 * half + 4, ggx, h, fallback);
}
void DirectionalF82x8(const RenderContext& c, size_t k, const HitLanes& h, int half, Packet* packet,
                      DirectionalLanes* d) {
  for (const int o : {8 * half, 8 * half + 4}) {
    simd8::DirectionalF82Lanes<lanes::F4>(c, k, h, o, packet, d);
  }
}

// ... built for AVX2 ...
FF_TARGET_BEGIN("avx2")
namespace simd8_avx2 {
namespace L = lanes::avx2;
#include "flawforge/render/integrator_lanes.inc"
}  // namespace simd8_avx2

void ShadeHits8Avx2(const HitGather& g, int half, const GgxDistribution& ggx, HitLanes* h,
                    int32_t* fallback) {
  simd8_avx2::ShadeHitsLanes<lanes::F8>(g, 8 * half, ggx, h, fallback);
}
void DirectionalF82x8Avx2(const RenderContext& c, size_t k, const HitLanes& h, int half,
                          Packet* packet, DirectionalLanes* d) {
  simd8_avx2::DirectionalF82Lanes<lanes::F8>(c, k, h, 8 * half, packet, d);
}
FF_TARGET_END

// ... and all 16 lanes of a block in one pass, built for AVX-512. The same
// operations per lane at every width, so the same bits (IntegratorTest
// checks it); RenderContext::simd picks one.
FF_TARGET_BEGIN("arch=x86-64-v4")
namespace simd16 {
namespace L = lanes::v4;
#include "flawforge/render/integrator_lanes.inc"
}  // namespace simd16

void ShadeHits16(const HitGather& g, const GgxDistribution& ggx, HitLanes* h, int32_t* fallback) {
  simd16::ShadeHitsLanes<lanes::F16>(g, 0, ggx, h, fallback);
}
void DirectionalF82x16(const RenderContext& c, size_t k, const HitLanes& h, Packet* packet,
                       DirectionalLanes* d) {
  simd16::DirectionalF82Lanes<lanes::F16>(c, k, h, 0, packet, d);
}

// Lanes' values (channel-major, RGB) written to 16 BGR pixels, interleaved in
// registers: three 64-byte stores instead of 48 scalar ones.
void WriteBgr16(const float (*rgb)[kBlock], cv::Vec3f* dst) {
  using lanes::F16;
  F16 r, g, b;
  std::memcpy(&r, rgb[0], sizeof r);
  std::memcpy(&g, rgb[1], sizeof g);
  std::memcpy(&b, rgb[2], sizeof b);
  const F16 bg0 =
      __builtin_shufflevector(b, g, 0, 16, 0, 1, 17, 0, 2, 18, 0, 3, 19, 0, 4, 20, 0, 5);
  const F16 bg1 =
      __builtin_shufflevector(b, g, 21, 0, 6, 22, 0, 7, 23, 0, 8, 24, 0, 9, 25, 0, 10, 26);
  const F16 bg2 =
      __builtin_shufflevector(b, g, 0, 11, 27, 0, 12, 28, 0, 13, 29, 0, 14, 30, 0, 15, 31, 0);
  const F16 out[3] = {
      __builtin_shufflevector(bg0, r, 0, 1, 16, 3, 4, 17, 6, 7, 18, 9, 10, 19, 12, 13, 20, 15),
      __builtin_shufflevector(bg1, r, 0, 21, 2, 3, 22, 5, 6, 23, 8, 9, 24, 11, 12, 25, 14, 15),
      __builtin_shufflevector(bg2, r, 26, 1, 2, 27, 4, 5, 28, 7, 8, 29, 10, 11, 30, 13, 14, 31)};
  static_assert(sizeof(cv::Vec3f) == 3 * sizeof(float));
  std::memcpy(static_cast<void*>(dst), out, sizeof out);
}
FF_TARGET_END

// The shadow rays and contributions of directional light k at a block with
// an untextured F82 lobe, 16 or 8 lanes per SIMD pass (DirectionalF82x16 / x8).
void FillDirectionalF82(const RenderContext& c, const BlockScratch& b, int n, size_t k,
                        Packet* packet, DirectionalLanes* d) {
  if (c.simd == SimdWidth::kAvx512) {
    DirectionalF82x16(c, k, b.lanes, packet, d);
    return;
  }
  const auto kernel = c.simd == SimdWidth::kAvx2 ? DirectionalF82x8Avx2 : DirectionalF82x8;
  for (int half = 0; half < kBlock / 8; ++half) {
    if (8 * half < n) {
      kernel(c, k, b.lanes, half, packet, d);
    } else {
      std::fill_n(packet->valid + static_cast<ptrdiff_t>(half) * 8, 8, 0);
      std::fill_n(d->lit + static_cast<ptrdiff_t>(half) * 8, 8, 0);
    }
  }
}

// Traces the shadow rays of FillDirectionalF82 and adds the unoccluded
// contributions to light k's sums, or with `direct` (one sample per pixel)
// writes them there. Adds the rays cast to *cast and those lit without
// tracing to *escaped.
void FinishDirectionalF82(const RenderContext& c, BlockScratch& b, int n, size_t k,
                          size_t num_lights, Packet* packet, const DirectionalLanes& d,
                          cv::Vec3f* direct, int64_t* cast, int64_t* escaped) {
  int traced = 0, lit = 0;
  for (int lane = 0; lane < kBlock; ++lane) {
    traced += packet->valid[lane] != 0;
    lit += d.lit[lane] != 0;
  }
  *cast += lit;
  *escaped += lit - traced;
  bool occluded[kBlock] = {};
  // Not flagged coherent: the rays traced are the few in a dent among lanes that
  // escaped, and Embree is 2-4% faster so.
  if (traced > 0) c.scene->OccludedPacket(packet, occluded, /*coherent=*/false);
  const auto& contrib = d.contrib;
  if (direct != nullptr && traced == 0 && n == kBlock && c.simd == SimdWidth::kAvx512) {
    WriteBgr16(contrib, direct);  // nothing occluded: contrib is 0 where not lit
    return;
  }
  if (direct != nullptr) {
    // One sample per pixel: its value is 0 + the contribution (BGR).
    for (int lane = 0; lane < n; ++lane) {
      const bool on = d.lit[lane] != 0 && !occluded[lane];
      direct[lane] = on ? cv::Vec3f(contrib[2][lane], contrib[1][lane], contrib[0][lane])
                        : cv::Vec3f(0.0f, 0.0f, 0.0f);
    }
    return;
  }
  for (int lane = 0; lane < kBlock; ++lane) {
    if (d.lit[lane] == 0 || occluded[lane]) continue;
    b.sums[static_cast<size_t>(lane) * num_lights + k] +=
        Rgb(contrib[0][lane], contrib[1][lane], contrib[2][lane]);
  }
}

// ShadeBlockLight for a directional light and an untextured F82 lobe.
void ShadeBlockDirectionalF82(const RenderContext& c, BlockScratch& b, int n, size_t k,
                              size_t num_lights, int64_t* cast, int64_t* escaped) {
  DirectionalLanes d;
  FillDirectionalF82(c, b, n, k, &b.shadow_packets[0], &d);
  FinishDirectionalF82(c, b, n, k, num_lights, &b.shadow_packets[0], d, nullptr, cast, escaped);
}

// One sample of a block with directional lights alone on an untextured F82
// lobe: the camera hits (b.hits) shaded by ShadeHits16 / 8, then every light by
// ShadeBlockDirectionalF82; the same values as the general loop. With
// `direct` (one sample per pixel), light k's values go straight to direct[k].
void ShadeBlockF82Directional(const RenderContext& c, BlockScratch& b, int n, size_t num_lights,
                              cv::Vec3f* const* direct, int64_t* hits, int64_t* shadow_rays,
                              int64_t* escaped) {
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
  alignas(64) int32_t fallback[kBlock] = {};
  if (c.simd == SimdWidth::kAvx512) {
    ShadeHits16(g, c.f82->ggx, &b.lanes, fallback);  // lanes past n are not valid: not shaded
  } else {
    const auto kernel = c.simd == SimdWidth::kAvx2 ? ShadeHits8Avx2 : ShadeHits8;
    for (int half = 0; half < kBlock / 8; ++half) {
      if (8 * half < n) {
        kernel(g, half, c.f82->ggx, &b.lanes, fallback);
      } else {
        std::fill_n(b.lanes.shaded + static_cast<ptrdiff_t>(half) * 8, 8, 0);
      }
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
  // Light k + 1's packet is filled before light k's is traced: Embree's
  // 64-byte loads of a packet just written in 32-byte halves would miss
  // store forwarding and wait for the stores to drain (~7% of a capture).
  DirectionalLanes d[2];
  FillDirectionalF82(c, b, n, 0, &b.shadow_packets[0], &d[0]);
  for (size_t k = 0; k < num_lights; ++k) {
    const size_t cur = k % 2;
    if (k + 1 < num_lights) {
      FillDirectionalF82(c, b, n, k + 1, &b.shadow_packets[1 - cur], &d[1 - cur]);
    }
    FinishDirectionalF82(c, b, n, k, num_lights, &b.shadow_packets[cur], d[cur],
                         direct != nullptr ? direct[k] : nullptr, shadow_rays, escaped);
  }
}
#endif

// Next-event estimation of light k at the first hits of a block (lanes[0, m)):
// the same samples, Bsdf values and contributions as SampleLights at each of
// them, one packet of shadow rays, and the unoccluded contributions added
// into b.sums[lane * num_lights + k]. Returns the number of shadow rays.
int64_t ShadeBlockLight(const RenderContext& c, BlockScratch& b, int m, size_t k, size_t num_lights,
                        int64_t* escaped) {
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
  Packet& packet = b.shadow_packets[0];
  std::fill(std::begin(packet.valid), std::end(packet.valid), 0);
  Rgb contributions[kBlock];
  bool lit[kBlock] = {};  // a shadow ray is cast (and traced, unless it escapes)
  int64_t cast = 0, traced = 0;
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
    lit[lane] = true;
    ++cast;
    if (Escapes(c, shadow.origin, shadow.direction, &shadow.t_far)) continue;
    packet.Set(lane, shadow);
    ++traced;
  }
  *escaped += cast - traced;
  bool occluded[kBlock] = {};
  // Parallel rays from neighbouring points: coherent for a directional light.
  if (traced > 0) {
    c.scene->OccludedPacket(&packet, occluded, light.kind == LightKind::kDirectional);
  }
  for (int lane = 0; lane < kBlock; ++lane) {
    if (!lit[lane] || occluded[lane]) continue;
    b.sums[static_cast<size_t>(lane) * num_lights + k] += contributions[lane];
  }
  return cast;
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
  c.simd = std::min(options.max_simd, CpuSimdWidth());
  {
    const geometry::Bounds bounds = scene.bounds();
    // Well clear of the rounding of any coordinate (~32 ulps of the largest)
    // and below the default ray offset (1e-5 of the diagonal), so that rays
    // off a face of the box escape.
    const float scale = std::max(
        {bounds.lo.cwiseAbs().maxCoeff(), bounds.hi.cwiseAbs().maxCoeff(), bounds.diagonal()});
    const float margin = 2e-6f * scale;
    const float inf = std::numeric_limits<float>::infinity();
    for (int a = 0; a < 3; ++a) {
      c.escape_lo[a] = options.escape_test ? bounds.lo[a] - margin : -inf;
      c.escape_hi[a] = options.escape_test ? bounds.hi[a] + margin : inf;
    }
  }
  // Area lights and the dome can be reached by BSDF rays (MIS); delta lights cannot.
  c.fixed_samples.resize(num_lights);
  for (size_t k = 0; k < num_lights; ++k) {
    if (!lights[k].is_delta()) c.area_lights.push_back(k);
    if (lights[k].kind == LightKind::kDirectional) {
      c.fixed_samples[k] = lights[k].SampleLi(Vec3f::Zero(), Vec3f::UnitZ(), Vec2f::Zero());
    }
  }
  // Below α = 0.1, |h|² − cos²θh loses too many digits near the highlight
  // for GgxF82LanesIso (within 1e-4 relative of Eval above it: bsdf_test).
  if (c.f82 && camera.orthographic() && c.f82->ggx.alpha_x == c.f82->ggx.alpha_y &&
      c.f82->ggx.alpha_x >= 0.1f) {
    const Vec3f view = -camera.GenerateRay(0.0, 0.0).direction;
    c.iso_views.resize(num_lights);
    for (size_t k = 0; k < num_lights; ++k) {
      if (c.fixed_samples[k]) {
        c.iso_views[k] = lanes::MakeIsoF82View(*c.f82, view.dot(c.fixed_samples[k]->wi));
      }
    }
  }
  // Whether paths go on past their first vertex's light samples.
  const bool continue_paths = options.bounces > 0 || !c.area_lights.empty();
  // Directional lights alone on an untextured F82 lobe: the first hits too
  // are shaded by the SIMD kernels (ShadeBlockF82Directional).
  bool all_f82_directional = c.f82.has_value() && !continue_paths && !SpecularOnly(constant_bsdf);
  for (const std::optional<LightSample>& fixed : c.fixed_samples) {
    all_f82_directional = all_f82_directional && fixed.has_value();
  }
  // One sample per pixel on that path: values go straight to the images.
  const bool direct = all_f82_directional && options.spp == 1;

  RenderedImages out;
  out.images.resize(num_lights);
  // Every pixel is written below, so no zero fill (it cost ~4% of a 1-spp
  // capture); huge pages, because first-touch page faults on 4 KiB pages cost
  // ~13% of a 1-spp capture, and the allocator hands the same buffers to the
  // next capture (util/huge_pages.h).
  for (auto& img : out.images) img = MakeHugePageMat(height, width, CV_32FC3);
  std::atomic<int64_t> hits{0}, shadow_rays{0}, shadow_escaped{0};
  const float inv_spp = 1.0f / static_cast<float>(options.spp);

  // A row at a time, kBlock pixels at a time: their camera rays in one
  // coherent Embree packet, then the shadow rays of each light in one packet
  // (parallel rays for a directional light). Each pixel's sums see the same
  // terms in the same order as a pixel-by-pixel loop, and rows never depend
  // on the thread count.
  // Sample s's stream, set up once: pixel p's is Rng(seed, p, kRenderStream).Fork(s),
  // that is sample_streams[s].WithIndex(p).
  std::vector<Rng> sample_streams;
  sample_streams.reserve(static_cast<size_t>(options.spp));
  for (int s = 0; s < options.spp; ++s) {
    sample_streams.push_back(Rng(options.seed, 0, kRenderStream).Fork(static_cast<uint64_t>(s)));
  }
  ParallelFor(pool, 0, height, [&](int64_t row) {
    thread_local BlockScratch scratch;
    BlockScratch& b = scratch;
    if (continue_paths && b.rngs.empty()) b.rngs.assign(kBlock, Rng(0, 0, kRenderStream));
    int64_t row_hits = 0, row_shadow = 0, row_escaped = 0;
    // The camera rays of sample s of the block at b0 into slot `slot`.
    const auto fill_camera = [&](int b0, int s, int slot) {
      const int n = std::min(kBlock, width - b0);
      const uint64_t index0 =
          static_cast<uint64_t>(row) * static_cast<uint64_t>(width) + static_cast<uint64_t>(b0);
      const Rng& stream = sample_streams[static_cast<size_t>(s)];
      // Delta lights alone: the jitter is all a sample draws, 8 pixels per Philox pass.
      std::array<uint32_t, 4> words[kBlock];
      if (!continue_paths) stream.BlocksForIndices(index0, static_cast<size_t>(n), 0, words);
      Packet& camera_packet = b.camera_packets[slot];
      Ray* rays = b.camera_ray_slots[slot];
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
        // Constructed in place (the callee writes rays[i]): assigning the
        // returned copy reloaded its floats 8 bytes at a time, which missed
        // store forwarding (~3% of a 1-spp capture).
        const Ray* ray = new (&rays[i]) Ray(
            camera.GenerateRay(b0 + i - 0.5 + cell.x(), static_cast<double>(row) - 0.5 + cell.y()));
        camera_packet.Set(i, *ray);
      }
    };
    // Without path continuation (whose streams go on in b.rngs after the
    // camera rays), the next sample's camera packet is filled before this
    // one is traced: Embree's 64-byte loads of a packet just written would
    // miss store forwarding and wait for the stores to drain.
    const bool pipelined = !continue_paths;
    int slot = 0;
    if (pipelined) fill_camera(0, 0, 0);
    for (int b0 = 0; b0 < width; b0 += kBlock) {
      const int n = std::min(kBlock, width - b0);
      if (direct) {
        b.direct_rows.resize(num_lights);
        for (size_t k = 0; k < num_lights; ++k) {
          b.direct_rows[k] = out.images[k].ptr<cv::Vec3f>(static_cast<int>(row)) + b0;
        }
      } else {
        b.sums.assign(static_cast<size_t>(kBlock) * num_lights, Rgb::Zero());
      }
      for (int s = 0; s < options.spp; ++s) {
        const int cur = slot;
        if (pipelined) {
          const bool last_sample = s + 1 == options.spp;
          const int next_b0 = last_sample ? b0 + kBlock : b0;
          if (next_b0 < width) fill_camera(next_b0, last_sample ? 0 : s + 1, 1 - cur);
          slot = 1 - cur;
        } else {
          fill_camera(b0, s, cur);
        }
        b.camera_rays = b.camera_ray_slots[cur];
        scene.IntersectPacket(&b.camera_packets[cur], b.hits, /*coherent=*/true);
#if defined(__x86_64__)
        if (all_f82_directional) {
          ShadeBlockF82Directional(c, b, n, num_lights, direct ? b.direct_rows.data() : nullptr,
                                   &row_hits, &row_shadow, &row_escaped);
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
              ShadeBlockDirectionalF82(c, b, n, k, num_lights, &row_shadow, &row_escaped);
              continue;
            }
#endif
            row_shadow += ShadeBlockLight(c, b, m, k, num_lights, &row_escaped);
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
    shadow_escaped += row_escaped;
  });
  out.camera_hits = hits.load();
  out.shadow_rays = shadow_rays.load();
  out.shadow_rays_escaped = shadow_escaped.load();
  return out;
}

}  // namespace flawforge::render
