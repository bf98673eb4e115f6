// End-to-end tests of `flawforge render` on a small copy of the example scene.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "flawforge/image/io.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/file.h"

namespace flawforge {
namespace {

using testing::RunCli;
using testing::ScratchDir;
using testing::SourceDir;

// Replaces `from` (which must occur) by `to`.
void Replace(std::string* text, const std::string& from, const std::string& to) {
  const auto pos = text->find(from);
  ASSERT_NE(pos, std::string::npos) << "examples/plate_dent_render.yaml lost: " << from;
  text->replace(pos, from.size(), to);
}

// The example scene at 64 × 64, spp 4, with `edit` applied to its text.
std::string SmallScene(const ScratchDir& dir, const std::string& name,
                       const std::function<void(std::string*)>& edit = {}) {
  std::string text = ReadFile(SourceDir() / "examples" / "plate_dent_render.yaml");
  Replace(&text, "width: 256, height: 256, spp: 16", "width: 64, height: 64, spp: 4");
  if (edit) edit(&text);
  const auto path = dir / name;
  std::ofstream(path) << text;
  return path.string();
}

TEST(RenderCommand, WritesEveryOutput) {
  ScratchDir dir;
  const std::string out = (dir / "out").string();
  const auto r = RunCli({"render", SmallScene(dir, "small.yaml"), "-o", out}, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("rendered 8 light image(s)"), std::string::npos) << r.out;
  for (int k = 0; k < 8; ++k) {
    const std::string stem = out + "/light_0" + std::to_string(k);
    const cv::Mat exr = image::Read(stem + ".exr");
    EXPECT_EQ(exr.type(), CV_32FC3) << k;
    EXPECT_EQ(exr.size(), cv::Size(64, 64));
    EXPECT_GT(cv::sum(exr)[1], 0.0) << k;
    EXPECT_EQ(image::Read(stem + ".png").type(), CV_16UC3) << k;
  }
  for (const char* f :
       {"normal.exr", "depth.exr", "position.exr", "albedo.exr", "defect_depth_um.exr"}) {
    EXPECT_TRUE(fs::exists(fs::path(out) / f)) << f;
  }
  const cv::Mat mask = image::Read(out + "/defect_mask.png");
  ASSERT_EQ(mask.type(), CV_8UC1);
  int on = 0;
  for (int y = 0; y < mask.rows; ++y) {
    for (int x = 0; x < mask.cols; ++x) {
      const uint8_t v = mask.at<uint8_t>(y, x);
      ASSERT_TRUE(v == 0 || v == 255) << static_cast<int>(v);
      on += v == 255;
    }
  }
  EXPECT_GT(on, 0);
  const cv::Mat ids = image::Read(out + "/defect_id.png");
  EXPECT_EQ(ids.type(), CV_16UC1);
  EXPECT_EQ(cv::countNonZero(ids), on);

  const auto defects = nlohmann::json::parse(ReadFile(fs::path(out) / "defects.json"));
  ASSERT_EQ(defects["defects"].size(), 1u);
  const auto& d = defects["defects"][0];
  EXPECT_EQ(d["type"], "dent");
  EXPECT_NEAR(d["max_depth_um"].get<double>(), 50.0, 2.5);
  EXPECT_GT(d["area_mm2"].get<double>(), 0.0);
  EXPECT_EQ(d["pixel_count"].get<int>(), on);
  const auto lights = nlohmann::json::parse(ReadFile(fs::path(out) / "lights.json"));
  ASSERT_EQ(lights["lights"].size(), 8u);
  for (const auto& l : lights["lights"]) {
    // 45° elevation in the camera frame.
    EXPECT_NEAR(l["direction_camera"][2].get<double>(), std::sqrt(0.5), 1e-5);
  }
  // The depth layer sees the dent: the deepest pixel is about 50 µm.
  double lo, hi;
  cv::minMaxLoc(image::Read(out + "/defect_depth_um.exr"), &lo, &hi);
  EXPECT_NEAR(hi, 50.0, 5.0);

  // A second run into the same folder is refused.
  const auto again = RunCli({"render", SmallScene(dir, "small.yaml"), "-o", out}, dir.path());
  EXPECT_EQ(again.exit_code, 2);
  EXPECT_NE(again.err.find("not empty"), std::string::npos) << again.err;
}

TEST(RenderCommand, CameraThatSeesNothingIsAnError) {
  ScratchDir dir;
  const std::string scene = SmallScene(dir, "away.yaml", [](std::string* t) {
    Replace(t, "look_at_mm: [0, 0, 0]", "look_at_mm: [0, 0, 200]");
  });
  const auto r = RunCli({"render", scene, "-o", (dir / "out").string()}, dir.path());
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("the camera sees nothing"), std::string::npos) << r.err;
}

TEST(RenderCommand, UnknownKeyNamesFileAndLine) {
  ScratchDir dir;
  const std::string scene =
      SmallScene(dir, "typo.yaml", [](std::string* t) { *t += "sensr: {bit_depth: 8}\n"; });
  const std::string text = ReadFile(scene);
  const int line = static_cast<int>(std::count(text.begin(), text.end(), '\n'));
  const auto r = RunCli({"render", scene, "-o", (dir / "out").string()}, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("typo.yaml:" + std::to_string(line) + ":"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("sensor"), std::string::npos) << r.err;  // the suggestion
  EXPECT_FALSE(fs::exists(dir / "out"));
}

}  // namespace
}  // namespace flawforge

namespace flawforge {
namespace {

// A render of a directional-light rig is also a photometric-stereo capture:
// `flawforge ps` reads the folder and recovers the rendered normals.
TEST(RenderCommand, OutputIsAPhotometricStereoCapture) {
  testing::ScratchDir dir;
  const std::string out = (dir / "out").string(), ps_out = (dir / "ps").string();
  auto r = testing::RunCli({"render", SmallScene(dir, "small.yaml"), "-o", out}, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string directions = ReadFile(fs::path(out) / "light_directions.txt");
  EXPECT_EQ(std::count(directions.begin(), directions.end(), '\n'), 8);
  EXPECT_TRUE(fs::exists(fs::path(out) / "filenames.txt"));
  EXPECT_TRUE(fs::exists(fs::path(out) / "mask.png"));
  r = testing::RunCli({"ps", out, "-o", ps_out, "--gt", out + "/normal.exr"}, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto metrics = nlohmann::json::parse(ReadFile(fs::path(ps_out) / "metrics.json"));
  // A metal plate at 4 spp: the flat part is recovered to a few degrees by the
  // Lambertian solver (the dent is where a metal-aware solver is needed).
  EXPECT_LT(metrics["median_angular_error_deg"].get<double>(), 5.0) << metrics.dump();
  EXPECT_EQ(metrics["num_lights"].get<int>(), 8);
}

TEST(RenderCommand, TexturesReachTheImagesAndTheAlbedoLayer) {
  ScratchDir dir;
  // The textured example, its relative map paths made absolute for the scratch copy.
  std::string text = ReadFile(SourceDir() / "examples" / "plate_textured_render.yaml");
  const std::string pbr = (SourceDir() / "tests/data/pbr").string();
  for (std::string::size_type pos; (pos = text.find("../tests/data/pbr")) != std::string::npos;) {
    text.replace(pos, std::string("../tests/data/pbr").size(), pbr);
  }
  Replace(&text, "width: 256, height: 256, spp: 16", "width: 64, height: 64, spp: 4");
  Replace(&text, "max_edge_um: 30", "max_edge_um: 100");
  const auto textured = dir / "textured.yaml";
  std::ofstream(textured) << text;
  const std::string out = (dir / "out").string();
  const auto r = RunCli({"render", textured.string(), "-o", out}, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const cv::Mat albedo = image::Read(out + "/albedo.exr");
  cv::Scalar mean, stddev;
  cv::meanStdDev(albedo, mean, stddev);
  EXPECT_GT(stddev[1], 0.01) << "the albedo layer shows no map";

  const std::string plain_out = (dir / "plain").string();
  const auto coarse = [](std::string* t) { Replace(t, "max_edge_um: 30", "max_edge_um: 100"); };
  const auto p =
      RunCli({"render", SmallScene(dir, "plain.yaml", coarse), "-o", plain_out}, dir.path());
  ASSERT_EQ(p.exit_code, 0) << p.err;
  const cv::Mat a = image::Read(out + "/light_00.exr"),
                b = image::Read(plain_out + "/light_00.exr");
  EXPECT_GT(cv::norm(a, b, cv::NORM_L1), 0.05 * cv::norm(b, cv::NORM_L1));
}

}  // namespace
}  // namespace flawforge
