// Route-1 throughput: samples per second of the `surface` generator at
// 512 x 512 with three corrosion defects, shaded, in memory (no disk), on 1
// and 2 threads. Prints the median of several repetitions.
//
//   route1_bench [samples_per_rep=24] [reps=5]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <vector>

#include "flawforge/photo/route.h"
#include "flawforge/util/thread_pool.h"

namespace {

constexpr const char* kRecipe = R"(
input:
  builtin: {finish: brushed, width: 512, height: 512, color: true}
  pixel_size_um: 40
surface:
  lights: [{azimuth_deg: 30, elevation_deg: 25, intensity: 1.0}]
  shadows: true
  defects:
    - type: corrosion
      count: 3
      tint: {}
)";

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  using namespace flawforge;
  const int samples = argc > 1 ? std::atoi(argv[1]) : 24;
  const int reps = argc > 2 ? std::atoi(argv[2]) : 5;
  const recipe::Dict root = recipe::Dict::Parse(kRecipe, "<route1_bench>");
  dataset::GeneratorContext ctx;
  ctx.seed = 1;
  const auto generator = photo::MakePhotoGenerator("surface", root.Child("surface"), ctx,
                                                   photo::InputFromRecipe(root, "", ctx.seed));
  root.ReportUnused();

  std::printf("route-1 surface generator, 512x512, 3 corrosion defects, shading + shadows\n");
  for (const int threads : {1, 2}) {
    ThreadPool pool(threads);
    // Warm-up: first-touch allocations and OpenCV's lazy initialisation.
    ParallelFor(pool, 0, 2 * threads, [&](int64_t i) { generator->Generate(i); });
    std::vector<double> rates;
    for (int r = 0; r < reps; ++r) {
      const int64_t first = static_cast<int64_t>(r) * samples;
      const auto t0 = std::chrono::steady_clock::now();
      ParallelFor(pool, first, first + samples, [&](int64_t i) { generator->Generate(i); });
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      rates.push_back(samples / s);
    }
    std::printf("threads=%d  median %.1f samples/s  (%d reps x %d samples; min %.1f, max %.1f)\n",
                threads, Median(rates), reps, samples,
                *std::min_element(rates.begin(), rates.end()),
                *std::max_element(rates.begin(), rates.end()));
  }
  return 0;
}
