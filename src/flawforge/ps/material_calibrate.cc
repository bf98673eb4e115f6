// Self-calibration of the material solver: the part's Principled parameters
// fitted to the capture itself, jointly with its normals, when the user does
// not know them.
//
// 1. Robust normals (rank trimming) of every pixel give a first idea of the
//    shape.
// 2. Calibration pixels: up to kCalibrationPixels with signal, spread over
//    the normals' directions and over how peaked their observations are (the
//    brightest over the mean: the specular lobe's shape is in the peaked ones,
//    and a part is mostly flat, so a plain sample would be all one normal).
// 3. NLopt (BOBYQA) minimises the mean robust misfit of the material solver over those pixels
// (lookup and refinement of each, for
//    each trial material) over base colour (grey), metallic, roughness and
//    specular level, from a metal and a dielectric start.
// 4. The normals of the fitted material pick new calibration pixels and the
//    fit is repeated from where it ended, until the misfit stops improving by
//    kMinGain (at most kMaxRounds).
#include <algorithm>
#include <cmath>
#include <map>
#include <nlopt.hpp>
#include <sstream>

#include "flawforge/ps/material_solver.h"
#include "flawforge/util/error.h"
#include "flawforge/util/log.h"

namespace flawforge::ps {
namespace {

constexpr int kCalibrationPixels = 1500;
constexpr int kMaxRounds = 3;
constexpr double kMinGain = 0.02;
constexpr int kMaxEvaluations = 200;
// The misfit is robust (Cauchy: log(1 + (e / scale)^2) of each pixel's
// relative misfit e): pixels no single normal explains (a crease's bottom,
// an edge) misfit under any material and would otherwise decide the fit.
constexpr double kMisfitScale = 0.02;
// The spread of the pixels' fitted scales (log), with the same robust loss.
constexpr double kScaleSpread = 0.05;

struct Pixel {
  int r, c;
};

// Pixels with a normal in `normals`, spread over normal direction (16 x 16
// bins of (nx, ny)) and peakedness (4 bins of log(max / mean)), an even share
// from each bin (every k-th of the bin's pixels in raster order).
std::vector<Pixel> PickPixels(const Capture& capture, const SolverResult& solved) {
  const int m = static_cast<int>(capture.images.size());
  const int nc = capture.images[0].channels();
  const bool codes = capture.images[0].depth() == CV_16U;
  std::map<int, std::vector<Pixel>> bins;
  for (int r = 0; r < solved.valid.rows; ++r) {
    const uint8_t* valid = solved.valid.ptr<uint8_t>(r);
    const cv::Vec3f* n = solved.normal.ptr<cv::Vec3f>(r);
    for (int c = 0; c < solved.valid.cols; ++c) {
      if (valid[c] == 0) continue;
      double sum = 0.0, top = 0.0;
      for (int i = 0; i < m; ++i) {
        double v = 0.0;
        for (int k = 0; k < nc; ++k) {
          v += codes ? capture.images[i].ptr<uint16_t>(r)[nc * c + k]
                     : capture.images[i].ptr<float>(r)[nc * c + k];
        }
        v /= std::max(1e-12, capture.light_intensities[i][1]);
        sum += v;
        top = std::max(top, v);
      }
      if (!(sum > 0.0)) continue;
      const double peak = std::log(top * m / sum) / std::log(static_cast<double>(m));  // 0..1
      const int bx = std::clamp(static_cast<int>((n[c][0] + 1.0f) * 8.0f), 0, 15);
      const int by = std::clamp(static_cast<int>((n[c][1] + 1.0f) * 8.0f), 0, 15);
      const int bp = std::clamp(static_cast<int>(peak * 4.0), 0, 3);
      bins[(bx * 16 + by) * 4 + bp].push_back({r, c});
    }
  }
  std::vector<Pixel> out;
  if (bins.empty()) return out;
  // Equal shares, the shares of small bins passed on to the larger ones.
  std::vector<std::vector<Pixel>*> order;
  order.reserve(bins.size());
  for (auto& [key, list] : bins) order.push_back(&list);
  std::sort(order.begin(), order.end(),
            [](const auto* a, const auto* b) { return a->size() < b->size(); });
  int left = kCalibrationPixels;
  for (size_t b = 0; b < order.size(); ++b) {
    const int share = left / static_cast<int>(order.size() - b);
    const std::vector<Pixel>& list = *order[b];
    const int take = std::min<int>(share, static_cast<int>(list.size()));
    for (int k = 0; k < take; ++k) {
      out.push_back(list[static_cast<size_t>(k) * list.size() / static_cast<size_t>(take)]);
    }
    left -= take;
  }
  std::sort(out.begin(), out.end(),
            [](const Pixel& a, const Pixel& b) { return a.r < b.r || (a.r == b.r && a.c < b.c); });
  return out;
}

// The capture at `pixels` only: a one-row image per light.
Capture Gather(const Capture& capture, const std::vector<Pixel>& pixels) {
  Capture sub = capture;
  sub.images.clear();
  sub.mask = cv::Mat();
  const int n = static_cast<int>(pixels.size());
  for (const cv::Mat& img : capture.images) {
    cv::Mat row(1, n, img.type());
    for (int k = 0; k < n; ++k) {
      const size_t bytes = img.elemSize();
      std::copy_n(img.ptr<uint8_t>(pixels[k].r) + bytes * pixels[k].c, bytes,
                  row.ptr<uint8_t>(0) + bytes * k);
    }
    sub.images.push_back(row);
  }
  if (!capture.view_directions.empty()) {
    sub.view_directions = cv::Mat(1, n, CV_32FC3);
    for (int k = 0; k < n; ++k) {
      sub.view_directions.at<cv::Vec3f>(0, k) =
          capture.view_directions.at<cv::Vec3f>(pixels[k].r, pixels[k].c);
    }
  }
  return sub;
}

render::Material FromParams(const std::vector<double>& x) {
  render::Material m;
  m.type = render::MaterialType::kPrincipled;
  m.base_color = render::Rgb::Constant(static_cast<float>(x[0]));
  m.metallic = static_cast<float>(x[1]);
  m.roughness = static_cast<float>(x[2]);
  m.specular_ior_level = static_cast<float>(x[3]);
  return m;
}

// Mean robust misfit of the material solver over the gathered pixels (a
// pixel it cannot solve counts as a relative misfit of 1).
double Misfit(const Capture& sub, const render::Material& material, const SolverOptions& base) {
  SolverOptions o = base;
  o.solver = "material";
  o.material = std::make_shared<const render::Material>(material);
  o.material_warm_start = false;  // the gathered pixels are not neighbours
  const SolverResult res = SolveMaterial(sub, o);
  double sum = 0.0;
  const int n = res.residual.cols;
  std::vector<double> log_scale;
  for (int k = 0; k < n; ++k) {
    const bool ok = res.valid.at<uint8_t>(0, k) != 0;
    const double e = ok ? res.residual.at<float>(0, k) : 1.0;
    const double u = e / kMisfitScale;
    sum += std::log1p(u * u);
    const cv::Scalar a = res.albedo.channels() == 1 ? cv::Scalar(res.albedo.at<float>(0, k))
                                                    : cv::Scalar(res.albedo.at<cv::Vec3f>(0, k)[1]);
    if (ok && a[0] > 0.0) log_scale.push_back(std::log(a[0]));
  }
  if (n == 0) return 1.0;
  // One material everywhere: under the right one, the fitted scale (albedo)
  // is the same on a highlight as on the flat surface; under a wrong one the
  // normals absorb the misfit and the scales spread instead.
  double spread = 0.0;
  if (!log_scale.empty()) {
    std::vector<double> sorted = log_scale;
    std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
    const double median = sorted[sorted.size() / 2];
    for (const double l : log_scale) {
      const double u = (l - median) / kScaleSpread;
      spread += std::log1p(u * u);
    }
    spread /= static_cast<double>(log_scale.size());
  }
  return sum / n + spread;
}

// What BOBYQA's callback needs: the gathered pixels, the solve's options, and
// a count of the calls.
struct Objective {
  const Capture* sub = nullptr;
  const SolverOptions* options = nullptr;
  int evaluations = 0;
};

}  // namespace

MaterialCalibration CalibrateMaterial(const Capture& capture, const SolverOptions& options) {
  CheckCapture(capture);
  SolverOptions robust = options;
  robust.solver = "robust";
  robust.material.reset();
  SolverResult solved = Solve(capture, robust);

  MaterialCalibration cal;
  // Base colour, metallic, roughness, specular level.
  const std::vector<double> lo = {0.05, 0.0, 0.03, 0.0}, hi = {1.0, 1.0, 1.0, 1.0};
  std::vector<std::vector<double>> starts = {{0.8, 1.0, 0.35, 0.5}, {0.5, 0.0, 0.35, 0.5}};
  std::vector<double> best;
  double best_misfit = 0.0;
  for (int round = 0; round < kMaxRounds; ++round) {
    const std::vector<Pixel> pixels = PickPixels(capture, solved);
    if (pixels.size() < 20) {
      throw Error(
          "too few pixels with signal to fit the material (" + std::to_string(pixels.size()) + ")",
          capture.image_paths.empty() ? std::string() : capture.image_paths[0],
          "give the part's material (--material FILE or rig.yaml 'material:'), or a "
          "capture whose mask covers the lit part");
    }
    const Capture sub = Gather(capture, pixels);
    // The material so far, on this round's pixels: what the round must beat.
    double before = 0.0;
    if (round > 0) {
      starts = {best};
      before = Misfit(sub, FromParams(best), options);
      ++cal.evaluations;
    }
    double round_best = 0.0;
    std::vector<double> round_x;
    for (const std::vector<double>& start : starts) {
      nlopt::opt opt(nlopt::LN_BOBYQA, 4);
      opt.set_lower_bounds(lo);
      opt.set_upper_bounds(hi);
      opt.set_initial_step(std::vector<double>{0.1, 0.25, 0.1, 0.2});
      opt.set_maxeval(round == 0 ? kMaxEvaluations : kMaxEvaluations / 2);
      opt.set_xtol_abs(1e-3);
      Objective objective{&sub, &options};
      opt.set_min_objective(
          [](const std::vector<double>& x, std::vector<double>&, void* data) {
            auto* o = static_cast<Objective*>(data);
            ++o->evaluations;
            return Misfit(*o->sub, FromParams(x), *o->options);
          },
          &objective);
      std::vector<double> x = start;
      double f = 0.0;
      try {
        opt.optimize(x, f);
      } catch (const nlopt::roundoff_limited&) {
        f = Misfit(sub, FromParams(x), options);
      }
      cal.evaluations += objective.evaluations;
      if (round_x.empty() || f < round_best) round_best = f, round_x = x;
    }
    std::ostringstream line;
    line << "round " << round + 1 << ": " << pixels.size() << " pixels, robust misfit "
         << round_best << " at base " << round_x[0] << ", metallic " << round_x[1] << ", roughness "
         << round_x[2] << ", specular " << round_x[3];
    cal.log.push_back(line.str());
    FF_LOG(Info) << "ps: material " << line.str();
    const bool improved = best.empty() || round_best < (1.0 - kMinGain) * before;
    if (best.empty() || round_best < before) {
      best = round_x;
      best_misfit = round_best;
    } else {
      best_misfit = before;
    }
    cal.rounds = round + 1;
    cal.pixels = static_cast<int>(pixels.size());
    if (!improved) break;
    SolverOptions with = options;
    with.solver = "material";
    with.material = std::make_shared<const render::Material>(FromParams(best));
    solved = SolveMaterial(capture, with);
  }
  cal.material = FromParams(best);
  cal.misfit = best_misfit;
  return cal;
}

}  // namespace flawforge::ps
