#include "flawforge/ps/fft.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

namespace flawforge::ps::fft {
namespace {

// Orthonormal DCT-II (or DCT-III) of one sequence, O(n^2) in double.
std::vector<double> NaiveDct(const std::vector<float>& x, bool inverse) {
  const int n = static_cast<int>(x.size());
  auto scale = [n](int k) { return k == 0 ? std::sqrt(1.0 / n) : std::sqrt(2.0 / n); };
  std::vector<double> y(n, 0.0);
  for (int k = 0; k < n; ++k) {
    double s = 0.0;
    for (int i = 0; i < n; ++i) {
      s += inverse ? scale(i) * x[i] * std::cos(std::numbers::pi * (2 * k + 1) * i / (2.0 * n))
                   : x[i] * std::cos(std::numbers::pi * (2 * i + 1) * k / (2.0 * n));
    }
    y[k] = inverse ? s : scale(k) * s;
  }
  return y;
}

std::vector<float> RandomData(size_t count, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> dist;
  std::vector<float> v(count);
  for (float& x : v) x = dist(rng);
  return v;
}

TEST(Fft, SupportedSizes) {
  EXPECT_TRUE(Supported(1));
  EXPECT_TRUE(Supported(200));
  EXPECT_TRUE(Supported(1000));
  EXPECT_TRUE(Supported(1024));
  EXPECT_TRUE(Supported(2 * 3 * 5 * 9));
  EXPECT_FALSE(Supported(0));
  EXPECT_FALSE(Supported(7));
  EXPECT_FALSE(Supported(14));
  EXPECT_FALSE(Supported(199));
}

// Every radix, odd and even sizes, sequence counts that fill a strip of 16
// partly: against the O(n^2) transform.
TEST(Fft, DctMatchesNaiveTransform) {
  for (const int n : {1, 2, 3, 4, 5, 6, 8, 9, 15, 16, 25, 45, 64, 75, 200, 1000}) {
    for (const bool inverse : {false, true}) {
      const int count = n >= 200 ? 3 : 19;
      std::vector<float> data = RandomData(static_cast<size_t>(n) * count, n + 7 * inverse);
      const std::vector<float> in = data;
      DctSequences(data, n, inverse);
      double worst = 0.0;
      for (int j = 0; j < count; ++j) {
        const std::vector<float> x(in.begin() + j * n, in.begin() + (j + 1) * n);
        const std::vector<double> y = NaiveDct(x, inverse);
        for (int k = 0; k < n; ++k) worst = std::max(worst, std::abs(y[k] - data[j * n + k]));
      }
      // Unit-variance data: float rounding over log n stages.
      EXPECT_LT(worst, 5e-6) << "n=" << n << " inverse=" << inverse;
    }
  }
}

// The 2-D transform is the row transform of the column transform (odd x even
// size, sides that do not fill the 16-wide strips), and its inverse undoes it.
TEST(Fft, Dct2IsSeparableAndInvertible) {
  const int h = 15, w = 40;
  const std::vector<float> v = RandomData(static_cast<size_t>(h) * w, 3);
  cv::Mat image(h, w, CV_32FC1);
  for (int r = 0; r < h; ++r) {
    for (int c = 0; c < w; ++c) image.at<float>(r, c) = v[static_cast<size_t>(r) * w + c];
  }
  cv::Mat spec = image.clone();
  Dct2(spec, false);
  // Naive: columns, then rows.
  cv::Mat cols(h, w, CV_64F), ref(h, w, CV_64F);
  for (int c = 0; c < w; ++c) {
    std::vector<float> x(h);
    for (int r = 0; r < h; ++r) x[r] = image.at<float>(r, c);
    const std::vector<double> y = NaiveDct(x, false);
    for (int r = 0; r < h; ++r) cols.at<double>(r, c) = y[r];
  }
  double worst = 0.0;
  for (int r = 0; r < h; ++r) {
    std::vector<float> x(w);
    for (int c = 0; c < w; ++c) x[c] = static_cast<float>(cols.at<double>(r, c));
    const std::vector<double> y = NaiveDct(x, false);
    for (int c = 0; c < w; ++c) worst = std::max(worst, std::abs(y[c] - spec.at<float>(r, c)));
  }
  EXPECT_LT(worst, 5e-6);
  Dct2(spec, true);
  EXPECT_LT(cv::norm(spec, image, cv::NORM_INF), 5e-6);
}

// The Poisson solve satisfies the Neumann grid equations it claims to (any
// rhs with zero sum), on an odd x even size.
TEST(Fft, PoissonSolvesNeumannEquations) {
  const int h = 45, w = 64;
  const std::vector<float> v = RandomData(static_cast<size_t>(h) * w, 5);
  cv::Mat rhs(h, w, CV_32FC1);
  double sum = 0.0;
  for (int i = 0; i < h * w; ++i) sum += v[i];
  for (int r = 0; r < h; ++r) {
    for (int c = 0; c < w; ++c) {
      rhs.at<float>(r, c) = static_cast<float>(v[static_cast<size_t>(r) * w + c] - sum / (h * w));
    }
  }
  cv::Mat z = rhs.clone();
  SolveNeumannPoisson(z);
  double worst = 0.0, mean = 0.0;
  for (int r = 0; r < h; ++r) {
    for (int c = 0; c < w; ++c) {
      const double zc = z.at<float>(r, c);
      double lap = 0.0;
      if (r > 0) lap += z.at<float>(r - 1, c) - zc;
      if (r + 1 < h) lap += z.at<float>(r + 1, c) - zc;
      if (c > 0) lap += z.at<float>(r, c - 1) - zc;
      if (c + 1 < w) lap += z.at<float>(r, c + 1) - zc;
      worst = std::max(worst, std::abs(lap - rhs.at<float>(r, c)));
      mean += zc;
    }
  }
  EXPECT_LT(worst, 1e-3);
  EXPECT_LT(std::abs(mean / (h * w)), 1e-4);
}

}  // namespace
}  // namespace flawforge::ps::fft
