// ImageFolder layout (torchvision.datasets.ImageFolder, most classifiers):
//   imagefolder/<split>/<OK|NG>/<stem>.png
// and, for a sample with extra layers (route 2: height, curvature, captures),
// a parallel tree per layer with the same relative paths, outside the class
// folders so that ImageFolder never takes a layer for an item:
//   imagefolder/layers/<layer>/<split>/<OK|NG>/<stem>.exr (or .png)
#include "flawforge/dataset/writer.h"

namespace flawforge::dataset {
namespace {

struct ImageFolderOptions {
  // "patch": one item per labelled patch; "sample": one per full sample (NG if it has a defect).
  std::string unit = "patch";
};

class ImageFolderWriter : public Writer {
 public:
  explicit ImageFolderWriter(ImageFolderOptions o) : options_(std::move(o)) {}
  std::string name() const override { return "imagefolder"; }
  bool writes_patches() const override { return options_.unit == "patch"; }

  void WriteSample(const fs::path& root, const SampleView& view,
                   SampleRecord* record) const override {
    if (options_.unit == "sample") {
      const std::string label = record->defects.empty() ? "OK" : "NG";
      const std::string item = record->split + "/" + label + "/" + SampleStem(record->index);
      WriteImageFile(root, "imagefolder/" + item + ".png", view.image_fixed, record);
      WriteLayerFiles(root, "imagefolder/", item, view, -1, {}, record);
      return;
    }
    for (size_t i = 0; i < record->patches.size(); ++i) {
      const auto& p = record->patches[i];
      const std::string item =
          record->split + "/" + p.label + "/" + PatchStem(record->index, p.index);
      WriteEncodedFile(root, "imagefolder/" + item + ".png", view.PatchPng(i, p.rect), record);
      WriteLayerFiles(root, "imagefolder/", item, view, static_cast<int>(i), p.rect, record);
    }
  }

 private:
  ImageFolderOptions options_;
};

std::unique_ptr<Writer> MakeImageFolderWriter(const recipe::Dict& d) {
  ImageFolderOptions o;
  o.unit = d.GetEnum("unit", o.unit, {"patch", "sample"});
  return std::make_unique<ImageFolderWriter>(o);
}

}  // namespace

FF_REGISTER_WRITER("imagefolder", MakeImageFolderWriter);

}  // namespace flawforge::dataset
