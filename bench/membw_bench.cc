// Memory bandwidth of this machine on 2 threads, STREAM-like, at the sizes of
// the photometric-stereo solve (bench/ps_bench.cc): what the least-squares
// normal solve, which reads its images once and writes its outputs once, can
// at best reach. Kernels over float32 arrays split in halves between the threads:
//   read    sum of an array (loads only)
//   write   fill an array with a constant, plain stores (each line is read
//           for ownership before it is written: 2 bytes of traffic per byte)
//   write_nt  the same with non-temporal (streaming) stores
//   copy    b = a, plain stores; copy_nt with streaming stores
// Arrays come from the huge-page allocator, as the solve's, and are touched
// once before timing. Prints per kernel and size the median GB/s (bytes the
// program reads plus bytes it writes, per second; RFO traffic not counted):
//
//   membw kernel=read mbytes=32 threads=2 median_gb_per_s=... reps=...
//
// Usage: membw_bench [reps]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <thread>
#include <vector>
#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "flawforge/util/huge_pages.h"

namespace {

constexpr int kThreads = 2;

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Runs body(begin, end) on kThreads threads over [0, n) in equal chunks.
void Parallel(size_t n, const std::function<void(size_t, size_t)>& body) {
  std::vector<std::thread> threads;
  const size_t chunk = (n / kThreads + 63) / 64 * 64;
  for (int t = 0; t < kThreads; ++t) {
    const size_t b = std::min(n, t * chunk), e = std::min(n, (t + 1) * chunk);
    threads.emplace_back(body, b, e);
  }
  for (auto& th : threads) th.join();
}

float SumRange(const float* a, size_t b, size_t e) {
  // Eight independent accumulators of 8 lanes: enough loads in flight.
  typedef float V8 __attribute__((vector_size(32)));
  V8 acc[8] = {};
  size_t i = b;
  for (; i + 64 <= e; i += 64) {
    for (int k = 0; k < 8; ++k) {
      V8 v;
      std::memcpy(&v, a + i + 8 * k, sizeof v);
      acc[k] += v;
    }
  }
  float s = 0.0f;
  for (int k = 0; k < 8; ++k) {
    for (int j = 0; j < 8; ++j) s += acc[k][j];
  }
  for (; i < e; ++i) s += a[i];
  return s;
}

#if defined(__x86_64__)
// Streaming stores of 8 floats at a time (SSE2: every x86-64 has it); `p` is
// 16-byte aligned (huge-page buffers are 2 MiB aligned, chunks multiples of 64).
void StreamFill(float* p, size_t b, size_t e, float value) {
  const __m128 v = _mm_set1_ps(value);
  for (size_t i = b; i < e; i += 4) _mm_stream_ps(p + i, v);
  _mm_sfence();
}
void StreamCopy(const float* a, float* p, size_t b, size_t e) {
  for (size_t i = b; i < e; i += 4) _mm_stream_ps(p + i, _mm_load_ps(a + i));
  _mm_sfence();
}
#else
void StreamFill(float* p, size_t b, size_t e, float value) { std::fill(p + b, p + e, value); }
void StreamCopy(const float* a, float* p, size_t b, size_t e) { std::copy(a + b, a + e, p + b); }
#endif

void Run(const char* kernel, size_t mbytes, int reps) {
  const size_t n = mbytes * (1u << 20) / sizeof(float);
  cv::Mat ma = flawforge::MakeHugePageMat(1, static_cast<int>(n), CV_32FC1);
  cv::Mat mb = flawforge::MakeHugePageMat(1, static_cast<int>(n), CV_32FC1);
  float* a = ma.ptr<float>();
  float* b = mb.ptr<float>();
  Parallel(n, [&](size_t lo, size_t hi) {
    std::fill(a + lo, a + hi, 1.0f);
    std::fill(b + lo, b + hi, 2.0f);
  });
  const std::string k = kernel;
  const double bytes = (k == "copy" || k == "copy_nt" ? 2.0 : 1.0) * n * sizeof(float);
  std::vector<double> rates;
  float sink[kThreads] = {};
  for (int rep = -1; rep < reps; ++rep) {
    const auto t0 = std::chrono::steady_clock::now();
    Parallel(n, [&](size_t lo, size_t hi) {
      if (k == "read") {
        sink[lo == 0 ? 0 : 1] += SumRange(a, lo, hi);
      } else if (k == "write") {
        std::fill(b + lo, b + hi, static_cast<float>(rep));
      } else if (k == "write_nt") {
        StreamFill(b, lo, hi, static_cast<float>(rep));
      } else if (k == "copy") {
        std::memcpy(b + lo, a + lo, (hi - lo) * sizeof(float));
      } else {
        StreamCopy(a, b, lo, hi);
      }
    });
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (rep >= 0) rates.push_back(bytes / dt * 1e-9);
  }
  std::fprintf(stderr, "sink %g %g\n", static_cast<double>(sink[0] + sink[1]),
               static_cast<double>(b[n / 3]));
  std::printf("membw kernel=%s mbytes=%zu threads=%d median_gb_per_s=%.2f reps=%d\n", kernel,
              mbytes, kThreads, Median(rates), reps);
}

}  // namespace

int main(int argc, char** argv) {
  const int reps = argc > 1 ? std::max(1, std::atoi(argv[1])) : 21;
  // 32 MiB: the 1024² x 8 solve's images; 256 MiB: a slice of the 2048² x 96 one
  // (1.5 GiB of images), far beyond any cache either way.
  for (size_t mb : {32, 256}) {
    for (const char* k : {"read", "write", "write_nt", "copy", "copy_nt"}) Run(k, mb, reps);
  }
  return 0;
}
