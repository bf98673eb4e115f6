#include <gtest/gtest.h>
#include <torch/script.h>

#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/learn/data.h"
#include "flawforge/learn/learn_testing.h"
#include "flawforge/learn/models.h"
#include "flawforge/learn/train.h"
#include "flawforge/metrics/classification.h"
#include "flawforge/metrics/visibility.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/rng.h"

namespace flawforge::learn {
namespace {

using flawforge::testing::ScratchDir;
using toy::LoadNet;
using toy::TinyOptions;
using toy::WriteToyImageFolder;

TEST(Evaluate, EndToEndSeparableToyDataset) {
  ScratchDir dir;
  WriteToyImageFolder(dir / "train", 40, 1);
  WriteToyImageFolder(dir / "test", 25, 2);
  TrainOptions o = TinyOptions(dir / "train", dir / "model");
  // From scratch on 64 images: small batches and many epochs.
  o.epochs = 30;
  o.batch_size = 8;
  o.lr = 3e-3;
  o.seed = 3;
  const TrainResult r = Train(o);
  EXPECT_EQ(r.train_items + r.val_items, 80);
  EXPECT_GT(r.best_epoch, 0);

  EvaluateOptions e;
  e.model_dir = (dir / "model").string();
  e.dataset = (dir / "test").string();
  e.output_dir = (dir / "eval").string();
  e.threads = 1;
  const EvaluateResult er = Evaluate(e);
  EXPECT_GT(er.report.auroc, 0.95);
  EXPECT_EQ(er.items.size(), 50u);
  const auto m = nlohmann::json::parse(ReadFile(dir / "eval/metrics.json"));
  for (const char* key : {"tp", "fn", "fp", "tn", "tpr", "fpr", "precision", "f1", "auroc",
                          "average_precision", "threshold", "tpr_by_depth_bin"}) {
    EXPECT_TRUE(m.contains(key)) << key;
  }
  EXPECT_EQ(m.at("tp").get<int64_t>() + m.at("fn").get<int64_t>(), 25);
  EXPECT_TRUE(fs::exists(dir / "eval/report.html"));
  EXPECT_TRUE(fs::exists(dir / "eval/scores.csv"));

  // A fixed threshold is applied as given.
  e.threshold_rule = "fixed:0.999999";
  e.output_dir = (dir / "eval2").string();
  EXPECT_DOUBLE_EQ(Evaluate(e).report.threshold, 0.999999);

  // A threshold set on held-out good photos (--calibrate): the lowest that
  // flags at most 5 % of them, whatever the validation split chose.
  WriteToyImageFolder(dir / "calib", 20, 7);
  e.threshold_rule.clear();
  e.calibrate = (dir / "calib" / "OK").string();
  e.output_dir = (dir / "eval_calibrated").string();
  const EvaluateResult calibrated = Evaluate(e);
  std::vector<Item> good;
  for (int i = 0; i < 20; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "%03d.png", i);
    Item it;
    it.path = (dir / "calib" / "OK" / name).string();
    it.name = name;
    good.push_back(it);
  }
  const std::vector<double> good_scores = ScoreImages(e.model_dir, good, "", 1);
  std::vector<metrics::ScoredItem> good_items(good_scores.size());
  for (size_t k = 0; k < good_scores.size(); ++k) good_items[k].score = good_scores[k];
  metrics::ThresholdRule fpr5;
  fpr5.kind = "target_fpr";
  fpr5.value = 0.05;
  EXPECT_DOUBLE_EQ(calibrated.report.threshold, metrics::SelectThreshold(good_items, fpr5));
  const auto mc = nlohmann::json::parse(ReadFile(dir / "eval_calibrated/metrics.json"));
  EXPECT_EQ(mc.at("calibration").at("images").get<int64_t>(), 20);
  EXPECT_LE(mc.at("calibration").at("fpr_at_threshold").get<double>(), 0.05);
  EXPECT_NE(mc.at("threshold_rule").get<std::string>().find("target_fpr:0.05 on 20 good photos"),
            std::string::npos)
      << mc.at("threshold_rule");
  // Test images as calibration photos, and a rule that needs defects, are refused.
  e.calibrate = (dir / "test" / "OK").string();
  EXPECT_THROW(Evaluate(e), Error);
  e.calibrate = (dir / "calib" / "OK").string();
  e.threshold_rule = "max_f1";
  EXPECT_THROW(Evaluate(e), Error);
  e.calibrate.clear();
  e.threshold_rule.clear();

  // The TorchScript export gives the C++ model's outputs.
  ClassifierNet net = LoadNet(dir / "model");
  torch::jit::Module ts = torch::jit::load((dir / "model/model.pt").string());
  torch::NoGradGuard no_grad;
  const torch::Tensor x = torch::randn({2, 3, 32, 32});
  EXPECT_TRUE(torch::allclose(ts.forward({x}).toTensor(), net->forward(x), 1e-5, 1e-5));

  // Features for FID: one row of feature_dim per image.
  const auto f =
      ExtractFeatures((dir / "model").string(),
                      {(dir / "test/OK/000.png").string(), (dir / "test/NG/000.png").string()}, 1);
  ASSERT_EQ(f.size(), 2u);
  EXPECT_EQ(f[0].size(), 1280u);

  // The CLI: evaluate and its errors.
  const testing::CliResult ok = testing::RunCli(
      {"evaluate", (dir / "model").string(), (dir / "test").string(), "-o", (dir / "cli").string(),
       "--threads", "1", "--threshold-rule", "target_tpr:0.9"},
      dir.path());
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
  EXPECT_TRUE(fs::exists(dir / "cli/metrics.json"));
  const testing::CliResult calibrated_cli =
      testing::RunCli({"evaluate", (dir / "model").string(), (dir / "test").string(), "-o",
                       (dir / "cli_calibrated").string(), "--threads", "1", "--calibrate",
                       (dir / "calib" / "OK").string(), "--threshold-rule", "target_fpr:0.1"},
                      dir.path());
  EXPECT_EQ(calibrated_cli.exit_code, 0) << calibrated_cli.err;
  const auto mcli = nlohmann::json::parse(ReadFile(dir / "cli_calibrated/metrics.json"));
  EXPECT_LE(mcli.at("calibration").at("fpr_at_threshold").get<double>(), 0.1);
  const testing::CliResult no_model = testing::RunCli(
      {"evaluate", (dir / "test").string(), (dir / "test").string(), "-o", (dir / "x").string()},
      dir.path());
  EXPECT_EQ(no_model.exit_code, 2) << no_model.err;
  EXPECT_NE(no_model.err.find("no trained model"), std::string::npos) << no_model.err;
  const testing::CliResult bad_rule =
      testing::RunCli({"evaluate", (dir / "model").string(), (dir / "test").string(), "-o",
                       (dir / "y").string(), "--threshold-rule", "best"},
                      dir.path());
  EXPECT_EQ(bad_rule.exit_code, 2) << bad_rule.err;
}

// A toy ImageFolder of 80 x 48 images (six 32-px tiles each, overlapping):
// OK = shaded noise; NG/dark and NG/bright = the same with one small blob of
// that kind, with NAME_mask.png beside.
void WriteTiledToy(const fs::path& root, int per_type, uint64_t seed) {
  for (const std::string cls : {"OK", "NG/dark", "NG/bright"}) {
    fs::create_directories(root / cls);
    const int n = cls == "OK" ? 2 * per_type : per_type;
    for (int i = 0; i < n; ++i) {
      Rng rng(seed, static_cast<uint64_t>(cls.size() * 1000 + static_cast<size_t>(i)),
              Stream::kUser);
      cv::Mat img(48, 80, CV_8UC1);
      for (int y = 0; y < img.rows; ++y) {
        for (int x = 0; x < img.cols; ++x) {
          img.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(140 + 0.3 * x + rng.Normal(0, 5));
        }
      }
      char name[32];
      std::snprintf(name, sizeof(name), "%03d", i);
      if (cls != "OK") {
        cv::Mat mask = cv::Mat::zeros(img.size(), CV_8UC1);
        const cv::Point c(static_cast<int>(rng.Uniform(8, 72)),
                          static_cast<int>(rng.Uniform(8, 40)));
        cv::circle(mask, c, 5, cv::Scalar(255), cv::FILLED);
        img.setTo(cls == "NG/dark" ? 30 : 250, mask);
        ASSERT_TRUE(cv::imwrite((root / cls / (std::string(name) + "_mask.png")).string(), mask));
      }
      ASSERT_TRUE(cv::imwrite((root / cls / (std::string(name) + ".png")).string(), img));
    }
  }
}

TEST(Evaluate, CpuPresetSetsTheCpuJudgeAndExplicitFlagsWin) {
  ScratchDir dir;
  WriteTiledToy(dir / "train", 4, 1);
  const std::vector<std::string> base = {"train",         (dir / "train").string(),
                                         "--preset",      "cpu",
                                         "--epochs",      "1",
                                         "--epoch-items", "32",
                                         "--batch",       "16",
                                         "--threads",     "1",
                                         "--width",       "0.5"};
  auto run = [&](const std::string& out, std::vector<std::string> extra) {
    std::vector<std::string> args = base;
    args.insert(args.end(), {"-o", (dir / out).string()});
    args.insert(args.end(), extra.begin(), extra.end());
    const testing::CliResult r = testing::RunCli(args, dir.path());
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return nlohmann::json::parse(ReadFile(dir / out / "model.json"));
  };
  const auto cpu = run("cpu", {});
  EXPECT_EQ(cpu.at("model").at("arch"), "resnet_small");
  EXPECT_EQ(cpu.at("model").at("width"), 0.5);  // given: wins over the preset's 1.0
  EXPECT_EQ(cpu.at("tiles").at("size"), 96);
  EXPECT_EQ(cpu.at("tiles").at("stride"), 64);
  EXPECT_EQ(cpu.at("input").at("size"), 96);
  EXPECT_EQ(cpu.at("input").at("normalize"), "image");
  const auto& opts = cpu.at("training").at("options");
  EXPECT_EQ(opts.at("select"), "last");
  EXPECT_EQ(opts.at("shift"), 0.25);
  EXPECT_EQ(opts.at("epoch_items"), 32);  // given
  EXPECT_EQ(opts.at("lr"), 2e-3);
  // --tiles none: whole images, and the preset's tile shift goes with the tiles.
  const auto whole = run("whole", {"--tiles", "none", "--normalize", "dataset"});
  EXPECT_TRUE(whole.at("tiles").is_null());
  EXPECT_FALSE(whole.at("training").at("options").contains("shift"));
  EXPECT_EQ(whole.at("input").at("normalize"), "dataset");
}

TEST(Evaluate, TilesScoreAnImageByItsMostSuspiciousTile) {
  ScratchDir dir;
  WriteTiledToy(dir / "train", 10, 1);
  WriteTiledToy(dir / "test", 4, 2);
  // --tiles without --input-size: the tiles are seen at their own 32 px.
  const testing::CliResult train =
      testing::RunCli({"train", (dir / "train").string(), "-o", (dir / "model").string(), "--tiles",
                       "32", "--width", "0.25", "--epochs", "2", "--batch", "16", "--threads", "1",
                       "--seed", "3", "--patience", "0"},
                      dir.path());
  ASSERT_EQ(train.exit_code, 0) << train.err;
  const auto model = nlohmann::json::parse(ReadFile(dir / "model/model.json"));
  EXPECT_EQ(model.at("input").at("size"), 32);
  EXPECT_EQ(model.at("tiles").at("size"), 32);
  EXPECT_EQ(model.at("tiles").at("stride"), 32);
  EXPECT_EQ(model.at("training").at("images"), 32);                // 40 images less 8 validating
  EXPECT_GT(model.at("training").at("items").get<int>(), 6 * 20);  // tiles, not images

  // evaluate tiles as the model was trained, per image.
  EvaluateOptions e;
  e.model_dir = (dir / "model").string();
  e.dataset = (dir / "test").string();
  e.output_dir = (dir / "eval").string();
  e.threads = 1;
  const EvaluateResult er = Evaluate(e);
  ASSERT_EQ(er.items.size(), 16u);
  const auto m = nlohmann::json::parse(ReadFile(dir / "eval/metrics.json"));
  EXPECT_EQ(m.at("tiles"), "32:32");
  EXPECT_EQ(m.at("test_tiles"), 16 * 6);
  EXPECT_EQ(m.at("tp").get<int>() + m.at("fn").get<int>(), 8);
  // Per type: each type's 4 NG images against the 8 OK.
  for (const char* type : {"bright", "dark"}) {
    ASSERT_TRUE(m.at("per_type").contains(type)) << m.at("per_type").dump();
    EXPECT_EQ(m.at("per_type").at(type).at("ng"), 4);
    EXPECT_EQ(m.at("per_type").at(type).at("ok"), 8);
  }
  const std::string html = ReadFile(dir / "eval/report.html");
  EXPECT_NE(html.find("id=\"per-type-table\""), std::string::npos);
  EXPECT_NE(html.find("bright"), std::string::npos);

  // The image's score is the maximum of its tiles scored one by one, each
  // written as an image of its own and given to the model untiled.
  const Dataset test = OpenDataset((dir / "test").string());
  std::vector<Item> tile_files;
  std::vector<size_t> image_of;
  for (size_t k = 0; k < test.items.size(); ++k) {
    const cv::Mat img = cv::imread(test.items[k].path, cv::IMREAD_UNCHANGED);
    const auto rects = TileRects(img.cols, img.rows, ParseTiles("32"));
    ASSERT_EQ(rects.size(), 6u);
    for (size_t t = 0; t < rects.size(); ++t) {
      Item it;
      it.path = (dir / "tiles" / (std::to_string(k) + "_" + std::to_string(t) + ".png")).string();
      it.name = it.path;
      fs::create_directories(dir / "tiles");
      ASSERT_TRUE(cv::imwrite(it.path, img(rects[t])));
      tile_files.push_back(it);
      image_of.push_back(k);
    }
  }
  const std::vector<double> one_by_one =
      ScoreImages((dir / "model").string(), tile_files, "none", 1);
  std::vector<double> max_of(test.items.size(), -1.0);
  for (size_t i = 0; i < one_by_one.size(); ++i) {
    max_of[image_of[i]] = std::max(max_of[image_of[i]], one_by_one[i]);
  }
  const std::vector<double> tiled = ScoreImages((dir / "model").string(), test.items, "", 1);
  ASSERT_EQ(tiled.size(), test.items.size());
  std::map<std::string, double> reported;
  for (const auto& s : er.items) reported[s.path] = s.score;
  bool differ_from_untiled = false;
  const std::vector<double> untiled = ScoreImages((dir / "model").string(), test.items, "none", 1);
  for (size_t k = 0; k < test.items.size(); ++k) {
    EXPECT_NEAR(tiled[k], max_of[k], 1e-5) << test.items[k].name;
    EXPECT_NEAR(reported.at(test.items[k].name), max_of[k], 1e-5) << test.items[k].name;
    differ_from_untiled |= std::abs(untiled[k] - tiled[k]) > 1e-4;
  }
  EXPECT_TRUE(differ_from_untiled);  // "none" really scores whole images

  // --tiles none on evaluate overrides the model's.
  const testing::CliResult none =
      testing::RunCli({"evaluate", (dir / "model").string(), (dir / "test").string(), "-o",
                       (dir / "eval_none").string(), "--tiles", "none", "--threads", "1"},
                      dir.path());
  ASSERT_EQ(none.exit_code, 0) << none.err;
  EXPECT_EQ(nlohmann::json::parse(ReadFile(dir / "eval_none/metrics.json")).at("tiles"), "none");
  EXPECT_NE(none.out.find("bright"), std::string::npos) << none.out;  // per-type lines

  // Training tiles need masks: an ImageFolder whose NG images have none is an error with a fix.
  std::vector<fs::path> masks;
  for (const auto& f : fs::recursive_directory_iterator(dir / "test")) {
    if (f.path().stem().string().find("_mask") != std::string::npos) masks.push_back(f.path());
  }
  for (const auto& f : masks) fs::remove(f);
  const testing::CliResult no_masks =
      testing::RunCli({"train", (dir / "test").string(), "-o", (dir / "m2").string(), "--tiles",
                       "32", "--width", "0.25", "--epochs", "1", "--threads", "1"},
                      dir.path());
  EXPECT_EQ(no_masks.exit_code, 2) << no_masks.err;
  EXPECT_NE(no_masks.err.find("_mask.png"), std::string::npos) << no_masks.err;
  const testing::CliResult bad = testing::RunCli(
      {"train", (dir / "train").string(), "-o", (dir / "m3").string(), "--tiles", "32:64"},
      dir.path());
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
}

// Defects the judge cannot see: NG images identical to the OK ones give a
// validation AUROC of exactly 0.5, and tstr says so on stderr, in model.json,
// metrics.json and the report.
TEST(Tstr, WarnsWhenTheJudgeCannotSeeTheDefectsOfItsOwnValidationSet) {
  ScratchDir dir;
  // Every image the same picture: every score ties, whichever images validate.
  WriteToyImageFolder(dir / "data", 12, 4);
  const std::string same = ReadFile(dir / "data/OK/000.png");
  std::vector<fs::path> files;
  for (const char* cls : {"OK", "NG"}) {
    for (const auto& e : fs::directory_iterator(dir / "data" / cls)) files.push_back(e.path());
  }
  for (const auto& f : files) WriteFileAtomic(f, same);
  const testing::CliResult r =
      testing::RunCli({"tstr", "--synthetic", (dir / "data").string(), "--real",
                       (dir / "data").string(), "-o", (dir / "out").string(), "--width", "0.25",
                       "--input-size", "32", "--epochs", "1", "--batch", "8", "--threads", "1"},
                      dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: the judge cannot see the defects"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("--tiles"), std::string::npos) << r.err;
  const auto model = nlohmann::json::parse(ReadFile(dir / "out/model/model.json"));
  EXPECT_DOUBLE_EQ(model.at("validation").at("auroc").get<double>(), 0.5);
  ASSERT_EQ(model.at("warnings").size(), 1u);
  EXPECT_EQ(model.at("warnings")[0].get<std::string>(), *metrics::VisibilityWarning(0.5));
  const auto m = nlohmann::json::parse(ReadFile(dir / "out/metrics.json"));
  ASSERT_EQ(m.at("warnings").size(), 1u);
  EXPECT_DOUBLE_EQ(m.at("validation_auroc").get<double>(), 0.5);
  EXPECT_NE(ReadFile(dir / "out/report.html").find("id=\"warnings\""), std::string::npos);
}

}  // namespace
}  // namespace flawforge::learn
