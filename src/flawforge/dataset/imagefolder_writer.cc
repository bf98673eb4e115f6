// ImageFolder layout (torchvision.datasets.ImageFolder, most classifiers):
//   imagefolder/<split>/<OK|NG>/<stem>.png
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

  void WriteSample(const fs::path& root, const SampleView& view,
                   SampleRecord* record) const override {
    const std::string base = "imagefolder/" + record->split + "/";
    if (options_.unit == "sample") {
      const std::string label = record->defects.empty() ? "OK" : "NG";
      WriteImageFile(root, base + label + "/" + SampleStem(record->index) + ".png",
                     view.image_fixed, record);
      return;
    }
    for (size_t i = 0; i < record->patches.size(); ++i) {
      const auto& p = record->patches[i];
      WriteEncodedFile(root, base + p.label + "/" + PatchStem(record->index, p.index) + ".png",
                       view.PatchPng(i, p.rect), record);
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
