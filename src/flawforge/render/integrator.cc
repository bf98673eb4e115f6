#include "flawforge/render/integrator.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <new>
#include <optional>

#include "flawforge/render/integrator_internal.h"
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

// The block loop's parts (integrator_internal.h).
using integrator_internal::BlockScratch;
using integrator_internal::ContinuePath;
using integrator_internal::kBlock;
using integrator_internal::MakeShadingPoint;
using integrator_internal::Packet;
using integrator_internal::PathState;
using integrator_internal::RenderContext;
using integrator_internal::SetLane;
using integrator_internal::ShadeBlockLight;
using integrator_internal::ShadeBsdf;
using integrator_internal::ShadingPoint;
using integrator_internal::SpecularOnly;
#if defined(__x86_64__)
using integrator_internal::ShadeBlockDirectionalF82;
using integrator_internal::ShadeBlockF82Directional;
#endif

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
