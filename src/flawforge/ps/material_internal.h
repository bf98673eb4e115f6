// What the material solver's files share (internal to ps/): the BSDF model
// of the rig, the candidate grids and their lookup (material_lookup.cc), the
// per-pixel refinement (material_refine.cc); material_solver.cc drives them
// pixel by pixel with the cast-shadow rounds, material_recipe.cc reads
// materials for it.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "flawforge/ps/lanes.h"
#include "flawforge/ps/material_solver.h"
#include "flawforge/render/math.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::ps::material_internal {

using render::Frame;
using render::Rgb;
using render::Vec3f;

// Candidate normals reach this far from the view axis.
constexpr float kMaxThetaDeg = 88.0f;
// Grid steps of the coarse and the fine lookup table.
constexpr float kCoarseStepDeg = 4.0f;
constexpr float kFineStepDeg = 1.0f;
// Fine cells searched on each side of a coarse candidate (the coarse cell's
// half diagonal is 2.8 fine cells).
constexpr int kFineRadius = 3;
// Local maxima of the coarse scores searched on the fine grid.
constexpr int kPeaks = 4;
// Peaks scoring within this fraction of the best are all refined (FitPixel).
constexpr float kPeakTie = 0.02f;
// Forward-difference step of the refinement's derivatives, radians.
constexpr float kDiffStep = 1e-3f;
// The refinement stops when the normal moves less than this, radians.
constexpr double kStopStep = 1e-5;
// Most lights a capture may have (per-pixel scratch lives on the stack).
constexpr int kMaxLights = 256;
// Shadow test: predictions below this fraction of the pixel's brightest are not tested.
constexpr float kShadowMinPrediction = 0.05f;
// Rounds of cast-shadow removal.
constexpr int kShadowRounds = 2;
// A fit this poor (relative RMS in the square-root space) tries the darkest
// observations as cast shadows, up to kMaxDarkDrops of them.
constexpr double kPoorFit = 0.05;
constexpr int kMaxDarkDrops = 3;

constexpr float kDegToRad = 3.14159265358979323846f / 180.0f;

// The BSDF under the rig's lights: predicted intensities of a normal.
class Model {
 public:
  Model(const render::Material& material, const Capture& capture)
      : bsdf_(render::MakeBsdf(material)) {
    for (const cv::Vec3d& l : capture.light_directions) {
      lights_.emplace_back(static_cast<float>(l[0]), static_cast<float>(l[1]),
                           static_cast<float>(l[2]));
    }
  }

  int num_lights() const { return static_cast<int>(lights_.size()); }

  // Luminance of f · cosθi per light into `lum` for unit normal `n` and view
  // `v` (camera frame); with `rgb`, also the colour (r, g, b) per light.
  void Predict(const Vec3f& n, const Vec3f& v, float* lum, Rgb* rgb = nullptr) const {
    const Frame frame = Frame::FromXZ(Vec3f::UnitX(), n);
    const Vec3f wo = frame.ToLocal(v);
    const int m = num_lights();
    // The lights above the surface, evaluated together (Bsdf::EvalMany: what
    // depends on wo alone is computed once; the same values as Eval).
    Vec3f wi[kMaxLights];
    int lit[kMaxLights];
    Rgb f[kMaxLights];
    int num_lit = 0;
    for (int i = 0; i < m; ++i) {
      const Vec3f w = frame.ToLocal(lights_[i]);
      if (wo.z() > 0.0f && w.z() > 0.0f) wi[num_lit] = w, lit[num_lit++] = i;
      lum[i] = 0.0f;
      if (rgb != nullptr) rgb[i] = Rgb::Zero();
    }
    if (num_lit > 0) bsdf_.EvalMany(wo, wi, num_lit, f);
    for (int j = 0; j < num_lit; ++j) {
      const int i = lit[j];
      const Rgb value = f[j] * wi[j].z();
      lum[i] = static_cast<float>(kLumaR) * value[0] + static_cast<float>(kLumaG) * value[1] +
               static_cast<float>(kLumaB) * value[2];
      if (rgb != nullptr) rgb[i] = value;
    }
  }

  // The square roots of Predict's luminances.
  void PredictSqrt(const Vec3f& n, const Vec3f& v, float* sqrt_lum) const {
    Predict(n, v, sqrt_lum);
    for (int i = 0; i < num_lights(); ++i) sqrt_lum[i] = std::sqrt(std::max(sqrt_lum[i], 0.0f));
  }

 private:
  render::Bsdf bsdf_;
  std::vector<Vec3f> lights_;
};

// Candidate normals on a square grid in azimuthal-equidistant coordinates
// (a, b) = θ (cos φ, sin φ) about the view axis, with the unit vectors of
// the square roots of their predicted luminances.
struct Grid {
  int side = 0;                // grid points per side
  int half = 0;                // index of the axis (side = 2 half + 1)
  float step = 0.0f;           // radians
  std::vector<int> index;      // [row * side + col] -> candidate or -1
  std::vector<int> row, col;   // per candidate
  std::vector<Vec3f> normals;  // per candidate, camera frame
  // The coarse scan works on the grid padded by one cell on each side, row
  // by row (stride side + 2): candidate k is at cell[k]; cells without a
  // candidate score -infinity (bias), so that the local-maximum test needs no
  // bounds and runs on whole rows.
  int stride = 0, cells = 0;   // cells: (side + 2)^2 rounded up to whole vectors (kLanes)
  std::vector<int> cell;       // per candidate
  std::vector<int> cell_to_k;  // per cell: its candidate, or -1
  std::vector<float> bias;     // per cell: 0 at a candidate, -infinity elsewhere
  // Unit-length vectors of the square roots of the predictions, by light and
  // padded cell ([light * cells + cell], 0 off the candidates: the coarse
  // scan) and by candidate ([k * m + light]).
  std::vector<float> by_light, by_candidate;
  int count() const { return static_cast<int>(normals.size()); }
};

// Everything one solve shares.
struct Context {
  const Capture* capture = nullptr;
  const SolverOptions* options = nullptr;
  const Model* model = nullptr;
  Grid coarse, fine;
  int num_lights = 0;
  int channels = 1;
  // Per light and image channel: 1 / intensity and luminance weight / intensity.
  std::vector<float> inv_intensity, luma_coeff;  // [i * channels + c]
  bool telecentric = true;
  // SignalFloor(): brightest normalised observations at or below it are no signal.
  float signal_floor = 0.0f;
};

// Per-pixel state of the fit.
struct PixelFit {
  Vec3f normal = Vec3f::UnitZ();
  float scale = 0.0f;
  double cost = 0.0;
  bool ok = false;
  // Model::Predict's luminances at `normal` (unscaled), as the refinement
  // left them: the shadow tests and the residual read them instead of
  // predicting again. Written for the first num_lights entries wherever ok is
  // set; left uninitialised otherwise (zeroing 1 KiB per fit costs more than
  // the fit of a warm-started pixel).
  float pred[kMaxLights];  // NOLINT(cppcoreguidelines-pro-type-member-init)
};

// material_lookup.cc

Grid MakeGrid(const Model& model, const Frame& view_frame, float step_deg, ThreadPool& pool);

// Normalised correlation of `y` with every candidate of `grid` into `corr`
// (grid.cells floats, by padded cell; -infinity off the candidates), over the
// kept observations (not all kept: ScoreCellsMasked's stand-in, same order).
void CoarseScores(const Grid& grid, const float* y, const bool* keep, bool all_kept, int m,
                  float* corr);

// The (up to) kPeaks best local maxima of `corr` over the grid's 8-neighbourhood,
// best first: a specular lobe makes the score steep near the true normal and
// flat far from it, so the coarse grid's single best can lie in a wrong basin.
// `corr` holds the scores by padded cell (CoarseScores); `scratch`, 2 * grid.cells floats.
// A candidate is a local maximum where no neighbour scores more, i.e. where
// it equals the maximum of its 3 x 3 cells (a separable maximum filter over
// the padded grid); the candidates are visited in order, so ties break as a
// scan of the grid does.
int CoarsePeaks(const Grid& grid, const float* corr, float* scratch, int* peaks);

// The fine candidate with the best (masked) correlation within kFineRadius
// cells of the coarse candidate `kc`; its score in `score`.
int BestFineNear(const Context& ctx, int kc, const float* y, const bool* keep, bool all_kept,
                 float* score);

// material_refine.cc

// Closed-form scale and cost of `pred` against `y` over the kept observations.
void ScaleAndCost(const float* y, const float* pred, const bool* keep, int m, float* scale,
                  double* cost);

// Lookup and refinement of one pixel over the kept observations, from the
// square roots `y` of its observations.
PixelFit FitPixel(const Context& ctx, const Vec3f& v, const float* y, const bool* keep,
                  bool all_kept, float* corr);

// The refinement alone from `start` (a neighbour's normal): no lookup.
PixelFit RefineFrom(const Context& ctx, const Vec3f& v, const float* y, const bool* keep,
                    const Vec3f& start);

// Warm start: a pixel whose left neighbour was fitted to within
// kWarmNeighbourFit is refined from that neighbour's normal, and the lookup
// is skipped when the result fits to within max(kWarmAccept, kWarmRatio x the
// neighbour's misfit). Neighbouring pixels of a part mostly share their
// normal's basin; a pixel that does not (an edge, a highlight's rim) fits
// worse from there and gets the full lookup.
constexpr double kWarmNeighbourFit = 0.05;
constexpr double kWarmAccept = 0.03;
constexpr double kWarmRatio = 1.5;
// ... and only from a neighbour whose observations (square roots) are this
// similar in direction (cosine): noise leaves 0.9998, a changing normal less.
constexpr double kWarmSimilarity = 0.999;
// The kWarmFirstCheck-th and every kWarmRecheck-th pixel of a warm chain also
// get the full lookup; when that fits better by kWarmRecheckBetter and its
// normal differs (cosine below kWarmSameNormal: 2 degrees), the chain was in
// a wrong basin: the lookup's fit is kept and the chain's pixels are solved
// again with the lookup, backwards, until one agrees with what the chain gave
// it. The early check catches a chain started from a pixel that fits badly
// (a crease on a dent's rim), whose misfit the acceptance ratio carries on.
constexpr int kWarmFirstCheck = 2;
// ... unless the chain's fit misfits by less than this (relative RMS): a
// wrong basin that fits that well cannot be told from the right one by its
// fit, and noise-free captures, where every chain fits so, pay nothing.
constexpr double kWarmCheckMinMisfit = 0.005;
constexpr int kWarmRecheck = 16;
constexpr double kWarmRecheckBetter = 0.8;
constexpr double kWarmSameNormal = 0.99939;

// RMS misfit of `fit` in the square-root space, relative to the mean square
// root of the kept observations.
double RelativeResidual(const PixelFit& fit, const float* sqrt_y, const bool* keep, int m);

}  // namespace flawforge::ps::material_internal
