// A reusable χ² goodness-of-fit test of a direction sampler against its pdf,
// for the tests of every sampler of the render core (BSDFs now; lights and
// measured BRDFs later). Header-only and free of GoogleTest so that any test
// or tool can use it.
//
// Method (as pbrt-v4's and Mitsuba's tests): draw N directions, histogram them
// over a (θ, φ) grid on the sphere, integrate the pdf over each cell
// numerically (midpoint rule on a sub-grid, with the sinθ Jacobian), pool
// cells whose expected count is below 5, add one cell for the samples the
// sampler failed to produce (expected N·(1 - ∫pdf)), and compute Pearson's
// statistic. The p-value comes from the χ² distribution with cells - 1
// degrees of freedom; the test rejects when p < significance / num_tests
// (Bonferroni over the tests of one suite).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include "flawforge/render/math.h"
#include "flawforge/util/rng.h"

namespace flawforge::render {

inline constexpr double kPiD = std::numbers::pi;

// Settings of one χ² test.
struct Chi2Options {
  int theta_bins = 10;         // over θ ∈ [0, π]
  int phi_bins = 20;           // over φ ∈ [0, 2π)
  int num_samples = 200000;    // directions drawn
  int subdivisions = 16;       // per cell and axis, for the pdf integral
  double significance = 1e-3;  // overall false-rejection rate of the suite
  int num_tests = 1;           // tests in the suite (Bonferroni correction)
  double min_expected = 5.0;   // cells below this expected count are pooled
  uint64_t seed = 1;
};

// The outcome of one χ² test.
struct Chi2Result {
  bool passed = false;
  double statistic = 0.0;
  int dof = 0;
  double p_value = 0.0;
  double pdf_integral = 0.0;  // ∫ pdf over the sphere (≤ 1)
  std::string message;        // why it failed, or a summary
};

// Regularised upper incomplete gamma function Q(a, x) = Γ(a, x) / Γ(a):
// series below a + 1, Lentz's continued fraction above (Numerical Recipes §6.2).
inline double RegularizedGammaQ(double a, double x) {
  if (x <= 0.0) return 1.0;
  const double log_prefix = -x + a * std::log(x) - std::lgamma(a);
  if (x < a + 1.0) {
    double term = 1.0 / a, sum = term;
    for (int n = 1; n < 1000; ++n) {
      term *= x / (a + n);
      sum += term;
      if (std::abs(term) < std::abs(sum) * 1e-15) break;
    }
    return std::max(0.0, 1.0 - sum * std::exp(log_prefix));
  }
  const double tiny = 1e-300;
  double b = x + 1.0 - a, c = 1.0 / tiny, d = 1.0 / b, h = d;
  for (int i = 1; i < 1000; ++i) {
    const double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (std::abs(d) < tiny) d = tiny;
    c = b + an / c;
    if (std::abs(c) < tiny) c = tiny;
    d = 1.0 / d;
    const double delta = d * c;
    h *= delta;
    if (std::abs(delta - 1.0) < 1e-15) break;
  }
  return std::exp(log_prefix) * h;
}

// P(X ≥ statistic) for X ~ χ²(dof).
inline double Chi2PValue(double statistic, int dof) {
  return RegularizedGammaQ(0.5 * dof, 0.5 * statistic);
}

// Runs the test. `sample(u2, uc, &w)` draws a unit direction from two
// uniforms (u2) and one more (uc), returning false when it produces none;
// `pdf(w)` is the solid-angle density it claims.
template <typename SampleFn, typename PdfFn>
Chi2Result Chi2GoodnessOfFit(SampleFn&& sample, PdfFn&& pdf, const Chi2Options& opt) {
  const int nt = opt.theta_bins, np = opt.phi_bins;
  std::vector<double> observed(static_cast<size_t>(nt * np), 0.0);
  double failed = 0.0;
  Rng rng(opt.seed, 0, Stream::kUser);
  for (int i = 0; i < opt.num_samples; ++i) {
    const Vec2f u2(rng.UniformF(), rng.UniformF());
    const float uc = rng.UniformF();
    Vec3f w;
    if (!sample(u2, uc, &w) || !std::isfinite(w.x()) || !std::isfinite(w.y()) ||
        !std::isfinite(w.z())) {
      failed += 1.0;
      continue;
    }
    const double theta = std::acos(std::clamp(static_cast<double>(w.z()), -1.0, 1.0));
    double phi = std::atan2(static_cast<double>(w.y()), static_cast<double>(w.x()));
    if (phi < 0.0) phi += 2.0 * kPiD;
    const int it = std::min(static_cast<int>(theta / kPiD * nt), nt - 1);
    const int ip = std::min(static_cast<int>(phi / (2.0 * kPiD) * np), np - 1);
    observed[static_cast<size_t>(it * np + ip)] += 1.0;
  }

  // Expected counts from the pdf integrated per cell.
  std::vector<double> expected(observed.size(), 0.0);
  const int s = opt.subdivisions;
  const double dt = kPiD / nt, dp = 2.0 * kPiD / np;
  double total = 0.0;
  for (int it = 0; it < nt; ++it) {
    for (int ip = 0; ip < np; ++ip) {
      double sum = 0.0;
      for (int a = 0; a < s; ++a) {
        const double theta = (it + (a + 0.5) / s) * dt;
        const double st = std::sin(theta), ct = std::cos(theta);
        for (int b = 0; b < s; ++b) {
          const double phi = (ip + (b + 0.5) / s) * dp;
          const Vec3f w(static_cast<float>(st * std::cos(phi)),
                        static_cast<float>(st * std::sin(phi)), static_cast<float>(ct));
          sum += static_cast<double>(pdf(w)) * st;
        }
      }
      const double integral = sum * (dt / s) * (dp / s);
      expected[static_cast<size_t>(it * np + ip)] = integral * opt.num_samples;
      total += integral;
    }
  }
  Chi2Result r;
  r.pdf_integral = total;
  if (total > 1.0 + 1e-2) {
    std::ostringstream os;
    os << "pdf integrates to " << total << " > 1";
    r.message = os.str();
    return r;
  }
  observed.push_back(failed);
  expected.push_back(std::max(0.0, 1.0 - total) * opt.num_samples);

  // Pool low-expectation cells into one.
  double pooled_obs = 0.0, pooled_exp = 0.0;
  int cells = 0;
  double stat = 0.0;
  for (size_t i = 0; i < observed.size(); ++i) {
    if (expected[i] < opt.min_expected) {
      pooled_obs += observed[i];
      pooled_exp += expected[i];
      continue;
    }
    stat += (observed[i] - expected[i]) * (observed[i] - expected[i]) / expected[i];
    ++cells;
  }
  if (pooled_exp > 0.0) {
    stat += (pooled_obs - pooled_exp) * (pooled_obs - pooled_exp) / pooled_exp;
    ++cells;
  } else if (pooled_obs > 0.0) {
    std::ostringstream os;
    os << pooled_obs << " samples fell where the pdf is zero";
    r.message = os.str();
    return r;
  }
  r.statistic = stat;
  r.dof = std::max(cells - 1, 1);
  r.p_value = Chi2PValue(stat, r.dof);
  r.passed = r.p_value >= opt.significance / opt.num_tests;
  std::ostringstream os;
  os << "chi2 = " << stat << ", dof = " << r.dof << ", p = " << r.p_value << " (reject below "
     << opt.significance / opt.num_tests << "), integral = " << total;
  r.message = os.str();
  return r;
}

}  // namespace flawforge::render
