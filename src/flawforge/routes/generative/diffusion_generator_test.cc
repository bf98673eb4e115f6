#include <gtest/gtest.h>

#include <cstring>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/learn/diffusion.h"
#include "flawforge/learn/diffusion_testing.h"
#include "flawforge/photo/route.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::generative {
namespace {

using flawforge::testing::ErrorOf;
using flawforge::testing::ScratchDir;
using flawforge::testing::TreeHashes;
namespace fs = std::filesystem;

class DiffusionGeneratorTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new ScratchDir("DiffusionGeneratorTest.suite");
    learn::testing::WriteTinyData(root_->path());
    learn::GeneratorTrainOptions o =
        learn::testing::TinyOptions(root_->path(), root_->path() / "model");
    o.surface_steps = 20;
    o.defect_steps = 60;
    o.critic_steps = 20;
    learn::TrainGenerator(o);
  }
  static void TearDownTestSuite() { delete root_; }

  // A recipe over the tiny good photos with `diffusion` as its section's extra keys.
  static std::string Recipe(const std::string& extra = "") {
    return "version: 1\nseed: 5\ncount: 6\n"
           "input: {images: " +
           (root_->path() / "good").string() +
           ", color_space: srgb, pixel_size_um: 100, foreground: none}\n"
           "generator: diffusion\n"
           "diffusion:\n  model: " +
           (root_->path() / "model").string() +
           "\n  steps: 3\n  candidates: 2\n  defect_free_fraction: 0.5\n" + extra +
           "writers: {imagefolder: {}}\n";
  }

  struct Built {
    recipe::Dict root;
    std::shared_ptr<const photo::InputSource> input;
    std::unique_ptr<dataset::Generator> generator;
  };
  static Built Build(const std::string& yaml) {
    Built b{recipe::Dict::Parse(yaml, "recipe.yaml"), nullptr, nullptr};
    auto in = photo::ParseInputOptions(b.root.Child("input"), "");
    b.input = std::make_shared<photo::InputSource>(in, 5);
    dataset::GeneratorContext ctx;
    ctx.seed = 5;
    b.generator = photo::MakePhotoGenerator("diffusion", b.root.Child("diffusion"), ctx, b.input);
    return b;
  }

  static ScratchDir* root_;
};
ScratchDir* DiffusionGeneratorTest::root_ = nullptr;

TEST_F(DiffusionGeneratorTest, OutsideTheMaskTheGoodPhotoBitForBitAndRecordsNameTheModel) {
  const Built b = Build(Recipe());
  const std::string hash = learn::DiffusionModel::Load((root_->path() / "model").string())->hash();
  int defective = 0;
  for (int64_t i = 0; i < 6; ++i) {
    const dataset::Sample s = b.generator->Generate(i);
    const photo::BaseImage base = b.input->Load(i);
    cv::Mat any = cv::Mat::zeros(s.image.size(), CV_8UC1);
    for (const cv::Mat& m : s.masks) any |= m;
    ASSERT_EQ(s.image.type(), base.linear.type());
    for (int y = 0; y < any.rows; ++y) {
      for (int x = 0; x < any.cols; ++x) {
        if (any.at<uint8_t>(y, x) != 0) continue;
        ASSERT_EQ(
            std::memcmp(s.image.ptr<float>(y, x), base.linear.ptr<float>(y, x), sizeof(float)), 0)
            << "sample " << i << " at " << x << "," << y;
      }
    }
    if (s.defects.empty()) continue;
    ++defective;
    EXPECT_EQ(s.params["generator"], "diffusion");
    const auto& rec = s.defects[0];
    EXPECT_EQ(rec.type, "Disc");
    EXPECT_EQ(rec.params["model"], hash);
    EXPECT_EQ(rec.params["model_type"], "Disc");
    ASSERT_EQ(rec.params["candidate_scores"].size(), 2u);
    const double best = rec.params["critic_score"].get<double>();
    for (const auto& c : rec.params["candidate_scores"]) EXPECT_LE(c.get<double>(), best);
    // The mask is where pixels changed: inside it the image differs somewhere.
    EXPECT_GT(cv::norm(s.image, base.linear, cv::NORM_INF, s.masks[0]), 0.0);
  }
  // defect_free_fraction 0.5 of 6 (a low-discrepancy sequence: within one of 3).
  EXPECT_GE(defective, 2);
  EXPECT_LE(defective, 4);
}

TEST_F(DiffusionGeneratorTest, SameFilesOnOneAndTwoThreads) {
  ScratchDir dir;
  WriteFileAtomic(dir / "recipe.yaml", Recipe());
  for (int threads : {1, 2}) {
    pipeline::GenerateOptions g;
    g.recipe_path = (dir / "recipe.yaml").string();
    g.output_dir = (dir / ("t" + std::to_string(threads))).string();
    g.threads = threads;
    g.progress = false;
    pipeline::RunGenerate(g);
  }
  auto a = TreeHashes(dir / "t1"), b = TreeHashes(dir / "t2");
  a.erase("manifest.sqlite");
  b.erase("manifest.sqlite");
  EXPECT_GT(a.size(), 6u);
  EXPECT_EQ(a, b);
}

TEST_F(DiffusionGeneratorTest, Route1ShapesAndBadRecipesAreErrorsWithKeyAndFix) {
  // masks: route1 takes a route-1 defect's footprint.
  const Built b = Build(
      Recipe("  types:\n    - {type: Disc, masks: route1, shape: {type: pit, radius_mm: 0.4}}\n"));
  bool found = false;
  for (int64_t i = 0; i < 6 && !found; ++i) {
    const dataset::Sample s = b.generator->Generate(i);
    if (s.defects.empty()) continue;
    EXPECT_EQ(s.defects[0].params["masks"], "route1");
    found = true;
  }
  EXPECT_TRUE(found);
  const std::string type = ErrorOf([&] { Build(Recipe("  types: [{type: Scratch}]\n")); });
  EXPECT_NE(type.find("did not learn type 'Scratch'"), std::string::npos) << type;
  EXPECT_NE(type.find("Disc"), std::string::npos) << type;
  const std::string shape = ErrorOf([&] { Build(Recipe("  masks: route1\n")); });
  EXPECT_NE(shape.find("shape"), std::string::npos) << shape;
  const std::string model = ErrorOf([&] {
    Build("version: 1\ninput: {images: " + (root_->path() / "good").string() +
          "}\ngenerator: diffusion\ndiffusion: {model: " + (root_->path() / "nowhere").string() +
          "}\n");
  });
  EXPECT_NE(model.find("no such model folder"), std::string::npos) << model;
  EXPECT_NE(model.find("train-generator"), std::string::npos) << model;
}

}  // namespace
}  // namespace flawforge::generative
