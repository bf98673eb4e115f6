// `flawforge fit-defects`: fit a route-1 recipe's defects to a user's real
// defect photos (docs/fit-defects.md), then check that a judge can see them.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include "flawforge/exe/commands.h"
#include "flawforge/fit/defect_fit.h"
#include "flawforge/image/io.h"
#include "flawforge/learn/data.h"
#include "flawforge/learn/train.h"
#include "flawforge/photo/route.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/recipe/recipe.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::exe {
namespace {

namespace fs = std::filesystem;

// What the visibility check does.
struct VisibilityOptions {
  // Run it at all.
  bool enabled = true;
  // Defective and good images each.
  int images_per_class = 60;
  // Training passes of `epoch_items` draws (a short training: the check asks
  // whether the defects are learnable at all, not how well a full training does).
  int epochs = 4;
  int64_t epoch_items = 800;
  // Classifier input side, pixels, without tiles.
  int input_size = 128;
  // Judge tiles ("SIZE[:STRIDE]" at the images' own resolution, as
  // `tstr --tiles`; the cpu preset's by default), or "none" for whole images
  // resized to input_size.
  std::string tiles = "96:64";
  int threads = 0;
  uint64_t seed = 1;
};

// Trains a small judge on images of the fitted recipe (good photos against
// the same photos' synthetic defects) and returns its validation AUROC.
double JudgeAuroc(const std::string& fitted_path, const VisibilityOptions& v) {
  const recipe::Recipe recipe = recipe::LoadRecipe(fitted_path);
  const pipeline::Plan plan = pipeline::BuildPlan(recipe);
  const auto input = photo::InputFromRecipe(recipe.root, recipe.base_dir, recipe.seed);
  const fs::path dir =
      fs::temp_directory_path() / ("flawforge_fit_visibility_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "OK");
  fs::create_directories(dir / "NG");
  const int n = v.images_per_class;
  for (int i = 0; i < n; ++i) {
    const dataset::Sample ng = plan.generator->Generate(i);
    // The good image: a base photo the defective images do not use.
    const photo::BaseImage ok = input->Load(n + i);
    const auto write = [](const fs::path& p, const cv::Mat& linear) {
      image::Write(p.string(), image::ToFixed(linear, 8, image::ColorSpace::kSrgb));
    };
    if (!ng.defects.empty()) {
      write(dir / "NG" / (std::to_string(i) + ".png"), ng.image);
      // The union of its masks, for the tiles' labels (NAME_mask.png).
      cv::Mat mask = cv::Mat::zeros(ng.image.size(), CV_8UC1);
      for (const cv::Mat& m : ng.masks) mask.setTo(255, m);
      image::Write((dir / "NG" / (std::to_string(i) + "_mask.png")).string(), mask);
    }
    write(dir / "OK" / (std::to_string(i) + ".png"), ok.linear);
  }
  // The judge a user trains with (tstr --preset cpu), for fewer draws.
  learn::TrainOptions t = learn::ApplyPreset("cpu", learn::TrainOptions{});
  t.dataset = dir.string();
  t.output_dir = (dir / "model").string();
  t.epochs = v.epochs;
  t.epoch_items = v.epoch_items;
  t.input_size = v.input_size;
  t.tiles = learn::ParseTiles(v.tiles);
  if (t.tiles.enabled()) {
    t.input_size = t.tiles.size;
  } else {
    t.shift = 0.0;  // moves tiles only
  }
  t.patience = 0;
  t.threads = v.threads;
  t.seed = v.seed;
  double auroc = 0.0;
  try {
    auroc = learn::Train(t).val_auroc;
  } catch (...) {
    fs::remove_all(dir);
    throw;
  }
  fs::remove_all(dir);
  return auroc;
}

}  // namespace

void AddFitDefectsCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("fit-defects",
                                 "Fit a route-1 recipe's defects to real defect photos with masks");
  auto o = std::make_shared<fit::FitDefectsOptions>();
  auto v = std::make_shared<VisibilityOptions>();
  auto seed = std::make_shared<int64_t>(1);
  cmd->add_option("recipe", o->recipe_path, "Recipe to fit (generator: surface)")->required();
  cmd->add_option("--real", o->real_path,
                  "Real defects: DIR/<type>/NAME.{png,jpg} + masks, an MVTec AD folder, or a "
                  ".txt list")
      ->required();
  cmd->add_option("-o,--output", o->output_path, "Fitted recipe to write (.yaml)")->required();
  cmd->add_option("--report", o->report_path, "HTML report (default: fit_report.html beside -o)");
  cmd->add_option("--map", o->map, "Real type to defect type, e.g. --map Break=chip (none = skip)");
  cmd->add_option("--budget", o->budget, "Objective evaluations in total")->capture_default_str();
  cmd->add_option("--samples-per-type", o->samples_per_type,
                  "Synthetic defects per type and evaluation")
      ->capture_default_str();
  cmd->add_option("--real-pixel-size-um", o->real_pixel_size_um,
                  "Pixel size of the real photos, µm (default: the recipe's)");
  cmd->add_option("--seed", *seed, "Seed of the synthetic samples")->capture_default_str();
  cmd->add_option("--threads", o->threads, "Worker threads (default: all cores)");
  cmd->add_flag(
      "--no-visibility-check", [v](int64_t) { v->enabled = false; },
      "Skip training a small judge on the fitted recipe's images");
  cmd->add_option("--visibility-images", v->images_per_class,
                  "Visibility check: defective and good images each")
      ->capture_default_str();
  cmd->add_option("--visibility-epochs", v->epochs, "Visibility check: training passes")
      ->capture_default_str();
  cmd->add_option("--visibility-draws", v->epoch_items, "Visibility check: training draws per pass")
      ->capture_default_str();
  cmd->add_option("--visibility-tiles", v->tiles,
                  "Visibility check: the judge (tstr --preset cpu) on tiles SIZE[:STRIDE] at "
                  "native resolution (none: whole images at 128 px)")
      ->capture_default_str();
  cmd->add_flag(
      "--keep-shading", [o](int64_t) { o->fit_shading = false; },
      "Keep the recipe's lights, ambient, diffuse and specular (a known rig)");
  cmd->add_flag(
      "--no-progress", [o](int64_t) { o->progress = false; }, "Hide progress lines");
  cmd->callback([o, v, seed] {
    if (*seed < 0) throw Error("--seed must be >= 0", "--seed", "use a non-negative integer");
    o->seed = static_cast<uint64_t>(*seed);
    const fit::FitDefectsResult r = fit::RunFitDefects(*o);
    std::printf("fitted %zu types in %d evaluations (%.1f s): distance %.4f -> %.4f\n",
                r.types.size(), r.evaluations, r.seconds, r.distance_before, r.distance_after);
    for (const fit::TypeComparison& c : r.types) {
      std::printf("  %s -> %s (surface.defects[%d]): %.4f -> %.4f\n", c.real_type.c_str(),
                  c.model_type.c_str(), c.entry, c.distance_before, c.distance_after);
    }
    std::printf("wrote %s and %s\n", o->output_path.c_str(), r.report_path.c_str());
    if (v->images_per_class < 4 || v->epochs < 1 || v->epoch_items < 32) {
      throw Error("the visibility check needs at least 4 images per class, 1 epoch and 32 draws",
                  "--visibility-images / --visibility-epochs / --visibility-draws",
                  "raise them, or skip the check "
                  "with --no-visibility-check");
    }
    if (v->enabled) {
      v->threads = o->threads;
      v->seed = o->seed;
      const double auroc = JudgeAuroc(o->output_path, *v);
      std::printf(
          "visibility: a small judge trained on the fitted recipe's images reaches "
          "validation AUROC %.3f\n",
          auroc);
      const std::string warning =
          fit::VisibilityWarning(auroc, o->output_path, learn::ParseTiles(v->tiles).enabled());
      if (!warning.empty()) std::fprintf(stderr, "%s\n", warning.c_str());
    }
  });
}

}  // namespace flawforge::exe
