// Random distributions of recipe values.
//
//   depth_um: 50                              # constant
//   depth_um: {uniform: [20, 80]}
//   depth_um: {normal: {mean: 50, std: 10}, min: 5, max: 100}   # truncated by rejection
//   radius_mm: {lognormal: {mu: 0.0, sigma: 0.5}}               # exp(N(mu, sigma))
//   count: {choice: [0, 1, 2, 3]}                                # equal weights
//   count: {choice: {values: [0, 1, 3], weights: [5, 3, 1]}}
//   profile: {choice: [V, U]}                                    # labels
#pragma once

#include <limits>
#include <string>
#include <vector>

#include "flawforge/util/rng.h"

namespace flawforge::recipe {

class Distribution {
 public:
  enum class Kind { kConstant, kUniform, kNormal, kLognormal, kChoice };

  // A constant.
  Distribution(double value = 0.0);  // NOLINT(google-explicit-constructor): recipes read as numbers
  static Distribution Constant(double value);
  static Distribution Uniform(double lo, double hi);
  static Distribution Normal(double mean, double std);
  static Distribution Lognormal(double mu, double sigma);
  static Distribution Choice(std::vector<double> values, std::vector<double> weights = {});
  static Distribution LabelChoice(std::vector<std::string> labels,
                                  std::vector<double> weights = {});
  static Distribution Label(std::string label);

  // Draws one value. Normal and lognormal honour min/max by rejection (then clamp).
  double Sample(Rng& rng) const;
  // Draws one integer: Sample() rounded to nearest.
  int64_t SampleInt(Rng& rng) const;
  // Draws one label; only for label distributions.
  const std::string& SampleLabel(Rng& rng) const;

  // Truncation bounds (normal, lognormal); returns *this for chaining.
  Distribution& Truncate(double lo, double hi);

  // Smallest and largest values Sample() can return.
  double SupportMin() const;
  double SupportMax() const;
  double Mean() const;
  bool is_label() const { return !labels_.empty(); }
  Kind kind() const { return kind_; }
  const std::vector<std::string>& labels() const { return labels_; }
  // A short description: "uniform[20, 80]".
  std::string ToString() const;

 private:
  Kind kind_ = Kind::kConstant;
  double a_ = 0.0,
         b_ = 0.0;  // constant: a; uniform: [a, b); normal: mean, std; lognormal: mu, sigma
  double lo_ = -std::numeric_limits<double>::infinity();
  double hi_ = std::numeric_limits<double>::infinity();
  std::vector<double> values_;
  std::vector<std::string> labels_;
  std::vector<double> cumulative_;  // normalised cumulative weights for choice
};

// Throws a flawforge::Error naming `field` unless every value `dist` can take
// lies in the range: above `lo` (or at it, if `lo_inclusive`) and at most `hi`.
// The message says what the distribution is and how to bound it.
void CheckRange(const Distribution& dist, const std::string& field, double lo, bool lo_inclusive,
                double hi, const std::string& fix);

}  // namespace flawforge::recipe
