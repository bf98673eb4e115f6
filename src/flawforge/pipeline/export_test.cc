#include "flawforge/pipeline/export.h"

#include <gtest/gtest.h>

#include <fstream>

#include "flawforge/dataset/manifest.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/testing/disc_generator.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/file.h"

namespace flawforge::pipeline {
namespace {

FF_REGISTER_PHOTO_GENERATOR("test_discs", testing::MakeDiscGenerator);

using testing::ErrorOf;
using testing::ErrorOnFullDisk;
using testing::ScratchDir;
using testing::TreeHashes;

// The disc recipe with extra layers (a float EXR and an 8-bit PNG, as route
// 2's), written with `writers` (a `writers:` section, or "" for the default
// three layouts).
fs::path Generate(const ScratchDir& dir, const std::string& name, const std::string& writers) {
  const fs::path recipe = dir / (name + ".yaml");
  std::ofstream(recipe)
      << "version: 1\nseed: 5\ncount: 12\n"
         "input: {builtin: {finish: brushed, width: 96, height: 64}, "
         "pixel_size_um: 20}\n"
         "generator: test_discs\n"
         "test_discs: {discs: {choice: [0, 1, 2]}, radius_px: {uniform: [4, 12]}, "
         "layers: true}\n"
         "patches: {size: 32, stride: 32, ng_min_pixels: 10}\n"
         "split: {val_fraction: 0.25, test_fraction: 0.25}\n"
      << writers;
  GenerateOptions g;
  g.recipe_path = recipe.string();
  g.output_dir = (dir / name).string();
  g.threads = 1;
  g.progress = false;
  RunGenerate(g);
  return dir / name;
}

// Files of `tree` under `folder`/ (a layout), by path.
std::map<std::string, std::string> Under(const std::map<std::string, std::string>& tree,
                                         const std::string& folder) {
  std::map<std::string, std::string> out;
  for (const auto& [path, hash] : tree) {
    if (path.rfind(folder + "/", 0) == 0) out[path] = hash;
  }
  return out;
}

// A layout the dataset lacks, written by export from the samples' files, is
// the layout generate writes: every per-sample file (images, masks, patches,
// layers) byte for byte, and the COCO annotations listing the same images and
// defects. The manifest lists every file with its checksum.
TEST(ExportTest, NewLayoutsFromTheSamplesMatchWhatGenerateWrites) {
  ScratchDir dir;
  const fs::path all = Generate(dir, "all", "");
  const fs::path one = Generate(dir, "one", "writers: {imagefolder: {}}\n");
  ASSERT_FALSE(fs::exists(one / "mvtec"));
  ExportOptions o;
  o.dataset = one.string();
  o.output_dir = (dir / "relaid").string();
  o.reviewed = false;
  o.writers = {"coco", "imagefolder", "mvtec"};
  const ExportResult r = RunExport(o);
  EXPECT_EQ(r.kept, 12);
  EXPECT_EQ(r.new_writers, (std::vector<std::string>{"coco", "mvtec"}));

  const auto want = TreeHashes(all), got = TreeHashes(dir / "relaid");
  for (const char* layout : {"imagefolder", "mvtec", "samples"}) {
    SCOPED_TRACE(layout);
    EXPECT_FALSE(Under(want, layout).empty());
    EXPECT_EQ(Under(got, layout), Under(want, layout));
  }
  EXPECT_FALSE(Under(want, "mvtec/layers/capture_00").empty());  // the PNG layer too
  auto coco_of = [](const fs::path& root) {
    nlohmann::json j = nlohmann::json::parse(ReadFile(root / "coco" / "annotations.json"));
    return std::make_pair(j["images"], j["annotations"]);
  };
  EXPECT_EQ(coco_of(dir / "relaid"), coco_of(all));

  const auto records = dataset::ReadManifestRecords(dataset::ManifestPath(dir / "relaid"));
  ASSERT_EQ(records.size(), 12u);
  bool has_mvtec = false;
  for (const auto& rec : records) {
    for (const auto& f : rec.files) {
      EXPECT_EQ(Sha256Hex(ReadFile(dir / "relaid" / f.path)), f.sha256) << f.path;
      has_mvtec = has_mvtec || f.path.rfind("mvtec/", 0) == 0;
    }
  }
  EXPECT_TRUE(has_mvtec);
  const dataset::DatasetMeta meta =
      dataset::ReadManifestMeta(dataset::ManifestPath(dir / "relaid"));
  EXPECT_EQ(*meta.writers, o.writers);

  // Fewer layouts: the dropped ones leave no file and no record.
  o.dataset = all.string();
  o.output_dir = (dir / "fewer").string();
  o.writers = {"mvtec"};
  EXPECT_TRUE(RunExport(o).new_writers.empty());
  EXPECT_TRUE(Under(TreeHashes(dir / "fewer"), "coco").empty());
  EXPECT_TRUE(Under(TreeHashes(dir / "fewer"), "imagefolder").empty());
  EXPECT_EQ(Under(TreeHashes(dir / "fewer"), "mvtec"), Under(want, "mvtec"));
  for (const auto& rec : dataset::ReadManifestRecords(dataset::ManifestPath(dir / "fewer"))) {
    for (const auto& f : rec.files) EXPECT_NE(f.path.rfind("coco/", 0), 0u) << f.path;
  }
}

// An export stopped midway (a full disk) is continued by rerunning it.
TEST(ExportTest, InterruptedExportContinuesByRerunning) {
  ScratchDir dir;
  const fs::path one = Generate(dir, "one", "writers: {imagefolder: {}}\n");
  ExportOptions o;
  o.dataset = one.string();
  o.reviewed = false;
  o.writers = {"imagefolder", "mvtec"};
  o.output_dir = (dir / "clean").string();
  RunExport(o);
  o.output_dir = (dir / "cut").string();
  const std::string full = ErrorOnFullDisk(20000, [&] { RunExport(o); }).Format();
  EXPECT_NE(full.find("No space left"), std::string::npos) << full;
  EXPECT_FALSE(fs::exists(dir / "cut" / "manifest.sqlite"));
  // Another command's folder is refused.
  WriteFileAtomic(dir / "cut" / ".flawforge" / "unfinished.json", R"({"command": "merge"})");
  EXPECT_NE(ErrorOf([&] { RunExport(o); }).find("unfinished merge"), std::string::npos);
  WriteFileAtomic(dir / "cut" / ".flawforge" / "unfinished.json", R"({"command": "export"})");
  RunExport(o);
  EXPECT_EQ(TreeHashes(dir / "cut"), TreeHashes(dir / "clean"));
}

TEST(ExportTest, BadLayoutsAndDamagedSamplesAreErrors) {
  ScratchDir dir;
  const fs::path one = Generate(dir, "one", "writers: {imagefolder: {}}\n");
  ExportOptions o;
  o.dataset = one.string();
  o.reviewed = false;
  o.output_dir = (dir / "a").string();
  o.writers = {"yolo"};
  const std::string unknown = ErrorOf([&] { RunExport(o); });
  EXPECT_NE(unknown.find("yolo"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find("mvtec"), std::string::npos) << unknown;  // names the known ones
  o.writers = {"mvtec", "mvtec"};
  EXPECT_NE(ErrorOf([&] { RunExport(o); }).find("once"), std::string::npos);

  // A damaged sample file: an error naming it, whichever way it is read.
  const auto records = dataset::ReadManifestRecords(dataset::ManifestPath(one));
  const fs::path image = one / records[3].image_path;
  WriteFileAtomic(image, ReadFile(image) + "x");
  o.writers = {"mvtec"};
  o.output_dir = (dir / "b").string();
  const std::string damaged = ErrorOf([&] { RunExport(o); });
  EXPECT_NE(damaged.find("checksum"), std::string::npos) << damaged;
  EXPECT_NE(damaged.find(records[3].image_path), std::string::npos) << damaged;
}

}  // namespace
}  // namespace flawforge::pipeline
