// `flawforge metrics A B`: image-similarity figures between two sets of
// images, e.g. real photos (A, the reference) and synthetic images (B).
//
// Paired metrics (SSIM, MS-SSIM, PSNR) compare image i of A with image i of B.
// Pairing ("pairing" option):
//   path   by relative path: both sets must hold the same relative paths;
//   order  by sorted order: both sets must hold as many images;
//   none   no paired metrics (distribution metrics only);
//   auto   path when the relative paths agree, else order when the counts
//          agree, else none when features are available, else an error.
// Distribution metrics (FID, KID, precision/recall, Inception Score) compare
// the feature sets of A and B and need a feature extractor; the result names
// it, since figures from different extractors are not comparable.
// Precision = share of B inside A's manifold (fidelity), recall = share of A
// inside B's (coverage); the Inception Score is given for each set.
#pragma once

#include <Eigen/Dense>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "flawforge/metrics/distribution.h"

namespace flawforge::metrics {

// Image files of a folder (recursive) or a glob pattern (`*`, `?`, `[..]`,
// no `**`), sorted by relative path: relative to the folder, or for a glob to
// the directory part before the first wildcard. Extensions: png, jpg, jpeg,
// tif, tiff, exr, bmp (any case). Throws flawforge::Error when nothing matches.
struct ImageSet {
  std::vector<std::string> paths, relative;
};
ImageSet ListImages(const std::string& folder_or_glob);

struct MetricsOptions {
  // Reference set (e.g. real photos) and compared set (e.g. synthetic): folder or glob.
  std::string a, b;
  // Output folder for metrics.json.
  std::string output_dir;
  // "auto", "path", "order" or "none" (see above).
  std::string pairing = "auto";
  // Span of pixel values for SSIM / PSNR; 0 = from the pixel type (255 for
  // 8-bit, 65535 for 16-bit, 1 for float).
  double data_range = 0.0;
  // Threads for SSIM and the distance computations; 0 = all cores.
  int threads = 0;
  // KID subsets, k of precision/recall, Inception Score splits (capped at the set size).
  KidOptions kid;
  int pr_k = 3;
  int is_splits = 10;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// Features of a list of images: N x D, and N x C class probabilities or empty.
struct Features {
  Eigen::MatrixXd features, probabilities;
};
using FeatureFunction = std::function<Features(const std::vector<std::string>& paths)>;

// What computes the features, written to metrics.json as `extractor`
// (e.g. {"kind": "torchscript", "path": ..., "sha256": ..., "input_size": 299}).
struct Extractor {
  FeatureFunction extract;  // empty: no distribution metrics
  nlohmann::json info;
};

struct MetricsResult {
  nlohmann::json json;  // what metrics.json holds
  std::string table;    // a short human-readable summary
};

// Computes the metrics, writes output_dir/metrics.json atomically and returns
// them. Throws flawforge::Error on bad input (unreadable images, pairs of
// different sizes, too few images for a distribution metric).
MetricsResult RunMetrics(const MetricsOptions& options, const Extractor& extractor);

}  // namespace flawforge::metrics
