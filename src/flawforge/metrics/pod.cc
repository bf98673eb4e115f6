#include "flawforge/metrics/pod.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>

#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/strings.h"

namespace flawforge::metrics {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = 3.14159265358979323846;
// The bootstrap's random stream (the first one free for extensions, Stream::kUser).
constexpr Stream kPodBootstrapStream = Stream::kUser;

// log F(u), the derivative of log F and its second derivative, at u.
// F is symmetric (1 - F(u) = F(-u)) for both links, so a hit contributes
// log F(eta) and a miss log F(-eta).
struct LinkTerms {
  double log_p = 0.0, d1 = 0.0, d2 = 0.0;
};

LinkTerms Terms(PodLink link, double u) {
  LinkTerms t;
  if (link == PodLink::kLogit) {
    t.log_p = u >= 0 ? -std::log1p(std::exp(-u)) : u - std::log1p(std::exp(u));
    const double f_neg = 1.0 / (1.0 + std::exp(u));  // F(-u) = 1 - F(u)
    t.d1 = f_neg;
    t.d2 = -f_neg * (1.0 - f_neg);
    return t;
  }
  // Probit: d/du log Phi(u) is the inverse Mills ratio phi(u) / Phi(u).
  double mills = 0.0;
  if (u > -35.0) {
    const double phi = std::exp(-0.5 * u * u) / std::sqrt(2.0 * kPi);
    const double cdf = 0.5 * std::erfc(-u / std::sqrt(2.0));
    t.log_p = u > 0 ? std::log1p(-0.5 * std::erfc(u / std::sqrt(2.0))) : std::log(cdf);
    mills = phi / cdf;
  } else {
    // Far in the tail Phi underflows; its asymptotic series does not.
    t.log_p = -0.5 * u * u - std::log(-u) - 0.5 * std::log(2.0 * kPi);
    mills = -u - 1.0 / u;
  }
  t.d1 = mills;
  t.d2 = -mills * (u + mills);
  return t;
}

double Cdf(PodLink link, double u) {
  if (link == PodLink::kLogit) return 1.0 / (1.0 + std::exp(-u));
  return 0.5 * std::erfc(-u / std::sqrt(2.0));
}

// The standard normal quantile, by Newton's method on Phi (well conditioned
// for the probabilities this file asks for, 0.5 .. 0.999).
double NormalQuantile(double p) {
  FF_CHECK(p > 0.0 && p < 1.0);
  double z = 0.0;
  for (int i = 0; i < 100; ++i) {
    const double step =
        (Cdf(PodLink::kProbit, z) - p) / (std::exp(-0.5 * z * z) / std::sqrt(2.0 * kPi));
    z -= std::clamp(step, -2.0, 2.0);
    if (std::abs(step) < 1e-14) break;
  }
  return z;
}

double Quantile(PodLink link, double p) {
  return link == PodLink::kLogit ? std::log(p / (1.0 - p)) : NormalQuantile(p);
}

// The data as the model sees them: x = ln(size), s = +1 (hit) or -1 (miss).
struct Points {
  std::vector<double> x, s;
};

Points ToPoints(const std::vector<HitMiss>& data) {
  Points p;
  for (const HitMiss& h : data) {
    p.x.push_back(std::log(h.size));
    p.s.push_back(h.hit ? 1.0 : -1.0);
  }
  return p;
}

// Log-likelihood of eta_i = b0 + b1 * x_i.
double LogLikelihood(PodLink link, const Points& p, double b0, double b1) {
  double sum = 0.0;
  for (size_t i = 0; i < p.x.size(); ++i) sum += Terms(link, p.s[i] * (b0 + b1 * p.x[i])).log_p;
  return sum;
}

// The maximum likelihood estimate of eta = beta0 + beta1 * x.
struct Mle {
  double beta0 = 0.0, beta1 = 0.0, log_likelihood = kNaN;
  int iterations = 0;
  bool converged = false;
};

double NullLogLikelihood(int64_t hits, int64_t misses) {
  const double share = static_cast<double>(hits) / static_cast<double>(hits + misses);
  return static_cast<double>(hits) * std::log(share) +
         static_cast<double>(misses) * std::log1p(-share);
}

// Newton's method on standardised x (z = (x - m) / sd) with step halving,
// from a constant POD at the share of hits; the log-likelihood is concave in
// (beta0, beta1) for both links, so every step that does not fall is safe.
Mle FitMle(PodLink link, const Points& p, int max_iterations) {
  double m = 0.0, sd = 0.0, hits = 0.0;
  for (size_t i = 0; i < p.x.size(); ++i) {
    m += p.x[i];
    hits += p.s[i] > 0 ? 1.0 : 0.0;
  }
  m /= static_cast<double>(p.x.size());
  for (const double x : p.x) sd += (x - m) * (x - m);
  sd = std::sqrt(sd / static_cast<double>(p.x.size()));
  Points z = p;
  for (double& x : z.x) x = (x - m) / sd;
  const double share = hits / static_cast<double>(p.x.size());
  std::array<double, 2> b = {Quantile(link, share), 0.0};
  double ll = LogLikelihood(link, z, b[0], b[1]);
  Mle out;
  for (out.iterations = 1; out.iterations <= max_iterations; ++out.iterations) {
    double g0 = 0.0, g1 = 0.0, h00 = 0.0, h01 = 0.0, h11 = 0.0;
    for (size_t i = 0; i < z.x.size(); ++i) {
      const LinkTerms t = Terms(link, z.s[i] * (b[0] + b[1] * z.x[i]));
      g0 += z.s[i] * t.d1;
      g1 += z.s[i] * t.d1 * z.x[i];
      h00 += t.d2;
      h01 += t.d2 * z.x[i];
      h11 += t.d2 * z.x[i] * z.x[i];
    }
    const double det = h00 * h11 - h01 * h01;
    if (!(det > 0.0)) break;  // not negative definite: nothing left to climb
    const double s0 = -(h11 * g0 - h01 * g1) / det, s1 = -(h00 * g1 - h01 * g0) / det;
    double step = 1.0, next = ll;
    int k = 0;
    for (; k < 40; ++k, step *= 0.5) {
      next = LogLikelihood(link, z, b[0] + step * s0, b[1] + step * s1);
      if (next >= ll) break;
    }
    if (k == 40) step = 0.0;  // no step climbs: at the maximum to rounding
    b = {b[0] + step * s0, b[1] + step * s1};
    ll = std::max(ll, next);
    if (std::abs(step * s0) + std::abs(step * s1) < 1e-10 || std::abs(g0) + std::abs(g1) < 1e-10) {
      out.converged = std::isfinite(ll);
      break;
    }
  }
  out.beta1 = b[1] / sd;
  out.beta0 = b[0] - b[1] * m / sd;
  out.log_likelihood = ll;
  return out;
}

// The largest log-likelihood of the curves with eta(x0) = t and a slope
// >= 0: eta_i = t + b * (x_i - x0), concave in b, maximised by a safeguarded
// Newton search for the root of the derivative.
double ProfileLogLikelihood(PodLink link, const Points& p, double x0, double t) {
  const auto derivs = [&](double b, double* g1, double* g2) {
    double a1 = 0.0, a2 = 0.0;
    for (size_t i = 0; i < p.x.size(); ++i) {
      const double d = p.x[i] - x0;
      const LinkTerms lt = Terms(link, p.s[i] * (t + b * d));
      a1 += p.s[i] * d * lt.d1;
      a2 += d * d * lt.d2;
    }
    *g1 = a1;
    *g2 = a2;
  };
  const auto ll = [&](double b) {
    double sum = 0.0;
    for (size_t i = 0; i < p.x.size(); ++i) {
      sum += Terms(link, p.s[i] * (t + b * (p.x[i] - x0))).log_p;
    }
    return sum;
  };
  double g1 = 0.0, g2 = 0.0;
  derivs(0.0, &g1, &g2);
  if (g1 <= 0.0) return ll(0.0);
  double spread = 0.0;
  for (const double x : p.x) spread = std::max(spread, std::abs(x - x0));
  const double unit = 1.0 / std::max(spread, 1e-12);
  double lo = 0.0, hi = unit;
  for (int k = 0; k < 60; ++k) {
    derivs(hi, &g1, &g2);
    if (g1 <= 0.0) break;
    lo = hi;
    hi *= 2.0;
  }
  if (g1 > 0.0) return ll(hi);  // rising still at an absurd slope: its supremum, near enough
  double b = 0.5 * (lo + hi);
  for (int k = 0; k < 100 && hi - lo > 1e-12 * (1.0 + hi); ++k) {
    derivs(b, &g1, &g2);
    if (std::abs(g1) < 1e-12) break;  // before b moves: b is the maximum
    if (g1 > 0.0) {
      lo = b;
    } else {
      hi = b;
    }
    const double newton = g2 < 0.0 ? b - g1 / g2 : kNaN;
    b = (std::isfinite(newton) && newton > lo && newton < hi) ? newton : 0.5 * (lo + hi);
  }
  return ll(b);
}

// The critical deviance of the bound: chi-square(1) at 2 * confidence - 1
// (a one-sided bound at `confidence` is one side of a two-sided region at
// 2 * confidence - 1).
double CriticalDeviance(double confidence) { return ChiSquare1Quantile(2.0 * confidence - 1.0); }

PodFit Flagged(PodFit fit, PodStatus status, std::string message) {
  fit.status = status;
  fit.message = std::move(message);
  return fit;
}

bool Separated(const Points& p) {
  double max_miss = -HUGE_VAL, min_hit = HUGE_VAL, max_hit = -HUGE_VAL, min_miss = HUGE_VAL;
  for (size_t i = 0; i < p.x.size(); ++i) {
    if (p.s[i] > 0) {
      min_hit = std::min(min_hit, p.x[i]);
      max_hit = std::max(max_hit, p.x[i]);
    } else {
      max_miss = std::max(max_miss, p.x[i]);
      min_miss = std::min(min_miss, p.x[i]);
    }
  }
  // All hits or all misses are separated too (one side is empty).
  return max_miss <= min_hit || max_hit < min_miss;
}

// The signed root of the deviance of ln a90 = q, sign(q - q_hat) sqrt(D(q)),
// is N(0, 1) only asymptotically; with tens of points it is skewed, and the
// chi-square bound covers a90 in about 93 % of data sets, not 95 %. Its
// `confidence` quantile is taken here from a parametric bootstrap instead:
// hit/miss data drawn from the fitted curve at the same sizes, refitted,
// and the signed root of the fitted curve's ln a90 under each refit. A
// bootstrap data set without a finite fit (separated, all hits or misses, a
// falling curve) counts as +infinity, which can only widen the bound.
double BootstrapSignedRootQuantile(const Points& p, const PodOptions& o, const PodFit& fit) {
  const double z90 = Quantile(o.link, 0.9);
  const double q_hat = fit.mu + fit.sigma * z90;
  std::vector<double> pod(p.x.size());
  for (size_t i = 0; i < p.x.size(); ++i) pod[i] = Cdf(o.link, (p.x[i] - fit.mu) / fit.sigma);
  Rng rng(o.seed, 0, kPodBootstrapStream);
  std::vector<double> roots;
  Points y = p;
  for (int b = 0; b < o.bootstrap_samples; ++b) {
    for (size_t i = 0; i < p.x.size(); ++i) y.s[i] = rng.Uniform() < pod[i] ? 1.0 : -1.0;
    double root = HUGE_VAL;
    if (!Separated(y)) {
      const Mle m = FitMle(o.link, y, o.max_iterations);
      if (m.converged && m.beta1 > 0.0) {
        const double q_star = (z90 - m.beta0) / m.beta1;
        const double d = 2.0 * (m.log_likelihood - ProfileLogLikelihood(o.link, y, q_hat, z90));
        root = std::copysign(std::sqrt(std::max(d, 0.0)), q_hat - q_star);
      }
    }
    roots.push_back(root);
  }
  std::sort(roots.begin(), roots.end());
  const auto k = static_cast<size_t>(std::ceil(o.confidence * static_cast<double>(roots.size())));
  return roots[std::min(roots.size(), std::max<size_t>(k, 1)) - 1];
}

// The one-sided upper bound on ln a90 by the profile likelihood; sets
// a90_95, a90_bounded, critical_deviance and the message of an unbounded one.
void BoundA90(const Points& p, const PodOptions& o, PodFit& fit) {
  double c = CriticalDeviance(o.confidence);
  if (o.bound == "lr_bootstrap") {
    const double k = BootstrapSignedRootQuantile(p, o, fit);
    c = std::isfinite(k) ? std::max(k, 0.0) * std::max(k, 0.0) : HUGE_VAL;
  }
  fit.critical_deviance = c;
  if (2.0 * (fit.log_likelihood - fit.null_log_likelihood) <= c) {
    fit.a90_bounded = false;
    fit.message =
        "a90/95 is not bounded: at this confidence the data do not rule out a POD that does "
        "not rise with size (the fit's deviance against a constant POD is below the "
        "critical value); test more defects, or defects over a wider size range";
    return;
  }
  const double z90 = Quantile(o.link, 0.9);
  const double q_hat = fit.mu + fit.sigma * z90;
  const auto deviance = [&](double q) {
    return 2.0 * (fit.log_likelihood - ProfileLogLikelihood(o.link, p, q, z90));
  };
  const double range = std::log(fit.max_size) - std::log(fit.min_size);
  const double h = std::max({fit.sigma, 0.1 * range, 1e-6});
  double lo = q_hat, hi = q_hat + h;
  int k = 0;
  for (; k < 60 && deviance(hi) <= c; ++k) {
    lo = hi;
    hi = q_hat + h * std::pow(2.0, k + 1);
  }
  if (k == 60) {
    fit.a90_bounded = false;
    fit.message = "a90/95 is not bounded: the likelihood ratio region reaches no upper end";
    return;
  }
  for (int i = 0; i < 200 && hi - lo > 1e-10 * (1.0 + std::abs(hi)); ++i) {
    const double mid = 0.5 * (lo + hi);
    (deviance(mid) <= c ? lo : hi) = mid;
  }
  fit.a90_bounded = true;
  fit.a90_95 = std::exp(0.5 * (lo + hi));
  fit.a90_95_extrapolated = fit.a90_95 > fit.max_size;
}

}  // namespace

const char* PodLinkName(PodLink link) { return link == PodLink::kLogit ? "logit" : "probit"; }

PodLink ParsePodLink(const std::string& text) {
  if (text == "logit") return PodLink::kLogit;
  if (text == "probit") return PodLink::kProbit;
  throw Error("unknown POD link '" + text + "'", "--link", "use logit or probit");
}

const char* PodStatusName(PodStatus status) {
  switch (status) {
    case PodStatus::kOk:
      return "ok";
    case PodStatus::kTooFewPoints:
      return "too_few_points";
    case PodStatus::kAllHits:
      return "all_hits";
    case PodStatus::kAllMisses:
      return "all_misses";
    case PodStatus::kSeparated:
      return "separated";
    case PodStatus::kDecreasing:
      return "decreasing";
    case PodStatus::kNotConverged:
      return "not_converged";
  }
  return "unknown";
}

void PodOptions::Check() const {
  FF_CHECK_OPTION(min_points >= 3, "min_points", "use at least 3 points");
  FF_CHECK_OPTION(confidence > 0.5 && confidence < 1.0, "confidence",
                  "use a confidence in (0.5, 1), e.g. 0.95");
  FF_CHECK_OPTION(max_iterations >= 1, "max_iterations", "use a positive count");
  FF_CHECK_OPTION(bound == "lr" || bound == "lr_bootstrap", "bound", "use lr or lr_bootstrap");
  FF_CHECK_OPTION(bootstrap_samples >= 20, "bootstrap", "use at least 20 bootstrap samples");
}

double ChiSquare1Quantile(double p) {
  FF_CHECK(p > 0.0 && p < 1.0);
  const double z = NormalQuantile(0.5 * (1.0 + p));
  return z * z;
}

PodFit FitPod(const std::vector<HitMiss>& data, const PodOptions& o) {
  o.Check();
  PodFit fit;
  fit.link = o.link;
  fit.confidence = o.confidence;
  fit.bound = o.bound;
  double max_miss = -HUGE_VAL, min_hit = HUGE_VAL, max_hit = -HUGE_VAL, min_miss = HUGE_VAL;
  for (size_t i = 0; i < data.size(); ++i) {
    const double a = data[i].size;
    if (!std::isfinite(a) || a <= 0.0) {
      throw Error("the size of hit/miss point " + std::to_string(i) + " is " + std::to_string(a) +
                      ", which has no logarithm",
                  "POD data", "give every defect a finite size > 0 (depth or area)");
    }
    fit.min_size = fit.points == 0 ? a : std::min(fit.min_size, a);
    fit.max_size = fit.points == 0 ? a : std::max(fit.max_size, a);
    ++fit.points;
    if (data[i].hit) {
      ++fit.hits;
      min_hit = std::min(min_hit, a);
      max_hit = std::max(max_hit, a);
    } else {
      ++fit.misses;
      max_miss = std::max(max_miss, a);
      min_miss = std::min(min_miss, a);
    }
  }
  if (fit.points < o.min_points) {
    return Flagged(fit, PodStatus::kTooFewPoints,
                   "only " + std::to_string(fit.points) + " hit/miss point(s); a POD fit needs " +
                       "at least " + std::to_string(o.min_points) +
                       " (MIL-HDBK-1823A asks for 60 or more)");
  }
  if (fit.misses == 0) {
    return Flagged(fit, PodStatus::kAllHits,
                   Fmt("every defect was detected (sizes %g to %g): the data say nothing about "
                       "where POD falls; test smaller defects",
                       fit.min_size, fit.max_size));
  }
  if (fit.hits == 0) {
    return Flagged(fit, PodStatus::kAllMisses,
                   Fmt("no defect was detected (sizes %g to %g): test larger defects, or check "
                       "the model and its threshold",
                       fit.min_size, fit.max_size));
  }
  if (max_miss <= min_hit) {
    fit.separation_low = max_miss;
    fit.separation_high = min_hit;
    return Flagged(fit, PodStatus::kSeparated,
                   Fmt("every miss (up to %g) is no larger than every hit (from %g): POD jumps "
                       "from 0 to 1 in between and its slope has no finite estimate; test more "
                       "defects between these sizes",
                       max_miss, min_hit));
  }
  if (max_hit < min_miss) {
    return Flagged(fit, PodStatus::kDecreasing,
                   Fmt("every hit (up to %g) is smaller than every miss (from %g): detection "
                       "falls with size; check the size measure and the model",
                       max_hit, min_miss));
  }

  const Points p = ToPoints(data);
  fit.null_log_likelihood = NullLogLikelihood(fit.hits, fit.misses);
  const Mle mle = FitMle(o.link, p, o.max_iterations);
  fit.iterations = mle.iterations;
  fit.log_likelihood = mle.log_likelihood;
  if (!mle.converged) {
    return Flagged(fit, PodStatus::kNotConverged,
                   "the maximum likelihood fit did not converge in " +
                       std::to_string(o.max_iterations) + " iterations");
  }
  const double beta0 = mle.beta0, beta1 = mle.beta1;
  if (!(beta1 > 0.0)) {
    return Flagged(fit, PodStatus::kDecreasing,
                   "the fitted POD does not rise with size (slope " + std::to_string(beta1) +
                       "); check the size measure and the model");
  }
  fit.status = PodStatus::kOk;
  fit.mu = -beta0 / beta1;
  fit.sigma = 1.0 / beta1;
  fit.a50 = std::exp(fit.mu);
  fit.a90 = std::exp(fit.mu + fit.sigma * Quantile(o.link, 0.9));
  BoundA90(p, o, fit);
  return fit;
}

double PodAt(const PodFit& fit, double a) {
  if (!fit.ok() || !(a > 0.0)) return kNaN;
  return Cdf(fit.link, (std::log(a) - fit.mu) / fit.sigma);
}

double PodLowerBoundAt(const std::vector<HitMiss>& data, const PodFit& fit, double a) {
  if (!fit.ok() || !(a > 0.0)) return kNaN;
  const Points p = ToPoints(data);
  const double c = fit.critical_deviance;
  const double x0 = std::log(a);
  const double t_hat = (x0 - fit.mu) / fit.sigma;
  const auto deviance = [&](double t) {
    return 2.0 * (fit.log_likelihood - ProfileLogLikelihood(fit.link, p, x0, t));
  };
  // Below t = -40 POD is 0 to double precision for either link.
  constexpr double kFloor = -40.0;
  double hi = t_hat, lo = t_hat - 1.0;
  for (int k = 1; lo > kFloor && deviance(lo) <= c; ++k) {
    hi = lo;
    lo = t_hat - std::pow(2.0, k);
  }
  if (lo <= kFloor && deviance(kFloor) <= c) return 0.0;
  lo = std::max(lo, kFloor);
  for (int i = 0; i < 100 && hi - lo > 1e-9; ++i) {
    const double mid = 0.5 * (lo + hi);
    (deviance(mid) <= c ? hi : lo) = mid;
  }
  return Cdf(fit.link, 0.5 * (lo + hi));
}

nlohmann::json ToJson(const PodFit& fit) {
  const auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); };
  nlohmann::json j;
  j["status"] = PodStatusName(fit.status);
  j["message"] = fit.message;
  j["link"] = PodLinkName(fit.link);
  j["confidence"] = fit.confidence;
  j["bound"] = fit.bound;
  j["critical_deviance"] = num(fit.critical_deviance);
  j["points"] = fit.points;
  j["hits"] = fit.hits;
  j["misses"] = fit.misses;
  j["min_size"] = num(fit.min_size);
  j["max_size"] = num(fit.max_size);
  j["mu"] = num(fit.mu);
  j["sigma"] = num(fit.sigma);
  j["a50"] = num(fit.a50);
  j["a90"] = num(fit.a90);
  j["a90_95"] = num(fit.a90_95);
  j["a90_bounded"] = fit.a90_bounded;
  j["a90_95_extrapolated"] = fit.a90_95_extrapolated;
  j["log_likelihood"] = num(fit.log_likelihood);
  j["null_log_likelihood"] = num(fit.null_log_likelihood);
  if (fit.status == PodStatus::kSeparated) {
    j["separation"] = {num(fit.separation_low), num(fit.separation_high)};
  }
  j["iterations"] = fit.iterations;
  return j;
}

}  // namespace flawforge::metrics
