#include "flawforge/dataset/record.h"

#include <cmath>
#include <cstdio>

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
  PatchRecord p;
  p.index = j.at("index").get<int>();
  const auto& r = j.at("rect");
  p.rect = cv::Rect(r[0].get<int>(), r[1].get<int>(), r[2].get<int>(), r[3].get<int>());
  p.label = j.at("label").get<std::string>();
  p.max_depth_um = JsonNumberOrNaN(j.at("max_depth_um"));
  p.depth_bin = j.at("depth_bin").get<int>();
  p.defect_px = j.at("defect_px").get<int64_t>();
  p.ng_px = j.at("ng_px").get<int64_t>();
  p.types = j.at("types").get<std::vector<std::string>>();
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
  SampleRecord r;
  r.index = j.at("index").get<int64_t>();
  r.split = j.at("split").get<std::string>();
  r.source = j.at("source").get<std::string>();
  r.width = j.at("width").get<int>();
  r.height = j.at("height").get<int>();
  r.channels = j.at("channels").get<int>();
  r.bit_depth = j.at("bit_depth").get<int>();
  r.pixel_size_um = j.at("pixel_size_um").get<double>();
  r.image_path = j.at("image").get<std::string>();
  for (const auto& d : j.at("defects")) r.defects.push_back(DefectRecordFromJson(d));
  for (const auto& p : j.at("patches")) r.patches.push_back(PatchRecordFromJson(p));
  for (const auto& f : j.at("files")) {
    r.files.push_back({f.at("path").get<std::string>(), f.at("sha256").get<std::string>(),
                       f.at("bytes").get<int64_t>()});
  }
  r.rle = j.at("rle").get<std::vector<std::string>>();
  r.params = j.value("params", nlohmann::json::object());
  if (j.contains("layers")) {
    for (const auto& l : j.at("layers")) {
      r.layer_paths.emplace_back(l.at("name").get<std::string>(), l.at("path").get<std::string>());
    }
  }
  return r;
}

}  // namespace flawforge::dataset
