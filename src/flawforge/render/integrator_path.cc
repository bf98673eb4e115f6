#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "flawforge/render/integrator_internal.h"

namespace flawforge::render::integrator_internal {
namespace {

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

}  // namespace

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

}  // namespace flawforge::render::integrator_internal
