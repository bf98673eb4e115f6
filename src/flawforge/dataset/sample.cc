#include "flawforge/dataset/sample.h"

#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include "flawforge/util/error.h"

namespace flawforge::dataset {

DefectRecord MakeDefectRecord(int instance, const std::string& type, const cv::Mat& mask,
                              const cv::Mat& depth_um, double pixel_size_um,
                              nlohmann::json params) {
  FF_CHECK(mask.type() == CV_8UC1);
  DefectRecord r;
  r.instance = instance;
  r.type = type;
  r.params = std::move(params);
  int x0 = mask.cols, y0 = mask.rows, x1 = -1, y1 = -1;
  double sum = 0.0, mx = 0.0;
  const bool has_depth = !depth_um.empty();
  for (int y = 0; y < mask.rows; ++y) {
    const uint8_t* m = mask.ptr<uint8_t>(y);
    const float* d = has_depth ? depth_um.ptr<float>(y) : nullptr;
    for (int x = 0; x < mask.cols; ++x) {
      if (m[x] == 0) continue;
      ++r.area_px;
      x0 = std::min(x0, x);
      x1 = std::max(x1, x);
      y0 = std::min(y0, y);
      y1 = std::max(y1, y);
      if (d != nullptr) {
        sum += d[x];
        mx = std::max(mx, static_cast<double>(d[x]));
      }
    }
  }
  if (r.area_px > 0) r.bbox = cv::Rect(x0, y0, x1 - x0 + 1, y1 - y0 + 1);
  const double px_mm = pixel_size_um * 1e-3;
  r.area_mm2 = static_cast<double>(r.area_px) * px_mm * px_mm;
  if (has_depth) {
    r.max_depth_um = mx;
    r.mean_depth_um = r.area_px > 0 ? sum / static_cast<double>(r.area_px) : 0.0;
  }
  return r;
}

cv::Mat UnionMask(const Sample& sample) {
  cv::Mat out = cv::Mat::zeros(sample.image.size(), CV_8UC1);
  for (const auto& m : sample.masks) out |= m;
  return out;
}

nlohmann::json JsonNumberOrNull(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

double JsonNumberOrNaN(const nlohmann::json& j) {
  return j.is_number() ? j.get<double>() : std::numeric_limits<double>::quiet_NaN();
}

nlohmann::json ToJson(const DefectRecord& r) {
  return {{"instance", r.instance},
          {"type", r.type},
          {"max_depth_um", JsonNumberOrNull(r.max_depth_um)},
          {"mean_depth_um", JsonNumberOrNull(r.mean_depth_um)},
          {"area_px", r.area_px},
          {"area_mm2", r.area_mm2},
          {"bbox", {r.bbox.x, r.bbox.y, r.bbox.width, r.bbox.height}},
          {"params", r.params}};
}

int64_t JsonInt(const nlohmann::json& j, const char* key, int64_t lo, int64_t hi) {
  if (!j.is_object() || !j.contains(key)) {
    throw Error(std::string("the record lacks '") + key + "'");
  }
  const nlohmann::json& v = j.at(key);
  bool ok = false;
  int64_t value = 0;
  if (v.is_number_unsigned()) {
    const uint64_t u = v.get<uint64_t>();
    ok = u <= static_cast<uint64_t>(hi);
    value = ok ? static_cast<int64_t>(u) : 0;
  } else if (v.is_number_integer()) {
    value = v.get<int64_t>();
    ok = true;
  }
  if (!ok || value < lo || value > hi) {
    throw Error(std::string("the record's '") + key + "' is " + v.dump().substr(0, 40) +
                ", not a whole number in " + std::to_string(lo) + ".." + std::to_string(hi));
  }
  return value;
}

cv::Rect JsonRect(const nlohmann::json& j, const char* key) {
  if (!j.is_object() || !j.contains(key) || !j.at(key).is_array() || j.at(key).size() != 4) {
    throw Error(std::string("the record's '") + key + "' is not [x, y, width, height]");
  }
  const nlohmann::json xywh = {
      {"x", j.at(key)[0]}, {"y", j.at(key)[1]}, {"width", j.at(key)[2]}, {"height", j.at(key)[3]}};
  constexpr int64_t kMax = std::numeric_limits<int>::max();
  return {static_cast<int>(JsonInt(xywh, "x", -kMax, kMax)),
          static_cast<int>(JsonInt(xywh, "y", -kMax, kMax)),
          static_cast<int>(JsonInt(xywh, "width", 0, kMax)),
          static_cast<int>(JsonInt(xywh, "height", 0, kMax))};
}

DefectRecord DefectRecordFromJson(const nlohmann::json& j) {
  constexpr int64_t kIntMax = std::numeric_limits<int>::max();
  DefectRecord r;
  try {
    r.instance = static_cast<int>(JsonInt(j, "instance", 0, kIntMax));
    r.type = j.at("type").get<std::string>();
    r.max_depth_um = JsonNumberOrNaN(j.at("max_depth_um"));
    r.mean_depth_um = JsonNumberOrNaN(j.at("mean_depth_um"));
    r.area_px = JsonInt(j, "area_px", 0, std::numeric_limits<int64_t>::max());
    r.area_mm2 = j.at("area_mm2").get<double>();
    r.bbox = JsonRect(j, "bbox");
    r.params = j.value("params", nlohmann::json::object());
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("a defect of the record is malformed: ") + e.what());
  }
  return r;
}

}  // namespace flawforge::dataset
