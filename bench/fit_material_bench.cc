// Material fitting (fit/material_fit.h): seconds for a full fit of 5
// parameters (base_color, metallic, roughness, specular_ior_level,
// anisotropic: 7 values) to 4 photos at 256² on 2 threads, and renders per
// second during the fit (one render = one image per photo). The "photos" are
// flawforge renders of a known material in examples/fit_material_cylinder.yaml
// (its fit: section gives the methods and budgets); the fit starts from the
// recipe's material. Medians of `reps` fits, wall and CPU seconds, the
// recovery errors, and where one evaluation's time goes (render vs loss).
//
//   fit_material_bench [SCENE.yaml] [reps=3]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <vector>

#include "flawforge/fit/material_fit.h"
#include "flawforge/fit/photo.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/render/integrator.h"
#include "flawforge/render/scene.h"
#include "flawforge/util/thread_pool.h"

namespace {

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

double Since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

int main(int argc, char** argv) {
  using namespace flawforge;
  const std::string path = argc > 1 ? argv[1] : "examples/fit_material_cylinder.yaml";
  const int reps = argc > 2 ? std::atoi(argv[2]) : 3;
  const recipe::Dict root = recipe::Dict::Load(path);
  fit::MaterialFitOptions options = fit::ParseMaterialFitOptions(root.Child("fit"));
  render::SceneOptions scene = render::ParseScene(root);
  scene.camera.width_px = scene.camera.height_px = 256;
  scene.render.threads = 2;
  options.params = {"base_color", "metallic", "roughness", "specular_ior_level", "anisotropic"};
  options.progress_interval_s = 0;

  render::Material truth = scene.material;
  truth.base_color = render::Rgb(0.7f, 0.5f, 0.3f);
  truth.metallic = 0.7f;
  truth.roughness = 0.4f;
  truth.specular_ior_level = 0.6f;
  truth.anisotropic = 0.3f;
  const render::BuiltScene built = render::BuildScene(scene);
  ThreadPool pool(2);
  render::IntegratorOptions integrator = render::MakeIntegratorOptions(scene);
  if (options.spp > 0) integrator.spp = options.spp;
  std::vector<cv::Mat> photos = render::RenderDirect(*built.scene, *built.camera, built.lights,
                                                     truth, integrator, pool, &built.textures)
                                    .images;
  // Clipped at full scale, as the scene's sensor would.
  for (cv::Mat& p : photos) p = cv::min(p, 1.0);

  std::vector<double> seconds, cpu, rps, evals;
  fit::MaterialFitResult last;
  for (int r = 0; r < reps; ++r) {
    const std::clock_t c0 = std::clock();
    last = fit::FitMaterial(scene, photos, options);
    cpu.push_back(static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC);
    seconds.push_back(last.seconds);
    rps.push_back(last.renders_per_second);
    evals.push_back(last.evaluations);
  }
  std::printf(
      "fit_material size=256 photos=%zu params=5 values=%zu spp=%d threads=2 loss=%s "
      "global=%s/%d local=%s/%d median_s_per_fit=%.2f cpu_s_per_fit=%.2f evaluations=%.0f "
      "renders_per_s=%.1f (reps=%d)\n",
      photos.size(), last.value_names.size(), integrator.spp, options.loss.c_str(),
      options.global_method.c_str(), options.global_max_evals, options.local_method.c_str(),
      options.local_max_evals, Median(seconds), Median(cpu), Median(evals), Median(rps), reps);
  std::printf(
      "recovery |error|: metallic %.4f roughness %.4f specular_ior_level %.4f anisotropic %.4f "
      "base_color (%.4f, %.4f, %.4f); loss %.4g -> %.4g\n",
      std::abs(last.fitted.metallic - truth.metallic),
      std::abs(last.fitted.roughness - truth.roughness),
      std::abs(last.fitted.specular_ior_level - truth.specular_ior_level),
      std::abs(last.fitted.anisotropic - truth.anisotropic),
      std::abs(last.fitted.base_color[0] - truth.base_color[0]),
      std::abs(last.fitted.base_color[1] - truth.base_color[1]),
      std::abs(last.fitted.base_color[2] - truth.base_color[2]), last.total_start,
      last.total_fitted);

  // Where one evaluation's time goes: the 4-light render and the 4 losses.
  std::vector<double> render_s, loss_s;
  const fit::Loss loss = fit::ParseLoss(options.loss);
  for (int r = 0; r < 10; ++r) {
    auto t0 = std::chrono::steady_clock::now();
    const std::vector<cv::Mat> images =
        render::RenderDirect(*built.scene, *built.camera, built.lights, scene.material, integrator,
                             pool, &built.textures)
            .images;
    render_s.push_back(Since(t0));
    t0 = std::chrono::steady_clock::now();
    double sum = 0.0;
    for (size_t k = 0; k < images.size(); ++k) {
      sum += fit::ImageLoss(loss, images[k], photos[k], {}, &pool);
    }
    loss_s.push_back(Since(t0));
    if (!std::isfinite(sum)) return 1;
  }
  const double rs = Median(render_s), ls = Median(loss_s);
  std::printf("per evaluation: render_s=%.4f loss_s=%.4f render_share=%.0f%% (medians of 10)\n", rs,
              ls, 100.0 * rs / (rs + ls));
  return 0;
}
