#include "flawforge/learn/diffusion.h"

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/learn/diffusion_masks.h"
#include "flawforge/learn/diffusion_testing.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/rng.h"

namespace flawforge::learn {
namespace {

using flawforge::testing::ErrorOf;
using flawforge::testing::ScratchDir;
using nlohmann::json;
using testing::TinyOptions;
using testing::WriteTinyData;

std::string WeightsHash(const fs::path& model) {
  return json::parse(ReadFile(model / "generator.json")).at("weights_sha256").get<std::string>();
}

// A good window in code units and a disc mask in its middle.
void GoodWindowWithDisc(cv::Mat* window, cv::Mat* mask) {
  testing::TinySurface(32, 32, 999).convertTo(*window, CV_32F, 1.0 / 255.0);
  *mask = cv::Mat::zeros(32, 32, CV_8UC1);
  cv::circle(*mask, {16, 16}, 6, cv::Scalar(255), cv::FILLED);
}

class DiffusionTest : public ::testing::Test {
 protected:
  // One tiny model for the suite (the same seed trains the same model).
  static void SetUpTestSuite() {
    root_ = new ScratchDir("DiffusionTest.suite");
    WriteTinyData(root_->path());
    result_ = new GeneratorTrainResult(TrainGenerator(TinyOptions(root_->path(), model_dir())));
  }
  static void TearDownTestSuite() {
    delete result_;
    delete root_;
  }
  static fs::path model_dir() { return root_->path() / "model"; }
  static ScratchDir* root_;
  static GeneratorTrainResult* result_;
};
ScratchDir* DiffusionTest::root_ = nullptr;
GeneratorTrainResult* DiffusionTest::result_ = nullptr;

TEST_F(DiffusionTest, TinyModelLearnsToInpaintTheDiscDefect) {
  ASSERT_TRUE(result_->finished);
  EXPECT_EQ(result_->types, std::vector<std::string>{"Disc"});
  EXPECT_EQ(result_->good_images, 8);
  EXPECT_EQ(result_->defects, 6);
  const auto model = DiffusionModel::Load(model_dir().string());
  ASSERT_EQ(model->types().size(), 1u);
  EXPECT_EQ(model->training_masks().size(), 6u);
  cv::Mat window, mask;
  GoodWindowWithDisc(&window, &mask);
  SamplerOptions so;
  so.steps = 10;
  const cv::Mat out = model->Inpaint(window, mask, 0, so, Rng(1, 0, Stream::kUser));
  // Inside the mask: dark as the real discs (level 30 of 255, the surface is
  // about 150); stated tolerance: mean below 80 of 255 after 300 steps.
  const double inside = cv::mean(out, mask)[0] * 255.0;
  const double surface = cv::mean(window, mask)[0] * 255.0;
  EXPECT_LT(inside, 80.0) << "surface " << surface;
  EXPECT_GT(surface, 120.0);
  // Outside the mask: the window, bit for bit.
  for (int y = 0; y < out.rows; ++y) {
    for (int x = 0; x < out.cols; ++x) {
      if (mask.at<uint8_t>(y, x) == 0) {
        ASSERT_EQ(out.at<float>(y, x), window.at<float>(y, x)) << x << "," << y;
      }
    }
  }
  // The critic finds the generated disc more defect-like than the untouched surface.
  EXPECT_GT(model->Score(out, mask, 0), model->Score(window, mask, 0));
}

TEST_F(DiffusionTest, SamplingIsAFunctionOfItsKey) {
  const auto model = DiffusionModel::Load(model_dir().string());
  cv::Mat window, mask;
  GoodWindowWithDisc(&window, &mask);
  SamplerOptions so;
  so.steps = 4;
  const cv::Mat a = model->Inpaint(window, mask, 0, so, Rng(1, 5, Stream::kUser));
  const cv::Mat b = model->Inpaint(window, mask, 0, so, Rng(1, 5, Stream::kUser));
  const cv::Mat c = model->Inpaint(window, mask, 0, so, Rng(1, 6, Stream::kUser));
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(a, c, cv::NORM_INF), 0.0);
  // A window whose sides are not multiples of the UNet's is padded and cut back.
  const cv::Rect odd(0, 0, 29, 27);
  const cv::Mat d =
      model->Inpaint(window(odd).clone(), mask(odd).clone(), 0, so, Rng(1, 5, Stream::kUser));
  EXPECT_EQ(d.size(), odd.size());
}

TEST_F(DiffusionTest, SameSeedGivesTheSameModelAndResumeEqualsOneRun) {
  ScratchDir dir;
  GeneratorTrainOptions o = TinyOptions(root_->path(), dir / "again");
  TrainGenerator(o);
  EXPECT_EQ(WeightsHash(dir / "again"), WeightsHash(model_dir()));

  // Stopped in stage 2, then resumed: the same model as one run.
  o.output_dir = (dir / "resumed").string();
  o.max_steps_this_run = 150;
  const GeneratorTrainResult part = TrainGenerator(o);
  EXPECT_FALSE(part.finished);
  EXPECT_FALSE(fs::exists(dir / "resumed" / "generator.json"));
  EXPECT_NE(ErrorOf([&] { TrainGenerator(o); }).find("--resume"), std::string::npos);
  EXPECT_NE(ErrorOf([&] { DiffusionModel::Load(o.output_dir); }).find("--resume"),
            std::string::npos);
  o.resume = true;
  o.max_steps_this_run = 0;
  const GeneratorTrainResult rest = TrainGenerator(o);
  EXPECT_TRUE(rest.finished);
  EXPECT_EQ(WeightsHash(dir / "resumed"), WeightsHash(model_dir()));
  EXPECT_EQ(ReadFile(dir / "resumed" / "critic.pt").size(),
            ReadFile(model_dir() / "critic.pt").size());
  // Resuming with other options is refused.
  o.output_dir = (dir / "other").string();
  o.resume = false;
  o.max_steps_this_run = 10;
  TrainGenerator(o);
  o.resume = true;
  o.lr = 1e-3;
  EXPECT_NE(ErrorOf([&] { TrainGenerator(o); }).find("options differ"), std::string::npos);
}

TEST_F(DiffusionTest, ModelFoldersOfAnotherVersionOrDamagedAreErrors) {
  ScratchDir dir;
  fs::copy(model_dir(), dir / "v", fs::copy_options::recursive);
  json meta = json::parse(ReadFile(dir / "v" / "generator.json"));
  meta["version"] = 99;
  WriteFileAtomic(dir / "v" / "generator.json", meta.dump());
  const std::string version = ErrorOf([&] { DiffusionModel::Load((dir / "v").string()); });
  EXPECT_NE(version.find("format version 99"), std::string::npos) << version;
  EXPECT_NE(version.find("train the model again"), std::string::npos) << version;

  fs::copy(model_dir(), dir / "w", fs::copy_options::recursive);
  WriteFileAtomic(dir / "w" / "weights.pt", "not a torch archive");
  const std::string weights = ErrorOf([&] { DiffusionModel::Load((dir / "w").string()); });
  EXPECT_NE(weights.find("weights.pt"), std::string::npos) << weights;
  EXPECT_NE(ErrorOf([&] { DiffusionModel::Load((dir / "none").string()); }).find("no such model"),
            std::string::npos);
}

TEST(DiffusionInputsTest, BadTrainingInputsAreErrorsWithFileAndFix) {
  ScratchDir dir;
  WriteTinyData(dir.path());
  GeneratorTrainOptions o = TinyOptions(dir.path(), dir / "m");
  // A defect photo without its mask.
  fs::create_directories(dir / "nomask" / "Disc");
  fs::copy(dir / "defects" / "Disc" / "d_00.png", dir / "nomask" / "Disc" / "d_00.png");
  o.defects = (dir / "nomask").string();
  std::string e = ErrorOf([&] { TrainGenerator(o); });
  EXPECT_NE(e.find("nomask"), std::string::npos) << e;
  EXPECT_NE(e.find("fix:"), std::string::npos) << e;
  // A mask of another size.
  fs::create_directories(dir / "size" / "Disc");
  fs::copy(dir / "defects" / "Disc" / "d_00.png", dir / "size" / "Disc" / "d_00.png");
  cv::imwrite((dir / "size" / "Disc" / "d_00_mask.png").string(), cv::Mat::zeros(10, 10, CV_8UC1));
  o.defects = (dir / "size").string();
  e = ErrorOf([&] { TrainGenerator(o); });
  EXPECT_NE(e.find("size"), std::string::npos) << e;
  // An empty folder of good photos.
  fs::create_directories(dir / "empty");
  o.defects = (dir / "defects").string();
  o.good = (dir / "empty").string();
  e = ErrorOf([&] { TrainGenerator(o); });
  EXPECT_NE(e.find("no images"), std::string::npos) << e;
  // No CUDA in Debian's libtorch: a clear error, not a crash.
  o.good = (dir / "good").string();
  o.device = "cuda";
  e = ErrorOf([&] { TrainGenerator(o); });
  EXPECT_NE(e.find("--device cpu"), std::string::npos) << e;
}

TEST(DiffusionMasksTest, WarpedMasksKeepTheBordersTheyTouched) {
  TrainingMask m;
  m.mask = cv::Mat::zeros(20, 30, CV_8UC1);
  cv::rectangle(m.mask, cv::Rect(0, 5, 12, 8), cv::Scalar(255), cv::FILLED);
  m.mask = m.mask(cv::boundingRect(m.mask)).clone();
  m.left = true;
  MaskWarpOptions o;
  o.elastic_px = 3;
  for (uint64_t k = 0; k < 20; ++k) {
    Rng rng(4, k, Stream::kUser);
    const WarpedMask w = WarpMask(m, o, rng);
    ASSERT_GT(cv::countNonZero(w.mask), 0);
    ASSERT_TRUE(w.left != w.right) << k;  // flipped or not, one side only
    const int col = w.left ? 0 : w.mask.cols - 1;
    // The touching side stays filled along most of the mask's height.
    EXPECT_GE(cv::countNonZero(w.mask.col(col)), w.mask.rows / 2) << k;
    Rng again(4, k, Stream::kUser);
    EXPECT_EQ(cv::norm(WarpMask(m, o, again).mask, w.mask, cv::NORM_INF), 0.0);
  }
}

}  // namespace
}  // namespace flawforge::learn
