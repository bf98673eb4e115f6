// Probability of detection from hit/miss data, as non-destructive testing
// estimates it (MIL-HDBK-1823A, "hit/miss"): a generalised linear model in
// the log of the defect size,
//
//   POD(a) = F((ln a - mu) / sigma),   F = logistic (logit link) or Phi (probit link),
//
// fitted by maximum likelihood (Newton's method with step halving), and the
// size a90/95 that is detected with 90 % probability at 95 % confidence: the
// one-sided upper bound on a90 by the likelihood ratio (the profile
// likelihood of ln a90 against the chi-square quantile with one degree of
// freedom at 0.90, i.e. a one-sided 95 % bound). No libtorch here: the
// scores come from the caller.
#pragma once

#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace flawforge::metrics {

// One inspected defect: its size (> 0, in the unit of the analysis, e.g. µm
// of depth) and whether it was detected.
struct HitMiss {
  double size = 0.0;
  bool hit = false;
};

// The link between the linear predictor and the probability.
enum class PodLink {
  // Logistic F (the log-odds are linear in ln a); the handbook's default.
  kLogit,
  // Standard normal F (a lognormal detection threshold).
  kProbit,
};
// "logit" or "probit"; and back (throws flawforge::Error naming "--link").
const char* PodLinkName(PodLink link);
PodLink ParsePodLink(const std::string& text);

// Why a fit has no (or only part of a) result. Every status but kOk leaves
// the values it cannot give as NaN and says why in PodFit::message.
enum class PodStatus {
  kOk,
  // Fewer than PodOptions::min_points points, or fewer than 2 hits or 2 misses.
  kTooFewPoints,
  kAllHits,
  kAllMisses,
  // Every miss is no larger than every hit: the maximum likelihood slope is
  // infinite, so POD jumps from 0 to 1 somewhere between the largest miss and
  // the smallest hit (PodFit::separation_low / separation_high).
  kSeparated,
  // The fitted POD falls with size (sigma would be negative).
  kDecreasing,
  // Newton's method did not converge in PodOptions::max_iterations.
  kNotConverged,
};
const char* PodStatusName(PodStatus status);

struct PodOptions {
  PodLink link = PodLink::kLogit;
  // Fewest points to fit at all.
  int min_points = 10;
  // Confidence of the one-sided bound on a90 (0.95: a90/95).
  double confidence = 0.95;
  // Newton iterations at most.
  int max_iterations = 100;
  // How a90/95 is found: "lr_bootstrap" (the profile likelihood of ln a90,
  // its critical value calibrated by a parametric bootstrap of the signed
  // root: close to the nominal coverage with tens of points) or "lr" (the
  // chi-square critical value: asymptotic, a little short of nominal below a
  // few hundred points).
  std::string bound = "lr_bootstrap";
  // Bootstrap data sets for "lr_bootstrap".
  int bootstrap_samples = 400;
  // Seed of the bootstrap: the fit is a pure function of (data, options).
  uint64_t seed = 0;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

struct PodFit {
  PodStatus status = PodStatus::kTooFewPoints;
  // What went wrong, for the user; empty when status is kOk.
  std::string message;
  PodLink link = PodLink::kLogit;
  double confidence = 0.95;
  // PodOptions::bound, and the deviance of ln a90 from its estimate at the
  // bound (chi-square(1) at 2 * confidence - 1 for "lr"; the squared
  // bootstrap quantile for "lr_bootstrap"; +inf when unbounded).
  std::string bound = "lr_bootstrap";
  double critical_deviance = std::numeric_limits<double>::quiet_NaN();
  int64_t points = 0, hits = 0, misses = 0;
  // Smallest and largest size in the data.
  double min_size = std::numeric_limits<double>::quiet_NaN();
  double max_size = std::numeric_limits<double>::quiet_NaN();
  // The curve: POD(a) = F((ln a - mu) / sigma).
  double mu = std::numeric_limits<double>::quiet_NaN();
  double sigma = std::numeric_limits<double>::quiet_NaN();
  // Sizes detected with probability 0.5 and 0.9 (exp(mu), exp(mu + sigma F^-1(0.9))).
  double a50 = std::numeric_limits<double>::quiet_NaN();
  double a90 = std::numeric_limits<double>::quiet_NaN();
  // One-sided upper confidence bound on a90 (a90/95 at confidence 0.95).
  // NaN when not bounded (see a90_bounded) or when the fit failed.
  double a90_95 = std::numeric_limits<double>::quiet_NaN();
  // False when the likelihood ratio region holds curves that never reach
  // 0.9 (the data do not show POD rising with size strongly enough: the
  // deviance of the fit against a constant POD is below the chi-square
  // critical value); a90_95 is then NaN and `message` says so.
  bool a90_bounded = false;
  // a90_95 lies beyond the largest size tested: an extrapolation.
  bool a90_95_extrapolated = false;
  // Maximised log-likelihood, and that of a constant POD (the share of hits).
  double log_likelihood = std::numeric_limits<double>::quiet_NaN();
  double null_log_likelihood = std::numeric_limits<double>::quiet_NaN();
  // kSeparated: the largest miss and the smallest hit.
  double separation_low = std::numeric_limits<double>::quiet_NaN();
  double separation_high = std::numeric_limits<double>::quiet_NaN();
  int iterations = 0;
  bool ok() const { return status == PodStatus::kOk; }
};

// Fits the POD curve to `data`. Throws flawforge::Error for a size that is
// not finite and positive (it has no logarithm) or bad options; degenerate
// data (too few points, all hits, all misses, separation, a falling curve)
// give a PodFit with that status, NaN values and a message, never an
// unflagged NaN.
PodFit FitPod(const std::vector<HitMiss>& data, const PodOptions& options = {});

// POD at size `a` under the fitted curve (NaN unless fit.ok()).
double PodAt(const PodFit& fit, double a);

// The lower confidence bound on POD at size `a` (at fit.confidence, one-sided,
// by the likelihood ratio: the smallest POD(a) of the curves whose deviance
// from the fit is within the chi-square critical value), for the plot's
// bound curve; NaN unless fit.ok(). `data` must be the data of the fit.
double PodLowerBoundAt(const std::vector<HitMiss>& data, const PodFit& fit, double a);

// The chi-square quantile with one degree of freedom at probability p.
double ChiSquare1Quantile(double p);

// The fit as JSON (NaN as null): status, message, link, counts, mu, sigma,
// a50, a90, a90_95, a90_bounded, a90_95_extrapolated, log-likelihoods.
nlohmann::json ToJson(const PodFit& fit);

}  // namespace flawforge::metrics
