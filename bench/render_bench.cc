// Renderer throughput: seconds per 8-light capture of the example scene
// (examples/plate_dent_render.yaml: metal Principled plate with a 50 µm dent,
// telecentric camera, a ring of 8 directional lights at 45°, shadows) at
// 512² and 1024², on 2 threads, and rays traced per second (camera samples +
// shadow rays, less those found to leave the scene's bounds untraced, whose
// share is printed as escaped). Medians of `reps` renders of the integrator alone (scene built
// once; its build time is printed too), wall and CPU seconds (the CPU time of both threads:
// steadier than wall time on a loaded machine). bench/render_vs_cycles.sh runs this beside Blender
// Cycles.
//
// Also the time to hand the built part to Embree and build its BVH alone
// (bvh_s: Scene::AddMesh + Commit, what Cycles' scene sync and BVH build do
// per render; the defects and refinement before it are flawforge's own),
// median of 3. escape=0 turns off IntegratorOptions::escape_test (every
// shadow ray traced), to measure what that test saves; simd=0, 1 or 2 caps
// the SIMD kernels at baseline x86-64, AVX2 or AVX-512 (the default: the
// CPU's widest), to measure the narrower ones.
//
//   render_bench SCENE.yaml [spp=16] [reps=3] [escape=1] [simd=2]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <vector>

#include "flawforge/render/integrator.h"
#include "flawforge/render/scene.h"
#include "flawforge/util/thread_pool.h"

int main(int argc, char** argv) {
  using namespace flawforge;
  if (argc < 2) {
    std::fprintf(stderr, "usage: render_bench SCENE.yaml [spp] [reps] [escape] [simd]\n");
    return 2;
  }
  const int spp = argc > 2 ? std::atoi(argv[2]) : 16;
  const int reps = argc > 3 ? std::atoi(argv[3]) : 3;
  const bool escape = argc > 4 ? std::atoi(argv[4]) != 0 : true;
  const int simd = argc > 5 ? std::atoi(argv[5]) : 2;
  if (simd < 0 || simd > 2) {
    std::fprintf(stderr, "simd must be 0 (baseline), 1 (AVX2) or 2 (AVX-512)\n");
    return 2;
  }
  for (const int size : {512, 1024}) {
    render::SceneOptions options = render::LoadScene(argv[1]);
    options.camera.width_px = size;
    options.camera.height_px = size;
    options.render.width = size;
    options.render.height = size;
    options.render.integrator.spp = spp;
    options.render.threads = 2;
    const auto b0 = std::chrono::steady_clock::now();
    const render::BuiltScene built = render::BuildScene(options);
    // Part, defects, refinement and the Embree BVH: once per capture in a generator.
    const double build_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - b0).count();
    std::vector<double> bvh_seconds;
    for (int r = 0; r < 3; ++r) {
      geometry::TriangleMesh part = built.scene->mesh(0);
      const auto t0 = std::chrono::steady_clock::now();
      render::Scene scene(*built.device);
      scene.AddMesh(std::move(part));
      scene.Commit();
      bvh_seconds.push_back(
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    std::sort(bvh_seconds.begin(), bvh_seconds.end());
    ThreadPool pool(2);
    render::IntegratorOptions integrator = render::MakeIntegratorOptions(options);
    integrator.escape_test = escape;
    integrator.max_simd = static_cast<render::SimdWidth>(simd);
    std::vector<double> seconds, cpu_seconds;
    int64_t rays = 0, shadow_cast = 0, shadow_escaped = 0;
    for (int r = 0; r < reps; ++r) {
      const std::clock_t c0 = std::clock();
      const auto t0 = std::chrono::steady_clock::now();
      const render::RenderedImages images =
          render::RenderDirect(*built.scene, *built.camera, built.lights, options.material,
                               integrator, pool, &built.textures);
      seconds.push_back(
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      cpu_seconds.push_back(static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC);
      rays =
          static_cast<int64_t>(size) * size * spp + images.shadow_rays - images.shadow_rays_escaped;
      shadow_cast = images.shadow_rays;
      shadow_escaped = images.shadow_rays_escaped;
    }
    std::sort(seconds.begin(), seconds.end());
    std::sort(cpu_seconds.begin(), cpu_seconds.end());
    const double median = seconds[seconds.size() / 2];
    std::printf(
        "render size=%d lights=%zu spp=%d threads=2 simd=%d median_s_per_capture=%.4f "
        "cpu_s_per_capture=%.4f rays_per_s=%.3g shadow_rays=%lld escaped=%.3f "
        "build_scene_s=%.3f bvh_s=%.4f (reps=%d)\n",
        size, built.lights.size(), spp,
        static_cast<int>(std::min(integrator.max_simd, render::CpuSimdWidth())), median,
        cpu_seconds[cpu_seconds.size() / 2], static_cast<double>(rays) / median,
        static_cast<long long>(shadow_cast),
        shadow_cast > 0 ? static_cast<double>(shadow_escaped) / static_cast<double>(shadow_cast)
                        : 0.0,
        build_s, bvh_seconds[1], reps);
  }
  return 0;
}
