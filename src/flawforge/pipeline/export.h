// `flawforge export OUT --reviewed -o OUT2`: a new dataset of the samples the
// experts accepted in `flawforge review` (and the defect-free samples, which
// have nothing to review), in the layouts the dataset was written in.
#pragma once

#include <cstdint>
#include <string>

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
  void Check() const;
};

struct ExportResult {
  int64_t kept = 0;
  int64_t rejected = 0, unreviewed = 0;  // defect samples left out
  int64_t files = 0;
};

// Copies the kept samples' files (each checked against its manifest checksum)
// and finalises the writers and the manifest. Throws flawforge::Error for an
// unfinished or damaged dataset, a non-empty output folder, or nothing to keep.
ExportResult RunExport(const ExportOptions& options);

}  // namespace flawforge::pipeline
