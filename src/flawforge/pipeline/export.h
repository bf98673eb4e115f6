// `flawforge export OUT [--reviewed] [--writers coco,mvtec] -o OUT2`: a new
// dataset of a dataset's samples — with --reviewed, those the experts accepted
// in `flawforge review` (and the defect-free samples, which have nothing to
// review) — in the layouts the dataset was written in, or in the layouts
// `writers` names. A layout the dataset has is copied file by file (each
// checked against its manifest checksum); a new one is written from the
// samples' own files (image, masks, layers), which needs the full-size
// samples that generate writes by default.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace flawforge::pipeline {

struct ExportOptions {
  // A finished dataset (generate's output folder).
  std::string dataset;
  // The new dataset's folder (new or empty).
  std::string output_dir;
  // Keep only accepted defect samples (and every defect-free sample).
  bool reviewed = true;
  // With `reviewed`, keep defect samples nobody has decided on too.
  bool include_unreviewed = false;
  // The layouts (writer names) of the new dataset; empty = the dataset's own.
  // A writer takes its options from the recipe's `writers:` item where it has
  // one, else its defaults.
  std::vector<std::string> writers;
  void Check() const;
};

struct ExportResult {
  int64_t kept = 0;
  int64_t rejected = 0, unreviewed = 0;  // defect samples left out
  int64_t files = 0;
  // The layouts written anew from the samples' files (not in the dataset).
  std::vector<std::string> new_writers;
};

// Copies the kept samples' files, writes the new layouts, and finalises the
// writers and the manifest. Throws flawforge::Error for an unfinished or
// damaged dataset, a non-empty output folder, an unknown writer, a new layout
// of a dataset without full-size samples, or nothing to keep.
ExportResult RunExport(const ExportOptions& options);

}  // namespace flawforge::pipeline
