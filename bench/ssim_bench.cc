// SSIM speed: flawforge's fused separable SSIM (metrics/ssim.h) beside the
// common OpenCV recipe (five cv::GaussianBlur calls on float images, 11 x 11,
// sigma 1.5, then the SSIM formula with whole-image operations), both on 2
// threads; `opencv` keeps its intermediate images between calls (no
// allocation), `opencv_naive` is the tutorial code allocating them each call, on the same float
// grey images at 1024^2 and 4096^2. Both means are over the interior skimage keeps (5 pixels
// cropped per side). Prints one line per size:
//
//   size=1024 threads=2 flawforge_ms=... opencv_ms=... opencv_naive_ms=... ratio=... ssim_...=...
//
// Usage: ssim_bench [reps] [dump_dir]   dump_dir: also write the images as raw
// float32 (a_SIZE.f32, b_SIZE.f32) for bench/ssim_skimage.py
// (bench/compare_ssim.sh runs all of it side by side).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "flawforge/metrics/ssim.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/thread_pool.h"

namespace {

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// A textured image in [0, 1] and a noisy, slightly blurred copy.
void MakePair(int size, cv::Mat* a, cv::Mat* b) {
  *a = cv::Mat(size, size, CV_32FC1);
  flawforge::Rng rng(7, static_cast<uint64_t>(size), flawforge::Stream::kUser);
  for (int r = 0; r < size; ++r) {
    float* p = a->ptr<float>(r);
    for (int c = 0; c < size; ++c) {
      p[c] = 0.5f + 0.25f * static_cast<float>(std::sin(0.05 * c) * std::cos(0.031 * r)) +
             0.2f * (rng.UniformF() - 0.5f);
    }
  }
  cv::GaussianBlur(*a, *b, cv::Size(3, 3), 0.8);
  for (int r = 0; r < size; ++r) {
    float* p = b->ptr<float>(r);
    for (int c = 0; c < size; ++c) {
      p[c] = std::clamp(p[c] + 0.05f * static_cast<float>(rng.Normal()), 0.0f, 1.0f);
    }
  }
}

// The usual OpenCV SSIM recipe (as in OpenCV's video-input PSNR/SSIM tutorial).
double OpenCvSsim(const cv::Mat& i1, const cv::Mat& i2, double data_range) {
  const double c1 = (0.01 * data_range) * (0.01 * data_range);
  const double c2 = (0.03 * data_range) * (0.03 * data_range);
  const cv::Size win(11, 11);
  cv::Mat mu1, mu2, s11, s22, s12;
  cv::GaussianBlur(i1, mu1, win, 1.5);
  cv::GaussianBlur(i2, mu2, win, 1.5);
  cv::GaussianBlur(i1.mul(i1), s11, win, 1.5);
  cv::GaussianBlur(i2.mul(i2), s22, win, 1.5);
  cv::GaussianBlur(i1.mul(i2), s12, win, 1.5);
  const cv::Mat mu1_2 = mu1.mul(mu1), mu2_2 = mu2.mul(mu2), mu1_mu2 = mu1.mul(mu2);
  s11 -= mu1_2;
  s22 -= mu2_2;
  s12 -= mu1_mu2;
  cv::Mat t1 = 2 * mu1_mu2 + c1, t2 = 2 * s12 + c2;
  const cv::Mat t3 = t1.mul(t2);
  t1 = mu1_2 + mu2_2 + c1;
  t2 = s11 + s22 + c2;
  cv::Mat map;
  cv::divide(t3, t1.mul(t2), map);
  const cv::Rect interior(5, 5, map.cols - 10, map.rows - 10);
  return cv::mean(map(interior))[0];
}

// The same recipe with every intermediate image kept from call to call (no
// allocation after the first call): OpenCV at its best.
struct OpenCvWorkspace {
  cv::Mat mu1, mu2, s11, s22, s12, t1, t2, t3, map;
};
double OpenCvSsimReused(const cv::Mat& i1, const cv::Mat& i2, double data_range,
                        OpenCvWorkspace& w) {
  const double c1 = (0.01 * data_range) * (0.01 * data_range);
  const double c2 = (0.03 * data_range) * (0.03 * data_range);
  const cv::Size win(11, 11);
  cv::GaussianBlur(i1, w.mu1, win, 1.5);
  cv::GaussianBlur(i2, w.mu2, win, 1.5);
  cv::multiply(i1, i1, w.t1);
  cv::GaussianBlur(w.t1, w.s11, win, 1.5);
  cv::multiply(i2, i2, w.t1);
  cv::GaussianBlur(w.t1, w.s22, win, 1.5);
  cv::multiply(i1, i2, w.t1);
  cv::GaussianBlur(w.t1, w.s12, win, 1.5);
  cv::multiply(w.mu1, w.mu2, w.t3);         // mu1 mu2
  cv::scaleAdd(w.t3, -1.0, w.s12, w.s12);   // sigma12
  cv::multiply(w.mu1, w.mu1, w.t1);         // mu1^2
  cv::multiply(w.mu2, w.mu2, w.t2);         // mu2^2
  cv::subtract(w.s11, w.t1, w.s11);         // sigma1^2
  cv::subtract(w.s22, w.t2, w.s22);         // sigma2^2
  cv::add(w.t1, w.t2, w.t1);                // mu1^2 + mu2^2
  w.t3.convertTo(w.t3, CV_32F, 2.0, c1);    // 2 mu1 mu2 + C1
  w.s12.convertTo(w.s12, CV_32F, 2.0, c2);  // 2 sigma12 + C2
  cv::multiply(w.t3, w.s12, w.t3);          // numerator
  w.t1.convertTo(w.t1, CV_32F, 1.0, c1);    // mu1^2 + mu2^2 + C1
  cv::add(w.s11, w.s22, w.t2);
  w.t2.convertTo(w.t2, CV_32F, 1.0, c2);  // sigma1^2 + sigma2^2 + C2
  cv::multiply(w.t1, w.t2, w.t1);         // denominator
  cv::divide(w.t3, w.t1, w.map);
  const cv::Rect interior(5, 5, w.map.cols - 10, w.map.rows - 10);
  return cv::mean(w.map(interior))[0];
}

void Dump(const std::string& path, const cv::Mat& m) {
  std::ofstream out(path, std::ios::binary);
  out.write(m.ptr<char>(0), static_cast<std::streamsize>(m.total() * m.elemSize()));
}

}  // namespace

int main(int argc, char** argv) {
  const int reps = argc > 1 ? std::max(1, std::atoi(argv[1])) : 9;
  const std::string dump = argc > 2 ? argv[2] : "";
  constexpr int kThreads = 2;
  cv::setNumThreads(kThreads);
  flawforge::ThreadPool pool(kThreads);
  for (const int size : {1024, 4096}) {
    cv::Mat a, b;
    MakePair(size, &a, &b);
    if (!dump.empty()) {
      Dump(dump + "/a_" + std::to_string(size) + ".f32", a);
      Dump(dump + "/b_" + std::to_string(size) + ".f32", b);
    }
    std::vector<double> ff_ms, cv_ms, naive_ms;
    double ff_value = 0, cv_value = 0, naive_value = 0;
    OpenCvWorkspace workspace;
    for (int rep = -1; rep < reps; ++rep) {  // rep -1 warms up
      auto t0 = std::chrono::steady_clock::now();
      ff_value = flawforge::metrics::Ssim(a, b, 1.0, &pool);
      auto t1 = std::chrono::steady_clock::now();
      cv_value = OpenCvSsimReused(a, b, 1.0, workspace);
      auto t2 = std::chrono::steady_clock::now();
      naive_value = OpenCvSsim(a, b, 1.0);
      auto t3 = std::chrono::steady_clock::now();
      if (rep < 0) continue;
      ff_ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
      cv_ms.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
      naive_ms.push_back(std::chrono::duration<double, std::milli>(t3 - t2).count());
    }
    const double f = Median(ff_ms), o = Median(cv_ms), n = Median(naive_ms);
    std::printf(
        "size=%d threads=%d flawforge_ms=%.2f opencv_ms=%.2f opencv_naive_ms=%.2f ratio=%.2f "
        "ssim_flawforge=%.8f ssim_opencv=%.8f ssim_opencv_naive=%.8f reps=%d\n",
        size, kThreads, f, o, n, o / f, ff_value, cv_value, naive_value, reps);
    std::fflush(stdout);
  }
  return 0;
}
