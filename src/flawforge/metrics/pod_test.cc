// The POD fit on simulated hit/miss data drawn from known curves: recovery
// of a50 and the slope, coverage of the a90/95 bound, and degenerate data.
#include "flawforge/metrics/pod.h"

#include <gtest/gtest.h>

#include <cmath>

#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::metrics {
namespace {

// `n` sizes log-uniform in [lo, hi], each a hit with probability
// F((ln a - mu) / sigma) under `link`.
std::vector<HitMiss> Simulate(PodLink link, double mu, double sigma, int n, double lo, double hi,
                              uint64_t seed) {
  Rng rng(seed, 0, Stream::kUser);
  std::vector<HitMiss> data;
  for (int i = 0; i < n; ++i) {
    const double a = std::exp(rng.Uniform(std::log(lo), std::log(hi)));
    const double u = (std::log(a) - mu) / sigma;
    const double pod =
        link == PodLink::kLogit ? 1.0 / (1.0 + std::exp(-u)) : 0.5 * std::erfc(-u / std::sqrt(2.0));
    data.push_back({a, rng.Uniform() < pod});
  }
  return data;
}

double TrueA90(PodLink link, double mu, double sigma) {
  return std::exp(mu + sigma * (link == PodLink::kLogit ? std::log(9.0) : 1.2815515655446004));
}

TEST(Pod, ChiSquareQuantile) {
  EXPECT_NEAR(ChiSquare1Quantile(0.90), 2.705543, 1e-5);
  EXPECT_NEAR(ChiSquare1Quantile(0.95), 3.841459, 1e-5);
}

TEST(Pod, LinkNames) {
  EXPECT_EQ(ParsePodLink("logit"), PodLink::kLogit);
  EXPECT_EQ(ParsePodLink("probit"), PodLink::kProbit);
  EXPECT_THROW(ParsePodLink("cloglog"), Error);
}

// With 4000 points the standard error of ln a50 is about 0.01 and that of
// sigma about 3 %: tolerances of 3 % on a50 and 10 % on sigma are 3 or more
// standard errors.
class PodRecovery : public ::testing::TestWithParam<PodLink> {};

TEST_P(PodRecovery, RecoversA50AndSlope) {
  const PodLink link = GetParam();
  const double mu = std::log(30.0), sigma = link == PodLink::kLogit ? 0.3 : 0.5;
  const auto data = Simulate(link, mu, sigma, 4000, 5.0, 150.0, 7);
  PodOptions o;
  o.link = link;
  const PodFit fit = FitPod(data, o);
  ASSERT_TRUE(fit.ok()) << fit.message;
  EXPECT_NEAR(fit.a50, 30.0, 0.03 * 30.0);
  EXPECT_NEAR(fit.sigma, sigma, 0.1 * sigma);
  const double a90 = TrueA90(link, mu, sigma);
  EXPECT_NEAR(fit.a90, a90, 0.05 * a90);
  ASSERT_TRUE(fit.a90_bounded) << fit.message;
  EXPECT_GT(fit.a90_95, fit.a90);
  EXPECT_LT(fit.a90_95, 1.1 * fit.a90);
  EXPECT_FALSE(fit.a90_95_extrapolated);
  EXPECT_GT(fit.log_likelihood, fit.null_log_likelihood);
}

INSTANTIATE_TEST_SUITE_P(Links, PodRecovery, ::testing::Values(PodLink::kLogit, PodLink::kProbit),
                         [](const auto& p) { return std::string(PodLinkName(p.param)); });

// The a90/95 is a 95 % one-sided bound: over 200 data sets of 100 points
// (sizes log-uniform over 4 .. 100, a50 = 20, sigma = 0.4) the bootstrap-
// calibrated bound lies at or above the true a90 in at least 93 % of them
// (the binomial spread of 200 repeats at 95 % is 1.5 %), and it is not so
// wide that it always does (at most 99 %). The plain chi-square bound ("lr")
// is printed beside it: 1 to 2 points lower here, which is why it is not the default.
TEST(Pod, A90_95CoversTheTrueA90) {
  const double mu = std::log(20.0), sigma = 0.4;
  const double a90 = TrueA90(PodLink::kLogit, mu, sigma);
  int covered = 0, bounded = 0, covered_lr = 0;
  const int repeats = 200;
  PodOptions lr;
  lr.bound = "lr";
  for (int r = 0; r < repeats; ++r) {
    const auto data = Simulate(PodLink::kLogit, mu, sigma, 100, 4.0, 100.0, 1000 + r);
    const PodFit fit = FitPod(data);
    ASSERT_TRUE(fit.ok()) << r << ": " << fit.message;
    // An unbounded a90/95 covers everything.
    covered += !fit.a90_bounded || fit.a90_95 >= a90 ? 1 : 0;
    bounded += fit.a90_bounded ? 1 : 0;
    const PodFit plain = FitPod(data, lr);
    covered_lr += !plain.a90_bounded || plain.a90_95 >= a90 ? 1 : 0;
  }
  const double coverage = static_cast<double>(covered) / repeats;
  RecordProperty("coverage", std::to_string(coverage));
  std::printf(
      "a90/95 coverage of the true a90: lr_bootstrap %d of %d (%.1f %%, %d bounded), "
      "lr %d of %d (%.1f %%)\n",
      covered, repeats, 100.0 * coverage, bounded, covered_lr, repeats,
      100.0 * covered_lr / repeats);
  EXPECT_GE(coverage, 0.93);
  EXPECT_LE(coverage, 0.99);
  EXPECT_GE(bounded, 190);
}

TEST(Pod, LowerBoundCurveIsBelowTheFitAndMeetsA90_95) {
  const auto data = Simulate(PodLink::kLogit, std::log(20.0), 0.4, 120, 4.0, 100.0, 3);
  const PodFit fit = FitPod(data);
  ASSERT_TRUE(fit.ok()) << fit.message;
  ASSERT_TRUE(fit.a90_bounded);
  for (const double a : {5.0, 10.0, 20.0, 40.0, 80.0}) {
    EXPECT_LT(PodLowerBoundAt(data, fit, a), PodAt(fit, a)) << a;
  }
  EXPECT_NEAR(PodAt(fit, fit.a50), 0.5, 1e-9);
  EXPECT_NEAR(PodAt(fit, fit.a90), 0.9, 1e-9);
  // The bound curve reaches 0.9 at a90/95: one region gives both.
  EXPECT_NEAR(PodLowerBoundAt(data, fit, fit.a90_95), 0.9, 2e-3);
}

TEST(Pod, AllHitsIsFlagged) {
  std::vector<HitMiss> data;
  for (int i = 1; i <= 20; ++i) data.push_back({static_cast<double>(i), true});
  const PodFit fit = FitPod(data);
  EXPECT_EQ(fit.status, PodStatus::kAllHits);
  EXPECT_FALSE(fit.ok());
  EXPECT_TRUE(std::isnan(fit.a50));
  EXPECT_TRUE(std::isnan(fit.a90_95));
  EXPECT_NE(fit.message.find("every defect was detected"), std::string::npos) << fit.message;
  EXPECT_TRUE(ToJson(fit)["a90"].is_null());
  EXPECT_EQ(ToJson(fit)["status"], "all_hits");
  EXPECT_TRUE(std::isnan(PodAt(fit, 10.0)));
}

TEST(Pod, AllMissesIsFlagged) {
  std::vector<HitMiss> data;
  for (int i = 1; i <= 20; ++i) data.push_back({static_cast<double>(i), false});
  const PodFit fit = FitPod(data);
  EXPECT_EQ(fit.status, PodStatus::kAllMisses);
  EXPECT_TRUE(std::isnan(fit.a90));
  EXPECT_NE(fit.message.find("no defect was detected"), std::string::npos) << fit.message;
}

TEST(Pod, PerfectSeparationIsFlagged) {
  std::vector<HitMiss> data;
  for (int i = 1; i <= 20; ++i) data.push_back({static_cast<double>(i), i > 12});
  const PodFit fit = FitPod(data);
  EXPECT_EQ(fit.status, PodStatus::kSeparated);
  EXPECT_DOUBLE_EQ(fit.separation_low, 12.0);
  EXPECT_DOUBLE_EQ(fit.separation_high, 13.0);
  EXPECT_TRUE(std::isnan(fit.sigma));
  EXPECT_EQ(ToJson(fit)["separation"][1], 13.0);
  // A tie at the border is still separated (quasi-complete): no finite MLE.
  data.push_back({12.0, true});
  EXPECT_EQ(FitPod(data).status, PodStatus::kSeparated);
}

TEST(Pod, TooFewPointsIsFlagged) {
  const std::vector<HitMiss> data = {{1, false}, {2, true}, {3, false}, {4, true}};
  const PodFit fit = FitPod(data);
  EXPECT_EQ(fit.status, PodStatus::kTooFewPoints);
  EXPECT_NE(fit.message.find("only 4"), std::string::npos) << fit.message;
  EXPECT_EQ(FitPod({}).status, PodStatus::kTooFewPoints);
}

TEST(Pod, FallingDetectionIsFlagged) {
  auto data = Simulate(PodLink::kLogit, std::log(20.0), 0.4, 100, 4.0, 100.0, 5);
  for (HitMiss& h : data) h.size = 400.0 / h.size;  // big becomes small
  const PodFit fit = FitPod(data);
  EXPECT_EQ(fit.status, PodStatus::kDecreasing);
  EXPECT_TRUE(std::isnan(fit.a90));
}

TEST(Pod, WeakEvidenceLeavesA90_95UnboundedAndSaysSo) {
  // Hits and misses alternate whatever the size: a slope may be fitted, but
  // a flat POD is as likely.
  std::vector<HitMiss> data;
  for (int i = 1; i <= 24; ++i) data.push_back({static_cast<double>(i), (i % 2 == 0) != (i > 20)});
  data.push_back({30.0, true});
  const PodFit fit = FitPod(data);
  // This data set fits an increasing curve (the last hits outweigh the
  // alternation), whose a90 the evidence cannot bound.
  ASSERT_TRUE(fit.ok()) << fit.message;
  EXPECT_GT(fit.sigma, 0.0);
  EXPECT_FALSE(fit.a90_bounded);
  EXPECT_TRUE(std::isnan(fit.a90_95));
  EXPECT_NE(fit.message.find("not bounded"), std::string::npos) << fit.message;
  EXPECT_TRUE(ToJson(fit)["a90_95"].is_null());
}

TEST(Pod, NonPositiveSizeIsAnError) {
  std::vector<HitMiss> data(20);
  for (int i = 0; i < 20; ++i) data[static_cast<size_t>(i)] = {static_cast<double>(i), i % 3 == 0};
  try {
    FitPod(data);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no logarithm"), std::string::npos) << e.what();
  }
  data[0].size = std::nan("");
  EXPECT_THROW(FitPod(data), Error);
}

TEST(Pod, BadOptionsAreErrors) {
  PodOptions o;
  o.confidence = 1.0;
  EXPECT_THROW(FitPod({}, o), Error);
}

}  // namespace
}  // namespace flawforge::metrics
