// The refinement of the material solver: Levenberg-Marquardt on the normal
// and scale from the lookup's best candidate, and the fit's residual.
#include <algorithm>
#include <cmath>

#include "flawforge/ps/material_internal.h"

namespace flawforge::ps::material_internal {

// Closed-form scale and cost of `pred` against `y` over the kept observations.
void ScaleAndCost(const float* y, const float* pred, const bool* keep, int m, float* scale,
                  double* cost) {
  double yp = 0.0, pp = 0.0;
  for (int i = 0; i < m; ++i) {
    if (!keep[i]) continue;
    yp += static_cast<double>(y[i]) * pred[i];
    pp += static_cast<double>(pred[i]) * pred[i];
  }
  *scale = pp > 0.0 ? static_cast<float>(yp / pp) : 0.0f;
  double c = 0.0;
  for (int i = 0; i < m; ++i) {
    if (!keep[i]) continue;
    const double r = y[i] - static_cast<double>(*scale) * pred[i];
    c += r * r;
  }
  *cost = c;
}

namespace {

double Cost(const float* y, const float* pred, float scale, const bool* keep, int m) {
  double c = 0.0;
  for (int i = 0; i < m; ++i) {
    if (!keep[i]) continue;
    const double r = y[i] - static_cast<double>(scale) * pred[i];
    c += r * r;
  }
  return c;
}

// Solves the symmetric 3x3 system a x = b (a = {a00, a01, a02, a11, a12, a22}).
bool Solve3(const double a[6], const double b[3], double x[3]) {
  const double c00 = a[3] * a[5] - a[4] * a[4];
  const double c01 = a[2] * a[4] - a[1] * a[5];
  const double c02 = a[1] * a[4] - a[2] * a[3];
  const double c11 = a[0] * a[5] - a[2] * a[2];
  const double c12 = a[1] * a[2] - a[0] * a[4];
  const double c22 = a[0] * a[3] - a[1] * a[1];
  const double det = a[0] * c00 + a[1] * c01 + a[2] * c02;
  if (!(std::abs(det) > 0.0) || !std::isfinite(det)) return false;
  x[0] = (c00 * b[0] + c01 * b[1] + c02 * b[2]) / det;
  x[1] = (c01 * b[0] + c11 * b[1] + c12 * b[2]) / det;
  x[2] = (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det;
  return true;
}

// Levenberg-Marquardt on (two angles of the normal, square root of the
// scale) from `fit`, on the square roots `y` of the observations: sqrt(I) =
// sqrt(s) sqrt(P) keeps the scale a factor, weighs the dim lights that
// constrain a normal near a highlight as much as the highlight (a specular
// lobe spans decades), and is the variance-stabilising transform of shot noise.
void Refine(const Model& model, const Vec3f& v, const float* y, const bool* keep, int m,
            int iterations, PixelFit* fit) {
  float p0[kMaxLights], pa[kMaxLights], pb[kMaxLights], pn[kMaxLights];
  Vec3f n = fit->normal;
  model.PredictSqrt(n, v, p0);
  float s = 0.0f;
  double cost = 0.0;
  ScaleAndCost(y, p0, keep, m, &s, &cost);
  double lambda = 1e-3;
  for (int it = 0; it < iterations; ++it) {
    const Frame frame = Frame::FromZ(n);
    model.PredictSqrt((n + kDiffStep * frame.x).normalized(), v, pa);
    model.PredictSqrt((n + kDiffStep * frame.y).normalized(), v, pb);
    double a[6] = {0, 0, 0, 0, 0, 0}, g[3] = {0, 0, 0};
    for (int i = 0; i < m; ++i) {
      if (!keep[i]) continue;
      const double j0 = s * (pa[i] - p0[i]) / kDiffStep;
      const double j1 = s * (pb[i] - p0[i]) / kDiffStep;
      const double j2 = p0[i];
      const double r = y[i] - static_cast<double>(s) * p0[i];
      a[0] += j0 * j0, a[1] += j0 * j1, a[2] += j0 * j2;
      a[3] += j1 * j1, a[4] += j1 * j2, a[5] += j2 * j2;
      g[0] += j0 * r, g[1] += j1 * r, g[2] += j2 * r;
    }
    bool accepted = false;
    double step = 0.0;
    while (lambda < 1e8) {
      double damped[6] = {a[0] * (1 + lambda), a[1], a[2],
                          a[3] * (1 + lambda), a[4], a[5] * (1 + lambda)};
      double d[3];
      if (!Solve3(damped, g, d)) {
        lambda *= 10.0;
        continue;
      }
      const Vec3f n_new =
          (n + static_cast<float>(d[0]) * frame.x + static_cast<float>(d[1]) * frame.y)
              .normalized();
      const float s_new = s + static_cast<float>(d[2]);
      step = std::sqrt(d[0] * d[0] + d[1] * d[1]);
      if (step < kStopStep) break;  // converged: the step would change nothing that matters
      if (n_new.dot(v) > 0.01f && s_new > 0.0f) {
        model.PredictSqrt(n_new, v, pn);
        const double c_new = Cost(y, pn, s_new, keep, m);
        if (c_new <= cost) {
          n = n_new;
          s = s_new;
          cost = c_new;
          std::copy(pn, pn + m, p0);
          lambda = std::max(1e-7, lambda * 0.3);
          accepted = true;
          break;
        }
      }
      if (step < kStopStep) break;  // no descent left at any damping
      lambda *= 10.0;
    }
    if (!accepted || step < kStopStep) break;
  }
  fit->normal = n;
  fit->scale = s * s;
  fit->cost = cost;
  fit->ok = s > 0.0f;
  for (int i = 0; i < m; ++i) fit->pred[i] = p0[i] * p0[i];
}

}  // namespace

// Lookup and refinement of one pixel over the kept observations, from the
// square roots `y` of its observations.
PixelFit FitPixel(const Context& ctx, const Vec3f& v, const float* y, const bool* keep,
                  bool all_kept, float* corr) {
  const int m = ctx.num_lights;
  CoarseScores(ctx.coarse, y, keep, all_kept, m, corr);
  int peaks[kPeaks];
  const int num_peaks = CoarsePeaks(ctx.coarse, corr, corr + ctx.coarse.cells, peaks);
  // Each peak's best fine normal, and its score.
  int fine[kPeaks];
  float scores[kPeaks];
  float top = -std::numeric_limits<float>::infinity();
  for (int p = 0; p < num_peaks; ++p) {
    fine[p] = BestFineNear(ctx, peaks[p], y, keep, all_kept, &scores[p]);
    if (fine[p] >= 0) top = std::max(top, scores[p]);
  }
  // Those that score within kPeakTie of the best are refined and the fit
  // with the least cost is kept: the score alone can pick the wrong one of
  // two near-equal peaks (seen on a metal blade's intact surface under a
  // ring at 60 degrees: 1.2340 against 1.2336, the first refining 35 degrees
  // off with 9 times the cost).
  PixelFit best;
  for (int p = 0; p < num_peaks; ++p) {
    if (fine[p] < 0 || scores[p] < top - kPeakTie * std::abs(top)) continue;
    PixelFit fit;
    fit.normal = ctx.fine.normals[fine[p]];
    // The tables assume their own view; the refinement uses this pixel's.
    Refine(*ctx.model, v, y, keep, m, ctx.options->material_iterations, &fit);
    if (fit.ok && (!best.ok || fit.cost < best.cost)) best = fit;
  }
  return best;
}

PixelFit RefineFrom(const Context& ctx, const Vec3f& v, const float* y, const bool* keep,
                    const Vec3f& start) {
  PixelFit fit;
  fit.normal = start;
  Refine(*ctx.model, v, y, keep, ctx.num_lights, ctx.options->material_iterations, &fit);
  return fit;
}

// RMS misfit of `fit` in the square-root space, relative to the mean square
// root of the kept observations.
double RelativeResidual(const PixelFit& fit, const float* sqrt_y, const bool* keep, int m) {
  if (!fit.ok) return std::numeric_limits<double>::infinity();
  double sum = 0.0;
  int kept = 0;
  for (int i = 0; i < m; ++i) {
    if (keep[i]) sum += sqrt_y[i], ++kept;
  }
  if (!(sum > 0.0)) return std::numeric_limits<double>::infinity();
  return std::sqrt(fit.cost / kept) / (sum / kept);
}

}  // namespace flawforge::ps::material_internal
