// Test helpers shared by the BSDF tests (bsdf_test, analytic_bsdfs_test,
// measured_brdf_test): directions from angles and stratified Monte Carlo
// estimates of hemispherical integrals.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "flawforge/render/math.h"
#include "flawforge/render/sampling.h"
#include "flawforge/util/rng.h"

namespace flawforge::render {

// The unit direction at polar angle `theta` and azimuth `phi` (radians).
inline Vec3f Direction(float theta, float phi) {
  return SphericalDirection(std::sin(theta), std::cos(theta), phi);
}

// Mean and standard error of the brightest channel of an RGB estimate (the
// channel is chosen after averaging: the mean of per-sample maxima would be
// biased upward for coloured lobes).
struct Estimate {
  double mean = 0.0, sigma = 0.0;
};

// Estimates E[sample_weight(u, uc)] over n_side² stratified 2-D samples `u`
// and uniform `uc`, drawn from `seed`.
template <typename Fn>
Estimate Integrate(int n_side, uint64_t seed, Fn&& sample_weight) {
  Rng rng(seed, 0, Stream::kUser);
  const int n = n_side * n_side;
  Eigen::Array3d sum = Eigen::Array3d::Zero(), sum2 = Eigen::Array3d::Zero();
  for (int i = 0; i < n; ++i) {
    const Vec2f u = StratifiedSample2D(i, n_side, n_side, Vec2f(rng.UniformF(), rng.UniformF()));
    const Eigen::Array3d v = sample_weight(u, rng.UniformF()).template cast<double>();
    sum += v;
    sum2 += v * v;
  }
  const Eigen::Array3d mean = sum / n;
  int c = 0;
  mean.maxCoeff(&c);
  Estimate e;
  e.mean = mean[c];
  e.sigma = std::sqrt(std::max(0.0, sum2[c] / n - mean[c] * mean[c]) / n);
  return e;
}

}  // namespace flawforge::render
