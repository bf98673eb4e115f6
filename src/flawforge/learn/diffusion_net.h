// The networks of route 3's diffusion model (learn/diffusion.h), internal to
// learn/: the inpainting UNet, the critic, and the noise schedule. Includes
// libtorch.
#pragma once

#include <torch/torch.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <vector>

#include "flawforge/learn/diffusion.h"
#include "flawforge/util/rng.h"

namespace flawforge::learn::diffusion {

// The shape of the UNet (generator.json's "unet").
struct UNetSpec {
  int channels = 1;
  int base = 32;
  std::vector<int> mults = {1, 2, 4};
  // Embeddings: 0 = surface (stage 1), 1..num_types = the defect types.
  int num_types = 1;
  int size_multiple() const { return 1 << (static_cast<int>(mults.size()) - 1); }
  nlohmann::json ToJson() const;
  static UNetSpec FromJson(const nlohmann::json& j);
};

// GroupNorm, SiLU, 3x3 convolution, plus the embedding (a per-channel
// shift), then again, added to the input (through a 1x1 projection when the
// channels change).
struct ResBlockImpl : torch::nn::Module {
  ResBlockImpl(int in, int out, int emb);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& emb);
  torch::nn::GroupNorm norm1{nullptr}, norm2{nullptr};
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, skip{nullptr};
  torch::nn::Linear emb_proj{nullptr};
};
TORCH_MODULE(ResBlock);

// x0-predicting UNet: input (x_t, mask), noise level t in [0, 1], type index;
// output the clean window. Levels of one ResBlock each, strided 3x3
// convolutions down, nearest-neighbour 2x + 3x3 convolution up, two ResBlocks
// at the bottom.
struct UNetImpl : torch::nn::Module {
  explicit UNetImpl(const UNetSpec& spec);
  // x_t: [N, C, H, W]; mask: [N, 1, H, W] in {0, 1}; t: [N] float; type: [N] int64.
  // H and W are multiples of spec.size_multiple().
  torch::Tensor forward(const torch::Tensor& x_t, const torch::Tensor& mask, const torch::Tensor& t,
                        const torch::Tensor& type);
  UNetSpec spec;
  torch::nn::Sequential time_mlp{nullptr};
  torch::nn::Embedding type_embedding{nullptr};
  torch::nn::Conv2d conv_in{nullptr}, conv_out{nullptr};
  torch::nn::GroupNorm norm_out{nullptr};
  std::vector<ResBlock> down, up;
  std::vector<torch::nn::Conv2d> downsample, upsample;
  ResBlock mid1{nullptr}, mid2{nullptr};
};
TORCH_MODULE(UNet);

// The critic: four strided convolutions over (window, mask), the mean and the
// maximum of the last map over the mask's cells, and one logit per type:
// "a real defect of this type under the mask" against "good surface".
struct CriticImpl : torch::nn::Module {
  CriticImpl(int channels, int num_types);
  // [N, num_types] logits.
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& mask);
  torch::nn::Sequential features{nullptr};
  torch::nn::Linear head{nullptr};
};
TORCH_MODULE(Critic);

// The cosine schedule (Nichol and Dhariwal 2021): the share of signal left at
// noise level t in [0, 1], clamped away from 0 and 1.
inline double AlphaBar(double t) {
  constexpr double kS = 0.008, kPi = 3.14159265358979323846;
  const double f = std::cos((t + kS) / (1.0 + kS) * kPi / 2.0);
  const double f0 = std::cos(kS / (1.0 + kS) * kPi / 2.0);
  const double a = (f * f) / (f0 * f0);
  return std::clamp(a, 1e-5, 1.0 - 1e-6);
}

// Sinusoidal embedding of t * 1000, [N, dim].
torch::Tensor TimeEmbedding(const torch::Tensor& t, int dim);

// Standard normal draws from `rng` (not torch's generator, so that a sample
// is a function of its own key), shaped as `like`, on the CPU.
torch::Tensor Normals(const torch::Tensor& like, Rng& rng);

// DDIM from pure noise under `mask` ([N, 1, H, W] in {0, 1}) to the clean
// window, the pixels outside the mask held at `known` ([N, C, H, W] in
// [-1, 1]) at every step; `embedding` is the type's index in the UNet's
// embedding (0 = surface, 1..K = the types). Returns the last x0 prediction.
torch::Tensor Sample(UNetImpl& net, const torch::Tensor& known, const torch::Tensor& mask,
                     int64_t embedding, const SamplerOptions& options, Rng& noise);

}  // namespace flawforge::learn::diffusion
