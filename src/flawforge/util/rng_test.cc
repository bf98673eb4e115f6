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

TEST(Rng, WithIndexEqualsAStreamKeyedByThatIndex) {
  const Rng base = Rng(11, 0, 1001).Fork(3);
  for (const uint64_t index : {uint64_t{0}, uint64_t{7}, uint64_t{1} << 40}) {
    Rng a = base.WithIndex(index), b = Rng(11, index, 1001).Fork(3);
    for (int i = 0; i < 9; ++i) EXPECT_EQ(a.NextU32(), b.NextU32()) << index << " " << i;
  }
  // A used stream starts over.
  Rng used = base;
  used.NextU32();
  Rng again = used.WithIndex(0), fresh = base.WithIndex(0);
  EXPECT_EQ(again.NextU32(), fresh.NextU32());
}

TEST(Rng, BlocksForIndicesEqualSequentialDraws) {
  const Rng base = Rng(5, 0, 1001).Fork(2);
  // 21: two 8-wide passes and a scalar tail; the index's high word changes inside.
  const uint64_t index0 = (uint64_t{1} << 32) - 10;
  for (const uint32_t block : {0u, 1u, 6u}) {
    std::vector<std::array<uint32_t, 4>> blocks(21);
    base.BlocksForIndices(index0, blocks.size(), block, blocks.data());
    for (size_t i = 0; i < blocks.size(); ++i) {
      Rng r = base.WithIndex(index0 + i);
      for (uint32_t skip = 0; skip < 4 * block; ++skip) r.NextU32();
      for (int w = 0; w < 4; ++w) EXPECT_EQ(blocks[i][w], r.NextU32()) << block << " " << i;
    }
  }
  Rng r = base.WithIndex(3);
  std::array<uint32_t, 4> one;
  base.BlocksForIndices(3, 1, 0, &one);
  EXPECT_EQ(Rng::ToUniformF(one[0]), r.UniformF());
}

}  // namespace
}  // namespace flawforge
