// `flawforge info OUT --html`: one self-contained page (inline JPEG and SVG,
// no scripts, no network) to look at a dataset before training on it: a
// contact sheet of samples with their defects outlined, crops of each defect
// type (beside the user's real defects with --real), histograms of defect
// area, depth and contrast, and the class balance of samples and patches.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace flawforge::pipeline {

// What the page shows.
struct InfoHtmlOptions {
  // Samples on the contact sheet, spread evenly over the dataset's sample order.
  int contact_samples = 24;
  // Longer side of a contact-sheet thumbnail, pixels.
  int thumbnail_px = 220;
  // Crops per defect type (synthetic, and as many real ones with `real`), spread evenly.
  int crops_per_type = 8;
  // Side of a defect crop, pixels.
  int crop_px = 128;
  // Samples read to measure defect contrast, spread evenly; 0 reads them all.
  int contrast_samples = 200;
  // Bins of each histogram.
  int histogram_bins = 24;
  // JPEG quality of the embedded pictures (1..100).
  int jpeg_quality = 82;
  // A folder or .txt list of real defect photos with masks (dataset/real_defects.h), or empty.
  std::string real;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// What was written.
struct InfoHtmlResult {
  std::string path;
  int64_t bytes = 0;
  int thumbnails = 0;
  int synthetic_crops = 0;
  int real_crops = 0;
  // Defects measured for the contrast histogram, and the samples read for them.
  int64_t contrast_defects = 0;
  int64_t contrast_samples = 0;
  // Real defect types whose name (case aside) matches no defect type of the dataset.
  std::vector<std::string> real_only_types;
};

// Writes the page of the dataset at `root` to `html_path` (atomically).
// Throws flawforge::Error with the path and the fix for a folder that is not
// a dataset, a sample file that is missing, or a bad `real` folder.
InfoHtmlResult WriteInfoHtml(const std::filesystem::path& root, const std::string& html_path,
                             const InfoHtmlOptions& options);

}  // namespace flawforge::pipeline
