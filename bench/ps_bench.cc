// Throughput of flawforge's photometric-stereo core, in memory, on 2 threads:
//  - the least-squares normal solve (ps::Solve, solver "lambertian": normals,
//    albedo, residual, confidence) at 1024^2 x 8 lights and 2048^2 x 96 lights,
//    on float32 images (case solve) and on 16-bit codes with a scale (case
//    solve16: 16-bit PNGs or a 16-bit sensor, read without a float copy);
//  - height from gradients (ps::IntegratePoisson, ps::IntegrateFrankotChellappa)
//    at 1024^2.
// The same synthetic data as bench/ps_numpy.py. Prints one line per case:
//
//   flawforge case=solve size=1024 lights=8 threads=2 median_ms=... mpix_per_s=...
//   flawforge case=poisson size=1024 threads=2 median_ms=... mpix_per_s=...
//
// Usage: ps_bench [reps]   (bench/compare_ps.sh runs it beside numpy / scipy;
// FF_PS_STREAM=0 turns SolverOptions::stream_outputs off)
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <numbers>
#include <opencv2/core/utility.hpp>
#include <string>
#include <vector>

#include "flawforge/ps/integrate.h"
#include "flawforge/ps/solver.h"
#include "flawforge/util/huge_pages.h"

namespace {

namespace ps = flawforge::ps;
constexpr int kThreads = 2;

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Median seconds of `reps` runs of `body`, after one warm-up run.
double TimeMedian(int reps, const std::function<void()>& body) {
  std::vector<double> s;
  for (int rep = -1; rep < reps; ++rep) {
    const auto t0 = std::chrono::steady_clock::now();
    body();
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (rep >= 0) s.push_back(dt);
  }
  return Median(s);
}

// Light k of m: a spiral over elevations 30..80 degrees (as bench/ps_numpy.py).
cv::Vec3d Light(int k, int m) {
  const double el = (30.0 + 50.0 * (k + 0.5) / m) * std::numbers::pi / 180.0;
  const double az = 2.0 * std::numbers::pi * k * 0.618034;
  return {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
}

// The normal of a wavy surface at pixel (r, c) of an n x n image.
cv::Vec3f Normal(int r, int c, int n) {
  const double u = 2.0 * std::numbers::pi * 3.0 * c / n, v = 2.0 * std::numbers::pi * 2.0 * r / n;
  const double gx = 0.3 * std::cos(u), gy = 0.3 * std::cos(v);
  const double len = std::sqrt(gx * gx + gy * gy + 1.0);
  return {static_cast<float>(-gx / len), static_cast<float>(-gy / len),
          static_cast<float>(1.0 / len)};
}

// codes: 16-bit images (round(60000 x value), image_scale 1 / 60000), else float32.
void BenchSolve(int n, int m, int reps, bool codes) {
  ps::Capture capture;
  constexpr double kFullScale = 60000.0;
  if (codes) capture.image_scale = 1.0 / kFullScale;
  cv::Mat normal(n, n, CV_32FC3);
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < n; ++c) normal.at<cv::Vec3f>(r, c) = Normal(r, c, n);
  }
  for (int k = 0; k < m; ++k) {
    const cv::Vec3d l = Light(k, m);
    // On huge pages, like numpy's arrays, so that both sides read the same kind of memory.
    cv::Mat img = flawforge::MakeHugePageMat(n, n, codes ? CV_16UC1 : CV_32FC1);
    for (int r = 0; r < n; ++r) {
      const cv::Vec3f* nr = normal.ptr<cv::Vec3f>(r);
      for (int c = 0; c < n; ++c) {
        const float v =
            std::max(0.0f, static_cast<float>(nr[c][0] * l[0] + nr[c][1] * l[1] + nr[c][2] * l[2]));
        if (codes) {
          img.ptr<uint16_t>(r)[c] = static_cast<uint16_t>(std::lround(v * kFullScale));
        } else {
          img.ptr<float>(r)[c] = v;
        }
      }
    }
    capture.images.push_back(img);
    capture.light_directions.push_back(l);
    capture.light_intensities.emplace_back(1.0, 1.0, 1.0);
  }
  ps::SolverOptions options;
  options.threads = kThreads;
  // FF_PS_STREAM=0: plain stores for the outputs, to compare with the streamed ones.
  const char* stream = std::getenv("FF_PS_STREAM");
  options.stream_outputs = stream == nullptr || std::string(stream) != "0";
  double checksum = 0.0;
  const double s = TimeMedian(reps, [&] {
    const ps::SolverResult res = ps::Solve(capture, options);
    checksum += res.normal.at<cv::Vec3f>(n / 3, n / 5)[2];
  });
  std::fprintf(stderr, "checksum %.6f\n", checksum);
  std::printf(
      "flawforge case=%s size=%d lights=%d threads=%d median_ms=%.2f mpix_per_s=%.1f reps=%d\n",
      codes ? "solve16" : "solve", n, m, kThreads, s * 1e3, n * static_cast<double>(n) / s * 1e-6,
      reps);
}

void BenchIntegrate(int n, int reps) {
  cv::Mat g = flawforge::MakeHugePageMat(n, n, CV_32FC2);
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < n; ++c) {
      const cv::Vec3f nv = Normal(r, c, n);
      g.at<cv::Vec2f>(r, c) = cv::Vec2f(-nv[0] / nv[2], nv[1] / nv[2]);
    }
  }
  cv::setNumThreads(kThreads);
  for (const char* method : {"poisson", "frankot_chellappa"}) {
    const bool poisson = method[0] == 'p';
    double checksum = 0.0;
    const double s = TimeMedian(reps, [&] {
      const cv::Mat z = poisson ? ps::IntegratePoisson(g) : ps::IntegrateFrankotChellappa(g);
      checksum += z.at<float>(n / 3, n / 5);
    });
    std::fprintf(stderr, "checksum %.6f\n", checksum);
    std::printf("flawforge case=%s size=%d threads=%d median_ms=%.2f mpix_per_s=%.1f reps=%d\n",
                method, n, kThreads, s * 1e3, n * static_cast<double>(n) / s * 1e-6, reps);
  }
}

}  // namespace

int main(int argc, char** argv) {
  const int reps = argc > 1 ? std::max(1, std::atoi(argv[1])) : 11;
  for (bool codes : {false, true}) {
    BenchSolve(1024, 8, reps, codes);
    BenchSolve(2048, 96, std::max(3, reps / 2), codes);
  }
  BenchIntegrate(1024, reps);
  return 0;
}
