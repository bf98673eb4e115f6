// Binary OK/NG classification metrics from per-item scores: the confusion
// matrix at a threshold, threshold selection, ROC and PR curves, AUROC,
// average precision and TPR per defect-depth bin (paper §5).
//
// Conventions: label 1 = NG (defect, the positive class), 0 = OK; a higher
// score means "more likely NG"; an item is predicted NG when score >= threshold.
#pragma once

#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace flawforge::metrics {

// One scored test item.
struct ScoredItem {
  // Classifier score (e.g. softmax probability of NG).
  double score = 0.0;
  // Ground truth: 1 = NG, 0 = OK.
  int label = 0;
  // Max defect depth in µm for NG items when known; NaN otherwise.
  double depth_um = std::numeric_limits<double>::quiet_NaN();
  // Where the item came from (image path); for the report's gallery.
  std::string path;
  // Defect types of an NG item (sorted, e.g. {"Blowhole"}), for metrics per
  // type; empty when unknown. Ignored for OK items.
  std::vector<std::string> types;
};

// Counts at one threshold, and the rates derived from them (NaN where the
// denominator is 0, e.g. TPR of a set with no NG).
struct Confusion {
  int64_t tp = 0, fn = 0, fp = 0, tn = 0;
  double tpr() const;
  double fpr() const;
  double precision() const;
  double f1() const;
};

// Confusion matrix of `items` at `threshold` (NG when score >= threshold).
Confusion ConfusionAt(const std::vector<ScoredItem>& items, double threshold);

// A curve as parallel arrays, one point per distinct threshold, ordered by
// decreasing threshold (ROC: x = FPR, y = TPR, from (0, 0) to (1, 1);
// PR: x = recall, y = precision).
struct Curve {
  std::vector<double> x, y, thresholds;
};
// The first point lies above every score (threshold +inf): ROC (0, 0), PR
// (recall 0, precision 1) as scikit-learn's end point. Empty when undefined:
// ROC with one class absent, PR without NG. Labels other than 0 / 1 and NaN
// scores throw flawforge::Error (in every function here).
Curve RocCurve(const std::vector<ScoredItem>& items);
Curve PrCurve(const std::vector<ScoredItem>& items);

// Area under the ROC curve (ties count half, as scikit-learn's roc_auc_score);
// NaN when one class is absent.
double Auroc(const std::vector<ScoredItem>& items);
// Average precision as scikit-learn's average_precision_score (step-wise sum
// of precision times recall increments); NaN when there is no NG.
double AveragePrecision(const std::vector<ScoredItem>& items);

// How the operating threshold is chosen (on a validation split).
struct ThresholdRule {
  // "target_tpr" (the highest threshold reaching `value` TPR), "target_fpr"
  // (the lowest threshold at which at most `value` of the OK items score at
  // or above it: needs no NG item, so good photos alone can set it),
  // "max_f1", or "fixed" (threshold = value).
  std::string kind = "max_f1";
  double value = 0.95;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};
// Threshold chosen on `items` by `rule`; throws flawforge::Error when the rule
// cannot be applied (e.g. target_tpr on a set without NG).
double SelectThreshold(const std::vector<ScoredItem>& items, const ThresholdRule& rule);

// TPR of the NG items whose depth falls in each bin [edges[i], edges[i+1]);
// use +inf as the last edge for an open-ended bin. NG items without a depth
// or outside every bin are not counted.
struct DepthBin {
  double lo_um = 0.0, hi_um = 0.0;
  int64_t ng = 0;        // NG items in the bin
  int64_t detected = 0;  // of which predicted NG
  double tpr() const;    // NaN when ng == 0
};
std::vector<DepthBin> TprByDepthBin(const std::vector<ScoredItem>& items, double threshold,
                                    const std::vector<double>& edges_um);

// One defect type's NG items against every OK item of the set: how well the
// classifier catches that kind of defect (an NG item of several types counts
// for each).
struct TypeMetrics {
  std::string type;
  int64_t ng = 0;        // NG items of this type
  int64_t detected = 0;  // of which predicted NG at the threshold
  int64_t ok = 0;        // OK items they were ranked against
  double tpr() const;    // NaN when ng == 0
  // AUROC of this type's NG items against all OK items; NaN without OK items.
  double auroc = 0.0;
};
// Metrics per defect type, in type order; empty when no NG item names a type.
std::vector<TypeMetrics> MetricsByType(const std::vector<ScoredItem>& items, double threshold);

// Everything `flawforge evaluate` reports about one scored test set.
struct ClassificationReport {
  double threshold = 0.5;
  std::string threshold_rule;  // how it was chosen, e.g. "max_f1 on synthetic val"
  Confusion confusion;
  double auroc = 0.0, average_precision = 0.0;
  Curve roc, pr;
  std::vector<DepthBin> depth_bins;
  std::vector<TypeMetrics> by_type;
};
ClassificationReport EvaluateScores(const std::vector<ScoredItem>& items, double threshold,
                                    const std::vector<double>& depth_edges_um);

// metrics.json content: keys tp, fn, fp, tn, tpr, fpr, precision, f1, auroc,
// average_precision, threshold, tpr_by_depth_bin (a list of
// {lo_um, hi_um, ng, detected, tpr}), per_type (an object keyed by defect type
// of {ng, detected, ok, tpr, auroc}; empty when no item names a type), plus
// roc / pr curves; NaN as null.
nlohmann::json ToJson(const ClassificationReport& report);

}  // namespace flawforge::metrics
