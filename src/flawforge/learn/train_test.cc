#include "flawforge/learn/train.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>

#include "flawforge/learn/learn_testing.h"
#include "flawforge/learn/models.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/rng.h"

namespace flawforge::learn {
namespace {

using flawforge::testing::ErrorOnFullDisk;
using flawforge::testing::ScratchDir;
using toy::LoadNet;
using toy::SameWeights;
using toy::TinyOptions;
using toy::WriteToyImageFolder;

TEST(Train, SameSeedGivesTheSameModelAndResumeEqualsOneRun) {
  ScratchDir dir;
  WriteToyImageFolder(dir / "data", 24, 1);
  const TrainOptions a = TinyOptions(dir / "data", dir / "a");
  TrainOptions b = a;
  b.output_dir = (dir / "b").string();
  Train(a);
  Train(b);
  EXPECT_TRUE(SameWeights(dir / "a", dir / "b"));
  const auto ja = nlohmann::json::parse(ReadFile(dir / "a/model.json"));
  const auto jb = nlohmann::json::parse(ReadFile(dir / "b/model.json"));
  EXPECT_EQ(ja.at("training").at("history").size(), 3u);
  EXPECT_EQ(ja.at("training").at("history")[2].at("train_loss"),
            jb.at("training").at("history")[2].at("train_loss"));

  // Another seed gives other weights.
  TrainOptions c = a;
  c.output_dir = (dir / "c").string();
  c.seed = 12;
  Train(c);
  EXPECT_FALSE(SameWeights(dir / "a", dir / "c"));

  // Interrupted after epoch 1, resumed: the same model as one run.
  TrainOptions d = a;
  d.output_dir = (dir / "d").string();
  d.max_epochs_this_run = 1;
  const TrainResult partial = Train(d);
  EXPECT_FALSE(partial.finished);
  EXPECT_FALSE(fs::exists(dir / "d/model.json"));
  EXPECT_THROW(Train(d), Error);  // the folder holds a checkpoint: needs --resume
  d.max_epochs_this_run = 0;
  d.resume = true;
  TrainOptions bad = d;
  bad.lr = 0.5;
  EXPECT_THROW(Train(bad), Error);  // options differ from the checkpoint's
  const TrainResult resumed = Train(d);
  EXPECT_TRUE(resumed.finished);
  EXPECT_EQ(resumed.history.size(), 3u);
  EXPECT_TRUE(SameWeights(dir / "a", dir / "d"));
}

// A full disk while a checkpoint is written (torch's archive goes through
// WriteFileAtomic like every file): a clear error naming the file, the last
// checkpoint intact, and --resume then gives the model of one run.
TEST(Train, FullDiskAtACheckpointIsAnErrorAndResumes) {
  ScratchDir dir;
  WriteToyImageFolder(dir / "data", 24, 1);
  const TrainOptions a = TinyOptions(dir / "data", dir / "a");
  TrainOptions one = a;
  one.output_dir = (dir / "one").string();
  one.max_epochs_this_run = 1;
  Train(one);
  const int64_t per_epoch = static_cast<int64_t>(fs::file_size(dir / "one" / "checkpoint.pt") +
                                                 fs::file_size(dir / "one" / "checkpoint.json"));
  Train(a);
  TrainOptions d = a;
  d.output_dir = (dir / "d").string();
  // Fails in epoch 2's checkpoint.pt.
  const Error e = ErrorOnFullDisk(per_epoch + per_epoch / 2, [&] { Train(d); });
  EXPECT_NE(e.what_text().find("No space left on device"), std::string::npos) << e.Format();
  EXPECT_NE(e.where().find("checkpoint.pt"), std::string::npos) << e.Format();
  EXPECT_NE(e.fix().find("--resume"), std::string::npos) << e.Format();
  EXPECT_EQ(nlohmann::json::parse(ReadFile(dir / "d" / "checkpoint.json")).at("epoch"), 1);
  d.resume = true;
  EXPECT_TRUE(Train(d).finished);
  EXPECT_TRUE(SameWeights(dir / "a", dir / "d"));
}

TEST(Train, PreciseBnRecomputesTheStatisticsAfterEachEpoch) {
  ScratchDir dir;
  WriteToyImageFolder(dir / "data", 24, 2);
  // Batch-norm statistics tracked over how many batches, in every layer.
  auto tracked = [](const fs::path& model) {
    std::set<int64_t> counts;
    for (const auto& b : LoadNet(model)->named_buffers()) {
      if (b.key().find("num_batches_tracked") != std::string::npos)
        counts.insert(b.value().item<int64_t>());
    }
    return counts;
  };
  TrainOptions o = TinyOptions(dir / "data", dir / "off");
  o.epochs = 2;
  o.precise_bn_batches = 0;  // running averages of every training step up to the kept epoch
  const TrainResult off = Train(o);
  const int64_t steps = off.train_items / o.batch_size;
  ASSERT_GE(steps, 2);
  EXPECT_EQ(tracked(dir / "off"), (std::set<int64_t>{steps * off.best_epoch}));
  o.output_dir = (dir / "one").string();
  o.precise_bn_batches = 1;  // reset and recomputed from 1 batch after each epoch
  Train(o);
  EXPECT_EQ(tracked(dir / "one"), (std::set<int64_t>{1}));
  EXPECT_FALSE(SameWeights(dir / "off", dir / "one"));
  o.output_dir = (dir / "bad").string();
  o.precise_bn_batches = -1;
  EXPECT_THROW(Train(o), Error);
}

TEST(Train, BadInputsAreErrors) {
  ScratchDir dir;
  WriteToyImageFolder(dir / "grey", 6, 3, /*grey=*/true);
  WriteToyImageFolder(dir / "colour", 6, 3);
  TrainOptions o = TinyOptions(dir / "grey", dir / "grey_model");
  o.epochs = 1;
  Train(o);
  EXPECT_EQ(nlohmann::json::parse(ReadFile(dir / "grey_model/model.json"))
                .at("input")
                .at("channels")
                .get<int>(),
            1);
  EvaluateOptions e;
  e.model_dir = (dir / "grey_model").string();
  e.dataset = (dir / "colour").string();
  e.output_dir = (dir / "e").string();
  EXPECT_THROW(Evaluate(e), Error);  // colour images, 1-channel model
  e.model_dir = (dir / "colour").string();
  EXPECT_THROW(Evaluate(e), Error);  // no model there

  TrainOptions bad = TinyOptions(dir / "missing", dir / "m1");
  EXPECT_THROW(Train(bad), Error);
  bad = TinyOptions(dir / "colour", dir / "m2");
  bad.arch = "vgg";
  EXPECT_THROW(Train(bad), Error);
  bad.arch = "resnet18";
  bad.width = 0.5;
  EXPECT_THROW(Train(bad), Error);
  bad = TinyOptions(dir / "colour", dir / "m3");
  bad.optimizer = "adam";
  EXPECT_THROW(Train(bad), Error);
  bad = TinyOptions(dir / "colour", dir / "m4");
  bad.shift = 0.25;  // moves tiles: needs --tiles
  EXPECT_THROW(Train(bad), Error);
  bad.tiles = ParseTiles("16");
  bad.shift = 0.75;  // more than half a tile
  EXPECT_THROW(Train(bad), Error);
  bad.shift = 0.0;
  bad.jitter = 1.5;
  EXPECT_THROW(Train(bad), Error);
  EXPECT_THROW(ApplyPreset("slow", TrainOptions()), Error);
  EXPECT_EQ(ApplyPreset("fast", TrainOptions()).input_size, 128);
  TrainOptions named;
  named.dataset = "d";
  named.output_dir = "m";
  const TrainOptions cpu = ApplyPreset("cpu", named);
  EXPECT_EQ(cpu.arch, "resnet_small");
  EXPECT_EQ(TilesText(cpu.tiles), "96:64");
  EXPECT_EQ(cpu.normalize, "image");
  EXPECT_EQ(cpu.select, "last");
  EXPECT_NO_THROW(cpu.Check());
  bad = TinyOptions(dir / "colour", dir / "m5");
  bad.normalize = "per_image";
  EXPECT_THROW(Train(bad), Error);
  bad.normalize = "image";
  bad.select = "best";
  EXPECT_THROW(Train(bad), Error);
  EXPECT_THROW(ParseThresholdRule("target_tpr"), Error);
  EXPECT_THROW(ParseThresholdRule("fixed:x"), Error);
  EXPECT_EQ(ParseThresholdRule("target_tpr:0.9").kind, "target_tpr");
}

TEST(Train, SelectLastKeepsTheFinalEpochAndImageNormalisationIsRecorded) {
  ScratchDir dir;
  WriteToyImageFolder(dir / "data", 12, 3, /*grey=*/true);
  TrainOptions o = TinyOptions(dir / "data", dir / "last");
  o.arch = "resnet_small";
  o.width = 0.5;
  o.select = "last";
  o.normalize = "image";
  o.epochs = 3;
  o.patience = 1;  // unused with select last: all 3 epochs run
  const TrainResult r = Train(o);
  ASSERT_EQ(r.history.size(), 3u);
  EXPECT_EQ(r.best_epoch, 3);
  const auto j = nlohmann::json::parse(ReadFile(dir / "last/model.json"));
  EXPECT_EQ(j.at("input").at("normalize"), "image");
  EXPECT_FLOAT_EQ(j.at("input").at("std")[0].get<float>(), kImageNormScale);
  // The weights kept are the last epoch's: resuming the checkpoint of a
  // 2-epoch run for a third gives the same model.
  TrainOptions d = o;
  d.output_dir = (dir / "resumed").string();
  d.max_epochs_this_run = 2;
  Train(d);
  d.max_epochs_this_run = 0;
  d.resume = true;
  Train(d);
  EXPECT_TRUE(SameWeights(dir / "last", dir / "resumed"));
  // Evaluate reads the normalisation back: scoring the training folder with
  // the model gives the validation scores model.json was written from.
  EvaluateOptions e;
  e.model_dir = (dir / "last").string();
  e.dataset = (dir / "data").string();
  e.output_dir = (dir / "eval").string();
  const EvaluateResult ev = Evaluate(e);
  ASSERT_EQ(ev.items.size(), 24u);
  const auto val = nlohmann::json::parse(ReadFile(dir / "last/val_scores.json"));
  ASSERT_FALSE(val.empty());
  for (const auto& v : val) {
    const auto it = std::find_if(ev.items.begin(), ev.items.end(), [&](const auto& s) {
      return s.path == v.at("name").get<std::string>();
    });
    ASSERT_NE(it, ev.items.end()) << v.dump();
    EXPECT_NEAR(it->score, v.at("score").get<double>(), 1e-5) << v.dump();
  }
}

TEST(Train, EpochItemsSetTheDrawsPerEpoch) {
  ScratchDir dir;
  WriteToyImageFolder(dir / "data", 6, 3, /*grey=*/true);
  TrainOptions o = TinyOptions(dir / "data", dir / "whole");
  o.epochs = 1;
  const TrainResult whole = Train(o);
  ASSERT_EQ(whole.history.size(), 1u);
  const int64_t batch = std::min<int64_t>(o.batch_size, whole.train_items);
  EXPECT_EQ(whole.history[0].steps, std::max<int64_t>(1, whole.train_items / batch));
  o.output_dir = (dir / "bounded").string();
  o.epoch_items = 3 * batch;
  const TrainResult bounded = Train(o);
  EXPECT_EQ(bounded.history[0].steps, 3);
  o.epoch_items = -1;
  EXPECT_THROW(Train(o), Error);
}

TEST(Train, TstrResNetAndSgdRun) {
  ScratchDir dir;
  WriteToyImageFolder(dir / "syn", 12, 4);
  WriteToyImageFolder(dir / "real", 8, 5);
  TstrOptions t;
  t.synthetic = (dir / "syn").string();
  t.real = (dir / "real").string();
  t.output_dir = (dir / "tstr").string();
  t.train = TinyOptions({}, {});
  t.train.arch = "resnet18";
  t.train.width = 1.0;
  t.train.optimizer = "sgd";
  t.train.balance = "loss";
  t.train.epochs = 2;
  const TstrResult r = RunTstr(t);
  EXPECT_EQ(r.evaluate.items.size(), 16u);
  EXPECT_TRUE(fs::exists(dir / "tstr/model/model.pt"));
  EXPECT_TRUE(fs::exists(dir / "tstr/metrics.json"));
  t.protocol = "trts";
  t.output_dir = (dir / "trts").string();
  EXPECT_EQ(RunTstr(t).evaluate.items.size(), 24u);
}

}  // namespace
}  // namespace flawforge::learn
