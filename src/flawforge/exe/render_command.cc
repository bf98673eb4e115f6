// `flawforge render`: the command line of pipeline::RunRender
// (pipeline/render.h: what it writes).
#include <cstdio>
#include <memory>
#include <string>

#include "flawforge/exe/commands.h"
#include "flawforge/fit/material_fit.h"
#include "flawforge/pipeline/render.h"

namespace flawforge::exe {

void AddRenderCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "render", "Render one view of one part under each light of a rig, with ground truth");
  auto opts = std::make_shared<pipeline::RenderCommandOptions>();
  cmd->add_option("scene", opts->scene_path, "Scene recipe (YAML)")->required();
  cmd->add_option("-o,--output", opts->output_dir, "Output folder (new or empty)")->required();
  cmd->add_option("--threads", opts->threads, "Worker threads (default: the recipe's, 0 = all)");
  opts->load_scene = fit::LoadSceneAllowingFit;
  cmd->callback([opts] {
    const pipeline::RenderSummary s = pipeline::RunRender(*opts);
    std::printf("rendered %d light image(s), %lld part pixel(s), %zu defect(s) into %s\n",
                s.num_lights, static_cast<long long>(s.hit_pixels), s.num_defects,
                opts->output_dir.c_str());
  });
}

}  // namespace flawforge::exe
