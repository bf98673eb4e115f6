// The SIMD kernels of RenderDirect's fast path (directional lights on an
// untextured F82 lobe), 8 lanes for baseline x86-64 and AVX2, 16 for AVX-512.
// Built with -fno-math-errno as integrator.cc (src/flawforge/CMakeLists.txt).
#include <algorithm>
#include <cstring>

#include "flawforge/render/integrator_internal.h"

namespace flawforge::render::integrator_internal {

#if defined(__x86_64__)
namespace {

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

}  // namespace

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

}  // namespace flawforge::render::integrator_internal
