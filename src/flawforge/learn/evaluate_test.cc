#include <gtest/gtest.h>
#include <torch/script.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/learn/data.h"
#include "flawforge/learn/learn_testing.h"
#include "flawforge/learn/models.h"
#include "flawforge/learn/train.h"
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

}  // namespace
}  // namespace flawforge::learn
