#include "flawforge/ps/material_solver.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include "flawforge/ps/material_internal.h"
#include "flawforge/render/math.h"
#include "flawforge/util/error.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::ps {
namespace material_internal {
namespace {

// The kept observations `fit` predicts lit (at least kShadowMinPrediction of
// the brightest prediction) that are below `ratio` of their prediction: into
// `trial` the kept ones minus those; returns how many.
int ShadowedBy(const PixelFit& fit, const float* y, const bool* keep, float ratio, int m,
               bool* trial) {
  const float* pred = fit.pred;
  float pmax = 0.0f;
  for (int i = 0; i < m; ++i) {
    if (keep[i]) pmax = std::max(pmax, fit.scale * pred[i]);
  }
  int dropped = 0;
  for (int i = 0; i < m; ++i) {
    const float p = fit.scale * pred[i];
    const bool shadow = keep[i] && p >= kShadowMinPrediction * pmax && y[i] < ratio * p;
    trial[i] = keep[i] && !shadow;
    dropped += shadow ? 1 : 0;
  }
  return dropped;
}

// T: the images' pixel type, float or uint16_t (codes, scaled by the context's coefficients).
template <typename T>
void SolveRow(const Context& ctx, int r, SolverResult& res, std::vector<float>& corr) {
  const Capture& cap = *ctx.capture;
  const SolverOptions& opt = *ctx.options;
  const int w = cap.images[0].cols, m = ctx.num_lights, nc = ctx.channels;
  const uint8_t* mask = cap.mask.empty() ? nullptr : cap.mask.ptr<uint8_t>(r);
  const cv::Vec3f* views = ctx.telecentric ? nullptr : cap.view_directions.ptr<cv::Vec3f>(r);
  std::vector<const T*> rows(m);
  for (int i = 0; i < m; ++i) rows[i] = cap.images[i].ptr<T>(r);
  float* out_n = res.normal.ptr<float>(r);
  float* out_a = res.albedo.ptr<float>(r);
  float* out_res = res.residual.ptr<float>(r);
  float* out_conf = res.confidence.ptr<float>(r);
  uint8_t* out_valid = res.valid.ptr<uint8_t>(r);
  const int ac = res.albedo.channels();

  float y[kMaxLights], sqrt_y[kMaxLights], pred[kMaxLights];
  bool keep[kMaxLights];
  Rgb rgb[kMaxLights];
  Vec3f view = Vec3f::UnitZ();
  // Reads pixel x's observations into y, sqrt_y (all kept) and its view;
  // false where it has none to solve (masked out, no signal, no view).
  const auto load = [&](int x) {
    if (mask != nullptr && mask[x] == 0) return false;
    float ymax = 0.0f;
    for (int i = 0; i < m; ++i) {
      const float* lc = &ctx.luma_coeff[static_cast<size_t>(i) * nc];
      float v = 0.0f;
      for (int c = 0; c < nc; ++c) v += lc[c] * rows[i][nc * x + c];
      y[i] = v;
      sqrt_y[i] = std::sqrt(std::max(v, 0.0f));
      ymax = std::max(ymax, v);
      keep[i] = true;
    }
    if (!(ymax > ctx.signal_floor)) return false;
    view = Vec3f::UnitZ();
    if (views != nullptr) {
      view = Vec3f(views[x][0], views[x][1], views[x][2]);
      const float len = view.norm();
      if (!(len > 0.0f)) return false;
      view /= len;
    }
    return true;
  };
  // The fit of the loaded pixel: refined from *start when that fits within
  // `accept` (then *warm, if given, is set), else the full lookup; then cast
  // shadows.
  // Returns the fit, `keep` and `kept` its observations.
  int kept = m;
  const auto fit_pixel = [&](const Vec3f* start, double accept, bool* warm) {
    PixelFit fit;
    bool accepted = false;
    if (start != nullptr) {
      fit = RefineFrom(ctx, view, sqrt_y, keep, *start);
      accepted = fit.ok && RelativeResidual(fit, sqrt_y, keep, m) <= accept;
    }
    if (warm != nullptr) *warm = accepted;
    if (!accepted) fit = FitPixel(ctx, view, sqrt_y, keep, true, corr.data());
    kept = m;
    if (fit.ok && opt.material_shadow_ratio > 0.0) {
      const float ratio = static_cast<float>(opt.material_shadow_ratio);
      double rel = RelativeResidual(fit, sqrt_y, keep, m);
      // Observations the fit predicts lit that are dark: cast shadows.
      for (int round = 0; round < kShadowRounds; ++round) {
        bool trial[kMaxLights];
        const int dropped = ShadowedBy(fit, y, keep, ratio, m, trial);
        if (dropped == 0 || kept - dropped < 3) break;
        const PixelFit refit = FitPixel(ctx, view, sqrt_y, trial, false, corr.data());
        const double refit_rel = RelativeResidual(refit, sqrt_y, trial, m);
        if (!refit.ok || !(refit_rel < rel)) break;
        fit = refit;
        rel = refit_rel;
        std::copy(trial, trial + m, keep);
        kept -= dropped;
      }
      // Still a poor fit: the fit may have tilted away from cast shadows to
      // explain them as attached ones. Try the hypothesis that the darkest 1,
      // 2, ... observations are shadowed; take one whose fit is much better and
      // predicts them brighter than they are.
      if (rel > kPoorFit) {
        int order[kMaxLights];
        int num = 0;
        for (int i = 0; i < m; ++i) {
          if (keep[i]) order[num++] = i;
        }
        std::sort(order, order + num,
                  [&](int a, int b) { return y[a] < y[b] || (y[a] == y[b] && a < b); });
        bool best_keep[kMaxLights];
        std::copy(keep, keep + m, best_keep);
        int best_kept = kept;
        for (int d = 1; d <= kMaxDarkDrops && kept - d >= 3; ++d) {
          bool trial[kMaxLights];
          std::copy(keep, keep + m, trial);
          for (int j = 0; j < d; ++j) trial[order[j]] = false;
          const PixelFit b = FitPixel(ctx, view, sqrt_y, trial, false, corr.data());
          if (!b.ok) continue;
          const double b_rel = RelativeResidual(b, sqrt_y, trial, m);
          if (!(b_rel < 0.5 * rel)) continue;
          // Every dropped observation must be darker than the new fit predicts.
          std::copy(b.pred, b.pred + m, pred);
          float pmax = 0.0f;
          for (int i = 0; i < m; ++i) {
            if (trial[i]) pmax = std::max(pmax, b.scale * pred[i]);
          }
          bool consistent = true;
          for (int j = 0; j < d; ++j) {
            const float p = b.scale * pred[order[j]];
            consistent = consistent && p >= kShadowMinPrediction * pmax && y[order[j]] < ratio * p;
          }
          if (!consistent) continue;
          fit = b;
          rel = b_rel;
          std::copy(trial, trial + m, best_keep);
          best_kept = kept - d;
        }
        std::copy(best_keep, best_keep + m, keep);
        kept = best_kept;
      }
    }
    return fit;
  };
  // Writes the loaded pixel's outputs from `fit` (ok), with its kept observations.
  const auto write = [&](int x, const PixelFit& fit) {
    // Per-channel scale given the normal, and the residual over the kept observations.
    if (ac == 3) {
      ctx.model->Predict(fit.normal, view, pred, rgb);
    } else {
      std::copy(fit.pred, fit.pred + m, pred);
    }
    double ysum = 0.0;
    for (int i = 0; i < m; ++i) {
      if (keep[i]) ysum += y[i];
    }
    // The linear scale least squares for the residual (the fit's is in sqrt space).
    float scale = 0.0f;
    double cost = 0.0;
    ScaleAndCost(y, pred, keep, m, &scale, &cost);
    const double mean_y = ysum / kept;
    const float residual =
        mean_y > 0.0 ? static_cast<float>(std::sqrt(cost / kept) / mean_y) : 1.0f;
    float albedo[3] = {scale, scale, scale};
    if (ac == 3) {
      for (int c = 0; c < 3; ++c) {
        double ip = 0.0, pp = 0.0;
        for (int i = 0; i < m; ++i) {
          if (!keep[i]) continue;
          const double p = rgb[i][2 - c];  // BGR channel c is RGB component 2 - c
          ip += p * ctx.inv_intensity[static_cast<size_t>(i) * nc + c] * rows[i][3 * x + c];
          pp += p * p;
        }
        albedo[c] = pp > 0.0 ? static_cast<float>(ip / pp) : 0.0f;
      }
    }
    for (int k = 0; k < 3; ++k) out_n[3 * x + k] = fit.normal[k];
    for (int c = 0; c < ac; ++c) out_a[ac * x + c] = albedo[c];
    out_res[x] = residual;
    out_conf[x] = std::max(0.0f, 1.0f - residual);
    out_valid[x] = 255;
  };

  // The last pixel of this row that was solved, if it was the one just left.
  bool prev_ok = false;
  Vec3f prev_normal = Vec3f::UnitZ();
  double prev_rel = 0.0;
  float prev_sqrt_y[kMaxLights] = {};
  // Pixels solved warm in a row since the last full lookup.
  int chain = 0;
  for (int x = 0; x < w; ++x) {
    const bool have_prev = prev_ok;
    prev_ok = false;
    if (!load(x)) {
      chain = 0;
      continue;
    }
    // Only from a neighbour that looks like this pixel: where the appearance
    // changes fast (a steep edge, a highlight's rim) a neighbour's basin can
    // be the wrong one, and a wrong start accepted there runs along the row.
    bool similar = false;
    if (have_prev && prev_rel <= kWarmNeighbourFit && opt.material_warm_start) {
      double dot = 0.0, aa = 0.0, bb = 0.0;
      for (int i = 0; i < m; ++i) {
        dot += static_cast<double>(sqrt_y[i]) * prev_sqrt_y[i];
        aa += static_cast<double>(sqrt_y[i]) * sqrt_y[i];
        bb += static_cast<double>(prev_sqrt_y[i]) * prev_sqrt_y[i];
      }
      similar = dot >= kWarmSimilarity * std::sqrt(aa * bb);
    }
    std::copy(sqrt_y, sqrt_y + m, prev_sqrt_y);
    bool warm = false;
    PixelFit fit = fit_pixel(similar ? &prev_normal : nullptr,
                             std::max(kWarmAccept, kWarmRatio * prev_rel), &warm);
    if (!fit.ok) {
      chain = 0;
      continue;
    }
    double rel = RelativeResidual(fit, sqrt_y, keep, m);
    chain = warm ? chain + 1 : 0;
    bool redo_chain = false;
    if ((chain == kWarmFirstCheck || (chain > 0 && chain % kWarmRecheck == 0)) &&
        rel > kWarmCheckMinMisfit) {
      // A warm chain can sit in a wrong basin that fits almost as well as the
      // right one (seen: 35 degrees off along a row right of a dent on
      // metal): the full lookup checks it (kWarmFirstCheck, kWarmRecheck).
      bool warm_keep[kMaxLights];
      std::copy(keep, keep + m, warm_keep);
      const int warm_kept = kept;
      std::fill(keep, keep + m, true);
      const PixelFit cold = fit_pixel(nullptr, 0.0, nullptr);
      const double cold_rel = cold.ok ? RelativeResidual(cold, sqrt_y, keep, m) : 0.0;
      if (cold.ok && cold_rel < kWarmRecheckBetter * rel &&
          cold.normal.dot(fit.normal) < kWarmSameNormal) {
        fit = cold;
        rel = cold_rel;
        redo_chain = true;
        chain = 0;
      } else {
        std::copy(warm_keep, warm_keep + m, keep);
        kept = warm_kept;
      }
    }
    write(x, fit);
    prev_ok = true;
    prev_normal = fit.normal;
    prev_rel = rel;
    if (redo_chain) {
      // The chain before this pixel was wrong from some pixel on: solve it
      // again with the full lookup, backwards, until it agrees.
      for (int back = x - 1; back >= 0 && out_valid[back] != 0; --back) {
        if (!load(back)) break;
        const PixelFit redo = fit_pixel(nullptr, 0.0, nullptr);
        if (!redo.ok) break;
        const Vec3f was(out_n[3 * back], out_n[3 * back + 1], out_n[3 * back + 2]);
        if (redo.normal.dot(was) >= kWarmSameNormal) break;
        write(back, redo);
      }
    }
  }
}

}  // namespace
}  // namespace material_internal

using material_internal::Context;
using material_internal::Frame;
using material_internal::kCoarseStepDeg;
using material_internal::kFineStepDeg;
using material_internal::kMaxLights;
using material_internal::MakeGrid;
using material_internal::Model;
using material_internal::SolveRow;
using material_internal::Vec3f;

SolverResult SolveMaterial(const Capture& capture, const SolverOptions& options) {
  options.Check();
  CheckCapture(capture);
  const render::Material* material =
      options.material ? options.material.get() : capture.material.get();
  if (material == nullptr) {
    throw Error("the material solver needs the part's material", {},
                "give --material FILE (a material mapping or a file with 'material:'), or a "
                "'material:' in the capture's rig.yaml");
  }
  material->Check();
  const int m = static_cast<int>(capture.images.size());
  if (m > kMaxLights) {
    throw Error("the material solver takes at most " + std::to_string(kMaxLights) +
                    " lights, got " + std::to_string(m),
                {}, "use fewer images");
  }
  const cv::Size size = capture.images[0].size();
  if (!capture.view_directions.empty() &&
      (capture.view_directions.size() != size || capture.view_directions.type() != CV_32FC3)) {
    throw Error("the view directions are not a " + std::to_string(size.width) + "x" +
                    std::to_string(size.height) + " CV_32FC3 image",
                {}, "give one unit view direction per pixel, or none for a telecentric camera");
  }

  const Model model(*material, capture);
  Context ctx;
  ctx.capture = &capture;
  ctx.options = &options;
  ctx.model = &model;
  ctx.num_lights = m;
  ctx.channels = capture.images[0].channels();
  ctx.telecentric = capture.view_directions.empty();
  ctx.signal_floor = static_cast<float>(SignalFloor(capture, options));
  for (int i = 0; i < m; ++i) {
    const cv::Vec3d& e = capture.light_intensities[i];  // (r, g, b)
    const double scale = capture.image_scale;           // stored units to linear
    if (ctx.channels == 1) {
      const double grey = kLumaR * e[0] + kLumaG * e[1] + kLumaB * e[2];
      ctx.inv_intensity.push_back(static_cast<float>(scale / grey));
      ctx.luma_coeff.push_back(static_cast<float>(scale / grey));
    } else {
      const double luma_bgr[3] = {kLumaB, kLumaG, kLumaR};
      for (int c = 0; c < 3; ++c) {
        const double ec = e[2 - c];
        ctx.inv_intensity.push_back(static_cast<float>(scale / ec));
        ctx.luma_coeff.push_back(static_cast<float>(luma_bgr[c] * scale / ec));
      }
    }
  }

  // The tables' view: +z (telecentric) or the mean view direction over the mask.
  Vec3f view_axis = Vec3f::UnitZ();
  if (!ctx.telecentric) {
    const cv::Scalar mean = cv::mean(capture.view_directions, capture.mask);
    const Vec3f axis(static_cast<float>(mean[0]), static_cast<float>(mean[1]),
                     static_cast<float>(mean[2]));
    if (axis.norm() > 1e-3f) view_axis = axis.normalized();
  }
  const Frame view_frame = Frame::FromXZ(Vec3f::UnitX(), view_axis);

  ThreadPool pool(options.threads);
  ctx.coarse = MakeGrid(model, view_frame, kCoarseStepDeg, pool);
  ctx.fine = MakeGrid(model, view_frame, kFineStepDeg, pool);

  SolverResult res;
  res.normal = cv::Mat::zeros(size, CV_32FC3);
  res.albedo =
      cv::Mat::zeros(size, ctx.channels == 3 && options.color_albedo ? CV_32FC3 : CV_32FC1);
  res.residual = cv::Mat::zeros(size, CV_32FC1);
  res.confidence = cv::Mat::zeros(size, CV_32FC1);
  res.valid = cv::Mat::zeros(size, CV_8UC1);
  const bool codes = capture.images[0].depth() == CV_16U;
  ParallelFor(pool, 0, size.height, [&](int64_t row) {
    std::vector<float> corr(3 * static_cast<size_t>(ctx.coarse.cells));  // scores, scratch
    if (codes) {
      SolveRow<uint16_t>(ctx, static_cast<int>(row), res, corr);
    } else {
      SolveRow<float>(ctx, static_cast<int>(row), res, corr);
    }
  });
  return res;
}

}  // namespace flawforge::ps
