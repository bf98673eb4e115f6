#include "flawforge/dataset/record.h"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>

#include "flawforge/util/error.h"

namespace flawforge::dataset {

std::string SampleMaskPath(const SampleRecord& r, size_t k) {
  static const std::string kSuffix = "_image.png";
  if (r.image_path.size() <= kSuffix.size() ||
      r.image_path.compare(r.image_path.size() - kSuffix.size(), kSuffix.size(), kSuffix) != 0) {
    return {};
  }
  char suffix[32];
  std::snprintf(suffix, sizeof(suffix), "_mask_%02zu.png", k);
  return r.image_path.substr(0, r.image_path.size() - kSuffix.size()) + suffix;
}

std::string PatchRecord::Category() const {
  if (label == "OK") return "good";
  if (types.size() == 1) return types[0];
  return "combined";
}

nlohmann::json ToJson(const PatchRecord& p) {
  return {{"index", p.index},         {"rect", {p.rect.x, p.rect.y, p.rect.width, p.rect.height}},
          {"label", p.label},         {"max_depth_um", JsonNumberOrNull(p.max_depth_um)},
          {"depth_bin", p.depth_bin}, {"defect_px", p.defect_px},
          {"ng_px", p.ng_px},         {"types", p.types}};
}

PatchRecord PatchRecordFromJson(const nlohmann::json& j) {
  constexpr int64_t kIntMax = std::numeric_limits<int>::max();
  constexpr int64_t kInt64Max = std::numeric_limits<int64_t>::max();
  PatchRecord p;
  try {
    p.index = static_cast<int>(JsonInt(j, "index", 0, kIntMax));
    p.rect = JsonRect(j, "rect");
    p.label = j.at("label").get<std::string>();
    p.max_depth_um = JsonNumberOrNaN(j.at("max_depth_um"));
    p.depth_bin = static_cast<int>(JsonInt(j, "depth_bin", -1, kIntMax));
    p.defect_px = JsonInt(j, "defect_px", 0, kInt64Max);
    p.ng_px = JsonInt(j, "ng_px", 0, kInt64Max);
    p.types = j.at("types").get<std::vector<std::string>>();
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("a patch of the record is malformed: ") + e.what());
  }
  return p;
}

nlohmann::json ToJson(const SampleRecord& r) {
  nlohmann::json defects = nlohmann::json::array();
  for (const auto& d : r.defects) defects.push_back(ToJson(d));
  nlohmann::json patches = nlohmann::json::array();
  for (const auto& p : r.patches) patches.push_back(ToJson(p));
  nlohmann::json files = nlohmann::json::array();
  for (const auto& f : r.files)
    files.push_back({{"path", f.path}, {"sha256", f.sha256}, {"bytes", f.bytes}});
  nlohmann::json out = {{"index", r.index},
                        {"split", r.split},
                        {"source", r.source},
                        {"width", r.width},
                        {"height", r.height},
                        {"channels", r.channels},
                        {"bit_depth", r.bit_depth},
                        {"pixel_size_um", r.pixel_size_um},
                        {"image", r.image_path},
                        {"defects", defects},
                        {"patches", patches},
                        {"files", files},
                        {"rle", r.rle},
                        {"params", r.params}};
  // Only where there are layers, so that records without them stay as they were.
  if (!r.layer_paths.empty()) {
    nlohmann::json layers = nlohmann::json::array();
    for (const auto& [name, path] : r.layer_paths)
      layers.push_back({{"name", name}, {"path", path}});
    out["layers"] = layers;
  }
  return out;
}

SampleRecord SampleRecordFromJson(const nlohmann::json& j) {
  constexpr int64_t kIntMax = std::numeric_limits<int>::max();
  SampleRecord r;
  try {
    r.index = JsonInt(j, "index", 0, std::numeric_limits<int64_t>::max());
    r.split = j.at("split").get<std::string>();
    r.source = j.at("source").get<std::string>();
    r.width = static_cast<int>(JsonInt(j, "width", 0, kIntMax));
    r.height = static_cast<int>(JsonInt(j, "height", 0, kIntMax));
    r.channels = static_cast<int>(JsonInt(j, "channels", 1, 4));
    r.bit_depth = static_cast<int>(JsonInt(j, "bit_depth", 1, 32));
    r.pixel_size_um = j.at("pixel_size_um").get<double>();
    r.image_path = j.at("image").get<std::string>();
    for (const auto& d : j.at("defects")) r.defects.push_back(DefectRecordFromJson(d));
    for (const auto& p : j.at("patches")) r.patches.push_back(PatchRecordFromJson(p));
    for (const auto& f : j.at("files")) {
      r.files.push_back({f.at("path").get<std::string>(), f.at("sha256").get<std::string>(),
                         JsonInt(f, "bytes", 0, std::numeric_limits<int64_t>::max())});
    }
    r.rle = j.at("rle").get<std::vector<std::string>>();
    r.params = j.value("params", nlohmann::json::object());
    if (j.contains("layers")) {
      for (const auto& l : j.at("layers")) {
        r.layer_paths.emplace_back(l.at("name").get<std::string>(),
                                   l.at("path").get<std::string>());
      }
    }
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("the record is malformed: ") + e.what());
  }
  return r;
}

}  // namespace flawforge::dataset
