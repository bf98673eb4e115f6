// Per-sample cost of making one sample in memory, as flawforge.Recipe.sample
// does in C++ (generate, describe, encode, union mask), one thread: the peer
// of bench/python_overhead.sh's Python loop over the same recipe. Prints the
// median over repetitions of the mean time per sample.
//
//   sample_bench RECIPE [samples_per_rep=20] [reps=5]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <opencv2/core/utility.hpp>
#include <vector>

#include "flawforge/pipeline/generate.h"
#include "flawforge/recipe/recipe.h"
#include "flawforge/util/error.h"

int main(int argc, char** argv) {
  using namespace flawforge;
  if (argc < 2) {
    std::fprintf(stderr, "usage: sample_bench RECIPE [samples_per_rep] [reps]\n");
    return 2;
  }
  const int samples = argc > 2 ? std::atoi(argv[2]) : 20;
  const int reps = argc > 3 ? std::atoi(argv[3]) : 5;
  try {
    const pipeline::Plan plan = pipeline::BuildPlan(recipe::LoadRecipe(argv[1]));
    cv::setNumThreads(1);
    auto one = [&](int64_t i) {
      const dataset::Sample s = plan.generator->Generate(i % plan.recipe.count);
      const dataset::SampleRecord r = pipeline::DescribeSample(plan, s);
      const cv::Mat fixed = image::ToFixed(s.image, s.bit_depth, s.encoding);
      const cv::Mat mask = dataset::UnionMask(s);
      return r.patches.size() + static_cast<size_t>(fixed.rows + mask.rows);
    };
    size_t sink = one(0);
    std::vector<double> ms;
    for (int r = 0; r < reps; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      for (int k = 0; k < samples; ++k) sink += one(static_cast<int64_t>(r) * samples + k);
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      ms.push_back(1e3 * s / samples);
    }
    std::sort(ms.begin(), ms.end());
    std::printf("C++ sample: median %.3f ms/sample (%d reps x %d; min %.3f, max %.3f) [%zu]\n",
                ms[ms.size() / 2], reps, samples, ms.front(), ms.back(), sink % 10);
  } catch (const Error& e) {
    std::fprintf(stderr, "%s\n", e.Format().c_str());
    return 2;
  }
  return 0;
}
