// `flawforge pod`: probability of detection of a trained model on defects a
// recipe makes (MIL-HDBK-1823A hit/miss). Samples are generated from the
// recipe (its own size distributions, or a grid of depths that overrides
// them), written as images, scored by the caller's model, called hits at the
// model's threshold, and a POD curve is fitted per defect type
// (metrics/pod.h). Writes OUT/pod.json and OUT/report.html. No libtorch
// here: the scoring is a function the caller gives (exe/ wraps learn/).
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "flawforge/metrics/pod.h"
#include "flawforge/recipe/recipe.h"

namespace flawforge::pipeline {

// A grid of depths (`--sweep depth_um=START:STOP:COUNT`): COUNT values
// evenly spaced from START to STOP (µm), each given to every defect of the
// recipe in place of its depth distribution.
struct PodSweep {
  std::string key = "depth_um";
  double start = 0.0, stop = 0.0;
  int count = 0;
  std::vector<double> Values() const;
};
// Parses "depth_um=START:STOP:COUNT" (0 < START <= STOP, COUNT >= 2, or
// COUNT = 1 with START = STOP); throws flawforge::Error naming --sweep.
PodSweep ParsePodSweep(const std::string& text);

// `recipe` with every defect's depth (depth_um, or max_depth_um for
// corrosion) set to `depth_um`, in every `defects` list of the recipe.
// Throws flawforge::Error naming the recipe when no defect has a depth.
recipe::Recipe WithDefectDepth(const recipe::Recipe& recipe, double depth_um);

struct PodRunOptions {
  // Recipe file.
  std::string recipe_path;
  // Output folder (pod.json, report.html, samples/).
  std::string output_dir;
  // Empty: the recipe's own distributions; else "depth_um=START:STOP:COUNT".
  std::string sweep;
  // Samples per sweep value.
  int per_level = 10;
  // Without a sweep: samples (default: the recipe's count).
  std::optional<int64_t> count;
  // Override of the recipe's seed.
  std::optional<uint64_t> seed;
  // The size of a defect: "depth" (its max_depth_um, µm) or "area" (area_mm2, mm²).
  std::string size = "depth";
  // The fit (link, confidence, bound, bootstrap).
  metrics::PodOptions fit;
  // Shown in the report and pod.json.
  std::string model_name;
  // Threads making the samples (<= 0: all cores); the output does not depend on it.
  int threads = 0;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// NG scores of images (paths), one per image, in order.
using PodScorer = std::function<std::vector<double>(const std::vector<std::string>& image_paths)>;

// One scored defect.
struct PodPoint {
  int64_t sample = 0;
  std::string type;
  double size = 0.0;
  double score = 0.0;
  bool hit = false;
};

struct PodTypeResult {
  std::string type;
  std::vector<PodPoint> points;
  metrics::PodFit fit;
};

struct PodRunResult {
  // Per defect type, sorted by type.
  std::vector<PodTypeResult> types;
  double threshold = 0.5;
  int64_t samples = 0;
  // Samples without a defect and how many of them were flagged (false calls).
  int64_t defect_free = 0, false_calls = 0;
  // Warnings (also in pod.json and the report).
  std::vector<std::string> warnings;
};

// Generates, scores (hit: score >= threshold), fits and writes the outputs.
// A sample with several defects gives one point: its largest defect (by the
// size measure), which is what the image-level score can speak for.
PodRunResult RunPod(const PodRunOptions& options, double threshold, const PodScorer& score);

}  // namespace flawforge::pipeline
