// Material-aware photometric stereo (ps/material_solver.h) beside the
// Lambertian and robust solvers: seconds per solve of one 8-light capture on
// ONE thread (wall and process CPU seconds: the CPU figure is the one to
// read on a shared machine), and each solver's mean angular error against the renderer's
// normal AOV. The capture is a scene recipe (e.g. examples/plate_dent_render.yaml)
// rendered noise-free (no sensor) at SIZE² once; medians of `reps` solves.
//
//   ps_material_bench SCENE.yaml [size=256] [spp=4] [reps=5]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <memory>
#include <vector>

#include "flawforge/ps/material_solver.h"
#include "flawforge/ps/normal_io.h"
#include "flawforge/render/aov.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/scene.h"
#include "flawforge/util/thread_pool.h"

int main(int argc, char** argv) {
  using namespace flawforge;
  if (argc < 2) {
    std::fprintf(stderr, "usage: ps_material_bench SCENE.yaml [size] [spp] [reps]\n");
    return 2;
  }
  const int size = argc > 2 ? std::atoi(argv[2]) : 256;
  const int spp = argc > 3 ? std::atoi(argv[3]) : 4;
  const int reps = argc > 4 ? std::atoi(argv[4]) : 5;
  render::SceneOptions options = render::LoadScene(argv[1]);
  options.camera.width_px = options.camera.height_px = size;
  options.render.width = options.render.height = size;
  options.render.integrator.spp = spp;
  options.render.threads = 2;
  const render::BuiltScene built = render::BuildScene(options);
  ThreadPool pool(2);
  const render::AovImages aov = render::RenderAov(*built.scene, *built.camera, pool);
  const render::RenderedImages rendered =
      render::RenderDirect(*built.scene, *built.camera, built.lights, options.material,
                           render::MakeIntegratorOptions(options), pool, &built.textures);
  ps::Capture capture;
  capture.mask = aov.mask;
  const Eigen::Matrix3f camera_from_world =
      built.camera->camera_from_world().rotation().cast<float>();
  for (size_t k = 0; k < built.lights.size(); ++k) {
    capture.images.push_back(rendered.images[k]);
    const Eigen::Vector3f d = (camera_from_world * built.lights[k].direction).normalized();
    capture.light_directions.emplace_back(d.x(), d.y(), d.z());
    const Eigen::Array3f& p = built.lights[k].power;
    capture.light_intensities.emplace_back(p[0], p[1], p[2]);
  }
  const cv::Mat defect = aov.defect_id >= 0;
  for (const char* solver : {"lambertian", "robust", "material"}) {
    ps::SolverOptions o;
    o.solver = solver;
    o.threads = 1;
    if (o.solver == "material") o.material = std::make_shared<render::Material>(options.material);
    std::vector<double> seconds, cpu_seconds;
    ps::SolverResult res;
    for (int r = 0; r < reps; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      const std::clock_t c0 = std::clock();
      res = ps::Solve(capture, o);
      cpu_seconds.push_back(static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC);
      seconds.push_back(
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    std::sort(seconds.begin(), seconds.end());
    std::sort(cpu_seconds.begin(), cpu_seconds.end());
    const ps::AngularErrorStats all = ps::AngularError(res.normal, aov.normal_camera, aov.mask);
    const ps::AngularErrorStats in = ps::AngularError(res.normal, aov.normal_camera, defect);
    std::printf(
        "ps solver=%-10s size=%d lights=%zu threads=1 median_s=%.4f median_cpu_s=%.4f (reps=%d) "
        "mean_err_deg all=%.3f defects=%.3f\n",
        solver, size, built.lights.size(), seconds[seconds.size() / 2],
        cpu_seconds[cpu_seconds.size() / 2], reps, all.mean_deg, in.mean_deg);
  }
  return 0;
}
