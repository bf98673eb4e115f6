// `flawforge defect-quality OUT --real DIR`: how close a generated dataset's
// defects are to the real ones, and whether the generator copied them.
//
//   - Crops: a square around each defect instance (its bounding box grown by
//     half its size, at least `min_side`), resized to `crop` pixels; the
//     generated ones from OUT's full-size samples, the real ones from DIR's
//     photos (dataset/real_defects.h layouts). Both written under
//     REPORT/crops/{generated,real}/ as PNG.
//   - FID and KID between the two crop sets, in the feature space of the
//     extractor given (flawforge's own judge or pretrained backbone).
//   - Memorisation: for each generated defect, its nearest real one by SSIM
//     of their bounding boxes with everything off the mask set to mid-grey
//     (a copied defect sits in new surroundings), averaged over the union of
//     the two masks only (metrics::MaskedSsim: the grey backdrop that a thin
//     defect is mostly made of is no likeness), the real one flipped each way;
//     at or above `copy_ssim` it counts as a near-copy. The report gives the
//     share of near-copies and the nearest pairs.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "flawforge/metrics/compare.h"

namespace flawforge::pipeline {

struct DefectQualityOptions {
  // A finished dataset with full-size samples (generate's output).
  std::string dataset;
  // The real defect photos with masks (for route 3: the model's training defects).
  std::string real;
  // Report folder (metrics.json, memorisation.json, crops/).
  std::string output_dir;
  // Side of the crops, pixels.
  int crop = 64;
  // Smallest square cut around a defect, pixels.
  int min_side = 32;
  // SSIM at or above which a generated crop counts as a copy of a real one.
  double copy_ssim = 0.8;
  // At most this many generated defects (evenly spread over the dataset); 0 = all.
  int max_generated = 2000;
  int threads = 0;
  void Check() const;
};

struct DefectQualityResult {
  nlohmann::json json;  // what metrics.json holds
  int64_t generated = 0, real = 0;
  double fid = 0.0, kid = 0.0, near_copy_share = 0.0, median_nearest_ssim = 0.0;
};

// Throws flawforge::Error on a dataset without full-size samples or defects,
// an unreadable real folder, or too few crops for FID / KID.
DefectQualityResult RunDefectQuality(const DefectQualityOptions& options,
                                     const metrics::Extractor& extractor);

}  // namespace flawforge::pipeline
