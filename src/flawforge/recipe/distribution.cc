#include "flawforge/recipe/distribution.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>

#include "flawforge/util/error.h"

namespace flawforge::recipe {
namespace {

std::vector<double> Cumulative(size_t n, std::vector<double> weights) {
  if (weights.empty()) weights.assign(n, 1.0);
  if (weights.size() != n) {
    throw Error("choice has " + std::to_string(n) + " values but " +
                    std::to_string(weights.size()) + " weights",
                {}, "give one weight per value");
  }
  double total = 0.0;
  for (double w : weights) {
    if (!(w >= 0.0) || !std::isfinite(w)) {
      throw Error("choice weights must be finite and >= 0", {}, "fix the weights");
    }
    total += w;
  }
  if (total <= 0.0) throw Error("choice weights sum to 0", {}, "give at least one positive weight");
  std::vector<double> cum(n);
  double acc = 0.0;
  for (size_t i = 0; i < n; ++i) {
    acc += weights[i];
    cum[i] = acc / total;
  }
  cum.back() = 1.0;
  return cum;
}

}  // namespace

Distribution::Distribution(double value) : kind_(Kind::kConstant), a_(value) {}

Distribution Distribution::Constant(double value) { return Distribution(value); }

Distribution Distribution::Uniform(double lo, double hi) {
  if (!(lo <= hi) || !std::isfinite(lo) || !std::isfinite(hi)) {
    throw Error("uniform needs finite [a, b] with a <= b", {}, "write uniform: [low, high]");
  }
  Distribution d;
  d.kind_ = Kind::kUniform;
  d.a_ = lo;
  d.b_ = hi;
  return d;
}

Distribution Distribution::Normal(double mean, double std) {
  if (!std::isfinite(mean) || !(std >= 0.0) || !std::isfinite(std)) {
    throw Error("normal needs a finite mean and std >= 0", {}, "write normal: {mean: M, std: S}");
  }
  Distribution d;
  d.kind_ = Kind::kNormal;
  d.a_ = mean;
  d.b_ = std;
  return d;
}

Distribution Distribution::Lognormal(double mu, double sigma) {
  if (!std::isfinite(mu) || !(sigma >= 0.0) || !std::isfinite(sigma)) {
    throw Error("lognormal needs a finite mu and sigma >= 0", {},
                "write lognormal: {mu: M, sigma: S} (parameters of the underlying normal)");
  }
  Distribution d;
  d.kind_ = Kind::kLognormal;
  d.a_ = mu;
  d.b_ = sigma;
  d.lo_ = 0.0;
  return d;
}

Distribution Distribution::Choice(std::vector<double> values, std::vector<double> weights) {
  if (values.empty())
    throw Error("choice needs at least one value", {}, "write choice: [a, b, ...]");
  for (double v : values) {
    if (!std::isfinite(v))
      throw Error("choice values must be finite numbers", {}, "fix the values");
  }
  Distribution d;
  d.kind_ = Kind::kChoice;
  d.cumulative_ = Cumulative(values.size(), std::move(weights));
  d.values_ = std::move(values);
  return d;
}

Distribution Distribution::LabelChoice(std::vector<std::string> labels,
                                       std::vector<double> weights) {
  if (labels.empty())
    throw Error("choice needs at least one value", {}, "write choice: [a, b, ...]");
  Distribution d;
  d.kind_ = Kind::kChoice;
  d.cumulative_ = Cumulative(labels.size(), std::move(weights));
  d.labels_ = std::move(labels);
  return d;
}

Distribution Distribution::Label(std::string label) { return LabelChoice({std::move(label)}); }

Distribution& Distribution::Truncate(double lo, double hi) {
  if (kind_ != Kind::kNormal && kind_ != Kind::kLognormal) {
    throw Error("min/max apply only to normal and lognormal", {},
                "remove min/max, or narrow the uniform/choice itself");
  }
  if (!(lo < hi)) throw Error("min must be below max", {}, "fix min/max");
  if (kind_ == Kind::kLognormal) lo = std::max(lo, 0.0);
  lo_ = lo;
  hi_ = hi;
  return *this;
}

double Distribution::Sample(Rng& rng) const {
  FF_CHECK_MSG(labels_.empty(), "numeric sample of a label distribution");
  switch (kind_) {
    case Kind::kConstant:
      return a_;
    case Kind::kUniform:
      return rng.Uniform(a_, b_);
    case Kind::kNormal:
    case Kind::kLognormal: {
      double x = 0.0;
      for (int attempt = 0; attempt < 64; ++attempt) {
        x = rng.Normal(a_, b_);
        if (kind_ == Kind::kLognormal) x = std::exp(x);
        if (x >= lo_ && x <= hi_) return x;
      }
      return std::clamp(x, lo_, hi_);
    }
    case Kind::kChoice: {
      const double u = rng.Uniform();
      const auto it = std::upper_bound(cumulative_.begin(), cumulative_.end(), u);
      const size_t i = std::min<size_t>(it - cumulative_.begin(), values_.size() - 1);
      return values_[i];
    }
  }
  return a_;
}

int64_t Distribution::SampleInt(Rng& rng) const { return std::llround(Sample(rng)); }

const std::string& Distribution::SampleLabel(Rng& rng) const {
  FF_CHECK_MSG(!labels_.empty(), "label sample of a numeric distribution");
  const double u = rng.Uniform();
  const auto it = std::upper_bound(cumulative_.begin(), cumulative_.end(), u);
  const size_t i = std::min<size_t>(it - cumulative_.begin(), labels_.size() - 1);
  return labels_[i];
}

double Distribution::SupportMin() const {
  switch (kind_) {
    case Kind::kConstant:
    case Kind::kUniform:
      return a_;
    case Kind::kNormal:
    case Kind::kLognormal:
      return b_ == 0.0 ? std::clamp(kind_ == Kind::kNormal ? a_ : std::exp(a_), lo_, hi_) : lo_;
    case Kind::kChoice:
      return values_.empty() ? 0.0 : *std::min_element(values_.begin(), values_.end());
  }
  return a_;
}

double Distribution::SupportMax() const {
  switch (kind_) {
    case Kind::kConstant:
      return a_;
    case Kind::kUniform:
      return b_;
    case Kind::kNormal:
    case Kind::kLognormal:
      return b_ == 0.0 ? std::clamp(kind_ == Kind::kNormal ? a_ : std::exp(a_), lo_, hi_) : hi_;
    case Kind::kChoice:
      return values_.empty() ? 0.0 : *std::max_element(values_.begin(), values_.end());
  }
  return a_;
}

double Distribution::Mean() const {
  switch (kind_) {
    case Kind::kConstant:
      return a_;
    case Kind::kUniform:
      return 0.5 * (a_ + b_);
    case Kind::kNormal:
      return a_;  // untruncated
    case Kind::kLognormal:
      return std::exp(a_ + 0.5 * b_ * b_);
    case Kind::kChoice: {
      if (values_.empty()) return 0.0;
      double m = 0.0, prev = 0.0;
      for (size_t i = 0; i < values_.size(); ++i) {
        m += (cumulative_[i] - prev) * values_[i];
        prev = cumulative_[i];
      }
      return m;
    }
  }
  return a_;
}

std::string Distribution::ToString() const {
  std::ostringstream os;
  switch (kind_) {
    case Kind::kConstant:
      os << a_;
      break;
    case Kind::kUniform:
      os << "uniform[" << a_ << ", " << b_ << "]";
      break;
    case Kind::kNormal:
      os << "normal(mean " << a_ << ", std " << b_ << ")";
      break;
    case Kind::kLognormal:
      os << "lognormal(mu " << a_ << ", sigma " << b_ << ")";
      break;
    case Kind::kChoice:
      os << "choice{";
      for (size_t i = 0; i < std::max(values_.size(), labels_.size()); ++i) {
        if (i) os << ", ";
        if (labels_.empty()) {
          os << values_[i];
        } else {
          os << labels_[i];
        }
      }
      os << "}";
      break;
  }
  return os.str();
}

void CheckRange(const Distribution& dist, const std::string& field, double lo, bool lo_inclusive,
                double hi, const std::string& fix) {
  const double mn = dist.SupportMin(), mx = dist.SupportMax();
  const bool ok = (lo_inclusive ? mn >= lo : mn > lo) && mx <= hi;
  if (ok) return;
  std::ostringstream what;
  what << "'" << field << "' is " << dist.ToString() << ", which can take values from " << mn
       << " to " << mx << ", but it must be " << (lo_inclusive ? ">= " : "> ") << lo;
  if (std::isfinite(hi)) what << " and <= " << hi;
  std::string how = fix;
  if (dist.kind() == Distribution::Kind::kNormal || dist.kind() == Distribution::Kind::kLognormal) {
    how +=
        " (bound a normal or lognormal with min: and max:, e.g. {normal: {mean: m, std: s}, min: "
        "a})";
  }
  throw Error(what.str(), {}, how).WithField(field);
}

}  // namespace flawforge::recipe
