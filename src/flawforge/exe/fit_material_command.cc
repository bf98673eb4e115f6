// `flawforge fit-material SCENE.yaml --photo IMG [--photo IMG2 ...] -o material.yaml`:
// fits the scene material's parameters to photos taken in the scene
// (fit/material_fit.h); writes the material file, fit_report.json and one
// before/after image per photo beside it.
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "flawforge/exe/commands.h"
#include "flawforge/fit/material_fit.h"
#include "flawforge/util/error.h"

namespace flawforge::exe {
namespace {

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

// Copies into `o` the values of `cli` whose flag was given on the command
// line of `cmd` (the others keep the recipe's `fit:` value); `bounds` as typed.
void ApplyGiven(const CLI::App& cmd, const fit::MaterialFitOptions& cli,
                const std::vector<std::string>& bounds, fit::MaterialFitOptions* o) {
  const auto given = [&cmd](const char* flag) { return cmd.count(flag) > 0; };
  if (given("--param")) o->params = cli.params;
  for (const std::string& text : bounds) {
    const auto [name, b] = ParseBound(text);
    o->bounds[name] = b;
  }
  if (given("--loss")) o->loss = cli.loss;
  if (given("--global")) o->global_method = cli.global_method;
  if (given("--local")) o->local_method = cli.local_method;
  if (given("--mask")) o->mask = cli.mask;
  if (given("--global-evals")) o->global_max_evals = cli.global_max_evals;
  if (given("--local-evals")) o->local_max_evals = cli.local_max_evals;
  if (given("--spp")) o->spp = cli.spp;
  if (given("--max-shift")) o->max_shift_px = cli.max_shift_px;
  // The flag callbacks ran in command-line order: the last one given wins.
  if (given("--align") || given("--no-align")) o->align = cli.align;
  if (given("--exposure") || given("--no-exposure")) o->exposure = cli.exposure;
}

}  // namespace

void AddFitMaterialCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "fit-material", "Fit the scene material's parameters to photos taken in the scene");
  auto request = std::make_shared<fit::FitMaterialRequest>();
  // The command line fills the recipe's own options type; what it gives
  // replaces the recipe's `fit:` values.
  auto cli = std::make_shared<fit::MaterialFitOptions>();
  auto bounds = std::make_shared<std::vector<std::string>>();  // NAME=MIN,MAX
  cmd->add_option("scene", request->scene_path, "Scene recipe (YAML, optional fit: section)")
      ->required();
  cmd->add_option("--photo", request->photo_paths,
                  "Photo (repeat: one per light, in the rig's order; or one lit by all)")
      ->required();
  cmd->add_option("-o,--output", request->output_path, "Output material file (YAML)")->required();
  cmd->add_option("--threads", request->threads, "Worker threads (default: the recipe's)");
  cmd->add_option("--param", cli->params, "Parameter to fit (repeat; replaces fit.params)");
  cmd->add_option("--bound", *bounds, "Bounds NAME=MIN,MAX (repeat)");
  cmd->add_option("--loss", cli->loss, "Loss: ssim, l1, l2 or ms_ssim");
  cmd->add_option("--global", cli->global_method, "Global method: crs2_lm, direct_l or none");
  cmd->add_option("--global-evals", cli->global_max_evals, "Global method's evaluations");
  cmd->add_option("--local", cli->local_method, "Local method: bobyqa, neldermead or none");
  cmd->add_option("--local-evals", cli->local_max_evals, "Local method's evaluations");
  cmd->add_option("--spp", cli->spp, "Samples per pixel of each render (0: the scene's)");
  cmd->add_option("--mask", cli->mask, "Pixels compared: all, part or a mask image");
  cmd->add_option("--max-shift", cli->max_shift_px, "Largest alignment shift, px");
  cmd->add_flag_callback(
      "--align", [cli] { cli->align = true; }, "Align each photo to the start render first");
  cmd->add_flag_callback(
      "--no-align", [cli] { cli->align = false; }, "Do not align");
  cmd->add_flag_callback(
      "--exposure", [cli] { cli->exposure = true; }, "Fit an exposure gain per photo");
  cmd->add_flag_callback(
      "--no-exposure", [cli] { cli->exposure = false; }, "No exposure gain");
  cmd->callback([cmd, request, cli, bounds] {
    request->override_options = [cmd, cli, bounds](fit::MaterialFitOptions* o) {
      ApplyGiven(*cmd, *cli, *bounds, o);
    };
    const fit::MaterialFitResult r = fit::RunFitMaterial(*request);
    std::printf(
        "fitted %zu value(s) to %zu photo(s): loss %.6g -> %.6g in %d evaluations, "
        "%.1f s (%.1f renders/s); wrote %s\n",
        r.value_names.size(), r.loss_start.size(), r.total_start, r.total_fitted, r.evaluations,
        r.seconds, r.renders_per_second, request->output_path.c_str());
  });
}

}  // namespace flawforge::exe
