// `flawforge fit-defects` end to end: a fit with the visibility check, and a
// bad input's exit code and message.
#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/file.h"

namespace flawforge {
namespace {

using testing::RunCli;
using testing::ScratchDir;

// Real "pits": grey photos with a dark disc and its mask.
void WriteRealPits(const fs::path& dir, int n) {
  fs::create_directories(dir / "Pit");
  for (int i = 0; i < n; ++i) {
    cv::Mat img(96, 96, CV_8UC1, cv::Scalar(150));
    cv::Mat mask = cv::Mat::zeros(96, 96, CV_8UC1);
    const cv::Point c(30 + 5 * i, 40 + 3 * i);
    cv::circle(img, c, 5 + i % 3, cv::Scalar(60), -1);
    cv::circle(mask, c, 5 + i % 3, cv::Scalar(255), -1);
    cv::imwrite((dir / "Pit" / ("p" + std::to_string(i) + ".png")).string(), img);
    cv::imwrite((dir / "Pit" / ("p" + std::to_string(i) + "_mask.png")).string(), mask);
  }
}

TEST(FitDefectsCommand, FitsAndChecksVisibility) {
  ScratchDir dir;
  WriteRealPits(dir / "real", 6);
  std::ofstream(dir / "r.yaml")
      << "version: 1\ncount: 10\n"
         "input: {builtin: {finish: cast, width: 96, height: 96}, pixel_size_um: 50}\n"
         "generator: surface\nsurface:\n  defects:\n    - {type: pit, depth_um: 10}\n";
  const auto r = RunCli(
      {"fit-defects", (dir / "r.yaml").string(), "--real", (dir / "real").string(), "-o",
       (dir / "out/fitted.yaml").string(), "--budget", "12", "--samples-per-type", "8", "--threads",
       "2", "--visibility-images", "12", "--visibility-epochs", "1", "--visibility-draws", "64"},
      dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("Pit -> pit"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("visibility: a small judge"), std::string::npos) << r.out;
  EXPECT_TRUE(fs::exists(dir / "out/fitted.yaml"));
  EXPECT_TRUE(fs::exists(dir / "out/fit_report.html"));
  EXPECT_EQ(RunCli({"validate", (dir / "out/fitted.yaml").string()}, dir.path()).exit_code, 0);
}

TEST(FitDefectsCommand, MissingRealFolderIsAnError) {
  ScratchDir dir;
  std::ofstream(dir / "r.yaml") << "version: 1\ngenerator: surface\n";
  const auto r = RunCli({"fit-defects", (dir / "r.yaml").string(), "--real",
                         (dir / "nowhere").string(), "-o", (dir / "f.yaml").string()},
                        dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("nowhere"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("does not exist"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace flawforge
