// The direct-lighting integrator of an N-light capture: one camera-ray pass
// shared by all lights of the rig, with shadow rays, stratified supersampling
// and optional indirect bounces; one linear float image per light.
//
// Per pixel and sample: a jittered camera ray inside the pixel's stratum; at
// each hit the shading frame (interpolated normal, tangent along the UV's u
// direction or world x projected onto the tangent plane), the Bsdf of the
// Material (MakeBsdf) and, for EACH light, one light sample Li with a shadow
// ray; f · |cosθi| · Li / pdf goes into that light's own image. Area lights
// (rect) and the dome are also reached by one BSDF-sampled ray per vertex,
// and the two estimates are combined by multiple importance sampling with the
// power heuristic (Veach), so near-mirror metals under a rect light or a dome
// converge without fireflies; delta lights (directional, point, spot) use
// light sampling alone. With `bounces` > 0 the path continues along that
// same BSDF ray and does next-event estimation per light at every vertex, so
// each image still holds only its own light.
//
// Randomness. Every uniform is drawn from flawforge::Rng keyed by
// (seed, pixel index, kRenderStream) forked by the sample index, in a fixed
// order that does not depend on the number or kind of lights: the light
// uniforms at a path vertex are shared by all lights (with delta lights alone
// and no bounces only the camera jitter is drawn: the tail no light uses). Each light's image is
// therefore bit-identical to rendering that light alone, and the output is
// independent of the thread count. Camera rays that miss give 0 (black
// background). Images are CV_32FC3 in OpenCV's BGR channel order (image/io.h).
//
// Speed. Pixels are traced 16 at a time: their camera rays as one Embree
// packet, then each light's shadow rays as one packet; shadow rays that
// surely leave the scene's bounds are lit untraced (escape_test). A
// directional light on an untextured single F82-tint lobe (a bare-metal
// Principled, an f0/f82 conductor) is shaded 16 pixels per SIMD pass with
// AVX-512, 8 with AVX2 or baseline x86-64 (the same bits), with the lobe in
// a 2-division form within 2e-6 (relative) of Bsdf::Eval, or, isotropic
// with α ≥ 0.1 under an orthographic camera, from the cosines alone
// (within 1e-4); with such lights alone the hits' shading frames are SIMD
// too. Everything else is the scalar code.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "flawforge/render/bsdf.h"
#include "flawforge/render/camera.h"
#include "flawforge/render/embree.h"
#include "flawforge/render/light.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::render {

class TextureSet;

// The Rng stream of the integrator's samples.
inline constexpr uint32_t kRenderStream = 1001;

// How the integrator samples.
// The SIMD kernels of the integrator's fast paths: 8 lanes per pass for
// baseline x86-64 or AVX2, or 16 for AVX-512. They give the same bits.
enum class SimdWidth { kBaseline, kAvx2, kAvx512 };

// The widest this CPU runs.
SimdWidth CpuSimdWidth();

struct IntegratorOptions {
  // Samples per pixel, stratified on an nx × ny grid with nx · ny == spp
  // (nx the largest divisor of spp not above sqrt(spp)).
  int spp = 16;
  // Indirect bounces after the first hit (0: direct lighting only).
  int bounces = 0;
  // Random seed (with the pixel and sample index it keys every draw).
  uint64_t seed = 0;
  // Shadow and bounce rays start this far off the surface along the geometric
  // normal, mm (0: 1e-5 of the scene's bounding-box diagonal, at least 1e-6 mm).
  double ray_offset_mm = 0.0;
  // A shadow ray whose origin lies beyond a face of the scene's bounding box
  // (by a margin of 2e-6 of its largest coordinate) and that points away from
  // that face cannot meet the scene: it is lit without tracing. Exact, so
  // the images are the same either way (tests compare); off traces them all.
  bool escape_test = true;
  // The widest SIMD kernels to use (the CPU's widest, up to this): narrower
  // ones for tests that compare them, and for measuring them.
  SimdWidth max_simd = SimdWidth::kAvx512;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// What the integrator produced.
struct RenderedImages {
  // One CV_32FC3 (BGR) linear image per light, in the order of `lights`.
  std::vector<cv::Mat> images;
  // Camera-ray samples that hit the scene.
  int64_t camera_hits = 0;
  // Shadow rays cast, and of those the ones found to leave the scene's
  // bounds without being traced (IntegratorOptions::escape_test).
  int64_t shadow_rays = 0;
  int64_t shadow_rays_escaped = 0;
};

// Renders one image per light of `lights`, seen by `camera`, with every mesh
// of `scene` made of `material` (its constants replaced per point by the maps
// of `textures`, if given, and its shading normal tilted by their normal map).
// Rows in parallel on `pool`; the result does not depend on the thread count.
// Throws flawforge::Error if `lights` is empty.
RenderedImages RenderDirect(const Scene& scene, const Camera& camera,
                            const std::vector<Light>& lights, const Material& material,
                            const IntegratorOptions& options, ThreadPool& pool,
                            const TextureSet* textures = nullptr);

}  // namespace flawforge::render
