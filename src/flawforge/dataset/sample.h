// One generated sample: its layers, its defects, and where it came from.
#pragma once

#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/image/io.h"

namespace flawforge::dataset {

// One defect instance of a sample, with exact ground truth.
struct DefectRecord {
  // 0-based instance number within the sample (matches masks[instance]).
  int instance = 0;
  // Defect type: "corrosion", "pit", "scratch", "crack", "draem", "cutpaste_patch", ...
  std::string type;
  // Deepest point below the undamaged surface, µm; NaN where depth is not modelled.
  double max_depth_um = std::numeric_limits<double>::quiet_NaN();
  // Mean depth over the instance mask, µm; NaN where depth is not modelled.
  double mean_depth_um = std::numeric_limits<double>::quiet_NaN();
  // Mask area in pixels and in mm².
  int64_t area_px = 0;
  double area_mm2 = 0.0;
  // Tight bounding box of the mask, pixels.
  cv::Rect bbox;
  // The parameters drawn for this instance (for provenance and analysis).
  nlohmann::json params = nlohmann::json::object();
};

// A named extra image of a sample, written beside the main image and cut with
// the same patch grid (route 2: height, curvature, the raw captures).
struct Layer {
  // Name in file and folder names: lowercase letters, digits and '_' ("height").
  std::string name;
  // CV_32FC1 or CV_32FC3 (BGR). Float layers are written as they are (EXR);
  // fixed-point layers hold values in [0, 1].
  cv::Mat image;
  // Written as 32-bit float EXR (true) or as a PNG with `encoding` and `bit_depth`.
  bool float_exr = true;
  image::ColorSpace encoding = image::ColorSpace::kLinear;
  int bit_depth = 16;
  // Unit of the values, for the docs and the record ("um", "1/um", "" for none).
  std::string unit;
  // A fixed-point layer as it was written (8/16-bit), when read back from a
  // dataset's files (export writing a new layout): written as is, not
  // re-encoded from `image`, so that the bytes match the dataset's.
  cv::Mat written;
  // The file extension the layer is written with: ".exr" or ".png".
  std::string Extension() const { return float_exr ? ".exr" : ".png"; }
};

struct Sample {
  // Sample index within the recipe (0-based).
  int64_t index = 0;
  // The image: linear float in [0, 1], CV_32FC1 or CV_32FC3 (BGR).
  cv::Mat image;
  // One binary mask (0 / 255, CV_8UC1, image size) per defect instance.
  std::vector<cv::Mat> masks;
  // Depth below the undamaged surface in µm (CV_32FC1, image size); empty where not modelled.
  cv::Mat depth_um;
  // Defect records, one per mask.
  std::vector<DefectRecord> defects;
  // Physical size of one pixel, µm.
  double pixel_size_um = 0.0;
  // Where the base image came from: an input path or "builtin:<finish>".
  std::string source;
  // How the image is encoded when written.
  image::ColorSpace encoding = image::ColorSpace::kSrgb;
  int bit_depth = 8;
  // Sample-level parameters drawn by the generator (lights, finish, ...).
  nlohmann::json params = nlohmann::json::object();
  // Extra named images of the image's size (route 2: height, curvature, captures).
  std::vector<Layer> layers;
};

// Builds the record of one instance from its mask (and depth, if any).
DefectRecord MakeDefectRecord(int instance, const std::string& type, const cv::Mat& mask,
                              const cv::Mat& depth_um, double pixel_size_um,
                              nlohmann::json params = nlohmann::json::object());

// The union of all instance masks (0 / 255).
cv::Mat UnionMask(const Sample& sample);

// A number as JSON, NaN (not modelled) as null; and back.
nlohmann::json JsonNumberOrNull(double v);
double JsonNumberOrNaN(const nlohmann::json& j);

// An integer member `key` of `j` in [lo, hi]. Throws flawforge::Error naming
// the key for a missing member, another type, a fraction, or a value out of
// range (JSON from a damaged file must not reach a narrowing conversion).
int64_t JsonInt(const nlohmann::json& j, const char* key, int64_t lo, int64_t hi);
// A member `key` of `j` holding [x, y, width, height], whole numbers with
// width and height >= 0; flawforge::Error otherwise.
cv::Rect JsonRect(const nlohmann::json& j, const char* key);

// JSON of a record (NaN depths become null), and back: the reading side
// throws flawforge::Error (naming the field, no `where`) for JSON that is not
// a record.
nlohmann::json ToJson(const DefectRecord& record);
DefectRecord DefectRecordFromJson(const nlohmann::json& j);

}  // namespace flawforge::dataset
