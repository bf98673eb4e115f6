// MVTec AD layout (anomalib's MVTec / Folder datamodules):
//   mvtec/train/good/<stem>.png                 defect-free items of the train split
//   mvtec/test/good/<stem>.png                  defect-free items of the val and test splits
//   mvtec/test/<defect>/<stem>.png              every defective item
//   mvtec/ground_truth/<defect>/<stem>_mask.png
// <defect> is the defect type, or "combined" when an item holds several types.
#include <set>

#include "flawforge/dataset/writer.h"
#include "flawforge/image/io.h"

namespace flawforge::dataset {
namespace {

struct MvtecOptions {
  // "patch": one item per labelled patch; "sample": one per full sample.
  std::string unit = "patch";
};

class MvtecWriter : public Writer {
 public:
  explicit MvtecWriter(MvtecOptions o) : options_(std::move(o)) {}
  std::string name() const override { return "mvtec"; }
  bool writes_patches() const override { return options_.unit == "patch"; }

  void WriteSample(const fs::path& root, const SampleView& view,
                   SampleRecord* record) const override {
    if (options_.unit == "sample") {
      std::set<std::string> types;
      for (const auto& d : record->defects) types.insert(d.type);
      const std::string category =
          types.empty() ? "good" : (types.size() == 1 ? *types.begin() : "combined");
      WriteItem(
          root, SampleStem(record->index), category,
          [&] { return image::Encode(view.image_fixed, ".png"); },
          [&] { return image::Encode(view.union_mask, ".png"); }, view, -1, {}, record);
      return;
    }
    for (size_t i = 0; i < record->patches.size(); ++i) {
      const auto& p = record->patches[i];
      WriteItem(
          root, PatchStem(record->index, p.index), p.Category(),
          [&] { return view.PatchPng(i, p.rect); }, [&] { return view.PatchMaskPng(i, p.rect); },
          view, static_cast<int>(i), p.rect, record);
    }
  }

 private:
  template <typename ImageBytes, typename MaskBytes>
  void WriteItem(const fs::path& root, const std::string& stem, const std::string& category,
                 ImageBytes image_png, MaskBytes mask_png, const SampleView& view, int patch,
                 const cv::Rect& rect, SampleRecord* record) const {
    if (category == "good") {
      const std::string split = record->split == "train" ? "train" : "test";
      const std::string item = split + "/good/" + stem;
      WriteEncodedFile(root, "mvtec/" + item + ".png", image_png(), record);
      WriteLayerFiles(root, "mvtec/", item, view, patch, rect, record);
      return;
    }
    const std::string item = "test/" + category + "/" + stem;
    WriteEncodedFile(root, "mvtec/" + item + ".png", image_png(), record);
    WriteLayerFiles(root, "mvtec/", item, view, patch, rect, record);
    WriteEncodedFile(root, "mvtec/ground_truth/" + category + "/" + stem + "_mask.png", mask_png(),
                     record);
  }

  MvtecOptions options_;
};

std::unique_ptr<Writer> MakeMvtecWriter(const recipe::Dict& d) {
  MvtecOptions o;
  o.unit = d.GetEnum("unit", o.unit, {"patch", "sample"});
  return std::make_unique<MvtecWriter>(o);
}

}  // namespace

FF_REGISTER_WRITER("mvtec", MakeMvtecWriter);

}  // namespace flawforge::dataset
