// `flawforge info`: what a dataset holds.
#pragma once

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "flawforge/dataset/manifest.h"

namespace flawforge::pipeline {

// The records of a dataset folder: the finished manifest, or the journal of
// an unfinished run.
struct DatasetContents {
  dataset::DatasetMeta meta;
  std::vector<dataset::SampleRecord> records;
  // False for an unfinished run (read from its journal).
  bool complete = false;
};

// Reads a dataset folder's records; throws flawforge::Error (path and fix) if it is not one.
DatasetContents ReadDatasetContents(const std::filesystem::path& root);

// Summary of a dataset folder (finished, or an unfinished run's journal).
struct DatasetInfo {
  std::string root;
  bool complete = false;
  std::string generator, recipe_name, recipe_sha256, flawforge_version;
  uint64_t seed = 0;
  int64_t count = 0;    // samples the run makes (this shard)
  int64_t samples = 0;  // samples present
  std::string shard;    // "k/n"
  std::map<std::string, int64_t> samples_by_split;
  std::map<std::string, int64_t> defects_by_type;
  std::map<std::string, int64_t> patches_by_label;                         // OK / NG
  std::map<std::string, std::map<std::string, int64_t>> patches_by_split;  // split -> label -> n
  std::map<std::string, int64_t> ng_patches_by_type;                       // MVTec category
  std::map<int, int64_t> ng_patches_by_depth_bin;
  // Defect instances by the depth bin of their max depth (-1: depth not modelled),
  // overall and per defect type.
  std::map<int, int64_t> defects_by_depth_bin;
  std::map<std::string, std::map<int, int64_t>> defects_by_type_and_bin;
  // Samples carrying each extra layer (route 2: height, curvature_mean, ...).
  std::map<std::string, int64_t> samples_by_layer;
  std::vector<double> depth_bins_um;  // edges, from the recipe
  int64_t files = 0;
  int64_t bytes = 0;
  // Label of a bin: "<10 µm", "10-25 µm", ">=100 µm".
  std::string BinLabel(int bin) const;
};

// Reads a dataset folder; throws flawforge::Error if it is not one.
DatasetInfo ReadDatasetInfo(const std::filesystem::path& root);
// The summary of contents read from `root`.
DatasetInfo SummarizeDataset(const DatasetContents& contents, const std::filesystem::path& root);
// Human-readable report.
std::string FormatInfo(const DatasetInfo& info);
nlohmann::json InfoToJson(const DatasetInfo& info);

}  // namespace flawforge::pipeline
