#include "flawforge/learn/models.h"

#include <gtest/gtest.h>
#include <torch/script.h>

#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::learn {
namespace {

TEST(MakeDivisible, MatchesTorchvision) {
  EXPECT_EQ(MakeDivisible(32 * 1.0), 32);
  EXPECT_EQ(MakeDivisible(32 * 0.25), 8);
  EXPECT_EQ(MakeDivisible(16 * 0.25), 8);
  EXPECT_EQ(MakeDivisible(24 * 0.5), 16);   // 12 -> 16 (rounds half up)
  EXPECT_EQ(MakeDivisible(96 * 0.35), 32);  // 33.6 -> 32
  EXPECT_EQ(MakeDivisible(320 * 0.75), 240);
  EXPECT_EQ(MakeDivisible(1280 * 1.4), 1792);
}

TEST(Models, ParameterCountsEqualTorchvision) {
  // torchvision.models.mobilenet_v2() and resnet18(): the well-known counts.
  ModelSpec mb;
  mb.num_classes = 1000;
  EXPECT_EQ(CountParameters(*MakeClassifier(mb)), 3504872);
  ModelSpec rn;
  rn.arch = "resnet18";
  rn.num_classes = 1000;
  rn.dropout = 0.0;
  EXPECT_EQ(CountParameters(*MakeClassifier(rn)), 11689512);
}

TEST(Models, ResNetSmallIsTheDocumentedNetwork) {
  // Stem-and-block stages of 16, 32, 64 and 128 channels at width 1: each a
  // 3x3/2 convolution (c_in * c * 9 + BN 2c) and a block of two 3x3 (2 * (c * c * 9 + 2c)).
  int64_t want = 0;
  int in = 1;
  for (const int c : {16, 32, 64, 128}) {
    want += in * c * 9 + 2 * c + 2 * (c * c * 9 + 2 * c);
    in = c;
  }
  want += 128 * 2 + 2;  // the linear classifier
  ModelSpec s;
  s.arch = "resnet_small";
  s.in_channels = 1;
  s.dropout = 0.0;
  ClassifierNet net = MakeClassifier(s);
  EXPECT_EQ(CountParameters(*net), want);
  EXPECT_EQ(net->feature_dim(), 128);
  // Stride 16: a 96-px tile gives a 6 x 6 feature map.
  net->eval();
  torch::NoGradGuard no_grad;
  EXPECT_EQ(net->feature_map(torch::rand({1, 1, 96, 96})).sizes(),
            (std::vector<int64_t>{1, 128, 6, 6}));
  s.width = 0.5;
  EXPECT_EQ(MakeClassifier(s)->feature_dim(), 64);
}

TEST(Models, OutputAndFeatureShapes) {
  for (const std::string arch : {"mobilenet_v2", "resnet_small", "resnet18"}) {
    for (const int channels : {1, 3}) {
      ModelSpec s;
      s.arch = arch;
      s.width = arch == "resnet18" ? 1.0 : 0.25;
      s.in_channels = channels;
      ClassifierNet net = MakeClassifier(s);
      net->eval();
      torch::NoGradGuard no_grad;
      const torch::Tensor x = torch::rand({2, channels, 64, 64});
      const torch::Tensor y = net->forward(x);
      EXPECT_EQ(y.sizes(), (std::vector<int64_t>{2, 2})) << arch;
      const torch::Tensor f = net->features(x);
      EXPECT_EQ(f.sizes(), (std::vector<int64_t>{2, net->feature_dim()})) << arch;
      EXPECT_EQ(net->feature_dim(), arch == "resnet18" ? 512 : arch == "resnet_small" ? 64 : 1280);
      // Any input size works (global pooling).
      EXPECT_EQ(net->forward(torch::rand({1, channels, 50, 70})).sizes(),
                (std::vector<int64_t>{1, 2}));
    }
  }
}

TEST(Models, BadSpecIsAnError) {
  ModelSpec s;
  s.arch = "vgg16";
  EXPECT_THROW(MakeClassifier(s), Error);
  s = ModelSpec();
  s.in_channels = 4;
  EXPECT_THROW(MakeClassifier(s), Error);
}

TEST(Models, TorchScriptExportGivesTheSameOutputs) {
  testing::ScratchDir dir;
  for (const std::string arch : {"mobilenet_v2", "resnet_small", "resnet18"}) {
    ModelSpec s;
    s.arch = arch;
    s.width = arch == "resnet18" ? 1.0 : 0.5;
    torch::manual_seed(3);
    ClassifierNet net = MakeClassifier(s);
    // Non-trivial BN statistics: a few training-mode passes.
    net->train();
    for (int i = 0; i < 3; ++i) net->forward(torch::rand({4, 3, 48, 48}));
    net->eval();
    torch::NoGradGuard no_grad;
    const std::string path = (dir / (arch + ".pt")).string();
    ExportTorchScript(net).save(path);
    torch::jit::Module loaded = torch::jit::load(path);
    const torch::Tensor x = torch::rand({3, 3, 48, 48});
    const torch::Tensor want = net->forward(x);
    const torch::Tensor got = loaded.forward({x}).toTensor();
    EXPECT_TRUE(torch::allclose(got, want, 1e-5, 1e-5)) << arch << "\n" << got << want;
    const torch::Tensor want_f = net->features(x);
    const torch::Tensor got_f = loaded.get_method("features")({x}).toTensor();
    EXPECT_TRUE(torch::allclose(got_f, want_f, 1e-5, 1e-5)) << arch;
  }
}

TEST(Models, FoldedBatchNormGivesTheSameOutputs) {
  for (const std::string arch : {"mobilenet_v2", "resnet_small", "resnet18"}) {
    ModelSpec s;
    s.arch = arch;
    s.width = arch == "resnet18" ? 1.0 : 0.5;
    torch::manual_seed(4);
    ClassifierNet net = MakeClassifier(s);
    // Non-trivial BN parameters and statistics.
    {
      torch::NoGradGuard no_grad;
      for (auto& m : net->modules(false)) {
        if (auto* bn = m->as<torch::nn::BatchNorm2d>()) {
          bn->weight.uniform_(0.5, 1.5);
          bn->bias.uniform_(-0.5, 0.5);
        }
      }
      net->train();
      for (int i = 0; i < 3; ++i) net->forward(torch::rand({4, 3, 48, 48}));
    }
    net->eval();
    const torch::Tensor x = torch::rand({3, 3, 48, 48});
    torch::Tensor want, want_f, got, got_f;
    {
      torch::NoGradGuard no_grad;
      want = net->forward(x);
      want_f = net->features(x);
    }
    {
      c10::InferenceMode inference;
      const FoldedBatchNorm folded(*net);
      const torch::Tensor xc = x.contiguous(torch::MemoryFormat::ChannelsLast);
      got = net->forward(xc).clone();
      got_f = net->features(xc).clone();
    }
    const double scale = want_f.abs().max().item<double>();
    EXPECT_GT(scale, 0.1) << arch;
    EXPECT_LT((got_f - want_f).abs().max().item<double>(), 1e-5 * scale) << arch;
    EXPECT_LT((got - want).abs().max().item<double>(),
              1e-5 * std::max(1.0, want.abs().max().item<double>()))
        << arch << "\n"
        << got << want;
    // Gone with the guard: the unfolded layers again, bit for bit.
    torch::NoGradGuard no_grad;
    EXPECT_TRUE(torch::equal(net->forward(x), want)) << arch;
  }
}

TEST(Models, WeightsRoundTrip) {
  testing::ScratchDir dir;
  ModelSpec s;
  s.width = 0.25;
  torch::manual_seed(1);
  ClassifierNet a = MakeClassifier(s);
  torch::manual_seed(2);
  ClassifierNet b = MakeClassifier(s);
  const std::string path = (dir / "w.pt").string();
  SaveWeights(a, path);
  LoadWeights(b, path);
  a->eval();
  b->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor x = torch::rand({2, 3, 32, 32});
  EXPECT_TRUE(torch::equal(a->forward(x), b->forward(x)));
  ModelSpec other = s;
  other.width = 0.5;
  ClassifierNet c = MakeClassifier(other);
  EXPECT_THROW(LoadWeights(c, path), Error);
}

// A failed write (a full disk, through WriteFileAtomic's test hook) is a
// flawforge::Error naming the file with the fix, and the file written before
// stays as it was.
TEST(Models, FailedWeightWriteIsAnErrorAndKeepsTheOldFile) {
  testing::ScratchDir dir;
  ModelSpec s;
  s.width = 0.25;
  ClassifierNet a = MakeClassifier(s);
  const std::string path = (dir / "w.pt").string();
  SaveWeights(a, path);
  const std::string before = ReadFile(path);
  const Error e = testing::ErrorOnFullDisk(1000, [&] { SaveWeights(a, path); });
  EXPECT_NE(e.where().find("w.pt"), std::string::npos) << e.where();
  EXPECT_NE(e.fix().find("free space on the disk"), std::string::npos) << e.fix();
  EXPECT_EQ(ReadFile(path), before);
  ClassifierNet b = MakeClassifier(s);
  EXPECT_NO_THROW(LoadWeights(b, path));
}

}  // namespace
}  // namespace flawforge::learn
