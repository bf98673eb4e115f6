#include "flawforge/learn/models.h"

#include <torch/script.h>

#include <algorithm>
#include <cmath>
#include <sstream>
#include <utility>

#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::learn {
namespace {

torch::Tensor Activate(torch::Tensor x, Act act) {
  switch (act) {
    case Act::kRelu:
      return torch::relu_(x);  // in place: fresh tensors cost page faults here
    case Act::kRelu6:
      // In place, as torchvision's ReLU6(inplace=True): hardtanh_'s backward is one
      // kernel on the result, clamp_'s four passes over the input (ge, le, and, where).
      return torch::hardtanh_(x, 0.0, 6.0);
    case Act::kNone:
      break;
  }
  return x;
}

// MobileNetV2, Sandler et al. 2018, Table 2: expansion t, channels c,
// repeats n, first stride s.
struct IrSetting {
  int t, c, n, s;
};
constexpr IrSetting kMobileNetV2Table[] = {{1, 16, 1, 1}, {6, 24, 2, 2}, {6, 32, 3, 2},
                                           {6, 64, 4, 2}, {6, 96, 3, 1}, {6, 160, 3, 2},
                                           {6, 320, 1, 1}};

Block Single(ConvBnAct layer) {
  return Block(std::vector<ConvBnAct>{std::move(layer)}, false, nullptr, Act::kNone);
}

void BuildMobileNetV2(const ModelSpec& spec, ClassifierNetImpl* net, int64_t* feature_dim) {
  int in = MakeDivisible(32 * spec.width);
  const int last = MakeDivisible(1280 * std::max(1.0, spec.width));
  net->blocks.push_back(Single(ConvBnAct(spec.in_channels, in, 3, 2, 1, Act::kRelu6)));
  for (const IrSetting& row : kMobileNetV2Table) {
    const int out = MakeDivisible(row.c * spec.width);
    for (int i = 0; i < row.n; ++i) {
      const int stride = i == 0 ? row.s : 1;
      const int hidden = static_cast<int>(std::lround(in * row.t));
      std::vector<ConvBnAct> layers;
      if (row.t != 1) layers.push_back(ConvBnAct(in, hidden, 1, 1, 1, Act::kRelu6));
      layers.push_back(ConvBnAct(hidden, hidden, 3, stride, hidden, Act::kRelu6));
      layers.push_back(ConvBnAct(hidden, out, 1, 1, 1, Act::kNone));
      net->blocks.push_back(
          Block(std::move(layers), stride == 1 && in == out, nullptr, Act::kNone));
      in = out;
    }
  }
  net->blocks.push_back(Single(ConvBnAct(in, last, 1, 1, 1, Act::kRelu6)));
  *feature_dim = last;
}

void BuildResNet18(const ModelSpec& spec, ClassifierNetImpl* net, int64_t* feature_dim) {
  net->blocks.push_back(Single(ConvBnAct(spec.in_channels, 64, 7, 2, 1, Act::kRelu)));
  net->maxpool_after_stem = true;
  int in = 64;
  for (const int out : {64, 128, 256, 512}) {
    for (int i = 0; i < 2; ++i) {
      const int stride = (i == 0 && out != 64) ? 2 : 1;
      std::vector<ConvBnAct> layers{ConvBnAct(in, out, 3, stride, 1, Act::kRelu),
                                    ConvBnAct(out, out, 3, 1, 1, Act::kNone)};
      ConvBnAct shortcut{nullptr};
      if (stride != 1 || in != out) shortcut = ConvBnAct(in, out, 1, stride, 1, Act::kNone);
      net->blocks.push_back(Block(std::move(layers), true, shortcut, Act::kRelu));
      in = out;
    }
  }
  *feature_dim = 512;
}

// A small plain ResNet for CPUs (arch "resnet_small"): four stages, each a
// 3x3 stride-2 convolution that doubles the channels (16, 32, 64, 128 times
// the width) followed by one basic residual block (3x3, 3x3, identity, ReLU);
// stride 16, about 0.5 M parameters at width 1. Dense 3x3 convolutions on few
// channels keep oneDNN busy where MobileNetV2's depthwise layers leave a CPU
// waiting on memory, so a training step costs a fraction as much (docs/judge.md,
// "The CPU judge").
void BuildResNetSmall(const ModelSpec& spec, ClassifierNetImpl* net, int64_t* feature_dim) {
  int in = spec.in_channels;
  const int base = MakeDivisible(16 * spec.width);
  for (const int out : {base, 2 * base, 4 * base, 8 * base}) {
    net->blocks.push_back(Single(ConvBnAct(in, out, 3, 2, 1, Act::kRelu)));
    std::vector<ConvBnAct> layers{ConvBnAct(out, out, 3, 1, 1, Act::kRelu),
                                  ConvBnAct(out, out, 3, 1, 1, Act::kNone)};
    net->blocks.push_back(Block(std::move(layers), true, nullptr, Act::kRelu));
    in = out;
  }
  *feature_dim = in;
}

}  // namespace

int MakeDivisible(double v, int divisor) {
  int new_v = std::max(divisor, static_cast<int>(v + divisor / 2.0) / divisor * divisor);
  if (new_v < 0.9 * v) new_v += divisor;
  return new_v;
}

ConvBnActImpl::ConvBnActImpl(int in, int out, int kernel, int the_stride, int the_groups,
                             Act the_act)
    : act(the_act), stride(the_stride), padding((kernel - 1) / 2), groups(the_groups) {
  conv = register_module("conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, kernel)
                                                       .stride(stride)
                                                       .padding(padding)
                                                       .groups(groups)
                                                       .bias(false)));
  bn = register_module("bn", torch::nn::BatchNorm2d(out));
}

torch::Tensor ConvBnActImpl::forward(const torch::Tensor& x) {
  if (folded_weight.defined() && !is_training()) {
    return Activate(torch::conv2d(x, folded_weight, folded_bias, stride, padding, 1, groups), act);
  }
  return Activate(bn(conv(x)), act);
}

FoldedBatchNorm::FoldedBatchNorm(ClassifierNetImpl& net) {
  torch::NoGradGuard no_grad;
  for (auto& m : net.modules(/*include_self=*/false)) {
    auto* l = m->as<ConvBnActImpl>();
    if (l == nullptr) continue;
    const torch::Tensor scale =
        l->bn->weight / torch::sqrt(l->bn->running_var + l->bn->options.eps());
    l->folded_weight = (l->conv->weight * scale.view({-1, 1, 1, 1})).contiguous();
    l->folded_bias = l->bn->bias - l->bn->running_mean * scale;
    layers_.push_back(l);
  }
}

FoldedBatchNorm::~FoldedBatchNorm() {
  for (ConvBnActImpl* l : layers_) {
    l->folded_weight = torch::Tensor();
    l->folded_bias = torch::Tensor();
  }
}

BlockImpl::BlockImpl(std::vector<ConvBnAct> the_layers, bool the_residual,
                     const ConvBnAct& the_shortcut, Act the_post)
    : layers(std::move(the_layers)), residual(the_residual), post(the_post) {
  for (size_t i = 0; i < layers.size(); ++i) register_module(std::to_string(i), layers[i]);
  if (the_shortcut) shortcut = register_module("shortcut", the_shortcut);
}

torch::Tensor BlockImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = x;
  for (auto& layer : layers) y = layer(y);
  // In place, as torchvision: y is a BatchNorm output, which its backward does not need.
  if (residual) y += shortcut ? shortcut(x) : x;
  return Activate(y, post);
}

ClassifierNetImpl::ClassifierNetImpl(const ModelSpec& spec) : spec_(spec) {
  spec.Check();
  if (spec.arch == "mobilenet_v2") {
    BuildMobileNetV2(spec, this, &feature_dim_);
  } else if (spec.arch == "resnet_small") {
    BuildResNetSmall(spec, this, &feature_dim_);
  } else {
    BuildResNet18(spec, this, &feature_dim_);
  }
  for (size_t i = 0; i < blocks.size(); ++i)
    register_module("block" + std::to_string(i), blocks[i]);
  dropout = register_module("dropout", torch::nn::Dropout(spec.dropout));
  fc = register_module("fc", torch::nn::Linear(feature_dim_, spec.num_classes));
}

torch::Tensor ClassifierNetImpl::feature_map(torch::Tensor x) {
  for (size_t i = 0; i < blocks.size(); ++i) {
    x = blocks[i](x);
    if (i == 0 && maxpool_after_stem) x = torch::max_pool2d(x, {3, 3}, {2, 2}, {1, 1});
  }
  return x;
}

torch::Tensor ClassifierNetImpl::features(torch::Tensor x) {
  return feature_map(std::move(x)).mean({2, 3});
}

torch::Tensor ClassifierNetImpl::forward(torch::Tensor x) {
  return fc(dropout(features(std::move(x))));
}

ClassifierNet MakeClassifier(const ModelSpec& spec) {
  ClassifierNet net(spec);
  torch::NoGradGuard no_grad;
  for (auto& m : net->modules(/*include_self=*/false)) {
    if (auto* conv = m->as<torch::nn::Conv2d>()) {
      torch::nn::init::kaiming_normal_(conv->weight, 0.0, torch::kFanOut, torch::kReLU);
    } else if (auto* bn = m->as<torch::nn::BatchNorm2d>()) {
      torch::nn::init::ones_(bn->weight);
      torch::nn::init::zeros_(bn->bias);
    }
  }
  if (spec.arch == "mobilenet_v2") {
    torch::nn::init::normal_(net->fc->weight, 0.0, 0.01);
    torch::nn::init::zeros_(net->fc->bias);
  }  // ResNet keeps Linear's default (Kaiming-uniform), as torchvision.
  return net;
}

int64_t CountParameters(const torch::nn::Module& module) {
  int64_t n = 0;
  for (const auto& p : module.parameters()) n += p.numel();
  return n;
}

namespace {

std::string Flat(const std::string& name) {
  std::string s = name;
  std::replace(s.begin(), s.end(), '.', '_');
  return s;
}

std::string IntList(std::initializer_list<int> v) {
  std::string s = "[";
  for (const int x : v) s += (s.size() > 1 ? ", " : "") + std::to_string(x);
  return s + "]";
}

// Appends the TorchScript of one ConvBnAct applied to `in`, assigned to `out`.
void EmitConvBnAct(const ConvBnActImpl& l, const std::string& prefix, const std::string& in,
                   const std::string& out, std::ostringstream& os) {
  const std::string p = "self." + Flat(prefix);
  char eps[64];
  std::snprintf(eps, sizeof(eps), "%.17g", l.bn->options.eps());
  os << "    " << out << " = torch.conv2d(" << in << ", " << p << "_conv_weight, None, "
     << IntList({l.stride, l.stride}) << ", " << IntList({l.padding, l.padding}) << ", [1, 1], "
     << l.groups << ")\n";
  os << "    " << out << " = torch.batch_norm(" << out << ", " << p << "_bn_weight, " << p
     << "_bn_bias, " << p << "_bn_running_mean, " << p << "_bn_running_var, False, 0.0, " << eps
     << ", False)\n";
  if (l.act == Act::kRelu) os << "    " << out << " = torch.relu(" << out << ")\n";
  if (l.act == Act::kRelu6) os << "    " << out << " = torch.clamp(" << out << ", 0.0, 6.0)\n";
}

}  // namespace

torch::jit::Module ExportTorchScript(const ClassifierNet& net) {
  torch::jit::Module m("FlawforgeClassifier");
  torch::NoGradGuard no_grad;
  for (const auto& p : net->named_parameters()) {
    m.register_parameter(Flat(p.key()), p.value().detach().clone(), /*is_buffer=*/false);
  }
  for (const auto& b : net->named_buffers()) m.register_buffer(Flat(b.key()), b.value().clone());

  std::ostringstream body;
  for (size_t i = 0; i < net->blocks.size(); ++i) {
    const BlockImpl& block = *net->blocks[i];
    const std::string prefix = "block" + std::to_string(i);
    for (size_t k = 0; k < block.layers.size(); ++k) {
      EmitConvBnAct(*block.layers[k], prefix + "." + std::to_string(k), k == 0 ? "x" : "y", "y",
                    body);
    }
    if (block.residual) {
      if (block.shortcut) {
        EmitConvBnAct(*block.shortcut, prefix + ".shortcut", "x", "s", body);
        body << "    y = y + s\n";
      } else {
        body << "    y = y + x\n";
      }
    }
    if (block.post == Act::kRelu) body << "    y = torch.relu(y)\n";
    if (block.post == Act::kRelu6) body << "    y = torch.clamp(y, 0.0, 6.0)\n";
    body << "    x = y\n";
    if (i == 0 && net->maxpool_after_stem) {
      body << "    x = torch.max_pool2d(x, [3, 3], [2, 2], [1, 1], [1, 1], False)\n";
    }
  }
  body << "    f = torch.mean(x, [2, 3])\n";
  std::ostringstream src;
  src << "def features(self, x):\n" << body.str() << "    return f\n";
  src << "def forward(self, x):\n"
      << body.str() << "    return torch.linear(f, self.fc_weight, self.fc_bias)\n";
  m.define(src.str());
  m.eval();
  return m;
}

void WriteTorchFileAtomic(const std::function<void(std::ostream&)>& write,
                          const std::filesystem::path& path) {
  std::ostringstream bytes;
  try {
    write(bytes);
  } catch (const c10::Error& e) {
    throw Error("could not serialise: " + std::string(e.what_without_backtrace()), path.string());
  }
  WriteFileAtomic(path, bytes.str());
}

void SaveWeights(const ClassifierNet& net, const std::string& path) {
  torch::serialize::OutputArchive archive;
  net->save(archive);
  WriteTorchFileAtomic([&](std::ostream& os) { archive.save_to(os); }, path);
}

void LoadWeights(ClassifierNet& net, const std::string& path) {
  const std::string fix =
      "point to a model folder written by flawforge train (same --arch and --width)";
  // Loading replaces tensors whatever their shape: compare shapes afterwards.
  std::vector<std::pair<std::string, std::vector<int64_t>>> shapes;
  for (const auto& p : net->named_parameters())
    shapes.emplace_back(p.key(), p.value().sizes().vec());
  for (const auto& b : net->named_buffers()) shapes.emplace_back(b.key(), b.value().sizes().vec());
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(path);
    net->load(archive);
  } catch (const c10::Error& e) {
    throw Error("could not load the model weights: " + std::string(e.what_without_backtrace()),
                path, fix);
  }
  auto params = net->named_parameters();
  auto buffers = net->named_buffers();
  for (const auto& [name, shape] : shapes) {
    const torch::Tensor* t = params.find(name);
    if (t == nullptr) t = buffers.find(name);
    if (t == nullptr || t->sizes().vec() != shape) {
      throw Error("the weights do not fit the model ('" + name + "' has another shape)", path, fix);
    }
  }
}

}  // namespace flawforge::learn
