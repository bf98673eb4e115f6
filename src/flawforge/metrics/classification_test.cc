#include "flawforge/metrics/classification.h"

#include <gtest/gtest.h>

#include <cmath>

#include "flawforge/util/error.h"

namespace flawforge::metrics {
namespace {

std::vector<ScoredItem> Items(const std::vector<std::pair<double, int>>& v) {
  std::vector<ScoredItem> out;
  for (const auto& [s, l] : v) {
    ScoredItem it;
    it.score = s;
    it.label = l;
    out.push_back(it);
  }
  return out;
}

// scikit-learn's documentation example: y = [0, 0, 1, 1], s = [0.1, 0.4, 0.35, 0.8].
std::vector<ScoredItem> SklearnExample() {
  return Items({{0.1, 0}, {0.4, 0}, {0.35, 1}, {0.8, 1}});
}

TEST(Classification, ConfusionAndRates) {
  // At 0.35: 0.35 and 0.8 (both NG) and 0.4 (OK) are predicted NG.
  const Confusion c = ConfusionAt(SklearnExample(), 0.35);
  EXPECT_EQ(c.tp, 2);
  EXPECT_EQ(c.fn, 0);
  EXPECT_EQ(c.fp, 1);
  EXPECT_EQ(c.tn, 1);
  EXPECT_DOUBLE_EQ(c.tpr(), 1.0);
  EXPECT_DOUBLE_EQ(c.fpr(), 0.5);
  EXPECT_DOUBLE_EQ(c.precision(), 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(c.f1(), 0.8);  // 2*2 / (2*2 + 1 + 0)
  // Nothing predicted NG: precision is 0/0.
  const Confusion none = ConfusionAt(SklearnExample(), 0.9);
  EXPECT_EQ(none.tp + none.fp, 0);
  EXPECT_TRUE(std::isnan(none.precision()));
  EXPECT_DOUBLE_EQ(none.tpr(), 0.0);
}

TEST(Classification, AurocAndApMatchSklearnExample) {
  // NG/OK pairs: 0.8 beats both OK, 0.35 beats 0.1 only -> 3/4.
  EXPECT_DOUBLE_EQ(Auroc(SklearnExample()), 0.75);
  // Thresholds 0.8 (R .5, P 1), 0.4 (R .5, P .5), 0.35 (R 1, P 2/3), 0.1 (R 1, P .5):
  // AP = .5 * 1 + 0 * .5 + .5 * 2/3 + 0 = 0.8333...
  EXPECT_NEAR(AveragePrecision(SklearnExample()), 0.5 + 0.5 * 2.0 / 3.0, 1e-12);
}

TEST(Classification, RocAndPrCurves) {
  const Curve roc = RocCurve(SklearnExample());
  const std::vector<double> fpr = {0, 0, 0.5, 0.5, 1}, tpr = {0, 0.5, 0.5, 1, 1};
  EXPECT_EQ(roc.x, fpr);
  EXPECT_EQ(roc.y, tpr);
  ASSERT_EQ(roc.thresholds.size(), 5u);
  EXPECT_TRUE(std::isinf(roc.thresholds[0]));
  EXPECT_DOUBLE_EQ(roc.thresholds[1], 0.8);
  EXPECT_DOUBLE_EQ(roc.thresholds[4], 0.1);
  const Curve pr = PrCurve(SklearnExample());
  const std::vector<double> recall = {0, 0.5, 0.5, 1, 1};
  EXPECT_EQ(pr.x, recall);
  ASSERT_EQ(pr.y.size(), 5u);
  EXPECT_DOUBLE_EQ(pr.y[0], 1.0);
  EXPECT_DOUBLE_EQ(pr.y[2], 0.5);
  EXPECT_DOUBLE_EQ(pr.y[3], 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(pr.y[4], 0.5);
}

TEST(Classification, TiesCountHalf) {
  // NG 0.5, 0.5; OK 0.5, 0.2. Each NG ties one OK (1/2) and beats one (1): 3/4.
  const auto items = Items({{0.5, 1}, {0.5, 0}, {0.5, 1}, {0.2, 0}});
  EXPECT_DOUBLE_EQ(Auroc(items), 0.75);
  // One group at 0.5: R 1, P 2/3.
  EXPECT_DOUBLE_EQ(AveragePrecision(items), 2.0 / 3.0);
  // All tied: AUROC 1/2, AP = prevalence.
  const auto tied = Items({{0.3, 1}, {0.3, 0}, {0.3, 0}, {0.3, 0}});
  EXPECT_DOUBLE_EQ(Auroc(tied), 0.5);
  EXPECT_DOUBLE_EQ(AveragePrecision(tied), 0.25);
  EXPECT_EQ(RocCurve(tied).x.size(), 2u);  // (0,0) and (1,1)
}

TEST(Classification, OneClassIsNaN) {
  const auto only_ok = Items({{0.1, 0}, {0.7, 0}});
  EXPECT_TRUE(std::isnan(Auroc(only_ok)));
  EXPECT_TRUE(std::isnan(AveragePrecision(only_ok)));
  EXPECT_TRUE(RocCurve(only_ok).x.empty());
  EXPECT_TRUE(PrCurve(only_ok).x.empty());
  const auto only_ng = Items({{0.1, 1}, {0.7, 1}});
  EXPECT_TRUE(std::isnan(Auroc(only_ng)));
  EXPECT_DOUBLE_EQ(AveragePrecision(only_ng), 1.0);
  EXPECT_TRUE(std::isnan(Auroc({})));
}

TEST(Classification, ThresholdRules) {
  ThresholdRule rule;
  rule.kind = "max_f1";
  // F1 at 0.8: 2/3, 0.4: 1/2, 0.35: 4/5, 0.1: 2/3.
  EXPECT_DOUBLE_EQ(SelectThreshold(SklearnExample(), rule), 0.35);
  rule.kind = "target_tpr";
  rule.value = 0.5;
  EXPECT_DOUBLE_EQ(SelectThreshold(SklearnExample(), rule), 0.8);
  rule.value = 0.9;
  EXPECT_DOUBLE_EQ(SelectThreshold(SklearnExample(), rule), 0.35);
  rule.kind = "fixed";
  rule.value = 0.42;
  EXPECT_DOUBLE_EQ(SelectThreshold(SklearnExample(), rule), 0.42);
  rule.kind = "target_tpr";
  rule.value = 0.9;
  EXPECT_THROW(SelectThreshold(Items({{0.2, 0}}), rule), Error);
  rule.value = 1.5;
  EXPECT_THROW(rule.Check(), Error);
  rule.kind = "youden";
  try {
    rule.Check();
    FAIL() << "unknown kind accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.field(), "threshold.kind");
  }
}

// target_fpr needs only OK items: the lowest threshold flagging at most that
// share of them (predicted NG at score >= threshold).
TEST(Classification, TargetFprOnGoodItemsAlone) {
  std::vector<std::pair<double, int>> pairs;
  for (int i = 1; i <= 20; ++i) pairs.emplace_back(0.05 * i, 0);  // 0.05 .. 1.0
  const std::vector<ScoredItem> ok = Items(pairs);
  ThresholdRule rule;
  rule.kind = "target_fpr";
  rule.value = 0.1;  // at most 2 of 20 at or above
  const double t = SelectThreshold(ok, rule);
  EXPECT_DOUBLE_EQ(t, 0.95);
  int64_t flagged = 0;
  for (const auto& it : ok) flagged += it.score >= t ? 1 : 0;
  EXPECT_EQ(flagged, 2);
  rule.value = 0.12;  // 2.4 of 20: still 2
  EXPECT_DOUBLE_EQ(SelectThreshold(ok, rule), 0.95);
  // Ties: three OK items at the top score flag 3 of 20 (15 %) together, so a
  // 10 % target puts the threshold just above them.
  std::vector<ScoredItem> ties = ok;
  ties[17].score = ties[18].score = ties[19].score = 1.0;
  rule.value = 0.1;
  const double above = SelectThreshold(ties, rule);
  EXPECT_GT(above, 1.0);
  EXPECT_LT(above, 1.0 + 1e-12);
  // NG items do not move it.
  pairs.emplace_back(0.99, 1);
  pairs.emplace_back(0.02, 1);
  const std::vector<ScoredItem> mixed = Items(pairs);
  EXPECT_DOUBLE_EQ(SelectThreshold(mixed, rule), 0.95);
  EXPECT_THROW(SelectThreshold(Items({{0.3, 1}}), rule), Error);  // no OK item
  rule.value = 1.0;
  EXPECT_THROW(rule.Check(), Error);
}

TEST(Classification, TprByDepthBin) {
  std::vector<ScoredItem> items = Items({{0.9, 1}, {0.2, 1}, {0.6, 1}, {0.7, 1}, {0.8, 0}});
  items[0].depth_um = 25;  // bin [20, inf), detected
  items[1].depth_um = 5;   // bin [0, 10), missed
  items[2].depth_um = 12;  // bin [10, 20), detected
  // items[3] has no depth: not counted.
  items[4].depth_um = 15;  // OK: not counted
  const double inf = std::numeric_limits<double>::infinity();
  const auto bins = TprByDepthBin(items, 0.5, {0, 10, 20, inf});
  ASSERT_EQ(bins.size(), 3u);
  EXPECT_EQ(bins[0].ng, 1);
  EXPECT_EQ(bins[0].detected, 0);
  EXPECT_DOUBLE_EQ(bins[0].tpr(), 0.0);
  EXPECT_EQ(bins[1].ng, 1);
  EXPECT_EQ(bins[1].detected, 1);
  EXPECT_EQ(bins[2].ng, 1);
  EXPECT_DOUBLE_EQ(bins[2].hi_um, inf);
  EXPECT_TRUE(std::isnan(TprByDepthBin(items, 0.5, {100, 200})[0].tpr()));
  EXPECT_THROW(TprByDepthBin(items, 0.5, {10, 5}), Error);
  EXPECT_THROW(TprByDepthBin(items, 0.5, {10}), Error);
}

TEST(Classification, MetricsPerTypeRankEachTypeAgainstEveryOk) {
  // OK 0.1, 0.4, 0.6; pit NG 0.8, 0.5; scratch NG 0.3; one NG of both types 0.7;
  // one NG without a type (counted in the totals only).
  auto items =
      Items({{0.1, 0}, {0.4, 0}, {0.6, 0}, {0.8, 1}, {0.5, 1}, {0.3, 1}, {0.7, 1}, {0.9, 1}});
  items[3].types = {"pit"};
  items[4].types = {"pit"};
  items[5].types = {"scratch"};
  items[6].types = {"pit", "scratch"};
  items[0].types = {"ignored on OK"};
  const auto by = MetricsByType(items, 0.55);
  ASSERT_EQ(by.size(), 2u);
  EXPECT_EQ(by[0].type, "pit");
  EXPECT_EQ(by[0].ng, 3);
  EXPECT_EQ(by[0].ok, 3);
  EXPECT_EQ(by[0].detected, 2);  // 0.8 and 0.7
  EXPECT_DOUBLE_EQ(by[0].tpr(), 2.0 / 3.0);
  // pit {0.8, 0.5, 0.7} against OK {0.1, 0.4, 0.6}: 8 of 9 pairs ranked right.
  EXPECT_DOUBLE_EQ(by[0].auroc, 8.0 / 9.0);
  EXPECT_EQ(by[1].type, "scratch");
  EXPECT_EQ(by[1].ng, 2);
  EXPECT_EQ(by[1].detected, 1);
  // scratch {0.3, 0.7} against OK: 0.3 beats 0.1 only (1 of 3), 0.7 beats all (3).
  EXPECT_DOUBLE_EQ(by[1].auroc, 4.0 / 6.0);
  const auto j = ToJson(EvaluateScores(items, 0.55, {}));
  EXPECT_EQ(j["per_type"]["pit"]["ng"], 3);
  EXPECT_DOUBLE_EQ(j["per_type"]["scratch"]["tpr"].get<double>(), 0.5);
  EXPECT_FALSE(j["per_type"].contains("ignored on OK"));
  // Without types: an empty object; without OK items: AUROC null.
  EXPECT_TRUE(ToJson(EvaluateScores(Items({{0.2, 0}, {0.9, 1}}), 0.5, {}))["per_type"].empty());
  EXPECT_TRUE(std::isnan(MetricsByType({items[3]}, 0.5)[0].auroc));
}

TEST(Classification, BadLabelIsError) {
  EXPECT_THROW(Auroc(Items({{0.1, 2}})), Error);
  EXPECT_THROW(ConfusionAt(Items({{std::nan(""), 1}}), 0.5), Error);
}

TEST(Classification, JsonKeysAndNull) {
  auto items = SklearnExample();
  items[3].depth_um = 30;
  auto report = EvaluateScores(items, 0.5, {0, 10, std::numeric_limits<double>::infinity()});
  report.threshold_rule = "fixed";
  const auto j = ToJson(report);
  for (const char* key : {"tp", "fn", "fp", "tn", "tpr", "fpr", "precision", "f1", "auroc",
                          "average_precision", "threshold", "tpr_by_depth_bin", "roc", "pr"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_EQ(j["tp"], 1);
  EXPECT_EQ(j["fn"], 1);
  EXPECT_EQ(j["fp"], 0);
  EXPECT_EQ(j["tn"], 2);
  EXPECT_DOUBLE_EQ(j["auroc"].get<double>(), 0.75);
  ASSERT_EQ(j["tpr_by_depth_bin"].size(), 2u);
  EXPECT_TRUE(j["tpr_by_depth_bin"][0]["tpr"].is_null());  // no NG in [0, 10)
  EXPECT_TRUE(j["tpr_by_depth_bin"][1]["hi_um"].is_null());
  EXPECT_EQ(j["tpr_by_depth_bin"][1]["detected"], 1);
  EXPECT_TRUE(j["roc"]["thresholds"][0].is_null());
  EXPECT_EQ(j["roc"]["fpr"].size(), 5u);
  // Nothing predicted NG: precision null, and the dump is valid JSON.
  const auto none = ToJson(EvaluateScores(items, 2.0, {}));
  EXPECT_TRUE(none["precision"].is_null());
  EXPECT_NO_THROW(nlohmann::json::parse(none.dump()));
}

}  // namespace
}  // namespace flawforge::metrics
