#include "flawforge/pipeline/info.h"

#include <cmath>
#include <sstream>

#include "flawforge/dataset/manifest.h"
#include "flawforge/dataset/options.h"
#include "flawforge/dataset/patcher.h"
#include "flawforge/recipe/recipe.h"
#include "flawforge/util/error.h"

namespace flawforge::pipeline {

std::string DatasetInfo::BinLabel(int bin) const {
  auto num = [](double v) {
    std::ostringstream os;
    os << v;
    return os.str();
  };
  if (depth_bins_um.empty()) return "all";
  if (bin <= 0) return "<" + num(depth_bins_um.front()) + " um";
  if (bin >= static_cast<int>(depth_bins_um.size()))
    return ">=" + num(depth_bins_um.back()) + " um";
  return num(depth_bins_um[bin - 1]) + "-" + num(depth_bins_um[bin]) + " um";
}

DatasetContents ReadDatasetContents(const std::filesystem::path& root) {
  DatasetContents c;
  std::error_code ec;
  if (std::filesystem::exists(dataset::JournalPath(root), ec)) {
    auto journal = dataset::Journal::Open(root);
    c.meta = journal->meta();
    c.records = journal->Records();
    c.complete = false;
  } else if (std::filesystem::exists(dataset::ManifestPath(root), ec)) {
    c.meta = dataset::ReadManifestMeta(dataset::ManifestPath(root));
    c.records = dataset::ReadManifestRecords(dataset::ManifestPath(root));
    c.complete = true;
  } else {
    throw Error("not a flawforge dataset (no manifest.sqlite)", root.string(),
                "give the folder written by flawforge generate -o");
  }
  return c;
}

DatasetInfo ReadDatasetInfo(const std::filesystem::path& root) {
  return SummarizeDataset(ReadDatasetContents(root), root);
}

DatasetInfo SummarizeDataset(const DatasetContents& contents, const std::filesystem::path& root) {
  DatasetInfo info;
  info.root = root.string();
  info.complete = contents.complete;
  const dataset::DatasetMeta& meta = contents.meta;
  const std::vector<dataset::SampleRecord>& records = contents.records;
  info.generator = meta.generator;
  info.recipe_name = meta.recipe_name;
  info.recipe_sha256 = meta.recipe_sha256;
  info.flawforge_version = meta.flawforge_version;
  info.seed = meta.seed;
  info.count = meta.ShardSize();
  info.shard = std::to_string(meta.shard_index) + "/" + std::to_string(meta.shard_count);
  info.samples = static_cast<int64_t>(records.size());
  try {
    const auto recipe = recipe::ParseRecipe(meta.recipe_text, meta.recipe_name, "");
    info.depth_bins_um = dataset::ParseDatasetOptions(recipe.root).patches.depth_bins_um;
  } catch (const Error&) {
    // The recipe of an older build may not parse here; bins are then unlabelled.
  }
  for (const auto& r : records) {
    ++info.samples_by_split[r.split];
    for (const auto& d : r.defects) {
      ++info.defects_by_type[d.type];
      const int bin = std::isfinite(d.max_depth_um)
                          ? dataset::DepthBin(d.max_depth_um, info.depth_bins_um)
                          : -1;
      ++info.defects_by_depth_bin[bin];
      ++info.defects_by_type_and_bin[d.type][bin];
    }
    for (const auto& [name, path] : r.layer_paths) ++info.samples_by_layer[name];
    for (const auto& p : r.patches) {
      ++info.patches_by_label[p.label];
      ++info.patches_by_split[r.split][p.label];
      if (p.label == "NG") {
        ++info.ng_patches_by_type[p.Category()];
        ++info.ng_patches_by_depth_bin[p.depth_bin];
      }
    }
    for (const auto& f : r.files) {
      ++info.files;
      info.bytes += f.bytes;
    }
  }
  return info;
}

std::string FormatInfo(const DatasetInfo& info) {
  std::ostringstream os;
  os << "dataset " << info.root
     << (info.complete ? "" : "  (UNFINISHED run: resume it with --resume)") << "\n";
  os << "  recipe " << info.recipe_name << " (sha256 " << info.recipe_sha256.substr(0, 12)
     << "), generator " << info.generator << ", seed " << info.seed << ", shard " << info.shard
     << ", flawforge " << info.flawforge_version << "\n";
  os << "  samples " << info.samples << " of " << info.count;
  for (const auto& [split, n] : info.samples_by_split) os << "  " << split << " " << n;
  os << "\n  defects";
  if (info.defects_by_type.empty()) os << " none";
  for (const auto& [type, n] : info.defects_by_type) os << "  " << type << " " << n;
  os << "\n";
  auto bins = [&](const std::map<int, int64_t>& by_bin) {
    for (const auto& [bin, n] : by_bin) {
      os << "  [" << bin << "] " << (bin < 0 ? "no depth" : info.BinLabel(bin)) << ": " << n;
    }
  };
  if (!info.defects_by_depth_bin.empty()) {
    os << "  defects by depth bin (max depth)";
    bins(info.defects_by_depth_bin);
    os << "\n";
    for (const auto& [type, by_bin] : info.defects_by_type_and_bin) {
      os << "    " << type << ":";
      bins(by_bin);
      os << "\n";
    }
  }
  if (!info.samples_by_layer.empty()) {
    os << "  layers";
    for (const auto& [name, n] : info.samples_by_layer) os << "  " << name << " " << n;
    os << "\n";
  }
  os << "  patches";
  if (info.patches_by_label.empty()) os << " none";
  for (const auto& [label, n] : info.patches_by_label) os << "  " << label << " " << n;
  os << "\n";
  for (const auto& [split, labels] : info.patches_by_split) {
    os << "    " << split << ":";
    for (const auto& [label, n] : labels) os << "  " << label << " " << n;
    os << "\n";
  }
  if (!info.ng_patches_by_type.empty()) {
    os << "  NG patches by type";
    for (const auto& [type, n] : info.ng_patches_by_type) os << "  " << type << " " << n;
    os << "\n  NG patches by depth bin (max depth)";
    bins(info.ng_patches_by_depth_bin);
    os << "\n";
  }
  os << "  files " << info.files << " (" << (info.bytes / 1024) << " KiB)\n";
  return os.str();
}

nlohmann::json InfoToJson(const DatasetInfo& info) {
  nlohmann::json bins = nlohmann::json::array();
  for (const auto& [bin, n] : info.ng_patches_by_depth_bin) {
    bins.push_back(
        {{"bin", bin}, {"label", bin < 0 ? "no depth" : info.BinLabel(bin)}, {"ng_patches", n}});
  }
  auto bin_list = [&](const std::map<int, int64_t>& by_bin, const char* key) {
    nlohmann::json out = nlohmann::json::array();
    for (const auto& [bin, n] : by_bin) {
      out.push_back({{"bin", bin}, {"label", bin < 0 ? "no depth" : info.BinLabel(bin)}, {key, n}});
    }
    return out;
  };
  nlohmann::json by_type_and_bin = nlohmann::json::object();
  for (const auto& [type, by_bin] : info.defects_by_type_and_bin) {
    by_type_and_bin[type] = bin_list(by_bin, "defects");
  }
  return {{"root", info.root},
          {"complete", info.complete},
          {"generator", info.generator},
          {"recipe", info.recipe_name},
          {"recipe_sha256", info.recipe_sha256},
          {"flawforge_version", info.flawforge_version},
          {"seed", info.seed},
          {"shard", info.shard},
          {"count", info.count},
          {"samples", info.samples},
          {"samples_by_split", info.samples_by_split},
          {"defects_by_type", info.defects_by_type},
          {"patches_by_label", info.patches_by_label},
          {"patches_by_split", info.patches_by_split},
          {"ng_patches_by_type", info.ng_patches_by_type},
          {"ng_patches_by_depth_bin", bins},
          {"defects_by_depth_bin", bin_list(info.defects_by_depth_bin, "defects")},
          {"defects_by_type_and_depth_bin", by_type_and_bin},
          {"samples_by_layer", info.samples_by_layer},
          {"depth_bins_um", info.depth_bins_um},
          {"files", info.files},
          {"bytes", info.bytes}};
}

}  // namespace flawforge::pipeline
