// Fitting a material's parameters to photos (`flawforge fit-material`): the
// scene (part, camera, lights) in which the photos were taken is built once;
// only the material changes between renders. The fitter minimises a loss
// (photo.h) summed over all photos with NLopt, a global method then a local
// one, re-rendering with the same sampling seed every time so that the
// objective is a deterministic, smooth function of the parameters.
//
// Photos and lights: with N photos and N lights in the rig, photo k is lit by
// light k alone; one photo with several lights is lit by all of them at once.
// Renders are scaled by the sensor's exposure · gain · vignetting and clipped
// at 1, as a camera records them (neither with `sensor: {enabled: false}`).
//
// The `fit:` section of the scene recipe (every key optional):
//   fit:
//     params: [base_color, metallic, roughness]   # names of Material::Params()
//     bounds: {roughness: [0.05, 0.9]}            # default: the parameter's range
//     loss: ssim                                  # ssim | l1 | l2 | ms_ssim
//     global: {method: crs2_lm, max_evals: 300}   # crs2_lm | direct_l | none
//     local: {method: bobyqa, max_evals: 200, xtol: 1e-4}  # bobyqa | neldermead | none
//     spp: 4                                      # 0: the scene's render.spp
//     exposure: false                             # a least-squares gain per photo
//     align: false                                # shift each photo onto the start render
//     max_shift_px: 8
//     mask: part                                  # all | part | PATH (non-zero = compared)
//     seed: 1                                     # CRS2's random points
#pragma once

#include <functional>
#include <map>
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "flawforge/fit/photo.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/render/scene.h"

namespace flawforge::fit {

// The `fit:` section; the CLI's flags override its fields.
struct MaterialFitOptions {
  // Parameters to fit, names of Material::Params() (a colour counts 3 values).
  std::vector<std::string> params = {"base_color", "metallic", "roughness"};
  // Bounds [min, max] per parameter (every channel of a colour); absent: its range.
  std::map<std::string, std::pair<double, double>> bounds;
  // Loss: ssim, l1, l2 or ms_ssim (photo.h).
  std::string loss = "ssim";
  // Global method: crs2_lm, direct_l or none.
  std::string global_method = "crs2_lm";
  // Evaluations the global method may spend.
  int global_max_evals = 300;
  // Local method, started from the global best: bobyqa, neldermead or none.
  std::string local_method = "bobyqa";
  // Evaluations the local method may spend.
  int local_max_evals = 200;
  // Local stop: a step below this fraction of every parameter's bound width.
  double local_xtol = 1e-4;
  // Samples per pixel of each render (0: the scene's render.spp).
  int spp = 0;
  // Fit one exposure gain per photo (closed form); the overall brightness of
  // base_color is then not determined by the photos.
  bool exposure = false;
  // Shift each photo onto the start render (phase correlation) before fitting.
  bool align = false;
  // Largest alignment shift accepted, pixels (a larger one is an error).
  double max_shift_px = 8.0;
  // Pixels compared: "all", "part" (where the camera sees the part) or an
  // image path (non-zero = compared; the recipe's relative to its folder).
  std::string mask = "all";
  // Seed of the global method's random points (CRS2).
  uint64_t seed = 1;
  // Seconds between progress lines on stderr (0: none).
  double progress_interval_s = 2.0;

  // Throws flawforge::Error naming the bad field: unknown loss or method,
  // budgets < 0 (both 0 is an error), no params, an unknown or repeated param
  // of `material`, bounds outside its range or min >= max, a bound for a param
  // that is not fitted.
  void Check(render::Material material) const;
};

// Reads a `fit:` mapping (every key read; values of the wrong type are errors
// at file:line). Check() is the caller's, once the material is known.
MaterialFitOptions ParseMaterialFitOptions(const recipe::Dict& fit);

// Loads a scene recipe that may also hold a `fit:` section (as fit-material's
// recipes do), so that the same file renders, compares and fits: the section
// is parsed and checked (a bad key there is still an error), then set aside.
render::SceneOptions LoadSceneAllowingFit(const std::string& path);

// What a fit produced.
struct MaterialFitResult {
  // The scene's material (clamped into the bounds) and the fitted one.
  render::Material start, fitted;
  // Names and values of the fitted scalars ("base_color.r", "metallic", ...).
  std::vector<std::string> value_names;
  std::vector<double> values_start, values_fitted;
  // Loss per photo at the start and at the end, and their sums.
  std::vector<double> loss_start, loss_fitted;
  double total_start = 0.0, total_fitted = 0.0;
  // Exposure gain per photo at the start and at the end (1 without exposure).
  std::vector<double> gain_start, gain_fitted;
  // Alignment per photo (zero shift without align).
  std::vector<Alignment> alignment;
  // Per photo, what the loss compared: the photo (aligned), the start and the
  // fitted render (gain applied, the photo's channels).
  std::vector<cv::Mat> photos, renders_start, renders_fitted;
  // Objective evaluations: global, local, all (each renders every photo once).
  int global_evals = 0, local_evals = 0, evaluations = 0;
  // Wall time of the optimisation (start render to fitted render), s.
  double seconds = 0.0;
  // Renders (one image per photo) and evaluations per second during fitting.
  double renders_per_second = 0.0, evaluations_per_second = 0.0;
  // NLopt's result for each phase ("none" if skipped).
  std::string global_result = "none", local_result = "none";
};

// Fits `options.params` of `scene.material` to `photos` (linear float,
// LoadPhoto) taken in `scene`. Throws flawforge::Error for a photo-count
// mismatch, a photo (or mask) whose size is not the render's, or bad options
// (Check()).
MaterialFitResult FitMaterial(const render::SceneOptions& scene, const std::vector<cv::Mat>& photos,
                              const MaterialFitOptions& options);

// The command: a scene recipe (with an optional `fit:` section), photos, the
// output material file and the CLI's overrides.
struct FitMaterialRequest {
  // Scene recipe (YAML).
  std::string scene_path;
  // Photos, in the order of the rig's lights.
  std::vector<std::string> photo_paths;
  // Output material file; fit_report.json and fit_NN.png go beside it.
  std::string output_path;
  // Worker threads (< 0: the recipe's render.threads).
  int threads = -1;
  // Applied to the recipe's fit options after parsing (the CLI's flags).
  std::function<void(MaterialFitOptions*)> override_options;
};

// Runs a fit and writes the material file, fit_report.json and one
// before/after PNG (photo | start | fitted) per photo beside it. Returns the result.
MaterialFitResult RunFitMaterial(const FitMaterialRequest& request);

}  // namespace flawforge::fit
