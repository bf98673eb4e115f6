// Throughput of flawforge's DRAEM baseline (baselines::DraemAugment), in memory:
// a fixed base image and a fixed, preloaded list of anomaly textures, the same
// work as bench/draem_numpy.py. Prints the median images/s over repetitions
// at 256^2 and 512^2 on 1 and 2 threads, one line per case:
//
//   flawforge size=256 threads=1 median_images_per_s=... reps=...
//
// Usage: draem_bench [reps]   (bench/compare_draem.sh runs it beside numpy)
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "flawforge/image/io.h"
#include "flawforge/routes/baselines/draem.h"
#include "flawforge/util/thread_pool.h"

namespace {

using flawforge::Rng;
using flawforge::Stream;
namespace baselines = flawforge::baselines;

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Runs `images` DRAEM samples per repetition and returns the median images/s.
double Run(const cv::Mat& base, const std::vector<cv::Mat>& textures,
           const baselines::DraemOptions& options, int threads, int images, int reps) {
  flawforge::ThreadPool pool(threads);
  std::vector<double> rates;
  // Checksum of the outputs, printed so that no work can be optimised away.
  double checksum = 0;
  for (int rep = -1; rep < reps; ++rep) {  // rep -1 warms caches and buffers
    std::vector<double> sums(static_cast<size_t>(images));
    const auto t0 = std::chrono::steady_clock::now();
    flawforge::ParallelFor(pool, 0, images, [&](int64_t i) {
      thread_local baselines::DraemScratch scratch;
      const Rng rng(42, static_cast<uint64_t>(i), Stream::kBaseline);
      const baselines::DraemResult r = baselines::DraemAugment(
          base, textures[static_cast<size_t>(i) % textures.size()], options, rng, {}, &scratch);
      sums[static_cast<size_t>(i)] = r.image.at<cv::Vec3f>(7, 7)[0] + r.components.size();
    });
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    for (const double v : sums) checksum += v;
    if (rep >= 0) rates.push_back(images / s);
  }
  std::fprintf(stderr, "checksum %.3f\n", checksum);
  return Median(rates);
}

}  // namespace

int main(int argc, char** argv) {
  const int reps = argc > 1 ? std::max(1, std::atoi(argv[1])) : 11;
  // flawforge parallelises over samples; OpenCV's own thread pool inside each
  // call would only oversubscribe the cores (and make "1 thread" a lie).
  cv::setNumThreads(1);
  baselines::DraemOptions options;  // DRAEM defaults, anomaly in every sample
  for (const int size : {256, 512}) {
    const cv::Size image_size(size, size);
    // Fixed inputs, made once: a colour base image and 8 textures of 320^2
    // (DTD-like sizes, so every sample resizes its texture as DRAEM does).
    const cv::Mat base = flawforge::image::ToLinear(
        baselines::DraemProceduralTexture(image_size, 3, Rng(1, 0, Stream::kUser)),
        flawforge::image::ColorSpace::kSrgb);
    std::vector<cv::Mat> textures;
    for (int k = 0; k < 8; ++k) {
      textures.push_back(baselines::DraemProceduralTexture(
          {320, 320}, 3, Rng(2, static_cast<uint64_t>(k), Stream::kUser)));
    }
    const int images = size == 256 ? 400 : 120;
    for (const int threads : {1, 2}) {
      const double rate = Run(base, textures, options, threads, images, reps);
      std::printf("flawforge size=%d threads=%d median_images_per_s=%.1f reps=%d\n", size, threads,
                  rate, reps);
      std::fflush(stdout);
    }
  }
  return 0;
}
