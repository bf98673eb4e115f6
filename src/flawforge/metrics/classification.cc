#include "flawforge/metrics/classification.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "flawforge/util/error.h"

namespace flawforge::metrics {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

double Ratio(int64_t num, int64_t den) {
  return den == 0 ? kNaN : static_cast<double>(num) / static_cast<double>(den);
}

// Cumulative counts at each distinct score, scores in decreasing order
// (scikit-learn's _binary_clf_curve): predicting NG for score >= thresholds[i]
// gives tps[i] true and fps[i] false positives.
struct BinaryCounts {
  std::vector<double> thresholds;
  std::vector<int64_t> tps, fps;
};

void CheckItems(const std::vector<ScoredItem>& items) {
  for (const auto& it : items) {
    if (it.label != 0 && it.label != 1) {
      throw Error("label " + std::to_string(it.label) + " is neither 0 (OK) nor 1 (NG)", it.path,
                  "give every scored item the label 0 or 1");
    }
    if (std::isnan(it.score)) {
      throw Error("score is NaN", it.path, "check the classifier's output");
    }
  }
}

BinaryCounts CountsByThreshold(const std::vector<ScoredItem>& items) {
  CheckItems(items);
  std::vector<size_t> order(items.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return items[a].score > items[b].score; });
  BinaryCounts c;
  int64_t tp = 0, fp = 0;
  for (size_t k = 0; k < order.size(); ++k) {
    const ScoredItem& it = items[order[k]];
    (it.label == 1 ? tp : fp) += 1;
    // Close a group at the last item of each run of equal scores.
    if (k + 1 == order.size() || items[order[k + 1]].score != it.score) {
      c.thresholds.push_back(it.score);
      c.tps.push_back(tp);
      c.fps.push_back(fp);
    }
  }
  return c;
}

}  // namespace

double Confusion::tpr() const { return Ratio(tp, tp + fn); }
double Confusion::fpr() const { return Ratio(fp, fp + tn); }
double Confusion::precision() const { return Ratio(tp, tp + fp); }
double Confusion::f1() const { return Ratio(2 * tp, 2 * tp + fp + fn); }

double DepthBin::tpr() const { return Ratio(detected, ng); }
double TypeMetrics::tpr() const { return Ratio(detected, ng); }

Confusion ConfusionAt(const std::vector<ScoredItem>& items, double threshold) {
  CheckItems(items);
  Confusion c;
  for (const auto& it : items) {
    const bool predicted_ng = it.score >= threshold;
    if (it.label == 1) {
      (predicted_ng ? c.tp : c.fn) += 1;
    } else {
      (predicted_ng ? c.fp : c.tn) += 1;
    }
  }
  return c;
}

Curve RocCurve(const std::vector<ScoredItem>& items) {
  const BinaryCounts c = CountsByThreshold(items);
  Curve roc;
  if (c.tps.empty()) return roc;
  const int64_t pos = c.tps.back(), neg = c.fps.back();
  if (pos == 0 || neg == 0) return roc;  // undefined with one class
  roc.x.push_back(0.0);
  roc.y.push_back(0.0);
  roc.thresholds.push_back(kInf);
  for (size_t i = 0; i < c.tps.size(); ++i) {
    roc.x.push_back(Ratio(c.fps[i], neg));
    roc.y.push_back(Ratio(c.tps[i], pos));
    roc.thresholds.push_back(c.thresholds[i]);
  }
  return roc;
}

Curve PrCurve(const std::vector<ScoredItem>& items) {
  const BinaryCounts c = CountsByThreshold(items);
  Curve pr;
  if (c.tps.empty() || c.tps.back() == 0) return pr;  // recall undefined without NG
  const int64_t pos = c.tps.back();
  // scikit-learn's end point (recall 0, precision 1) comes first here, above
  // every score.
  pr.x.push_back(0.0);
  pr.y.push_back(1.0);
  pr.thresholds.push_back(kInf);
  for (size_t i = 0; i < c.tps.size(); ++i) {
    pr.x.push_back(Ratio(c.tps[i], pos));
    pr.y.push_back(Ratio(c.tps[i], c.tps[i] + c.fps[i]));
    pr.thresholds.push_back(c.thresholds[i]);
  }
  return pr;
}

double Auroc(const std::vector<ScoredItem>& items) {
  const Curve roc = RocCurve(items);
  if (roc.x.empty()) return kNaN;
  // Trapezoids over the distinct-threshold points: a group of tied scores is
  // one diagonal segment, so each tied (NG, OK) pair counts one half.
  double area = 0.0;
  for (size_t i = 1; i < roc.x.size(); ++i) {
    area += (roc.x[i] - roc.x[i - 1]) * (roc.y[i] + roc.y[i - 1]) * 0.5;
  }
  return area;
}

double AveragePrecision(const std::vector<ScoredItem>& items) {
  const Curve pr = PrCurve(items);
  if (pr.x.empty()) return kNaN;
  // AP = sum_n (R_n - R_{n-1}) P_n, no interpolation (scikit-learn).
  double ap = 0.0;
  for (size_t i = 1; i < pr.x.size(); ++i) ap += (pr.x[i] - pr.x[i - 1]) * pr.y[i];
  return ap;
}

void ThresholdRule::Check() const {
  if (kind == "target_tpr") {
    FF_CHECK_OPTION(value > 0.0 && value <= 1.0, "threshold.value",
                    "for target_tpr give the TPR to reach, in (0, 1], e.g. 0.95");
  } else if (kind == "target_fpr") {
    FF_CHECK_OPTION(value >= 0.0 && value < 1.0, "threshold.value",
                    "for target_fpr give the largest share of OK items to flag, in [0, 1), "
                    "e.g. 0.05");
  } else if (kind == "fixed") {
    FF_CHECK_OPTION(std::isfinite(value), "threshold.value", "give a finite score threshold");
  } else if (kind != "max_f1") {
    throw Error("unknown threshold rule '" + kind + "'", {},
                "use one of: target_tpr, target_fpr, max_f1, fixed")
        .WithField("threshold.kind");
  }
}

double SelectThreshold(const std::vector<ScoredItem>& items, const ThresholdRule& rule) {
  rule.Check();
  if (rule.kind == "fixed") return rule.value;
  const BinaryCounts c = CountsByThreshold(items);
  if (rule.kind == "target_fpr") {
    if (c.fps.empty() || c.fps.back() == 0) {
      throw Error("cannot choose a threshold by target_fpr: the set has no OK item", {},
                  "give good (OK) images to set the threshold on");
    }
    // Thresholds decrease along c, FPR increases: the last within the target
    // is the lowest. If even the highest score of an OK item flags too many,
    // the threshold goes just above it (nothing is flagged).
    const int64_t neg = c.fps.back();
    double best = std::nextafter(c.thresholds.front(), std::numeric_limits<double>::infinity());
    for (size_t i = 0; i < c.fps.size(); ++i) {
      if (Ratio(c.fps[i], neg) > rule.value) break;
      best = c.thresholds[i];
    }
    return best;
  }
  if (c.tps.empty() || c.tps.back() == 0) {
    throw Error("cannot choose a threshold by " + rule.kind + ": the set has no NG item", {},
                "use a validation split with NG items, or threshold kind 'fixed'");
  }
  const int64_t pos = c.tps.back();
  if (rule.kind == "target_tpr") {
    // Thresholds decrease along c, TPR increases: the first reaching the target is the highest.
    for (size_t i = 0; i < c.tps.size(); ++i) {
      if (Ratio(c.tps[i], pos) >= rule.value) return c.thresholds[i];
    }
    return c.thresholds.back();  // TPR 1 at the lowest score; not reached only by rounding
  }
  // max_f1: the highest threshold among those with the best F1.
  double best_f1 = -1.0, best = c.thresholds.front();
  for (size_t i = 0; i < c.tps.size(); ++i) {
    const int64_t fn = pos - c.tps[i];
    const double f1 = Ratio(2 * c.tps[i], 2 * c.tps[i] + c.fps[i] + fn);
    if (f1 > best_f1) {
      best_f1 = f1;
      best = c.thresholds[i];
    }
  }
  return best;
}

std::vector<DepthBin> TprByDepthBin(const std::vector<ScoredItem>& items, double threshold,
                                    const std::vector<double>& edges_um) {
  if (edges_um.size() == 1) {
    throw Error("one depth-bin edge makes no bin", {}, "give at least two edges, e.g. 0 10 inf");
  }
  for (size_t i = 0; i < edges_um.size(); ++i) {
    if (std::isnan(edges_um[i]) || (i > 0 && !(edges_um[i] > edges_um[i - 1]))) {
      throw Error("depth-bin edges must increase strictly", {},
                  "give increasing edges in µm, e.g. 0 10 20 inf");
    }
  }
  CheckItems(items);
  std::vector<DepthBin> bins;
  for (size_t i = 0; i + 1 < edges_um.size(); ++i) {
    DepthBin b;
    b.lo_um = edges_um[i];
    b.hi_um = edges_um[i + 1];
    bins.push_back(b);
  }
  for (const auto& it : items) {
    if (it.label != 1 || std::isnan(it.depth_um)) continue;
    for (auto& b : bins) {
      if (it.depth_um >= b.lo_um && it.depth_um < b.hi_um) {
        ++b.ng;
        if (it.score >= threshold) ++b.detected;
        break;
      }
    }
  }
  return bins;
}

std::vector<TypeMetrics> MetricsByType(const std::vector<ScoredItem>& items, double threshold) {
  CheckItems(items);
  std::vector<std::string> types;
  for (const auto& it : items) {
    if (it.label == 1) types.insert(types.end(), it.types.begin(), it.types.end());
  }
  std::sort(types.begin(), types.end());
  types.erase(std::unique(types.begin(), types.end()), types.end());
  std::vector<ScoredItem> ok;
  for (const auto& it : items) {
    if (it.label == 0) ok.push_back(it);
  }
  std::vector<TypeMetrics> out;
  for (const auto& type : types) {
    TypeMetrics m;
    m.type = type;
    m.ok = static_cast<int64_t>(ok.size());
    std::vector<ScoredItem> subset = ok;
    for (const auto& it : items) {
      if (it.label != 1 || std::find(it.types.begin(), it.types.end(), type) == it.types.end()) {
        continue;
      }
      ++m.ng;
      if (it.score >= threshold) ++m.detected;
      subset.push_back(it);
    }
    m.auroc = Auroc(subset);
    out.push_back(std::move(m));
  }
  return out;
}

ClassificationReport EvaluateScores(const std::vector<ScoredItem>& items, double threshold,
                                    const std::vector<double>& depth_edges_um) {
  ClassificationReport r;
  r.threshold = threshold;
  r.confusion = ConfusionAt(items, threshold);
  r.auroc = Auroc(items);
  r.average_precision = AveragePrecision(items);
  r.roc = RocCurve(items);
  r.pr = PrCurve(items);
  if (!depth_edges_um.empty()) r.depth_bins = TprByDepthBin(items, threshold, depth_edges_um);
  r.by_type = MetricsByType(items, threshold);
  return r;
}

namespace {

// A finite number, or null (JSON has neither NaN nor infinity).
nlohmann::json Num(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }

nlohmann::json Array(const std::vector<double>& v) {
  nlohmann::json a = nlohmann::json::array();
  for (double x : v) a.push_back(Num(x));
  return a;
}

}  // namespace

nlohmann::json ToJson(const ClassificationReport& report) {
  const Confusion& c = report.confusion;
  nlohmann::json j;
  j["tp"] = c.tp;
  j["fn"] = c.fn;
  j["fp"] = c.fp;
  j["tn"] = c.tn;
  j["tpr"] = Num(c.tpr());
  j["fpr"] = Num(c.fpr());
  j["precision"] = Num(c.precision());
  j["f1"] = Num(c.f1());
  j["auroc"] = Num(report.auroc);
  j["average_precision"] = Num(report.average_precision);
  j["threshold"] = Num(report.threshold);
  j["threshold_rule"] = report.threshold_rule;
  nlohmann::json bins = nlohmann::json::array();
  for (const auto& b : report.depth_bins) {
    // hi_um null = open-ended bin.
    bins.push_back({{"lo_um", Num(b.lo_um)},
                    {"hi_um", Num(b.hi_um)},
                    {"ng", b.ng},
                    {"detected", b.detected},
                    {"tpr", Num(b.tpr())}});
  }
  j["tpr_by_depth_bin"] = bins;
  nlohmann::json per_type = nlohmann::json::object();
  for (const auto& t : report.by_type) {
    per_type[t.type] = {{"ng", t.ng},
                        {"detected", t.detected},
                        {"ok", t.ok},
                        {"tpr", Num(t.tpr())},
                        {"auroc", Num(t.auroc)}};
  }
  j["per_type"] = per_type;
  // The first point's threshold (above every score) is null.
  j["roc"] = {{"fpr", Array(report.roc.x)},
              {"tpr", Array(report.roc.y)},
              {"thresholds", Array(report.roc.thresholds)}};
  j["pr"] = {{"recall", Array(report.pr.x)},
             {"precision", Array(report.pr.y)},
             {"thresholds", Array(report.pr.thresholds)}};
  return j;
}

}  // namespace flawforge::metrics
