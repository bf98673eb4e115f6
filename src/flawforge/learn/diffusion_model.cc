// Route 3's networks and its sampler: the UNet and critic of
// learn/diffusion_net.h, and DiffusionModel (learn/diffusion.h).
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "flawforge/dataset/real_defects.h"
#include "flawforge/learn/diffusion.h"
#include "flawforge/learn/diffusion_net.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/rng.h"

namespace flawforge::learn {
namespace fs = std::filesystem;
using nlohmann::json;

namespace diffusion {

json UNetSpec::ToJson() const {
  return {{"channels", channels}, {"base", base}, {"mults", mults}, {"num_types", num_types}};
}

UNetSpec UNetSpec::FromJson(const json& j) {
  UNetSpec s;
  s.channels = j.at("channels").get<int>();
  s.base = j.at("base").get<int>();
  s.mults = j.at("mults").get<std::vector<int>>();
  s.num_types = j.at("num_types").get<int>();
  return s;
}

namespace {
constexpr int kGroups = 8;
torch::nn::Conv2dOptions Conv3(int in, int out, int stride = 1) {
  return torch::nn::Conv2dOptions(in, out, 3).stride(stride).padding(1);
}
}  // namespace

ResBlockImpl::ResBlockImpl(int in, int out, int emb) {
  norm1 = register_module("norm1", torch::nn::GroupNorm(kGroups, in));
  conv1 = register_module("conv1", torch::nn::Conv2d(Conv3(in, out)));
  emb_proj = register_module("emb_proj", torch::nn::Linear(emb, out));
  norm2 = register_module("norm2", torch::nn::GroupNorm(kGroups, out));
  conv2 = register_module("conv2", torch::nn::Conv2d(Conv3(out, out)));
  if (in != out)
    skip = register_module("skip", torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 1)));
}

torch::Tensor ResBlockImpl::forward(const torch::Tensor& x, const torch::Tensor& emb) {
  torch::Tensor h = conv1(torch::silu(norm1(x)));
  h = h + emb_proj(emb).unsqueeze(-1).unsqueeze(-1);
  h = conv2(torch::silu(norm2(h)));
  return h + (skip ? skip(x) : x);
}

torch::Tensor TimeEmbedding(const torch::Tensor& t, int dim) {
  const int half = dim / 2;
  const torch::Tensor freqs =
      torch::exp(-std::log(10000.0) * torch::arange(half, t.options()) / static_cast<double>(half));
  const torch::Tensor a = (t * 1000.0).unsqueeze(1) * freqs.unsqueeze(0);
  return torch::cat({torch::sin(a), torch::cos(a)}, 1);
}

UNetImpl::UNetImpl(const UNetSpec& s) : spec(s) {
  const int emb = 4 * s.base;
  time_mlp = register_module(
      "time_mlp", torch::nn::Sequential(torch::nn::Linear(s.base, emb), torch::nn::SiLU(),
                                        torch::nn::Linear(emb, emb)));
  type_embedding = register_module("type_embedding", torch::nn::Embedding(s.num_types + 1, emb));
  conv_in = register_module("conv_in", torch::nn::Conv2d(Conv3(s.channels + 1, s.base)));
  int ch = s.base;
  std::vector<int> skips;
  const int levels = static_cast<int>(s.mults.size());
  for (int i = 0; i < levels; ++i) {
    const int out = s.base * s.mults[static_cast<size_t>(i)];
    down.push_back(register_module("down" + std::to_string(i), ResBlock(ch, out, emb)));
    ch = out;
    skips.push_back(ch);
    if (i + 1 < levels) {
      downsample.push_back(
          register_module("downsample" + std::to_string(i), torch::nn::Conv2d(Conv3(ch, ch, 2))));
    }
  }
  mid1 = register_module("mid1", ResBlock(ch, ch, emb));
  mid2 = register_module("mid2", ResBlock(ch, ch, emb));
  for (int i = levels - 1; i >= 0; --i) {
    const int out = s.base * s.mults[static_cast<size_t>(i)];
    up.push_back(register_module("up" + std::to_string(i),
                                 ResBlock(ch + skips[static_cast<size_t>(i)], out, emb)));
    ch = out;
    if (i > 0) {
      upsample.push_back(
          register_module("upsample" + std::to_string(i), torch::nn::Conv2d(Conv3(ch, ch))));
    }
  }
  norm_out = register_module("norm_out", torch::nn::GroupNorm(kGroups, ch));
  conv_out = register_module("conv_out", torch::nn::Conv2d(Conv3(ch, s.channels)));
}

torch::Tensor UNetImpl::forward(const torch::Tensor& x_t, const torch::Tensor& mask,
                                const torch::Tensor& t, const torch::Tensor& type) {
  const torch::Tensor emb = time_mlp->forward(TimeEmbedding(t, spec.base)) + type_embedding(type);
  torch::Tensor h = conv_in(torch::cat({x_t, mask}, 1));
  std::vector<torch::Tensor> skips;
  for (size_t i = 0; i < down.size(); ++i) {
    h = down[i](h, emb);
    skips.push_back(h);
    if (i < downsample.size()) h = downsample[i](h);
  }
  h = mid2(mid1(h, emb), emb);
  for (size_t j = 0; j < up.size(); ++j) {
    h = up[j](torch::cat({h, skips.back()}, 1), emb);
    skips.pop_back();
    if (j < upsample.size()) {
      h = upsample[j](
          torch::nn::functional::interpolate(h, torch::nn::functional::InterpolateFuncOptions()
                                                    .scale_factor(std::vector<double>{2.0, 2.0})
                                                    .mode(torch::kNearest)));
    }
  }
  return conv_out(torch::silu(norm_out(h)));
}

CriticImpl::CriticImpl(int channels, int num_types) {
  features = torch::nn::Sequential();
  const int widths[] = {channels + 1, 16, 32, 64, 64};
  for (int i = 0; i < 4; ++i) {
    features->push_back(torch::nn::Conv2d(Conv3(widths[i], widths[i + 1], 2)));
    features->push_back(torch::nn::GroupNorm(kGroups, widths[i + 1]));
    features->push_back(torch::nn::SiLU());
  }
  register_module("features", features);
  head = register_module("head", torch::nn::Linear(128, num_types));
}

torch::Tensor CriticImpl::forward(const torch::Tensor& x, const torch::Tensor& mask) {
  const torch::Tensor f = features->forward(torch::cat({x, mask}, 1));
  // The mask at the features' resolution (any of its pixels in the cell).
  const torch::Tensor m = std::get<0>(torch::adaptive_max_pool2d(mask, {f.size(2), f.size(3)}));
  const torch::Tensor w = m / m.sum({2, 3}, true).clamp_min(1.0);
  const torch::Tensor mean = (f * w).sum({2, 3});
  const torch::Tensor max = (f + (m - 1.0) * 1e4).amax({2, 3});
  return head(torch::cat({mean, max}, 1));
}

// Standard normal draws from `rng`, shaped as `like`.
torch::Tensor Normals(const torch::Tensor& like, Rng& rng) {
  torch::Tensor z = torch::empty(like.sizes(), torch::kFloat32);
  float* p = z.data_ptr<float>();
  const int64_t n = z.numel();
  for (int64_t i = 0; i < n; ++i) p[i] = static_cast<float>(rng.Normal());
  return z;
}

torch::Tensor Sample(UNetImpl& net, const torch::Tensor& known, const torch::Tensor& mk,
                     int64_t embedding, const SamplerOptions& o, Rng& noise) {
  const torch::Tensor keep = 1.0 - mk;
  const int64_t n = known.size(0);
  const torch::Tensor type_t = torch::full({n}, embedding, torch::kInt64);
  torch::Tensor x = mk * Normals(known, noise) + keep * known;
  torch::Tensor x0;
  for (int k = o.steps; k >= 1; --k) {
    const double t = static_cast<double>(k) / o.steps;
    const double ab = AlphaBar(t);
    const double ab_prev = k == 1 ? 1.0 : AlphaBar(static_cast<double>(k - 1) / o.steps);
    x0 = net.forward(x, mk, torch::full({n}, t, torch::kFloat32), type_t).clamp(-1.0, 1.0);
    if (k == 1) break;
    const torch::Tensor eps = (x - std::sqrt(ab) * x0) / std::sqrt(1.0 - ab);
    const double sigma =
        o.eta * std::sqrt((1.0 - ab_prev) / (1.0 - ab)) * std::sqrt(1.0 - ab / ab_prev);
    torch::Tensor next =
        std::sqrt(ab_prev) * x0 + std::sqrt(std::max(0.0, 1.0 - ab_prev - sigma * sigma)) * eps;
    if (sigma > 0) next = next + sigma * Normals(known, noise);
    x = mk * next + keep * known;
  }
  return x0;
}

}  // namespace diffusion

// ---------------------------------------------------------------- the model ----

struct DiffusionModel::Impl {
  std::string dir;
  std::vector<std::string> types;
  int crop = 64;
  int grow_px = 0;
  std::string hash;
  std::vector<TrainingMask> masks;
  diffusion::UNet unet{nullptr};
  diffusion::Critic critic{nullptr};
};

namespace {

// HWC float window -> [1, C, H, W] tensor in [-1, 1].
torch::Tensor ToTensor(const cv::Mat& window) {
  cv::Mat w = window.isContinuous() ? window : window.clone();
  const torch::Tensor t =
      torch::from_blob(w.data, {w.rows, w.cols, w.channels()}, torch::kFloat32).clone();
  return (t.permute({2, 0, 1}).unsqueeze(0) * 2.0 - 1.0).contiguous();
}

torch::Tensor MaskTensor(const cv::Mat& mask) {
  cv::Mat m;
  cv::Mat(mask > 127).convertTo(m, CV_32F, 1.0 / 255.0);
  return torch::from_blob(m.data, {1, 1, m.rows, m.cols}, torch::kFloat32).clone();
}

// `image` grown on the right and bottom by mirroring, to sides that are
// multiples of `m`.
cv::Mat PadToMultiple(const cv::Mat& image, int m, int border) {
  const int w = (image.cols + m - 1) / m * m, h = (image.rows + m - 1) / m * m;
  if (w == image.cols && h == image.rows) return image;
  cv::Mat out;
  cv::copyMakeBorder(image, out, 0, h - image.rows, 0, w - image.cols, border);
  return out;
}

json ReadJson(const fs::path& path) {
  try {
    return json::parse(ReadFile(path));
  } catch (const json::exception& e) {
    throw Error(std::string("bad JSON: ") + e.what(), path.string(),
                "train the model again with flawforge train-generator");
  }
}

}  // namespace

DiffusionModel::DiffusionModel(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
DiffusionModel::~DiffusionModel() = default;

std::shared_ptr<const DiffusionModel> DiffusionModel::Load(const std::string& model_dir) {
  const fs::path dir(model_dir);
  const fs::path meta_path = dir / "generator.json";
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    throw Error("no such model folder", model_dir,
                "give the folder flawforge train-generator -o wrote");
  }
  if (!fs::exists(meta_path, ec)) {
    const bool training = fs::exists(dir / "checkpoint.json", ec);
    throw Error(training ? "the model's training has not finished (a checkpoint, no generator.json)"
                         : "not a generator model folder (no generator.json)",
                model_dir,
                training ? "finish it: flawforge train-generator ... -o " + model_dir + " --resume"
                         : "give the folder flawforge train-generator -o wrote");
  }
  const json meta = ReadJson(meta_path);
  if (meta.value("format", std::string()) != "flawforge-diffusion") {
    throw Error(
        "not a diffusion generator model (format '" + meta.value("format", std::string()) + "')",
        meta_path.string(), "give the folder flawforge train-generator -o wrote");
  }
  const int version = meta.value("version", 0);
  if (version != kGeneratorFormatVersion) {
    throw Error("model folder of format version " + std::to_string(version) +
                    "; this flawforge reads version " + std::to_string(kGeneratorFormatVersion),
                meta_path.string(), "train the model again with this flawforge's train-generator");
  }
  auto impl = std::make_unique<Impl>();
  impl->dir = model_dir;
  try {
    impl->types = meta.at("types").get<std::vector<std::string>>();
    impl->crop = meta.at("crop").get<int>();
    impl->grow_px = meta.at("grow_px").get<int>();
    const diffusion::UNetSpec spec = diffusion::UNetSpec::FromJson(meta.at("unet"));
    if (spec.num_types != static_cast<int>(impl->types.size()) ||
        (spec.channels != 1 && spec.channels != 3)) {
      throw Error("generator.json's unet does not match its types or channels", meta_path.string(),
                  "train the model again with flawforge train-generator");
    }
    impl->unet = diffusion::UNet(spec);
    impl->critic = diffusion::Critic(spec.channels, spec.num_types);
  } catch (const json::exception& e) {
    throw Error(std::string("generator.json lacks a field: ") + e.what(), meta_path.string(),
                "train the model again with flawforge train-generator");
  }
  const fs::path weights = dir / "weights.pt";
  const std::string bytes = ReadFile(weights);
  impl->hash = Sha256Hex(bytes).substr(0, 16);
  if (meta.value("weights_sha256", std::string()) != Sha256Hex(bytes)) {
    throw Error("weights.pt is not the file generator.json was written with (its hash differs)",
                weights.string(), "train the model again, or restore the folder as it was written");
  }
  try {
    torch::serialize::InputArchive ar;
    ar.load_from(weights.string());
    impl->unet->load(ar);
    torch::serialize::InputArchive car;
    car.load_from((dir / "critic.pt").string());
    impl->critic->load(car);
  } catch (const c10::Error& e) {
    throw Error(std::string("the weights do not fit generator.json: ") + e.what_without_backtrace(),
                model_dir, "train the model again with flawforge train-generator");
  }
  impl->unet->eval();
  impl->critic->eval();
  const fs::path masks_json = dir / "masks.json";
  if (fs::exists(masks_json, ec)) {
    const json list = ReadJson(masks_json);  // kept alive: the loop reads into it
    for (const json& m : list.at("masks")) {
      TrainingMask t;
      t.type = m.at("type").get<std::string>();
      t.source = m.at("source").get<std::string>();
      t.mask = dataset::ReadBinaryMask((dir / m.at("file").get<std::string>()).string());
      t.image_size =
          cv::Size(m.at("image_size").at(0).get<int>(), m.at("image_size").at(1).get<int>());
      t.left = m.at("left").get<bool>();
      t.right = m.at("right").get<bool>();
      t.top = m.at("top").get<bool>();
      t.bottom = m.at("bottom").get<bool>();
      impl->masks.push_back(std::move(t));
    }
  }
  // One thread per sample: the generator runs samples in parallel, and a
  // sample computed on one thread is the same whatever the thread count.
  torch::set_num_threads(1);
  return std::shared_ptr<const DiffusionModel>(new DiffusionModel(std::move(impl)));
}

const std::string& DiffusionModel::dir() const { return impl_->dir; }
const std::vector<std::string>& DiffusionModel::types() const { return impl_->types; }
int DiffusionModel::channels() const { return impl_->unet->spec.channels; }
int DiffusionModel::crop() const { return impl_->crop; }
int DiffusionModel::grow_px() const { return impl_->grow_px; }
int DiffusionModel::size_multiple() const { return impl_->unet->spec.size_multiple(); }
const std::string& DiffusionModel::hash() const { return impl_->hash; }
const std::vector<TrainingMask>& DiffusionModel::training_masks() const { return impl_->masks; }

int DiffusionModel::TypeIndex(const std::string& type) const {
  const auto it = std::find(impl_->types.begin(), impl_->types.end(), type);
  return it == impl_->types.end() ? -1 : static_cast<int>(it - impl_->types.begin());
}

cv::Mat DiffusionModel::Inpaint(const cv::Mat& window, const cv::Mat& mask, int type,
                                const SamplerOptions& o, const Rng& rng) const {
  FF_CHECK(window.depth() == CV_32F && window.channels() == channels());
  FF_CHECK(mask.type() == CV_8UC1 && mask.size() == window.size());
  FF_CHECK(type >= 0 && type < static_cast<int>(impl_->types.size()) && o.steps >= 1);
  c10::InferenceMode inference;
  const int m = size_multiple();
  const torch::Tensor known = ToTensor(PadToMultiple(window, m, cv::BORDER_REFLECT_101));
  const torch::Tensor mk = MaskTensor(PadToMultiple(mask, m, cv::BORDER_CONSTANT));
  Rng noise = rng;
  const torch::Tensor x0 = diffusion::Sample(*impl_->unet, known, mk, type + 1, o, noise);
  // Back to [0, 1] HWC; only masked pixels are taken from it.
  const torch::Tensor out = ((x0[0] + 1.0) * 0.5).clamp(0.0, 1.0).permute({1, 2, 0}).contiguous();
  const int padded_w = static_cast<int>(out.size(1));
  cv::Mat result = window.clone();
  const float* src = out.data_ptr<float>();
  const int c = window.channels();
  for (int y = 0; y < window.rows; ++y) {
    const uint8_t* mrow = mask.ptr<uint8_t>(y);
    float* dst = result.ptr<float>(y);
    const float* srow = src + static_cast<int64_t>(y) * padded_w * c;
    for (int xx = 0; xx < window.cols; ++xx) {
      if (mrow[xx] <= 127) continue;
      for (int ch = 0; ch < c; ++ch) dst[xx * c + ch] = srow[xx * c + ch];
    }
  }
  return result;
}

double DiffusionModel::Score(const cv::Mat& window, const cv::Mat& mask, int type) const {
  FF_CHECK(window.depth() == CV_32F && window.channels() == channels());
  FF_CHECK(mask.type() == CV_8UC1 && mask.size() == window.size());
  FF_CHECK(type >= 0 && type < static_cast<int>(impl_->types.size()));
  c10::InferenceMode inference;
  const torch::Tensor x = ToTensor(window);
  const torch::Tensor mk = MaskTensor(mask);
  const torch::Tensor logits = impl_->critic->forward(x, mk);
  return torch::sigmoid(logits[0][type]).item<double>();
}

}  // namespace flawforge::learn
