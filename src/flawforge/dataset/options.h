// Options of the dataset output shared by every route: patches, splits, writers.
#pragma once

#include <string>
#include <vector>

#include "flawforge/recipe/dict.h"

namespace flawforge::dataset {

// How samples are cut into labelled patches (the `patches:` section).
struct PatchOptions {
  // Whether to cut patches at all (ImageFolder / MVTec with unit: patch need them).
  bool enabled = true;
  // Patch side in pixels (the paper uses 200x200).
  int size = 200;
  // Step between patch origins in pixels.
  int stride = 200;
  // Add a last row / column of patches flush with the image edge so that every pixel is covered.
  bool cover_edges = true;
  // A patch is NG if it holds at least this many defect pixels deeper than ng_min_depth_um.
  int64_t ng_min_pixels = 20;
  // Depth threshold for NG pixels, µm (ignored where depth is not modelled, by the generator or
  // for one instance such as a stain: then any of its mask pixels counts).
  double ng_min_depth_um = 5.0;
  // A patch is OK only if it holds no defect pixel at all; patches in between are skipped.
  // Fraction of OK patches kept (deterministic per patch), to balance classes.
  double keep_ok = 1.0;
  // Severity index edges on the patch's max depth, µm: index = number of edges <= depth.
  std::vector<double> depth_bins_um = {10, 25, 50, 75, 100};
  void Check() const;
};

// Train / val / test assignment, per sample (so patches of one sample never straddle splits).
struct SplitOptions {
  // Fraction of samples in the validation split.
  double val_fraction = 0.2;
  // Fraction of samples in the test split.
  double test_fraction = 0.0;
  void Check() const;
};

struct DatasetOptions {
  PatchOptions patches;
  SplitOptions split;
};

// Reads `patches:` and `split:` from the recipe's top level.
DatasetOptions ParseDatasetOptions(const recipe::Dict& root);

}  // namespace flawforge::dataset
