#include "flawforge/learn/pretrain.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "flawforge/learn/learn_testing.h"
#include "flawforge/learn/models.h"
#include "flawforge/learn/train.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/rng.h"

namespace flawforge::learn {
namespace {

using flawforge::testing::ScratchDir;

// Good "parts": grey stripes and grain, `w` x `h` pixels.
void WriteGoodImages(const fs::path& dir, int count, int w, int h) {
  fs::create_directories(dir);
  for (int i = 0; i < count; ++i) {
    Rng rng(3, static_cast<uint64_t>(i), Stream::kUser);
    cv::Mat img(h, w, CV_8U);
    const double period = rng.Uniform(6, 12), base = rng.Uniform(100, 160);
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        const double v = base + 20 * std::sin(2 * M_PI * x / period) + rng.Normal(0, 3);
        img.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(v);
      }
    }
    char name[32];
    std::snprintf(name, sizeof(name), "good_%02d.png", i);
    ASSERT_TRUE(cv::imwrite((dir / name).string(), img));
  }
}

PretrainOptions TinyPretrain(const fs::path& images, const fs::path& out) {
  PretrainOptions o;
  o.images = images.string();
  o.output_dir = out.string();
  o.width = 0.25;
  o.input_size = 32;
  o.epochs = 1;
  o.batch_size = 4;
  o.threads = 1;
  o.seed = 5;
  return o;
}

// name -> tensor of a torch archive's keys that `net` also has under "block*".
std::map<std::string, torch::Tensor> ReadBackboneWeights(const fs::path& file,
                                                         ClassifierNetImpl& net) {
  torch::serialize::InputArchive archive;
  archive.load_from(file.string());
  std::map<std::string, torch::Tensor> out;
  for (const auto& p : net.named_parameters()) {
    torch::Tensor t;
    if (archive.try_read(p.key(), t, false)) out[p.key()] = t;
  }
  for (const auto& b : net.named_buffers()) {
    torch::Tensor t;
    if (archive.try_read(b.key(), t, true)) out[b.key()] = t;
  }
  return out;
}

TEST(Pretrain, WritesALoadableBackboneThatInitialisesTheFeatureLayersExactly) {
  ScratchDir dir;
  WriteGoodImages(dir / "good", 6, 48, 40);
  const PretrainOptions o = TinyPretrain(dir / "good", dir / "bb");
  const PretrainResult r = Pretrain(o);
  ASSERT_EQ(r.history.size(), 1u);
  EXPECT_EQ(r.images, 6);
  EXPECT_EQ(r.grid, 1);  // 32 px / stride 32
  EXPECT_TRUE(std::isfinite(r.history[0].loss));
  const nlohmann::json meta = nlohmann::json::parse(ReadFile(dir / "bb/backbone.json"));
  EXPECT_EQ(meta.at("objective").at("name"), "corruption_prediction");
  EXPECT_EQ(meta.at("input").at("channels"), 1);
  EXPECT_EQ(meta.at("history").size(), 1u);
  const BackboneInfo info = ReadBackboneInfo((dir / "bb").string());
  EXPECT_EQ(info.spec.arch, "mobilenet_v2");
  EXPECT_EQ(info.spec.width, 0.25);
  EXPECT_EQ(info.spec.in_channels, 1);
  EXPECT_EQ(info.input_size, 32);
  EXPECT_THROW(Pretrain(o), Error);  // the folder already holds a backbone

  // A classifier initialised from it holds exactly its feature weights and
  // statistics, and keeps its own head.
  torch::manual_seed(99);
  ClassifierNet net = MakeClassifier(info.spec);
  const torch::Tensor fc_before = net->fc->weight.clone();
  // Normalised otherwise than the backbone was pretrained: an error.
  EXPECT_THROW(InitFromBackbone((dir / "bb").string(), MakeInputSpec(32, 1, false, true), *net),
               Error);
  InitFromBackbone((dir / "bb").string(), MakeInputSpec(32, 1, false), *net);
  const auto saved = ReadBackboneWeights(dir / "bb/weights.pt", *net);
  int64_t compared = 0;
  for (const auto& p : net->named_parameters()) {
    if (p.key().rfind("block", 0) != 0) {
      EXPECT_FALSE(saved.count(p.key())) << p.key();
      continue;
    }
    ASSERT_TRUE(saved.count(p.key())) << p.key();
    EXPECT_TRUE(torch::equal(p.value(), saved.at(p.key()))) << p.key();
    ++compared;
  }
  for (const auto& b : net->named_buffers()) {
    ASSERT_TRUE(saved.count(b.key())) << b.key();
    EXPECT_TRUE(torch::equal(b.value(), saved.at(b.key()))) << b.key();
  }
  EXPECT_GT(compared, 50);
  EXPECT_TRUE(torch::equal(net->fc->weight, fc_before));
  // Pretraining changed the weights (they are not a fresh initialisation).
  torch::manual_seed(o.seed);
  ClassifierNet fresh = MakeClassifier(info.spec);
  EXPECT_FALSE(torch::equal(fresh->blocks[1]->layers[0]->conv->weight,
                            net->blocks[1]->layers[0]->conv->weight));

  // The same seed and thread count give the same backbone.
  PretrainOptions again = o;
  again.output_dir = (dir / "bb2").string();
  Pretrain(again);
  for (const auto& [key, t] : ReadBackboneWeights(dir / "bb2/weights.pt", *net)) {
    EXPECT_TRUE(torch::equal(t, saved.at(key))) << key;
  }

  // Tiles at native resolution: images smaller than a tile are enlarged first.
  PretrainOptions tiles = o;
  tiles.output_dir = (dir / "tiles").string();
  tiles.tile_size = 64;
  tiles.input_size = 64;
  EXPECT_EQ(Pretrain(tiles).grid, 2);
  EXPECT_EQ(
      nlohmann::json::parse(ReadFile(dir / "tiles/backbone.json")).at("input").at("tile_size"), 64);
}

TEST(Pretrain, TrainWithBackboneAndMismatchesAreErrors) {
  ScratchDir dir;
  WriteGoodImages(dir / "good", 4, 40, 40);
  Pretrain(TinyPretrain(dir / "good", dir / "bb"));
  toy::WriteToyImageFolder(dir / "data", 8, 7, /*grey=*/true);

  TrainOptions t = toy::TinyOptions(dir / "data", dir / "model");
  t.epochs = 1;
  t.backbone = (dir / "bb").string();
  Train(t);
  const auto meta = nlohmann::json::parse(ReadFile(dir / "model/model.json"));
  EXPECT_EQ(meta.at("training").at("options").at("backbone"), t.backbone);

  auto expect_mismatch = [&](TrainOptions bad, const std::string& word) {
    bad.output_dir = (dir / ("bad_" + word)).string();
    try {
      Train(bad);
      ADD_FAILURE() << "no error for " << word;
    } catch (const Error& e) {
      EXPECT_NE(e.where().find("backbone.json"), std::string::npos) << e.Format();
      EXPECT_NE(e.what_text().find(word), std::string::npos) << e.Format();
      EXPECT_NE(e.fix().find("--width 0.25 --input-size 32 --channels 1"), std::string::npos)
          << e.Format();
    }
  };
  TrainOptions bad = t;
  bad.width = 0.5;
  expect_mismatch(bad, "width");
  bad = t;
  bad.input_size = 48;
  expect_mismatch(bad, "input size");
  bad = t;
  bad.channels = 3;
  expect_mismatch(bad, "channels");
  bad = t;
  bad.arch = "resnet18";
  bad.width = 1.0;
  expect_mismatch(bad, "arch");
  bad = t;
  bad.normalize = "image";
  expect_mismatch(bad, "normalize");

  // The CPU judge's pair: a resnet_small backbone normalised per image, and a
  // classifier trained from it the same way.
  PretrainOptions cpu = TinyPretrain(dir / "good", dir / "bb_cpu");
  cpu.arch = "resnet_small";
  cpu.width = 0.5;
  cpu.normalize = "image";
  Pretrain(cpu);
  EXPECT_EQ(
      nlohmann::json::parse(ReadFile(dir / "bb_cpu/backbone.json")).at("input").at("normalize"),
      "image");
  EXPECT_TRUE(ReadBackboneInfo((dir / "bb_cpu").string()).per_image);
  TrainOptions tc = t;
  tc.output_dir = (dir / "model_cpu").string();
  tc.backbone = (dir / "bb_cpu").string();
  tc.arch = "resnet_small";
  tc.width = 0.5;
  tc.normalize = "image";
  EXPECT_NO_THROW(Train(tc));
  const PretrainOptions preset = ApplyPretrainPreset("cpu", PretrainOptions());
  EXPECT_EQ(preset.arch, "resnet_small");
  EXPECT_EQ(preset.tile_size, 96);
  EXPECT_EQ(preset.normalize, "image");

  // Not a backbone: a missing folder, a classifier's model folder, a damaged file.
  bad = t;
  bad.output_dir = (dir / "m1").string();
  bad.backbone = (dir / "missing").string();
  EXPECT_THROW(Train(bad), Error);
  bad.backbone = (dir / "model").string();
  EXPECT_THROW(Train(bad), Error);
  WriteFileAtomic(dir / "bb/weights.pt", "not a torch archive");
  bad.backbone = (dir / "bb").string();
  EXPECT_THROW(Train(bad), Error);

  PretrainOptions p = TinyPretrain(dir / "good", dir / "bb3");
  p.tile_size = 8;
  EXPECT_THROW(Pretrain(p), Error);
  p = TinyPretrain(dir / "empty", dir / "bb4");
  fs::create_directories(dir / "empty");
  EXPECT_THROW(Pretrain(p), Error);
  EXPECT_THROW(ApplyPretrainPreset("slow", PretrainOptions()), Error);
  EXPECT_EQ(ApplyPretrainPreset("fast", PretrainOptions()).input_size, 128);
}

TEST(Pretrain, PretextLossDecreasesOnATinySet) {
  ScratchDir dir;
  WriteGoodImages(dir / "good", 8, 64, 64);
  PretrainOptions o = TinyPretrain(dir / "good", dir / "bb");
  o.input_size = 64;
  o.batch_size = 16;
  o.epochs = 60;  // one step each
  const PretrainResult r = Pretrain(o);
  ASSERT_EQ(r.history.size(), 60u);
  EXPECT_EQ(r.grid, 2);
  auto mean_loss = [&](size_t begin, size_t end) {
    double s = 0.0;
    for (size_t i = begin; i < end; ++i) s += r.history[i].loss;
    return s / static_cast<double>(end - begin);
  };
  const double first = mean_loss(0, 10), last = mean_loss(50, 60);
  EXPECT_LT(last, 0.9 * first) << "first " << first << ", last " << last;
}

}  // namespace
}  // namespace flawforge::learn
