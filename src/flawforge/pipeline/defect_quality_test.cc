#include "flawforge/pipeline/defect_quality.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/learn/diffusion_testing.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::pipeline {
namespace {

using flawforge::testing::ErrorOf;
using flawforge::testing::ScratchDir;
namespace fs = std::filesystem;

// A stand-in extractor for the test: each crop's mean, spread and gradient energy.
metrics::Extractor StatsExtractor() {
  metrics::Extractor ex;
  ex.info = {{"kind", "test_stats"}};
  ex.extract = [](const std::vector<std::string>& paths) {
    metrics::Features f;
    f.features.resize(static_cast<Eigen::Index>(paths.size()), 3);
    for (size_t i = 0; i < paths.size(); ++i) {
      cv::Mat img = cv::imread(paths[i], cv::IMREAD_GRAYSCALE), gx;
      img.convertTo(img, CV_32F, 1.0 / 255.0);
      cv::Sobel(img, gx, CV_32F, 1, 0);
      cv::Scalar m, s;
      cv::meanStdDev(img, m, s);
      const auto r = static_cast<Eigen::Index>(i);
      f.features(r, 0) = m[0];
      f.features(r, 1) = s[0];
      f.features(r, 2) = cv::mean(cv::abs(gx))[0];
    }
    return f;
  };
  return ex;
}

void Generate(const fs::path& dir, const std::string& name, const std::string& defects) {
  WriteFileAtomic(dir / (name + ".yaml"),
                  "version: 1\nseed: 4\ncount: 12\n"
                  "input: {images: " +
                      (dir / "good").string() +
                      ", color_space: srgb, pixel_size_um: 100, foreground: none}\n"
                      "generator: surface\nsurface:\n  defects: [" +
                      defects +
                      "]\n"
                      "writers: {imagefolder: {}}\n");
  GenerateOptions g;
  g.recipe_path = (dir / (name + ".yaml")).string();
  g.output_dir = (dir / name).string();
  g.threads = 1;
  g.progress = false;
  RunGenerate(g);
}

TEST(DefectQualityTest, MovedRealDefectsAreNearCopiesAndPaintedOnesAreNot) {
  ScratchDir dir;
  learn::testing::WriteTinyData(dir.path());
  const std::string real = (dir / "defects").string();
  Generate(dir.path(), "moved",
           "{type: exemplar, real: " + real + ", flip: false, match: none, feather_px: 0}");
  Generate(dir.path(), "painted", "{type: pit, radius_mm: 0.4, depth_um: 30}");
  DefectQualityOptions o;
  o.real = real;
  o.threads = 1;
  o.dataset = (dir / "moved").string();
  o.output_dir = (dir / "q_moved").string();
  const DefectQualityResult moved = RunDefectQuality(o, StatsExtractor());
  o.dataset = (dir / "painted").string();
  o.output_dir = (dir / "q_painted").string();
  const DefectQualityResult painted = RunDefectQuality(o, StatsExtractor());
  EXPECT_EQ(moved.generated, 12);
  EXPECT_EQ(moved.real, 6);
  // Moved whole, a real defect is a copy (SSIM 1); moved against the 48 x 40
  // photo's border, part of it is cut off, and it is not (0.6-0.75 here).
  EXPECT_GE(moved.near_copy_share, 0.4);
  EXPECT_LT(painted.near_copy_share, 0.2);
  EXPECT_GT(moved.median_nearest_ssim, painted.median_nearest_ssim);
  EXPECT_TRUE(std::isfinite(moved.fid));
  EXPECT_LT(moved.fid, painted.fid);
  EXPECT_TRUE(fs::exists(dir / "q_moved" / "memorisation.json"));
  EXPECT_TRUE(fs::exists(dir / "q_moved" / "metrics.json"));
  // Without an extractor: an error saying which flag gives one.
  EXPECT_NE(ErrorOf([&] { RunDefectQuality(o, metrics::Extractor{}); }).find("--model"),
            std::string::npos);
}

}  // namespace
}  // namespace flawforge::pipeline
