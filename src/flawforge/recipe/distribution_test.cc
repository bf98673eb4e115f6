#include "flawforge/recipe/distribution.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <vector>

#include "flawforge/recipe/dict.h"

namespace flawforge::recipe {
namespace {

// Kolmogorov-Smirnov statistic of `xs` against a CDF.
template <typename Cdf>
double KsStatistic(std::vector<double> xs, Cdf cdf) {
  std::sort(xs.begin(), xs.end());
  double d = 0;
  const double n = static_cast<double>(xs.size());
  for (size_t i = 0; i < xs.size(); ++i) {
    const double f = cdf(xs[i]);
    d = std::max({d, f - i / n, (i + 1) / n - f});
  }
  return d;
}

std::vector<double> Draw(const Distribution& d, int n, uint64_t seed = 1) {
  Rng rng(seed, 0, Stream::kUser);
  std::vector<double> xs(n);
  for (auto& x : xs) x = d.Sample(rng);
  return xs;
}

constexpr int kN = 20000;
// KS critical value at p = 0.001 for n = 20000: 1.95 / sqrt(n).
const double kKsCritical = 1.95 / std::sqrt(static_cast<double>(kN));

TEST(Distribution, Constant) {
  for (double x : Draw(Distribution(3.5), 10)) EXPECT_EQ(x, 3.5);
}

TEST(Distribution, UniformKs) {
  const auto xs = Draw(Distribution::Uniform(2, 6), kN);
  EXPECT_LT(KsStatistic(xs, [](double x) { return std::clamp((x - 2) / 4, 0.0, 1.0); }),
            kKsCritical);
  EXPECT_GE(*std::min_element(xs.begin(), xs.end()), 2.0);
  EXPECT_LT(*std::max_element(xs.begin(), xs.end()), 6.0);
}

TEST(Distribution, NormalKs) {
  const auto xs = Draw(Distribution::Normal(50, 10), kN);
  EXPECT_LT(
      KsStatistic(xs, [](double x) { return 0.5 * std::erfc(-(x - 50) / (10 * std::sqrt(2.0))); }),
      kKsCritical);
}

TEST(Distribution, TruncatedNormalStaysInBounds) {
  Distribution d = Distribution::Normal(0, 10);
  d.Truncate(-5, 5);
  const auto xs = Draw(d, kN);
  for (double x : xs) {
    ASSERT_GE(x, -5);
    ASSERT_LE(x, 5);
  }
  EXPECT_EQ(d.SupportMin(), -5);
  EXPECT_EQ(d.SupportMax(), 5);
}

TEST(Distribution, LognormalKs) {
  const auto xs = Draw(Distribution::Lognormal(1.0, 0.5), kN);
  EXPECT_LT(
      KsStatistic(xs,
                  [](double x) {
                    return x <= 0 ? 0.0
                                  : 0.5 * std::erfc(-(std::log(x) - 1.0) / (0.5 * std::sqrt(2.0)));
                  }),
      kKsCritical);
}

TEST(Distribution, ChoiceFollowsWeights) {
  const auto d = Distribution::Choice({0, 1, 3}, {5, 3, 2});
  std::map<double, int> hist;
  for (double x : Draw(d, kN)) ++hist[x];
  // Chi-squared, 2 dof, p = 0.001: 13.8.
  const double expected[] = {0.5 * kN, 0.3 * kN, 0.2 * kN};
  const double observed[] = {static_cast<double>(hist[0]), static_cast<double>(hist[1]),
                             static_cast<double>(hist[3])};
  double chi2 = 0;
  for (int i = 0; i < 3; ++i) chi2 += std::pow(observed[i] - expected[i], 2) / expected[i];
  EXPECT_LT(chi2, 13.8);
  EXPECT_EQ(hist.size(), 3u);
  EXPECT_NEAR(d.Mean(), 0.3 + 0.6, 1e-12);
}

TEST(Distribution, LabelChoice) {
  const auto d = Distribution::LabelChoice({"V", "U"}, {1, 3});
  Rng rng(5, 0, Stream::kUser);
  int u = 0;
  for (int i = 0; i < 4000; ++i) u += d.SampleLabel(rng) == "U";
  EXPECT_NEAR(u, 3000, 150);
}

TEST(Distribution, BadParametersThrow) {
  EXPECT_THROW(Distribution::Uniform(5, 1), Error);
  EXPECT_THROW(Distribution::Normal(0, -1), Error);
  EXPECT_THROW(Distribution::Choice({}), Error);
  EXPECT_THROW(Distribution::Choice({1, 2}, {1}), Error);
  EXPECT_THROW(Distribution::Choice({1, 2}, {0, 0}), Error);
}

TEST(DistributionFromYaml, AllForms) {
  const Dict d = Dict::Parse(
      "a: 4\n"
      "b: {uniform: [1, 2]}\n"
      "c: {normal: {mean: 5, std: 1}, min: 4, max: 6}\n"
      "d: {lognormal: {mu: 0, sigma: 1}}\n"
      "e: {choice: [1, 2, 3]}\n"
      "f: {choice: {values: [1, 2], weights: [1, 0]}}\n",
      "t.yaml");
  EXPECT_EQ(d.GetDist("a", 0).kind(), Distribution::Kind::kConstant);
  EXPECT_EQ(d.GetDist("b", 0).kind(), Distribution::Kind::kUniform);
  const auto c = d.GetDist("c", 0);
  EXPECT_EQ(c.SupportMin(), 4);
  EXPECT_EQ(c.SupportMax(), 6);
  EXPECT_EQ(d.GetDist("d", 0).kind(), Distribution::Kind::kLognormal);
  EXPECT_EQ(d.GetDist("e", 0).SupportMax(), 3);
  Rng rng(1, 1, Stream::kUser);
  EXPECT_EQ(d.GetDist("f", 0).Sample(rng), 1);
  EXPECT_EQ(d.GetDist("missing", 7).Sample(rng), 7);
  EXPECT_NO_THROW(d.ReportUnused());
}

TEST(DistributionFromYaml, ErrorsNameTheLocation) {
  const Dict d = Dict::Parse("x: 1\ndepth_um: {unifrom: [1, 2]}\n", "r.yaml");
  try {
    d.GetDist("depth_um", 0);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "r.yaml:2:1");
    EXPECT_NE(e.what_text().find("did you mean 'uniform'"), std::string::npos) << e.what();
  }
  const Dict bad = Dict::Parse("u: {uniform: [3, 1]}\n", "r.yaml");
  EXPECT_THROW(bad.GetDist("u", 0), Error);
}

}  // namespace
}  // namespace flawforge::recipe

namespace flawforge::recipe {
namespace {

TEST(Distribution, CheckRangeExplainsUnboundedNormals) {
  EXPECT_NO_THROW(CheckRange(Distribution::Uniform(1, 5), "depth_um", 0, false, 10, "fix"));
  EXPECT_THROW(CheckRange(Distribution::Uniform(0, 5), "depth_um", 0, false, 10, "fix"), Error);
  EXPECT_NO_THROW(CheckRange(Distribution::Uniform(0, 5), "count", 0, true, 10, "fix"));
  EXPECT_THROW(CheckRange(Distribution::Uniform(1, 11), "depth_um", 0, false, 10, "fix"), Error);
  try {
    CheckRange(Distribution::Normal(5, 3), "depth_um", 0, false, 1e9, "use a positive depth");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.field(), "depth_um");
    EXPECT_NE(e.fix().find("min:"), std::string::npos);
  }
  Distribution bounded = Distribution::Normal(5, 3);
  bounded.Truncate(1, 20);
  EXPECT_NO_THROW(CheckRange(bounded, "depth_um", 0, false, 1e9, "fix"));
}

}  // namespace
}  // namespace flawforge::recipe
