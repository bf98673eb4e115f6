// The POD fit (metrics/pod.h) on simulated hit/miss data: median
// milliseconds per fit with the bootstrap-calibrated bound and with the
// chi-square bound, at several numbers of points.
// Usage: pod_bench [reps=9]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "flawforge/metrics/pod.h"
#include "flawforge/util/rng.h"

namespace {

using flawforge::metrics::HitMiss;

std::vector<HitMiss> Simulate(int n, uint64_t seed) {
  flawforge::Rng rng(seed, 0, flawforge::Stream::kUser);
  std::vector<HitMiss> data(static_cast<size_t>(n));
  for (auto& h : data) {
    h.size = std::exp(rng.Uniform(std::log(4.0), std::log(100.0)));
    const double u = (std::log(h.size) - std::log(20.0)) / 0.4;
    h.hit = rng.Uniform() < 1.0 / (1.0 + std::exp(-u));
  }
  return data;
}

}  // namespace

int main(int argc, char** argv) {
  const int reps = argc > 1 ? std::atoi(argv[1]) : 9;
  std::printf("%-8s %-14s %12s\n", "points", "bound", "ms per fit");
  for (const int n : {60, 100, 300, 1000}) {
    const auto data = Simulate(n, 5);
    for (const char* bound : {"lr_bootstrap", "lr"}) {
      flawforge::metrics::PodOptions o;
      o.bound = bound;
      std::vector<double> ms;
      for (int r = 0; r < reps; ++r) {
        const auto t0 = std::chrono::steady_clock::now();
        const auto fit = flawforge::metrics::FitPod(data, o);
        ms.push_back(
            std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0)
                .count());
        if (!fit.ok()) return 1;
      }
      std::nth_element(ms.begin(), ms.begin() + reps / 2, ms.end());
      std::printf("%-8d %-14s %12.2f\n", n, bound, ms[static_cast<size_t>(reps / 2)]);
    }
  }
  return 0;
}
