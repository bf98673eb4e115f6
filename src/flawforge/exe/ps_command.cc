// `flawforge ps`: photometric stereo on real or synthetic captures.
#include <cstdio>
#include <memory>

#include "flawforge/exe/commands.h"
#include "flawforge/ps/run.h"

namespace flawforge::exe {

void AddPsCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "ps", "Photometric stereo: normal, albedo, height and curvature maps from a capture folder");
  auto opts = std::make_shared<ps::PsRunOptions>();
  cmd->add_option("input", opts->input,
                  "Capture: DiLiGenT-layout folder, folder with rig.yaml, or a rig .yaml file")
      ->required();
  cmd->add_option("-o,--output", opts->output_dir, "Output folder")->required();
  cmd->add_option("--solver", opts->solver, "Normal solver: lambertian, robust or material");
  cmd->add_option("--material", opts->material_path,
                  "Material file for --solver material ('version: 1' + 'material:', as "
                  "fit-material writes, or a scene recipe with 'material:'); default: the "
                  "rig.yaml's");
  cmd->add_option("--gt", opts->gt_path,
                  "Ground-truth normals (.mat as DiLiGenT's Normal_gt, .png, .exr, .pfm)");
  cmd->add_option("--regions", opts->regions_path,
                  "Region labels (grey 8/16-bit image, e.g. flawforge render's defect_id.png): "
                  "solved pixels, reasons and errors per region in metrics.json");
  cmd->add_option("--pixel-size-um", opts->pixel_size_um,
                  "Pixel size on the part in micrometres (heights come out in um)");
  cmd->add_option("--integrator", opts->integrator,
                  "Height integrator: poisson or frankot_chellappa");
  cmd->add_option("--irregularity-sigma-px", opts->irregularity_sigma_px,
                  "Smoothing sigma (pixels) of the irregularity map's trend");
  cmd->add_option("--threads", opts->threads, "Worker threads (default: all cores)");
  cmd->callback([opts] {
    const ps::PsRunResult r = ps::RunPs(*opts);
    std::printf("solved %lld of %lld pixel(s) from %d light(s); maps in %s\n",
                static_cast<long long>(r.solved_pixels), static_cast<long long>(r.report.pixels),
                r.num_lights, opts->output_dir.c_str());
    if (r.error) {
      std::printf(
          "angular error vs ground truth: mean %.3f deg, median %.3f deg over %lld pixels\n",
          r.error->mean_deg, r.error->median_deg, static_cast<long long>(r.error->pixels));
    }
    for (const auto& g : r.regions) {
      std::printf("  %-10s %8lld pixel(s), solved %6.2f %%", g.name.c_str(),
                  static_cast<long long>(g.pixels),
                  g.pixels > 0
                      ? 100.0 * static_cast<double>(g.solved) / static_cast<double>(g.pixels)
                      : 0.0);
      if (g.mean_error_deg >= 0) std::printf(", mean error %.3f deg", g.mean_error_deg);
      std::printf("\n");
    }
  });
}

}  // namespace flawforge::exe
