// `flawforge fit-defects`: fits a route-1 recipe's defect distributions so
// that its synthetic defects look like a user's few real ones
// (docs/fit-defects.md).
//
// The objective compares, per real type, the distribution of metrics::DefectStats
// (defect_stats.h) of the real defects with that of synthetic defects drawn by
// the recipe's own generator at fixed sample indices (common random numbers:
// the same indices, seed and base photos in every evaluation, so the
// objective is a deterministic function of the parameters). It is minimised
// with NLopt's BOBYQA, entry by entry and then for the shared shading.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "flawforge/metrics/defect_stats.h"

namespace flawforge::fit {

struct FitDefectsOptions {
  // The recipe to fit (must use `generator: surface`).
  std::string recipe_path;
  // Real defects: a folder or list as dataset::ReadRealDefects reads.
  std::string real_path;
  // The fitted recipe to write.
  std::string output_path;
  // The HTML report; empty = fit_report.html beside output_path.
  std::string report_path;
  // Overrides of the real-type → defect-type mapping, "Real=type" (type
  // "none" leaves a real type out on purpose).
  std::vector<std::string> map;
  // Objective evaluations in total, over all stages.
  int budget = 240;
  // Synthetic defects drawn per real type in each evaluation.
  int samples_per_type = 24;
  // Seed of the synthetic samples (the recipe's seed is not used, so the fit
  // does not change when the user reseeds the dataset).
  uint64_t seed = 1;
  // Pixel size of the real photos, µm; 0 = the recipe's input.pixel_size_um.
  double real_pixel_size_um = 0.0;
  // Fit the shared shading (lights, ambient, diffuse, specular) too; false
  // when the recipe's lights are known (measured rig).
  bool fit_shading = true;
  // Worker threads for the synthetic samples (0 = all hardware threads).
  int threads = 0;
  // Print a progress line per stage and every few evaluations.
  bool progress = true;
  // Statistics options shared by real and synthetic defects (pixel size is set
  // from the recipe).
  metrics::DefectStatsOptions stats;
  void Check() const;
};

// One fitted recipe value.
struct FittedValue {
  // Dotted recipe path ("surface.defects[1].depth_um", "surface.ambient").
  std::string key;
  // The value before and after, as YAML flow text.
  std::string before, after;
  // What statistic drove it (for the comment).
  std::string why;
};

// Real vs synthetic statistics of one real type.
struct TypeComparison {
  std::string real_type;
  // The defect type that models it and its index in surface.defects.
  std::string model_type;
  int entry = -1;
  // Real photos of the type and their share among all real photos.
  int num_photos = 0;
  double share = 0.0;
  // Rows: regions; columns: metrics::DefectStatValues().
  std::vector<std::vector<double>> real, before, after;
  // Objective terms of this type before and after.
  double distance_before = 0.0, distance_after = 0.0;
  // Per-statistic distances (names in FitDefectsResult::objective_stats).
  std::vector<double> stat_distance_before, stat_distance_after;
};

struct FitDefectsResult {
  std::vector<TypeComparison> types;
  // Real types no registered defect type models (named on stderr and in the report).
  std::vector<std::string> unmodelled;
  std::vector<FittedValue> fitted;
  // The statistics the objective compares, by name.
  std::vector<std::string> objective_stats;
  // Sum of the per-type distances before and after.
  double distance_before = 0.0, distance_after = 0.0;
  int evaluations = 0;
  double seconds = 0.0;
  // The fitted recipe text (as written).
  std::string fitted_yaml;
  std::string report_path;
};

// Normalised 1-D Wasserstein-1 distance between two samples: the mean
// absolute difference of their quantile functions on a fixed grid, over
// `scale`. Empty `b` gives `empty_penalty`.
double Wasserstein1(std::vector<double> a, std::vector<double> b, double scale,
                    double empty_penalty = 4.0);

// Maps real type names to defect types: `overrides` ("Real=type") first, then
// the name itself (case-insensitive), then synonyms (break → chip, uneven →
// stain, blowhole → blowhole or pit, ...), each only if registered. Unmapped
// real types get "". Throws flawforge::Error for a malformed override or one
// naming an unregistered type.
std::map<std::string, std::string> MapRealTypes(const std::vector<std::string>& real_types,
                                                const std::vector<std::string>& registered,
                                                const std::vector<std::string>& overrides);

// Runs the fit: reads the recipe and the real defects, fits, writes the
// fitted recipe and the report. Throws flawforge::Error for bad inputs (naming
// the file and the fix): a recipe that is not route 1, no real defects, a
// real folder without masks or with masks of the wrong size.
FitDefectsResult RunFitDefects(const FitDefectsOptions& options);

// The warning `fit-defects` prints when a judge cannot tell a recipe's
// defects from good images on its own synthetic validation set (the judge's
// metrics::VisibilityWarning, naming the recipe); empty when `auroc` ≥ 0.7.
std::string VisibilityWarning(double auroc, const std::string& what, bool tiled = false);

}  // namespace flawforge::fit
