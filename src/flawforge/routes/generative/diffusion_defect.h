// Route 3's defects as a route-1 defect model: a mask placed on the photo
// (a training mask warped, or a route-1 defect's footprint) and the pixels
// under it inpainted by the trained diffusion model (learn/diffusion.h),
// the best of N candidates by the model's critic. Used by `generator:
// diffusion` (diffusion_generator.cc) and, as `type: diffusion`, inside a
// route-1 recipe's surface.defects.
#pragma once

#include <memory>
#include <string>

#include "flawforge/learn/diffusion.h"
#include "flawforge/learn/diffusion_masks.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/routes/surface/defects.h"

namespace flawforge::generative {

// What one type's instances are made with.
struct DiffusionDefectOptions {
  // The model folder (train-generator's -o).
  std::string model;
  // The learned type to generate (a folder name of train-generator's --defects).
  std::string model_type;
  // Where masks come from: "training" (the model's training masks of this
  // type, warped) or "route1" (the footprint of a route-1 defect, `shape`).
  std::string masks = "training";
  learn::MaskWarpOptions warp;
  learn::SamplerOptions sampler;
  // Candidates per instance; the critic's most defect-like is kept.
  int candidates = 4;
  // Pixels of the photo around the mask that the model sees, each side.
  int context_px = 24;
  // A mask within this many pixels of its photo's border is set against the
  // same border of the new photo (when the part fills the photo).
  void Check() const;
};

// Reads the keys above from `dict` (not `model` / `model_type`, which the
// caller sets), for `type` entries of `generator: diffusion` and for `type:
// diffusion` items. `shape` (a route-1 defect item) is read when masks is route1.
DiffusionDefectOptions ParseDiffusionDefectOptions(const recipe::Dict& dict,
                                                   DiffusionDefectOptions defaults);

// Loads (once per folder and process) the model at `path`.
std::shared_ptr<const learn::DiffusionModel> LoadDiffusionModel(const std::string& path);

// The defect model; throws flawforge::Error naming `dict`'s key `type_key`
// for a type the model did not learn, or masks: training on a model without
// masks of that type. `shape` is the route-1 model for masks: route1 (else null).
std::unique_ptr<surface::DefectModel> MakeDiffusionDefect(
    const DiffusionDefectOptions& o, std::shared_ptr<const learn::DiffusionModel> model,
    std::shared_ptr<const surface::DefectModel> shape, const recipe::Dict& dict,
    const std::string& type_key);

// Resolves a path of a recipe item against the recipe's folder.
std::string RecipePath(const recipe::Dict& dict, const std::string& path);

}  // namespace flawforge::generative
