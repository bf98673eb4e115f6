// What the manifest keeps of a written sample: its defects, patches and files.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "flawforge/dataset/sample.h"
#include "flawforge/util/file.h"

namespace flawforge::dataset {

// One labelled patch of a sample.
struct PatchRecord {
  // Patch number within the sample (row-major over the patch grid).
  int index = 0;
  cv::Rect rect;
  // "OK" or "NG".
  std::string label;
  // Deepest defect pixel in the patch, µm (0 for OK; NaN where depth is not modelled).
  double max_depth_um = 0.0;
  // Severity index of max_depth_um by the recipe's bin edges (-1 for OK or no depth).
  int depth_bin = -1;
  // Defect pixels in the patch (any depth), and those counted for the NG rule.
  int64_t defect_px = 0;
  int64_t ng_px = 0;
  // Defect types present in the patch, sorted.
  std::vector<std::string> types;
  // The MVTec category: "good", the single type, or "combined".
  std::string Category() const;
};

struct SampleRecord {
  int64_t index = 0;
  // "train", "val" or "test".
  std::string split;
  std::string source;
  int width = 0, height = 0, channels = 0, bit_depth = 8;
  double pixel_size_um = 0.0;
  std::vector<DefectRecord> defects;
  std::vector<PatchRecord> patches;
  // Every file written for this sample, paths relative to the dataset root, sorted.
  std::vector<FileRecord> files;
  // The sample's image path relative to the root (for COCO), or empty.
  std::string image_path;
  // The sample's extra layers (Sample::layers) in order: name and the path of
  // the full-sample file relative to the root (for COCO's image records).
  std::vector<std::pair<std::string, std::string>> layer_paths;
  // Per-instance COCO RLE (compressed counts), aligned with `defects`.
  std::vector<std::string> rle;
  // Generator parameters of the sample.
  nlohmann::json params = nlohmann::json::object();
};

// The full-size mask file of defect `k` of a sample that generate wrote:
// beside its image (STEM_image.png), STEM_mask_KK.png, relative to the
// dataset root; empty when the record has no full-size image.
std::string SampleMaskPath(const SampleRecord& r, size_t k);

nlohmann::json ToJson(const PatchRecord& p);
PatchRecord PatchRecordFromJson(const nlohmann::json& j);
nlohmann::json ToJson(const SampleRecord& r);
SampleRecord SampleRecordFromJson(const nlohmann::json& j);

}  // namespace flawforge::dataset
