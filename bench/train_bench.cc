// Judge classifier throughput (learn/models.h): training (forward, backward,
// AdamW step) and inference images/s of MobileNetV2 on random batches, as
// the paper's setting (200x200 patches, batch 32, 2 classes) and the fast
// preset (128 px, width 0.5), with channels-last batches and, for inference,
// batch norm folded into the convolutions, as flawforge trains and scores.
// bench/compare_train.sh runs it beside the
// PyTorch peer bench/train_torch.py. Prints medians over repetitions, and the
// median milliseconds of each phase of a training step.
//
//   train_bench [threads=2] [reps=5] [steps=3]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "flawforge/learn/models.h"

namespace {

using flawforge::learn::ClassifierNet;
using flawforge::learn::MakeClassifier;
using flawforge::learn::ModelSpec;

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

void Run(const char* name, double width, int size, int batch, int reps, int steps) {
  ModelSpec spec;
  spec.width = width;
  torch::manual_seed(0);
  ClassifierNet net = MakeClassifier(spec);
  torch::optim::AdamW opt(net->parameters(), torch::optim::AdamWOptions(1e-3).weight_decay(1e-4));
  // As learn/train.cc: channels-last batches, and for inference batch norm folded into the
  // convolutions under InferenceMode (the same outputs to float rounding).
  const torch::Tensor x =
      torch::randn({batch, 3, size, size}).contiguous(torch::MemoryFormat::ChannelsLast);
  const torch::Tensor y = torch::randint(0, 2, {batch}, torch::kLong);
  // Seconds of each phase of one step: zero_grad, forward (with the loss), backward, AdamW step.
  using Clock = std::chrono::steady_clock;
  std::vector<double> phase[4];
  auto train_step = [&] {
    const auto t0 = Clock::now();
    opt.zero_grad();
    const auto t1 = Clock::now();
    torch::Tensor loss = torch::nn::functional::cross_entropy(net->forward(x), y);
    const auto t2 = Clock::now();
    loss.backward();
    const auto t3 = Clock::now();
    opt.step();
    const auto t4 = Clock::now();
    const Clock::time_point t[] = {t0, t1, t2, t3, t4};
    for (int k = 0; k < 4; ++k)
      phase[k].push_back(std::chrono::duration<double>(t[k + 1] - t[k]).count());
  };
  net->train();
  train_step();  // warm-up
  for (auto& p : phase) p.clear();
  std::vector<double> train_rates, infer_rates;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = Clock::now();
    for (int s = 0; s < steps; ++s) train_step();
    const double sec = std::chrono::duration<double>(Clock::now() - t0).count();
    train_rates.push_back(steps * batch / sec);
  }
  net->eval();
  {
    c10::InferenceMode inference;
    const flawforge::learn::FoldedBatchNorm folded(*net);
    net->forward(x);  // warm-up
    for (int r = 0; r < reps; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      for (int s = 0; s < steps; ++s) net->forward(x);
      const double sec =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      infer_rates.push_back(steps * batch / sec);
    }
  }
  std::printf("%-28s train %8.1f img/s   inference %8.1f img/s\n", name, Median(train_rates),
              Median(infer_rates));
  std::printf("%-28s step ms: zero_grad %.1f  forward %.1f  backward %.1f  optimizer %.1f\n", "",
              1e3 * Median(phase[0]), 1e3 * Median(phase[1]), 1e3 * Median(phase[2]),
              1e3 * Median(phase[3]));
}

}  // namespace

int main(int argc, char** argv) {
  const int threads = argc > 1 ? std::atoi(argv[1]) : 2;
  const int reps = argc > 2 ? std::atoi(argv[2]) : 5;
  const int steps = argc > 3 ? std::atoi(argv[3]) : 3;
  torch::set_num_threads(threads);
  std::printf("flawforge (libtorch C++), %d thread(s), batch 32, median of %d x %d steps\n",
              threads, reps, steps);
  Run("mobilenet_v2 w1.0 200px", 1.0, 200, 32, reps, steps);
  Run("fast preset w0.5 128px", 0.5, 128, 32, reps, steps);
  return 0;
}
