// RunRender called directly (exe/render_command_test.cc covers the command line).
#include "flawforge/pipeline/render.h"

#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>

#include "flawforge/image/io.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::pipeline {
namespace {

using testing::ScratchDir;
using testing::SourceDir;

// The example scene at 32 × 32, spp 1.
std::string TinyScene(const ScratchDir& dir) {
  std::string text = ReadFile(SourceDir() / "examples" / "plate_dent_render.yaml");
  const std::string from = "width: 256, height: 256, spp: 16";
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << "examples/plate_dent_render.yaml lost: " << from;
  if (pos != std::string::npos) text.replace(pos, from.size(), "width: 32, height: 32, spp: 1");
  const auto path = dir / "tiny.yaml";
  std::ofstream(path) << text;
  return path.string();
}

TEST(RunRender, WritesTheImagesItReports) {
  ScratchDir dir;
  RenderCommandOptions opts;
  opts.scene_path = TinyScene(dir);
  opts.output_dir = (dir / "out").string();
  opts.threads = 1;
  const RenderSummary s = RunRender(opts);
  EXPECT_EQ(s.num_lights, 8);  // the example's ring
  EXPECT_GT(s.hit_pixels, 0);
  EXPECT_LE(s.hit_pixels, 32 * 32);
  EXPECT_EQ(s.num_defects, 1u);
  for (int k = 0; k < s.num_lights; ++k) {
    const cv::Mat exr = image::Read(opts.output_dir + "/light_0" + std::to_string(k) + ".exr");
    EXPECT_EQ(exr.size(), cv::Size(32, 32)) << k;
  }
  const nlohmann::json defects =
      nlohmann::json::parse(ReadFile(fs::path(opts.output_dir) / "defects.json"));
  EXPECT_EQ(defects["defects"].size(), s.num_defects);
}

TEST(RunRender, RefusesAFolderWithFiles) {
  ScratchDir dir;
  RenderCommandOptions opts;
  opts.scene_path = TinyScene(dir);
  opts.output_dir = (dir / "out").string();
  fs::create_directories(opts.output_dir);
  std::ofstream(fs::path(opts.output_dir) / "keep.txt") << "mine";
  EXPECT_THROW(RunRender(opts), Error);
  EXPECT_EQ(ReadFile(fs::path(opts.output_dir) / "keep.txt"), "mine");
}

TEST(RunRender, ChecksItsOptions) {
  RenderCommandOptions opts;
  opts.output_dir = "unused";
  EXPECT_THROW(opts.Check(), Error);  // no scene
}

}  // namespace
}  // namespace flawforge::pipeline
