// Surface-optics commands around texture sets:
//   flawforge fit-textures SCENE.yaml --photo IMG ... -o DIR
//       per-texel base-colour / roughness (/ metallic) maps from photos under
//       the rig's lights (fit/texture_fit.h)
//   flawforge texture-material DIR -o material.yaml
//       a material file from a folder of PBR maps (fit/texture_folder.h)
//   flawforge compare-optics SCENE.yaml --photo IMG --brdf M.yaml --textures T -o DIR
//       BRDF only / texture only / both against a photo (fit/compare_optics.h)
//   flawforge design-optics SCENE.yaml --space SPACE.yaml -o DIR
//       the rig that shows the scene's defects best (design/optics_design.h)
#include <cstdio>
#include <memory>
#include <string>

#include "flawforge/design/optics_design.h"
#include "flawforge/exe/commands.h"
#include "flawforge/fit/compare_optics.h"
#include "flawforge/fit/texture_fit.h"
#include "flawforge/fit/texture_folder.h"
#include "flawforge/util/error.h"

namespace flawforge::exe {

void AddFitTexturesCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "fit-textures",
      "Fit per-texel base-colour and roughness maps to photos under the rig's lights");
  auto run = std::make_shared<fit::FitTexturesRun>();
  cmd->add_option("scene", run->scene_path, "Scene recipe (its material is the prior)")->required();
  cmd->add_option("--photo", run->photo_paths,
                  "Photo (repeat: one per light, photo k under light k)")
      ->required();
  cmd->add_option("-o,--output", run->output_dir, "Output folder (new or empty)")->required();
  cmd->add_flag("--metallic", run->fit.fit_metallic, "Also fit metallic per texel (principled)");
  cmd->add_option("--prior-weight", run->fit.prior_weight,
                  "Weight of the scene's material as a prior per texel (default 1e-4)");
  cmd->add_option("--roughness-steps", run->fit.roughness_steps,
                  "Roughness grid points before refinement (default 25)");
  cmd->add_option("--texture-width", run->fit.texture_width,
                  "Map width, texels (0: one texel per pixel)");
  cmd->add_option("--texture-height", run->fit.texture_height,
                  "Map height, texels (0: one texel per pixel)");
  cmd->add_option("--area-light-samples", run->fit.area_light_samples,
                  "Light samples per pixel for rect and dome lights (default 16)");
  cmd->add_option("--align", run->align_max_px,
                  "Align each photo onto a render of the prior, up to this many pixels (0: off)");
  cmd->add_option("--threads", run->fit.threads, "Worker threads (0: all cores)");
  cmd->callback([run] {
    const std::string report = fit::RunFitTextures(*run);
    std::printf("fitted texture maps to %zu photo(s) into %s (report: %s)\n",
                run->photo_paths.size(), run->output_dir.c_str(), report.c_str());
  });
}

void AddTextureMaterialCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("texture-material",
                                 "Write a material file for a folder of PBR texture maps");
  auto opts = std::make_shared<fit::TextureMaterialOptions>();
  auto output = std::make_shared<std::string>();
  cmd->add_option("folder", opts->folder, "Folder of maps (ambientCG, Poly Haven or generic names)")
      ->required();
  cmd->add_option("-o,--output", *output, "Output material file (YAML)")->required();
  cmd->add_option("--type", opts->type, "Material type: principled, conductor or lambert");
  cmd->add_option("--mapping", opts->mapping, "Texture mapping: uv or triplanar");
  CLI::Option* scale_mm =
      cmd->add_option("--scale-mm", opts->scale_mm, "Triplanar: size of one tile on the part, mm");
  CLI::Option* uv_scale = cmd->add_option("--uv-scale", opts->uv_scale, "UV: repeats per UV unit");
  cmd->add_option("--normal-convention", opts->normal_convention,
                  "opengl or directx, for a normal map whose name does not say");
  cmd->callback([opts, output, scale_mm, uv_scale] {
    // The flag of the other mapping would be silently dropped.
    if (opts->mapping == "uv" && scale_mm->count() > 0) {
      throw Error("--scale-mm applies to triplanar mapping only", "--scale-mm",
                  "add --mapping triplanar, or use --uv-scale with uv mapping");
    }
    if (opts->mapping == "triplanar" && uv_scale->count() > 0) {
      throw Error("--uv-scale applies to uv mapping only", "--uv-scale",
                  "use --scale-mm with triplanar mapping");
    }
    const fit::TextureFolder found = fit::WriteTextureMaterial(*opts, *output);
    const render::TextureOptions& t = found.textures;
    int maps = 0;
    for (const std::string* p : {&t.base_color, &t.roughness, &t.metallic, &t.normal}) {
      if (!p->empty()) ++maps;
    }
    std::printf("wrote %s: %d map(s), %zu file(s) not used\n", output->c_str(), maps,
                found.warnings.size());
  });
}

void AddCompareOpticsCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "compare-optics",
      "Render a specimen with BRDF only, texture only and both; SSIM of each against a photo");
  auto req = std::make_shared<fit::CompareOpticsRequest>();
  cmd->add_option("scene", req->scene_path, "Scene recipe (part, camera, lights)")->required();
  cmd->add_option("--photo", req->photo_paths,
                  "Real photo (repeat: one per light; or one lit by all lights)")
      ->required();
  cmd->add_option("--brdf", req->brdf_path, "Material file of the BRDF model")->required();
  cmd->add_option("--textures", req->textures_path,
                  "Texture folder, or a material file whose maps are used")
      ->required();
  cmd->add_option("-o,--output", req->output_dir, "Output folder (new or empty)")->required();
  cmd->add_flag("--exposure", req->exposure, "Fit an exposure gain per render and photo");
  cmd->add_flag("--align", req->align, "Align each photo onto the BRDF + texture render");
  cmd->add_option("--max-shift", req->max_shift_px, "Largest alignment shift, px (default 8)");
  cmd->add_option("--mask", req->mask, "Pixels compared: all or part (default all)");
  cmd->add_option("--spp", req->spp, "Samples per pixel (0: the scene's)");
  cmd->add_option("--threads", req->threads, "Worker threads (default: the recipe's)");
  cmd->callback([req] {
    const fit::CompareOpticsResult r = fit::RunCompareOptics(*req);
    for (const fit::OpticsVariant& v : r.variants) {
      std::printf("%-8s SSIM %.4f  L1 %.5f\n", v.name.c_str(), v.mean_ssim, v.mean_l1);
    }
    std::printf("best: %s; wrote %s/compare.html\n", r.best.c_str(), req->output_dir.c_str());
  });
}

void AddDesignOpticsCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("design-optics",
                                 "Sweep or optimise a rig's lights, camera and sensor for the "
                                 "visibility of a scene's defects");
  auto opts = std::make_shared<design::DesignOpticsOptions>();
  cmd->add_option("scene", opts->scene_path, "Scene recipe (its rig is the baseline)")->required();
  cmd->add_option("--space", opts->space_path, "Design space: the parameters to vary (YAML)")
      ->required();
  cmd->add_option("-o,--output", opts->output_dir, "Output folder (new or empty)")->required();
  cmd->add_option("--threads", opts->threads, "Worker threads (0: all cores)");
  cmd->callback([opts] {
    const design::DesignOpticsResult r = design::RunDesignOptics(*opts);
    const design::RigScore& best = r.rows[r.best].score;
    const design::RigScore& base = r.rows[0].score;
    std::printf(
        "%zu rig(s) scored; best: rig %zu, mean CNR %.3g (baseline %.3g), %.0f %% visible "
        "(baseline %.0f %%)\n",
        r.rows.size() - 1, r.best, best.mean_cnr, base.mean_cnr, 100.0 * best.visible_fraction,
        100.0 * base.visible_fraction);
    std::printf("%d rig(s) rendered; time: render %.2f s, processing %.2f s, scoring %.2f s\n",
                r.timings.rigs_rendered, r.timings.render_s, r.timings.processing_s,
                r.timings.scoring_s);
    std::printf("wrote %s, %s, %s\n", r.designs_csv.c_str(), r.best_yaml.c_str(),
                r.report_html.c_str());
  });
}

}  // namespace flawforge::exe
