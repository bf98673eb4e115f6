// `flawforge fit-material SCENE.yaml --photo IMG [--photo IMG2 ...] -o material.yaml`:
// fits the scene material's parameters to photos taken in the scene
// (fit/material_fit.h); writes the material file, fit_report.json and one
// before/after image per photo beside it.
#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "flawforge/exe/commands.h"
#include "flawforge/fit/material_fit.h"
#include "flawforge/util/error.h"

namespace flawforge::exe {
namespace {

// The flags that override the recipe's `fit:` section (unset: keep it).
struct FitMaterialFlags {
  std::vector<std::string> params;
  std::vector<std::string> bounds;  // NAME=MIN,MAX
  std::string loss, global_method, local_method, mask;
  int global_evals = -1, local_evals = -1, spp = -1;
  double max_shift_px = -1;
  std::optional<bool> align, exposure;
};

// "roughness=0.05,0.9" → (name, (min, max)).
std::pair<std::string, std::pair<double, double>> ParseBound(const std::string& text) {
  const auto eq = text.find('=');
  const auto comma = text.find(',', eq == std::string::npos ? 0 : eq);
  double lo = 0, hi = 0;
  if (eq == std::string::npos || eq == 0 || comma == std::string::npos ||
      std::sscanf(text.c_str() + eq + 1, "%lf", &lo) != 1 ||
      std::sscanf(text.c_str() + comma + 1, "%lf", &hi) != 1) {
    throw Error("cannot read --bound '" + text + "'", {}, "write --bound NAME=MIN,MAX");
  }
  return {text.substr(0, eq), {lo, hi}};
}

void ApplyFlags(const FitMaterialFlags& f, fit::MaterialFitOptions* o) {
  if (!f.params.empty()) o->params = f.params;
  for (const std::string& text : f.bounds) {
    const auto [name, b] = ParseBound(text);
    o->bounds[name] = b;
  }
  if (!f.loss.empty()) o->loss = f.loss;
  if (!f.global_method.empty()) o->global_method = f.global_method;
  if (!f.local_method.empty()) o->local_method = f.local_method;
  if (!f.mask.empty()) o->mask = f.mask;
  if (f.global_evals >= 0) o->global_max_evals = f.global_evals;
  if (f.local_evals >= 0) o->local_max_evals = f.local_evals;
  if (f.spp >= 0) o->spp = f.spp;
  if (f.max_shift_px >= 0) o->max_shift_px = f.max_shift_px;
  if (f.align) o->align = *f.align;
  if (f.exposure) o->exposure = *f.exposure;
}

}  // namespace

void AddFitMaterialCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "fit-material", "Fit the scene material's parameters to photos taken in the scene");
  auto request = std::make_shared<fit::FitMaterialRequest>();
  auto flags = std::make_shared<FitMaterialFlags>();
  cmd->add_option("scene", request->scene_path, "Scene recipe (YAML, optional fit: section)")
      ->required();
  cmd->add_option("--photo", request->photo_paths,
                  "Photo (repeat: one per light, in the rig's order; or one lit by all)")
      ->required();
  cmd->add_option("-o,--output", request->output_path, "Output material file (YAML)")->required();
  cmd->add_option("--threads", request->threads, "Worker threads (default: the recipe's)");
  cmd->add_option("--param", flags->params, "Parameter to fit (repeat; replaces fit.params)");
  cmd->add_option("--bound", flags->bounds, "Bounds NAME=MIN,MAX (repeat)");
  cmd->add_option("--loss", flags->loss, "Loss: ssim, l1, l2 or ms_ssim");
  cmd->add_option("--global", flags->global_method, "Global method: crs2_lm, direct_l or none");
  cmd->add_option("--global-evals", flags->global_evals, "Global method's evaluations");
  cmd->add_option("--local", flags->local_method, "Local method: bobyqa, neldermead or none");
  cmd->add_option("--local-evals", flags->local_evals, "Local method's evaluations");
  cmd->add_option("--spp", flags->spp, "Samples per pixel of each render (0: the scene's)");
  cmd->add_option("--mask", flags->mask, "Pixels compared: all, part or a mask image");
  cmd->add_option("--max-shift", flags->max_shift_px, "Largest alignment shift, px");
  cmd->add_flag_callback(
      "--align", [flags] { flags->align = true; }, "Align each photo to the start render first");
  cmd->add_flag_callback(
      "--no-align", [flags] { flags->align = false; }, "Do not align");
  cmd->add_flag_callback(
      "--exposure", [flags] { flags->exposure = true; }, "Fit an exposure gain per photo");
  cmd->add_flag_callback(
      "--no-exposure", [flags] { flags->exposure = false; }, "No exposure gain");
  cmd->callback([request, flags] {
    request->override_options = [flags](fit::MaterialFitOptions* o) { ApplyFlags(*flags, o); };
    const fit::MaterialFitResult r = fit::RunFitMaterial(*request);
    std::printf(
        "fitted %zu value(s) to %zu photo(s): loss %.6g -> %.6g in %d evaluations, "
        "%.1f s (%.1f renders/s); wrote %s\n",
        r.value_names.size(), r.loss_start.size(), r.total_start, r.total_fitted, r.evaluations,
        r.seconds, r.renders_per_second, request->output_path.c_str());
  });
}

}  // namespace flawforge::exe
