// What the integrator's files share (internal to render/): integrator.cc
// runs the block loop of RenderDirect, integrator_path.cc the scalar
// next-event estimation and path continuation, integrator_simd.cc the SIMD
// kernels of directional lights on an untextured F82 lobe. The small helpers
// are inline here so that every file inlines them as the single file did.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <vector>

#include "flawforge/render/bsdf_lanes.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/texture.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/simd.h"

namespace flawforge::render::integrator_internal {

// Everything shading needs at one hit.
struct ShadingPoint {
  Vec3f position = Vec3f::Zero();
  // Geometric normal on the side the ray came from.
  Vec3f geometric_normal = Vec3f::UnitZ();
  // Interpolated texture coordinates (0 without mesh UVs).
  Vec2f uv = Vec2f::Zero();
  Frame frame;
};

inline ShadingPoint MakeShadingPoint(const Scene& scene, const Ray& ray, const Hit& hit) {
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
inline float PowerHeuristic(float pdf_a, float pdf_b) {
  const float a = pdf_a * pdf_a, b = pdf_b * pdf_b;
  if (!(a > 0.0f)) return 0.0f;
  // Guards overflow for the huge densities of near-mirror lobes.
  if (!std::isfinite(a)) return 1.0f;
  return a / (a + b);
}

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
inline void SetLane(const ShadingPoint& sp, const Vec3f& wo, const GgxDistribution& ggx, int i,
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
inline const Bsdf& ShadeBsdf(const RenderContext& c, ShadingPoint* sp, Bsdf* textured_bsdf) {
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

inline bool SpecularOnly(const Bsdf& bsdf) {
  // Near-mirror lobes only: light samples would (almost) never land in the
  // lobe, so BSDF sampling alone carries area lights and the dome.
  return (bsdf.Flags() & (kBsdfDiffuse | kBsdfGlossy)) == 0;
}

// integrator_path.cc

// The rest of a path after its first vertex's light samples: the BSDF ray
// (emission of area lights, MIS) and, with bounces, further vertices with
// scalar shadow rays. Adds into sum[0, num_lights).
void ContinuePath(const RenderContext& c, PathState& path, Rng& rng, Rgb* sum,
                  int64_t* shadow_count);

// Next-event estimation of light k at the first hits of a block (lanes[0, m)):
// the same samples, Bsdf values and contributions as SampleLights at each of
// them, one packet of shadow rays, and the unoccluded contributions added
// into b.sums[lane * num_lights + k]. Returns the number of shadow rays.
int64_t ShadeBlockLight(const RenderContext& c, BlockScratch& b, int m, size_t k, size_t num_lights,
                        int64_t* escaped);

#if defined(__x86_64__)
// integrator_simd.cc

// ShadeBlockLight for a directional light and an untextured F82 lobe.
void ShadeBlockDirectionalF82(const RenderContext& c, BlockScratch& b, int n, size_t k,
                              size_t num_lights, int64_t* cast, int64_t* escaped);

// One sample of a block with directional lights alone on an untextured F82
// lobe: the camera hits (b.hits) shaded by ShadeHits16 / 8, then every light by
// ShadeBlockDirectionalF82; the same values as the general loop. With
// `direct` (one sample per pixel), light k's values go straight to direct[k].
void ShadeBlockF82Directional(const RenderContext& c, BlockScratch& b, int n, size_t num_lights,
                              cv::Vec3f* const* direct, int64_t* hits, int64_t* shadow_rays,
                              int64_t* escaped);
#endif

}  // namespace flawforge::render::integrator_internal
