#include "flawforge/metrics/compare.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "flawforge/image/io.h"
#include "flawforge/metrics/ssim.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::metrics {
namespace {

namespace fs = std::filesystem;

cv::Mat Noise(int size, uint64_t seed, double level) {
  cv::Mat m(size, size, CV_8UC1);
  Rng rng(seed, 0, Stream::kUser);
  for (int r = 0; r < size; ++r) {
    for (int c = 0; c < size; ++c) {
      const double v = 128 + 60 * std::sin(0.1 * c) * std::cos(0.13 * r) + level * rng.Normal();
      m.at<uint8_t>(r, c) = cv::saturate_cast<uint8_t>(v);
    }
  }
  return m;
}

// Mean and spread of the pixels as a 2-d "feature".
Features MeanStdFeatures(const std::vector<std::string>& paths) {
  Features f;
  f.features.resize(static_cast<Eigen::Index>(paths.size()), 2);
  for (size_t i = 0; i < paths.size(); ++i) {
    cv::Scalar mean, sd;
    cv::meanStdDev(image::Read(paths[i]), mean, sd);
    f.features(static_cast<Eigen::Index>(i), 0) = mean[0];
    f.features(static_cast<Eigen::Index>(i), 1) = sd[0];
  }
  return f;
}

TEST(Compare, ListImagesFolderAndGlob) {
  testing::ScratchDir dir;
  image::Write((dir / "a/x/1.png").string(), Noise(16, 1, 5));
  image::Write((dir / "a/2.PNG").string(), Noise(16, 2, 5));
  WriteFileAtomic(dir / "a/notes.txt", "not an image");
  const ImageSet folder = ListImages((dir / "a").string());
  EXPECT_EQ(folder.relative, (std::vector<std::string>{"2.PNG", "x/1.png"}));
  const ImageSet glob = ListImages((dir / "a/x/*.png").string());
  EXPECT_EQ(glob.relative, std::vector<std::string>{"1.png"});
  EXPECT_THROW(ListImages((dir / "missing").string()), Error);
  EXPECT_THROW(ListImages((dir / "a/*.jpg").string()), Error);
}

TEST(Compare, PairedByPathMatchesDirectSsim) {
  testing::ScratchDir dir;
  std::vector<double> expected;
  for (int i = 0; i < 3; ++i) {
    const cv::Mat a = Noise(48, 10 + i, 10), b = Noise(48, 20 + i, 25);
    const std::string name = "p" + std::to_string(i) + ".png";
    image::Write((dir / "real" / name).string(), a);
    image::Write((dir / "syn" / name).string(), b);
    expected.push_back(Ssim(a, b, 255.0));
  }
  MetricsOptions o;
  o.a = (dir / "real").string();
  o.b = (dir / "syn").string();
  o.output_dir = (dir / "out").string();
  o.threads = 2;
  const MetricsResult r = RunMetrics(o, {});
  EXPECT_EQ(r.json["pairing"], "path");
  EXPECT_EQ(r.json["paired"]["pairs"], 3);
  EXPECT_EQ(r.json["paired"]["data_range"], 255.0);
  const double mean = (expected[0] + expected[1] + expected[2]) / 3.0;
  EXPECT_NEAR(r.json["paired"]["ssim"]["mean"].get<double>(), mean, 1e-12);
  EXPECT_EQ(r.json["paired"]["per_pair"][1]["a"], "p1.png");
  EXPECT_TRUE(r.json["paired"]["ms_ssim"].is_null());  // 48 px < 176 px
  EXPECT_TRUE(r.json["extractor"].is_null());
  EXPECT_TRUE(fs::exists(dir / "out/metrics.json"));
  const auto on_disk = nlohmann::json::parse(ReadFile(dir / "out/metrics.json"));
  EXPECT_EQ(on_disk, r.json);
  EXPECT_NE(r.table.find("SSIM"), std::string::npos);
}

TEST(Compare, DistributionMetricsWithExtractor) {
  testing::ScratchDir dir;
  for (int i = 0; i < 12; ++i) {
    image::Write((dir / "real" / ("r" + std::to_string(i) + ".png")).string(), Noise(24, i, 8));
  }
  for (int i = 0; i < 9; ++i) {
    image::Write((dir / "syn" / ("s" + std::to_string(i) + ".png")).string(),
                 Noise(24, 100 + i, 30));
  }
  MetricsOptions o;
  o.a = (dir / "real").string();
  o.b = (dir / "syn").string();
  o.output_dir = (dir / "out").string();
  o.kid.subsets = 5;
  Extractor ex{MeanStdFeatures, {{"kind", "test"}, {"path", "mean-std"}}};
  const MetricsResult r = RunMetrics(o, ex);
  EXPECT_EQ(r.json["pairing"], "none");  // 12 vs 9 images
  EXPECT_TRUE(r.json["paired"].is_null());
  EXPECT_EQ(r.json["extractor"]["path"], "mean-std");
  const auto& d = r.json["distribution"];
  // Spread 8 vs 30 grey levels: the feature sets differ clearly.
  EXPECT_GT(d["fid"].get<double>(), 50.0);
  EXPECT_GT(d["kid"]["mean"].get<double>(), 0.0);
  EXPECT_EQ(d["kid"]["subset_size"], 9);
  EXPECT_EQ(d["feature_dim"], 2);
  EXPECT_TRUE(d["inception_score"].is_null());
  // Against itself: FID 0.
  o.b = o.a;
  EXPECT_NEAR(RunMetrics(o, ex).json["distribution"]["fid"].get<double>(), 0.0, 1e-6);
}

TEST(Compare, BadInputIsError) {
  testing::ScratchDir dir;
  image::Write((dir / "a/1.png").string(), Noise(32, 1, 5));
  image::Write((dir / "a/2.png").string(), Noise(32, 2, 5));
  image::Write((dir / "b/1.png").string(), Noise(32, 3, 5));
  MetricsOptions o;
  o.a = (dir / "a").string();
  o.b = (dir / "b").string();
  o.output_dir = (dir / "out").string();
  EXPECT_THROW(RunMetrics(o, {}), Error);  // 2 vs 1 and no extractor
  o.pairing = "order";
  EXPECT_THROW(RunMetrics(o, {}), Error);
  o.pairing = "sideways";
  EXPECT_THROW(RunMetrics(o, {}), Error);
  // Different sizes in a pair.
  image::Write((dir / "b/2.png").string(), Noise(40, 4, 5));
  o.pairing = "path";
  EXPECT_THROW(RunMetrics(o, {}), Error);
}

}  // namespace
}  // namespace flawforge::metrics
