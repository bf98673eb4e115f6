// Route 3's diffusion model (learn/diffusion_net.h): training steps/s
// (forward, the mask-weighted x0 loss, backward, AdamW, the weights' moving
// average) and sampling images/s (25 DDIM steps under a mask) at 128 x 128,
// grey, the cpu preset's UNet (32 channels, levels x1 x2 x4), as
// flawforge's train-generator and diffusion generator run them.
// bench/compare_diffusion.sh runs it beside the same UNet in PyTorch
// (bench/diffusion_torch.py). Prints medians over repetitions.
//
//   diffusion_bench [threads=2] [reps=5] [steps=5] [batch=8] [size=128]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "flawforge/learn/diffusion_net.h"
#include "flawforge/util/huge_pages.h"
#include "flawforge/util/rng.h"

namespace {

using namespace flawforge::learn;

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  const int threads = argc > 1 ? std::atoi(argv[1]) : 2;
  const int reps = argc > 2 ? std::atoi(argv[2]) : 5;
  const int steps = argc > 3 ? std::atoi(argv[3]) : 5;
  const int batch = argc > 4 ? std::atoi(argv[4]) : 8;
  const int size = argc > 5 ? std::atoi(argv[5]) : 128;
  // As the flawforge executable runs (util/huge_pages.h); FF_MALLOC=default leaves glibc's
  // defaults.
  const char* malloc_mode = std::getenv("FF_MALLOC");
  if (malloc_mode == nullptr || std::string(malloc_mode) != "default") {
    flawforge::KeepFreedMemoryForReuse();
  }
  torch::set_num_threads(threads);
  torch::manual_seed(0);
  diffusion::UNetSpec spec;
  spec.channels = 1;
  spec.num_types = 5;
  diffusion::UNet net(spec), ema(spec);
  torch::optim::AdamW opt(net->parameters(), torch::optim::AdamWOptions(5e-4).weight_decay(0.0));
  const torch::Tensor x0 = torch::rand({batch, 1, size, size}) * 2 - 1;
  const torch::Tensor mask = (torch::rand({batch, 1, size, size}) > 0.7).to(torch::kFloat32);
  const torch::Tensor t = torch::rand({batch});
  const torch::Tensor type = torch::randint(0, 6, {batch}, torch::kInt64);
  const torch::Tensor eps = torch::randn({batch, 1, size, size});
  const torch::Tensor ab = torch::rand({batch, 1, 1, 1});
  using Clock = std::chrono::steady_clock;
  // Seconds of each phase: forward with the loss, backward, AdamW, moving average.
  std::vector<double> phase[4];
  auto step = [&] {
    const auto t0 = Clock::now();
    const torch::Tensor x_t = mask * (ab.sqrt() * x0 + (1.0 - ab).sqrt() * eps) + (1.0 - mask) * x0;
    const torch::Tensor pred = net->forward(x_t, mask, t, type);
    const torch::Tensor w = mask + 0.05 * (1.0 - mask);
    const torch::Tensor loss = (w * (pred - x0).pow(2)).sum() / w.sum();
    const auto t1 = Clock::now();
    opt.zero_grad();
    loss.backward();
    const auto t2 = Clock::now();
    opt.step();
    const auto t3 = Clock::now();
    {
      torch::NoGradGuard no_grad;
      auto src = net->parameters();
      auto dst = ema->parameters();
      for (size_t i = 0; i < src.size(); ++i) dst[i].mul_(0.999).add_(src[i], 0.001);
    }
    const auto t4 = Clock::now();
    const Clock::time_point at[] = {t0, t1, t2, t3, t4};
    for (int k = 0; k < 4; ++k)
      phase[k].push_back(std::chrono::duration<double>(at[k + 1] - at[k]).count());
    return loss.item<double>();
  };
  net->train();
  step();  // warm-up
  for (auto& p : phase) p.clear();
  std::vector<double> train_rate;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = Clock::now();
    for (int s = 0; s < steps; ++s) step();
    train_rate.push_back(steps / std::chrono::duration<double>(Clock::now() - t0).count());
  }
  std::printf("train %dpx batch %d threads %d: %.3f steps/s\n", size, batch, threads,
              Median(train_rate));
  std::printf("  phases ms: forward %.1f, backward %.1f, adamw %.1f, average %.1f\n",
              1e3 * Median(phase[0]), 1e3 * Median(phase[1]), 1e3 * Median(phase[2]),
              1e3 * Median(phase[3]));

  ema->eval();
  const torch::Tensor known = torch::rand({1, 1, size, size}) * 2 - 1;
  torch::Tensor mk = torch::zeros({1, 1, size, size});
  mk.slice(2, size / 4, 3 * size / 4).slice(3, size / 4, 3 * size / 4).fill_(1.0f);
  SamplerOptions so;
  so.steps = 25;
  std::vector<double> sample_rate;
  c10::InferenceMode inference;
  for (int r = 0; r <= reps; ++r) {
    flawforge::Rng rng(0, static_cast<uint64_t>(r), 1000);
    const auto t0 = Clock::now();
    const torch::Tensor out = diffusion::Sample(*ema, known, mk, 1, so, rng);
    if (r > 0)
      sample_rate.push_back(1.0 / std::chrono::duration<double>(Clock::now() - t0).count());
  }
  std::printf("sample %dpx %d DDIM steps threads %d: %.3f images/s\n", size, so.steps, threads,
              Median(sample_rate));
  return 0;
}
