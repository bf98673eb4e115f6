// The DRAEM baseline (Zavrtanik et al., ICCV 2021): anomalies made from a
// thresholded, rotated Perlin noise mask filled with an augmented texture.
//
// The `draem:` generator (draem.cc) wraps DraemAugment with input loading and
// per-component masks; the function itself is public so that benchmarks and
// tests can run it in memory on a fixed image and texture.
#pragma once

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/recipe/dict.h"
#include "flawforge/recipe/distribution.h"
#include "flawforge/routes/baselines/perlin.h"
#include "flawforge/util/rng.h"

namespace flawforge::baselines {

// The augmentations DRAEM applies to its anomaly texture, by recipe name.
const std::vector<std::string>& DraemOpNames();

struct DraemOptions {
  // Probability that a sample gets an anomaly at all (DRAEM trains with 0.5).
  double anomaly_probability = 1.0;
  // Exponent e of the 2^e noise cells across the image, drawn for x and y apart.
  recipe::Distribution scale_exponent = recipe::Distribution::Choice({0, 1, 2, 3, 4, 5});
  // Rotation of the noise pattern, degrees.
  recipe::Distribution rotation_deg = recipe::Distribution::Uniform(-90.0, 90.0);
  // Noise (in [-1, 1]) above this becomes anomaly.
  double threshold = 0.5;
  // Share of the base image kept inside the anomaly: (1 - beta) texture + beta image.
  recipe::Distribution beta = recipe::Distribution::Uniform(0.0, 0.8);
  // Texture source: "input" (another base image), "procedural", or a folder / glob.
  std::string anomaly_source = "input";
  // How 8/16-bit anomaly-source files are encoded: "srgb" or "linear".
  std::string anomaly_color_space = "srgb";
  // Texture augmentations to pick from (see DraemOpNames()).
  std::vector<std::string> augment_ops = DraemOpNames();
  // How many distinct augmentations each texture gets (DRAEM: 3).
  int num_augment_ops = 3;
  // Connected components of the mask smaller than this (pixels) are dropped.
  int min_component_area_px = 16;

  // Throws flawforge::Error naming the first invalid field.
  void Check() const;
};

// Reads the `draem:` section; a path in anomaly_source resolves against base_dir.
DraemOptions ParseDraemOptions(const recipe::Dict& dict, const std::string& base_dir);

// Whether the sample keyed by `rng` gets an anomaly (DraemAugment draws the same).
bool DraemDrawsAnomaly(const DraemOptions& options, const Rng& rng);

// Buffers DraemAugment reuses between calls; keep one per thread.
struct DraemScratch {
  PerlinScratch perlin;
  cv::Mat noise, texture8, resized8, stats, centroids, mask, labels, texture;
  std::vector<float> lut, mask_row;
};

// One connected component of a DRAEM mask.
struct DraemComponent {
  int label = 0;  // its value in DraemResult::labels
  cv::Rect bbox;
  int area_px = 0;
};

// With a scratch, mask, labels and texture share its buffers: they stay valid
// until the scratch's next use (copy them to keep them longer).
struct DraemResult {
  // Whether an anomaly was drawn and survived the threshold and minimum area.
  bool has_anomaly = false;
  // The output image, same size and type as the base.
  cv::Mat image;
  // Union of the kept components, CV_8UC1 0 / 255.
  cv::Mat mask;
  // Component labels (CV_32SC1), 0 outside; empty when there is no anomaly.
  cv::Mat labels;
  // The kept components (dropped ones are neither in mask nor blended).
  std::vector<DraemComponent> components;
  // The augmented texture blended in (linear float, image size and type), or empty.
  cv::Mat texture;
  // What was drawn: scale_exponents, angle_deg, beta (the exact float used), ops.
  nlohmann::json params = nlohmann::json::object();
};

// Makes one DRAEM sample from `base` (linear float, CV_32FC1/3) and `texture`
// (8-bit sRGB-coded, 1 or 3 channels, any size; converted to the base's
// channels and resized to its size). Inside the mask m the output is
// base (1 - m) + (1 - beta) texture m + beta base m; outside it is the base,
// bit for bit. `roi` (CV_8UC1, optional) limits where the mask may be. A pure
// function of its arguments; `scratch` only saves allocations.
DraemResult DraemAugment(const cv::Mat& base, const cv::Mat& texture, const DraemOptions& options,
                         const Rng& rng, const cv::Mat& roi = cv::Mat(),
                         DraemScratch* scratch = nullptr);

// A coloured fractal-noise texture (8-bit, `channels` channels) for the
// "procedural" anomaly source.
cv::Mat DraemProceduralTexture(cv::Size size, int channels, const Rng& rng);

}  // namespace flawforge::baselines
