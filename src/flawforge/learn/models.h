// The judge's classifiers (paper §5): MobileNetV2 (Sandler et al. 2018) and
// ResNet-18 (He et al. 2016) as one libtorch module built from a small
// layer description, so that the same description also gives the
// TorchScript export (model.pt, loadable by Python's torch.jit.load).
//
// This header includes libtorch; only learn/*.cc and learn tests include it.
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "flawforge/learn/model_spec.h"

namespace flawforge::learn {

// Channels rounded as torchvision's _make_divisible: to a multiple of
// `divisor`, at least `divisor`, never more than 10 % below `v`.
int MakeDivisible(double v, int divisor = 8);

// Activation after a convolution + batch norm.
enum class Act { kNone, kRelu, kRelu6 };

// Convolution (no bias) + BatchNorm2d + activation.
struct ConvBnActImpl : torch::nn::Module {
  ConvBnActImpl(int in, int out, int kernel, int stride, int groups, Act act);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::Conv2d conv{nullptr};
  torch::nn::BatchNorm2d bn{nullptr};
  Act act = Act::kNone;
  int stride = 1, padding = 0, groups = 1;
  // Set by FoldedBatchNorm (eval mode only): the batch norm folded into the
  // convolution's weight and a bias. Not parameters; never saved.
  torch::Tensor folded_weight, folded_bias;
};
TORCH_MODULE(ConvBnAct);

// One block: a chain of ConvBnAct, optionally added to its input (through a
// projection shortcut when given), then an optional activation. MobileNetV2's
// inverted residual is (1x1 expand, 3x3 depthwise, 1x1 linear project), with
// the identity added when stride 1 and in == out; ResNet's BasicBlock is
// (3x3, 3x3) + shortcut, then ReLU.
struct BlockImpl : torch::nn::Module {
  BlockImpl(std::vector<ConvBnAct> layers, bool residual, const ConvBnAct& shortcut, Act post);
  torch::Tensor forward(const torch::Tensor& x);

  std::vector<ConvBnAct> layers;
  bool residual = false;
  ConvBnAct shortcut{nullptr};
  Act post = Act::kNone;
};
TORCH_MODULE(Block);

// The whole classifier: blocks (the stem is block 0), an optional 3x3/2 max
// pool after the stem (ResNet), global average pooling, dropout, linear.
struct ClassifierNetImpl : torch::nn::Module {
  explicit ClassifierNetImpl(const ModelSpec& spec);
  // Logits, [N, num_classes].
  torch::Tensor forward(torch::Tensor x);
  // Penultimate features (after global average pooling), [N, feature_dim()].
  torch::Tensor features(torch::Tensor x);
  // The last feature map, before the pooling: [N, feature_dim(), H', W'] with
  // H', W' the input's size / 32 rounded up (for heads that look per location).
  torch::Tensor feature_map(torch::Tensor x);
  int64_t feature_dim() const { return feature_dim_; }
  const ModelSpec& spec() const { return spec_; }

  std::vector<Block> blocks;
  bool maxpool_after_stem = false;
  torch::nn::Dropout dropout{nullptr};
  torch::nn::Linear fc{nullptr};

 private:
  ModelSpec spec_;
  int64_t feature_dim_ = 0;
};
TORCH_MODULE(ClassifierNet);

// While alive, `net`'s eval-mode forward and features run each batch norm
// folded into its convolution (weight scaled by gamma / sqrt(var + eps), bias
// beta - mean * that scale): one pass over the activations fewer per layer,
// the same outputs up to float rounding. For scoring only: `net` must be in
// eval mode and its parameters and buffers unchanged while the guard lives.
class FoldedBatchNorm {
 public:
  explicit FoldedBatchNorm(ClassifierNetImpl& net);
  ~FoldedBatchNorm();
  FoldedBatchNorm(const FoldedBatchNorm&) = delete;
  FoldedBatchNorm& operator=(const FoldedBatchNorm&) = delete;

 private:
  std::vector<ConvBnActImpl*> layers_;
};

// Builds the network `spec` describes, with torchvision's initialisation
// (Kaiming-normal fan-out convolutions, unit BN, N(0, 0.01) linear for
// MobileNetV2, Kaiming-uniform linear for ResNet) from torch's global
// generator: call torch::manual_seed first for reproducible weights.
ClassifierNet MakeClassifier(const ModelSpec& spec);

// Number of trainable parameters.
int64_t CountParameters(const torch::nn::Module& module);

// A TorchScript module with the same parameters, buffers and arithmetic as
// `net` in eval mode: methods forward(x) -> logits and features(x) ->
// penultimate features, written as TorchScript source, so that Python's
// torch.jit.load runs it without flawforge.
torch::jit::Module ExportTorchScript(const ClassifierNet& net);

// Writes a file with `write(stream)` (a torch archive's save_to, a
// TorchScript module's save) into memory, then to `path` by WriteFileAtomic,
// as every flawforge file is written (fsync, rename, the full-disk test hook):
// a failed write (a full disk, an unwritable folder) is a flawforge::Error
// naming `path` with the fix, and the file that was there before is left as it
// was.
void WriteTorchFileAtomic(const std::function<void(std::ostream&)>& write,
                          const std::filesystem::path& path);

// Saves / loads the C++ module's parameters and buffers (torch::save format).
void SaveWeights(const ClassifierNet& net, const std::string& path);
void LoadWeights(ClassifierNet& net, const std::string& path);

}  // namespace flawforge::learn
