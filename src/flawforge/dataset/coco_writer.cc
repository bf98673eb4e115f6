// COCO instance segmentation (detectron2, mmdetection, YOLO converters):
//   coco/annotations.json with file_name relative to the dataset root, one
//   annotation per defect instance with a compressed-RLE mask and the defect's
//   ground truth in "attributes". An image with extra layers (route 2) lists
//   them in "layers": {name: file_name of the full-sample layer file}.
#include <map>
#include <set>

#include "flawforge/dataset/writer.h"
#include "flawforge/version.h"

namespace flawforge::dataset {
namespace {

class CocoWriter : public Writer {
 public:
  std::string name() const override { return "coco"; }

  // The RLEs are computed per sample (into the record) so that finalising needs no mask reads.
  void WriteSample(const fs::path&, const SampleView&, SampleRecord*) const override {}

  void Finalize(const fs::path& root, const std::vector<SampleRecord>& records,
                std::vector<FileRecord>* files) const override {
    std::set<std::string> types;
    for (const auto& r : records) {
      for (const auto& d : r.defects) types.insert(d.type);
    }
    std::map<std::string, int> category_id;
    nlohmann::json categories = nlohmann::json::array();
    for (const auto& t : types) {
      const int id = static_cast<int>(category_id.size()) + 1;
      category_id[t] = id;
      categories.push_back({{"id", id}, {"name", t}, {"supercategory", "defect"}});
    }
    nlohmann::json images = nlohmann::json::array();
    nlohmann::json annotations = nlohmann::json::array();
    int64_t annotation_id = 1;
    for (const auto& r : records) {
      const int64_t image_id = r.index + 1;
      nlohmann::json image = {{"id", image_id},
                              {"file_name", r.image_path},
                              {"width", r.width},
                              {"height", r.height},
                              {"split", r.split}};
      if (!r.layer_paths.empty()) {
        nlohmann::json layers = nlohmann::json::object();
        for (const auto& [name, path] : r.layer_paths) layers[name] = path;
        image["layers"] = layers;
      }
      images.push_back(std::move(image));
      for (size_t k = 0; k < r.defects.size(); ++k) {
        const auto& d = r.defects[k];
        if (d.area_px == 0) continue;
        const nlohmann::json defect = ToJson(d);
        annotations.push_back(
            {{"id", annotation_id++},
             {"image_id", image_id},
             {"category_id", category_id.at(d.type)},
             {"segmentation", {{"size", {r.height, r.width}}, {"counts", r.rle.at(k)}}},
             {"area", d.area_px},
             {"bbox", {d.bbox.x, d.bbox.y, d.bbox.width, d.bbox.height}},
             {"iscrowd", 0},
             {"attributes",
              {{"type", d.type},
               {"instance", d.instance},
               {"max_depth_um", defect["max_depth_um"]},
               {"mean_depth_um", defect["mean_depth_um"]},
               {"area_mm2", d.area_mm2}}}});
      }
    }
    nlohmann::json doc = {
        {"info",
         {{"description", "flawforge synthetic defect dataset"}, {"version", FLAWFORGE_VERSION}}},
        {"licenses", nlohmann::json::array()},
        {"images", images},
        {"annotations", annotations},
        {"categories", categories}};
    files->push_back(WriteBytesFile(root, "coco/annotations.json", doc.dump(1) + "\n"));
  }
};

std::unique_ptr<Writer> MakeCocoWriter(const recipe::Dict&) {
  return std::make_unique<CocoWriter>();
}

}  // namespace

FF_REGISTER_WRITER("coco", MakeCocoWriter);

}  // namespace flawforge::dataset
