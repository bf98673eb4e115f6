#include "flawforge/dataset/writer.h"

#include <cstdio>

#include "flawforge/image/io.h"
#include "flawforge/util/file.h"
#include "flawforge/util/registry.h"

namespace flawforge::dataset {
namespace {

Registry<WriterFactory>& Writers() {
  static Registry<WriterFactory> registry("writer");
  return registry;
}

}  // namespace

bool RegisterWriter(const std::string& name, WriterFactory factory, const RegistrationSite& where) {
  return Writers().Add(name, std::move(factory), where);
}

std::vector<std::string> WriterNames() { return Writers().Names(); }

const std::vector<std::string>& DefaultWriterNames() {
  static const std::vector<std::string> names = {"coco", "imagefolder", "mvtec"};
  return names;
}

std::vector<std::string> RecipeWriterNames(const recipe::Dict& root) {
  if (!root.Contains("writers")) return DefaultWriterNames();
  const recipe::Dict section = root.Child("writers");
  for (const auto& key : section.Keys()) {
    if (!Writers().Contains(key)) {
      const Error unknown = Writers().UnknownName(key);
      section.Fail(key, unknown.what_text(), unknown.fix());
    }
  }
  std::vector<std::string> names;
  for (const auto& name : Writers().Names()) {
    if (section.Contains(name)) names.push_back(name);
  }
  return names;
}

std::vector<std::unique_ptr<Writer>> MakeWriters(const recipe::Dict& root,
                                                 const std::vector<std::string>& names) {
  const recipe::Dict section = root.Contains("writers")
                                   ? root.Child("writers")
                                   : recipe::Dict::Empty(root.file(), "writers");
  std::vector<std::unique_ptr<Writer>> writers;
  for (const auto& name : names) {
    writers.push_back(Writers().Get(name)(section.Child(name)));
    // The manifest records writers by name() and merge rebuilds them by it.
    FF_CHECK_MSG(writers.back()->name() == name, "writer registered as '"
                                                     << name << "' calls itself '"
                                                     << writers.back()->name() << "'");
  }
  return writers;
}

std::vector<std::unique_ptr<Writer>> MakeWriters(const recipe::Dict& root) {
  return MakeWriters(root, RecipeWriterNames(root));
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
    layer_fixed_[k] = !layer.written.empty() ? layer.written
                      : layer.float_exr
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
    std::string path = prefix;
    path.append("layers/").append(layer.name).append("/").append(item).append(layer.Extension());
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
