#include "flawforge/dataset/writer.h"

#include <cstdio>
#include <map>

#include "flawforge/image/io.h"
#include "flawforge/util/file.h"
#include "flawforge/util/strings.h"

namespace flawforge::dataset {
namespace {

std::map<std::string, WriterFactory>& Registry() {
  static std::map<std::string, WriterFactory> registry;
  return registry;
}

}  // namespace

bool RegisterWriter(const std::string& name, WriterFactory factory) {
  Registry()[name] = std::move(factory);
  return true;
}

std::vector<std::string> WriterNames() {
  std::vector<std::string> names;
  for (const auto& [name, f] : Registry()) names.push_back(name);
  return names;
}

std::vector<std::unique_ptr<Writer>> MakeWriters(const recipe::Dict& root) {
  std::vector<std::unique_ptr<Writer>> writers;
  if (!root.Contains("writers")) {
    const recipe::Dict defaults = recipe::Dict::Empty(root.file(), "writers");
    for (const auto& [name, factory] : Registry()) writers.push_back(factory(defaults.Child(name)));
    return writers;
  }
  const recipe::Dict section = root.Child("writers");
  const auto names = WriterNames();
  for (const auto& key : section.Keys()) {
    if (!Registry().count(key)) {
      const std::string near = NearestWord(key, names);
      section.Fail(key, "is not a writer" + (near.empty() ? "" : " (did you mean '" + near + "'?)"),
                   "use one of " + JoinOr(names));
    }
  }
  for (const auto& [name, factory] : Registry()) {
    if (section.Contains(name)) writers.push_back(factory(section.Child(name)));
  }
  return writers;
}

std::string SampleStem(int64_t index) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%08lld", static_cast<long long>(index));
  return buf;
}

std::string PatchStem(int64_t index, int patch) {
  char buf[48];
  std::snprintf(buf, sizeof(buf), "%08lld_p%03d", static_cast<long long>(index), patch);
  return buf;
}

FileRecord WriteBytesFile(const fs::path& root, const std::string& relative_path,
                          const std::string& bytes) {
  WriteFileAtomic(root / relative_path, bytes);
  return {relative_path, Sha256Hex(bytes), static_cast<int64_t>(bytes.size())};
}

const std::string& SampleView::PatchPng(size_t i, const cv::Rect& rect) const {
  if (patch_png_.at(i).empty()) patch_png_[i] = image::Encode(image_fixed(rect), ".png");
  return patch_png_[i];
}

const std::string& SampleView::PatchMaskPng(size_t i, const cv::Rect& rect) const {
  if (mask_png_.at(i).empty()) mask_png_[i] = image::Encode(union_mask(rect), ".png");
  return mask_png_[i];
}

const cv::Mat& SampleView::LayerFixed(size_t k) const {
  const Layer& layer = sample.layers.at(k);
  if (layer_fixed_.at(k).empty()) {
    layer_fixed_[k] = layer.float_exr
                          ? layer.image
                          : image::ToFixed(layer.image, layer.bit_depth, layer.encoding);
  }
  return layer_fixed_[k];
}

const std::string& SampleView::LayerBytes(size_t k) const {
  if (layer_bytes_.at(k).empty()) {
    layer_bytes_[k] = image::Encode(LayerFixed(k), sample.layers[k].Extension());
  }
  return layer_bytes_[k];
}

const std::string& SampleView::LayerPatchBytes(size_t k, size_t i, const cv::Rect& rect) const {
  std::string& bytes = layer_patch_bytes_.at(k).at(i);
  if (bytes.empty()) bytes = image::Encode(LayerFixed(k)(rect), sample.layers[k].Extension());
  return bytes;
}

void WriteLayerFiles(const fs::path& root, const std::string& prefix, const std::string& item,
                     const SampleView& view, int patch, const cv::Rect& rect,
                     SampleRecord* record) {
  for (size_t k = 0; k < view.sample.layers.size(); ++k) {
    const Layer& layer = view.sample.layers[k];
    const std::string path = prefix + "layers/" + layer.name + "/" + item + layer.Extension();
    WriteEncodedFile(
        root, path,
        patch < 0 ? view.LayerBytes(k) : view.LayerPatchBytes(k, static_cast<size_t>(patch), rect),
        record);
  }
}

void WriteEncodedFile(const fs::path& root, const std::string& relative_path,
                      const std::string& bytes, SampleRecord* record) {
  record->files.push_back(WriteBytesFile(root, relative_path, bytes));
}

void WriteImageFile(const fs::path& root, const std::string& relative_path, const cv::Mat& image,
                    SampleRecord* record) {
  const std::string ext = fs::path(relative_path).extension().string();
  record->files.push_back(WriteBytesFile(root, relative_path, image::Encode(image, ext)));
}

}  // namespace flawforge::dataset
