// `flawforge fit-brdf`: fit an analytic BSDF model to BRDF measurements (MERL
// table, CSV) or convert a material file to another model (docs/fitting.md).
#include <cstdio>
#include <memory>
#include <string>

#include "flawforge/exe/commands.h"
#include "flawforge/fit/brdf_fit.h"

namespace flawforge::exe {

void AddFitBrdfCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "fit-brdf", "Fit an analytic BSDF (principled, ggx, lafortune, ward) to BRDF measurements");
  auto opts = std::make_shared<fit::FitBrdfCommandOptions>();
  auto model = std::make_shared<std::string>("principled");
  auto metric = std::make_shared<std::string>("log");
  cmd->add_option("measurements", opts->input,
                  "MERL .binary table, .csv of samples, or a material .yaml to convert")
      ->required();
  cmd->add_option("-o,--output", opts->output, "Material file to write (.yaml)")->required();
  cmd->add_option("--model", *model, "principled, ggx, lafortune or ward")->capture_default_str();
  cmd->add_option("--metric", *metric, "log or cosine (docs/fitting.md)")->capture_default_str();
  cmd->add_option("--max-samples", opts->fit.max_samples, "Measurements used at most (0 = all)")
      ->capture_default_str();
  cmd->add_option("--report", opts->report, "JSON report to write");
  cmd->add_option("--lobes", opts->fit.lafortune_lobes, "lafortune: cosine lobes, 1..3")
      ->capture_default_str();
  cmd->add_flag("--anisotropic", opts->fit.anisotropic,
                "ggx, principled: fit anisotropic and anisotropic_rotation too");
  cmd->add_option("--starts", opts->fit.num_starts, "Random starts of the search")
      ->capture_default_str();
  cmd->add_option("--seed", opts->fit.seed, "Seed of the random starts")->capture_default_str();
  cmd->callback([opts, model, metric] {
    opts->fit.model = fit::ParseBrdfModel(*model);
    opts->fit.metric = fit::ParseBrdfMetric(*metric);
    const fit::BrdfFitResult r = fit::RunFitBrdf(*opts);
    const auto& rel = r.rms_relative_error;
    std::printf(
        "fitted %s to %d samples: %s error %.6g, RMS relative error (r, g, b) %.4f %.4f %.4f "
        "(%d evaluations, %.2f s); wrote %s\n",
        fit::BrdfModelName(opts->fit.model), r.num_samples, fit::BrdfMetricName(opts->fit.metric),
        r.error, rel[0], rel[1], rel[2], r.evaluations, r.seconds, opts->output.c_str());
  });
}

}  // namespace flawforge::exe
