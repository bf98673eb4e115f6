#include "flawforge/util/rng.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace flawforge {
namespace {

// Known-answer vectors of Philox4x32-10 (Salmon et al., Random123).
TEST(Philox, KnownAnswers) {
  EXPECT_EQ(Philox4x32({0, 0, 0, 0}, {0, 0}),
            (std::array<uint32_t, 4>{0x6627e8d5u, 0xe169c58du, 0xbc57ac4cu, 0x9b00dbd8u}));
  EXPECT_EQ(
      Philox4x32({0xffffffffu, 0xffffffffu, 0xffffffffu, 0xffffffffu}, {0xffffffffu, 0xffffffffu}),
      (std::array<uint32_t, 4>{0x408f276du, 0x41c83b0eu, 0xa20bc7c6u, 0x6d5451fdu}));
  EXPECT_EQ(
      Philox4x32({0x243f6a88u, 0x85a308d3u, 0x13198a2eu, 0x03707344u}, {0xa4093822u, 0x299f31d0u}),
      (std::array<uint32_t, 4>{0xd16cfe09u, 0x94fdccebu, 0x5001e420u, 0x24126ea1u}));
}

TEST(Rng, SameKeySameStream) {
  Rng a(7, 42, Stream::kDefect), b(7, 42, Stream::kDefect);
  for (int i = 0; i < 100; ++i) EXPECT_EQ(a.NextU32(), b.NextU32());
}

TEST(Rng, KeysGiveDifferentStreams) {
  Rng base(7, 42, Stream::kDefect);
  Rng other_seed(8, 42, Stream::kDefect), other_index(7, 43, Stream::kDefect),
      other_stream(7, 42, Stream::kNoise);
  const uint64_t v = base.NextU64();
  EXPECT_NE(v, other_seed.NextU64());
  EXPECT_NE(v, other_index.NextU64());
  EXPECT_NE(v, other_stream.NextU64());
  Rng f1 = base.Fork(1), f2 = base.Fork(2);
  EXPECT_NE(f1.NextU64(), f2.NextU64());
}

// Chi-squared test of uniformity over 64 bins (critical value at p = 0.001, 63 dof: 103.4).
TEST(Rng, UniformChiSquared) {
  Rng rng(1, 0, Stream::kUser);
  constexpr int kBins = 64, kN = 640000;
  std::vector<int> hist(kBins);
  for (int i = 0; i < kN; ++i) ++hist[static_cast<int>(rng.Uniform() * kBins)];
  double chi2 = 0;
  const double expected = static_cast<double>(kN) / kBins;
  for (int h : hist) chi2 += (h - expected) * (h - expected) / expected;
  EXPECT_LT(chi2, 103.4);
}

TEST(Rng, PositionalDrawsUniformAndIndependentOfOrder) {
  Rng rng(3, 5, Stream::kDefect);
  EXPECT_EQ(rng.At(1, 2, 3), rng.At(1, 2, 3));
  EXPECT_NE(rng.At(1, 2, 3), rng.At(2, 1, 3));
  constexpr int kBins = 16;
  std::vector<int> hist(kBins);
  for (uint32_t y = 0; y < 200; ++y) {
    for (uint32_t x = 0; x < 200; ++x) ++hist[static_cast<int>(rng.UniformAt(x, y, 0) * kBins)];
  }
  double chi2 = 0;
  const double expected = 40000.0 / kBins;
  for (int h : hist) chi2 += (h - expected) * (h - expected) / expected;
  EXPECT_LT(chi2, 37.7);  // p = 0.001, 15 dof
}

TEST(Rng, NormalMoments) {
  Rng rng(2, 0, Stream::kUser);
  constexpr int kN = 200000;
  double s = 0, s2 = 0, s4 = 0;
  for (int i = 0; i < kN; ++i) {
    const double x = rng.Normal();
    s += x;
    s2 += x * x;
    s4 += x * x * x * x;
  }
  const double mean = s / kN, var = s2 / kN - mean * mean, kurt = s4 / kN;
  EXPECT_NEAR(mean, 0.0, 5 * std::sqrt(1.0 / kN));
  EXPECT_NEAR(var, 1.0, 0.02);
  EXPECT_NEAR(kurt, 3.0, 0.1);
}

TEST(Rng, UniformIntUnbiased) {
  Rng rng(9, 0, Stream::kUser);
  std::vector<int> hist(3);
  for (int i = 0; i < 30000; ++i) ++hist[rng.UniformInt(3)];
  for (int h : hist) EXPECT_NEAR(h, 10000, 400);
}

TEST(Rng, SuccessiveOutputsUncorrelated) {
  Rng rng(4, 0, Stream::kUser);
  constexpr int kN = 100000;
  double prev = rng.Uniform(), sxy = 0, sx = 0, sxx = 0;
  for (int i = 0; i < kN; ++i) {
    const double x = rng.Uniform();
    sxy += prev * x;
    sx += x;
    sxx += x * x;
    prev = x;
  }
  const double m = sx / kN, cov = sxy / kN - m * m, var = sxx / kN - m * m;
  EXPECT_LT(std::abs(cov / var), 0.015);
}

}  // namespace
}  // namespace flawforge
