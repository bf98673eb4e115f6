#include "flawforge/learn/feature_extractor.h"

#include <gtest/gtest.h>
#include <torch/script.h>

#include <nlohmann/json.hpp>

#include "flawforge/image/io.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::learn {
namespace {

namespace fs = std::filesystem;

// A TorchScript module: features = per-channel means, logits = 3 x features.
void SaveTinyModule(const fs::path& path, bool with_logits) {
  torch::jit::Module m("Tiny");
  if (with_logits) {
    m.define(R"(
def forward(self, x):
    f = x.mean(dim=[2, 3])
    return f, f * 3.0
)");
  } else {
    m.define(R"(
def forward(self, x):
    return x.mean(dim=[2, 3])
)");
  }
  m.save(path.string());
}

// Constant-colour 8-bit BGR images: resizing keeps the colour exactly.
std::vector<std::string> WriteImages(const fs::path& dir, const std::vector<cv::Scalar>& bgr) {
  std::vector<std::string> paths;
  for (size_t i = 0; i < bgr.size(); ++i) {
    const std::string p = (dir / ("img" + std::to_string(i) + ".png")).string();
    image::Write(p, cv::Mat(20 + 3 * static_cast<int>(i), 17, CV_8UC3, bgr[i]));
    paths.push_back(p);
  }
  return paths;
}

TEST(FeatureExtractor, RunsTorchScriptWithNormalisation) {
  testing::ScratchDir dir;
  SaveTinyModule(dir / "tiny.pt", true);
  const auto paths = WriteImages(dir.path(), {{255, 0, 0}, {0, 51, 102}, {10, 20, 30}});
  FeatureExtractorOptions o;
  o.model_path = (dir / "tiny.pt").string();
  o.input_size = 16;
  o.batch_size = 2;  // two batches
  o.normalize = "unit";
  const ExtractedFeatures unit = ExtractTorchScriptFeatures(o, paths);
  ASSERT_EQ(unit.features.rows(), 3);
  ASSERT_EQ(unit.features.cols(), 3);
  // RGB order: image 0 is pure blue in BGR -> (0, 0, 1).
  EXPECT_NEAR(unit.features(0, 2), 1.0, 1e-6);
  EXPECT_NEAR(unit.features(0, 0), 0.0, 1e-6);
  EXPECT_NEAR(unit.features(1, 0), 102.0 / 255.0, 1e-6);
  EXPECT_NEAR(unit.features(1, 1), 51.0 / 255.0, 1e-6);
  // Probabilities = softmax(3 f), rows sum to 1.
  ASSERT_EQ(unit.probabilities.rows(), 3);
  const double e0 = std::exp(0.0), e2 = std::exp(3.0);
  EXPECT_NEAR(unit.probabilities(0, 2), e2 / (2 * e0 + e2), 1e-6);
  o.normalize = "imagenet";
  const ExtractedFeatures imagenet = ExtractTorchScriptFeatures(o, paths);
  EXPECT_NEAR(imagenet.features(1, 0), (102.0 / 255.0 - 0.485) / 0.229, 1e-5);
  o.normalize = "symmetric";
  EXPECT_NEAR(ExtractTorchScriptFeatures(o, paths).features(0, 2), 1.0, 1e-6);
  // Features-only module: no probabilities.
  SaveTinyModule(dir / "plain.pt", false);
  o.model_path = (dir / "plain.pt").string();
  EXPECT_EQ(ExtractTorchScriptFeatures(o, paths).probabilities.size(), 0);
}

TEST(FeatureExtractor, BadInputIsError) {
  testing::ScratchDir dir;
  const auto paths = WriteImages(dir.path(), {{1, 2, 3}});
  FeatureExtractorOptions o;
  EXPECT_THROW(o.Check(), Error);  // no model
  o.model_path = (dir / "missing.pt").string();
  EXPECT_THROW(ExtractTorchScriptFeatures(o, paths), Error);
  WriteFileAtomic(dir / "junk.pt", "not a torchscript file");
  o.model_path = (dir / "junk.pt").string();
  EXPECT_THROW(ExtractTorchScriptFeatures(o, paths), Error);
  o.normalize = "zscore";
  EXPECT_THROW(o.Check(), Error);
}

TEST(FeatureExtractor, MetricsCommandWritesExtractorAndFigures) {
  testing::ScratchDir dir;
  SaveTinyModule(dir / "tiny.pt", true);
  std::vector<cv::Scalar> a, b;
  for (int i = 0; i < 8; ++i) {
    a.emplace_back(20 * i, 100, 200 - 10 * i);
    b.emplace_back(30 + 15 * i, 90 + i, 150);
  }
  fs::create_directories(dir / "a");
  fs::create_directories(dir / "b");
  WriteImages(dir / "a", a);
  WriteImages(dir / "b", b);
  const auto r = testing::RunCli({"metrics", (dir / "a").string(), (dir / "b").string(), "-o",
                                  (dir / "out").string(), "--features", (dir / "tiny.pt").string(),
                                  "--input-size", "16", "--kid-subsets", "4", "--threads", "2"},
                                 dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("FID"), std::string::npos);
  const auto j = nlohmann::json::parse(ReadFile(dir / "out/metrics.json"));
  EXPECT_EQ(j["extractor"]["kind"], "torchscript");
  EXPECT_EQ(j["extractor"]["sha256"], Sha256Hex(ReadFile(dir / "tiny.pt")));
  EXPECT_EQ(j["pairing"], "path");
  EXPECT_EQ(j["paired"]["pairs"], 8);
  EXPECT_GT(j["distribution"]["fid"].get<double>(), 0.0);
  EXPECT_EQ(j["distribution"]["feature_dim"], 3);
  EXPECT_FALSE(j["distribution"]["inception_score"].is_null());
  // Bad input: exit 2 with a message.
  const auto bad = testing::RunCli(
      {"metrics", (dir / "a").string(), (dir / "nope").string(), "-o", (dir / "o2").string()},
      dir.path());
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("error:"), std::string::npos);
}

}  // namespace
}  // namespace flawforge::learn
