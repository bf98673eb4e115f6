#include "flawforge/ps/material_solver.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <limits>
#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "flawforge/ps/lanes.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/render/math.h"
#include "flawforge/util/error.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::ps {
namespace {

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
// Forward-difference step of the refinement's derivatives, radians.
constexpr float kDiffStep = 1e-3f;
// The refinement stops when the normal moves less than this, radians.
constexpr double kStopStep = 1e-5;
// Most lights a capture may have (per-pixel scratch lives on the stack).
constexpr int kMaxLights = 64;
// Shadow test: predictions below this fraction of the pixel's brightest are not tested.
constexpr float kShadowMinPrediction = 0.05f;
// Rounds of cast-shadow removal.
constexpr int kShadowRounds = 2;
// A fit this poor (relative RMS in the square-root space) tries the darkest
// observations as cast shadows, up to kMaxDarkDrops of them.
constexpr double kPoorFit = 0.05;
constexpr int kMaxDarkDrops = 3;

constexpr float kDegToRad = 3.14159265358979323846f / 180.0f;

FF_ALWAYS_INLINE VF MaxVF(VF a, VF b) { return a > b ? a : b; }

// out[p] = bias[p] + sum_i y[i] cols[i * cells + p] over p in [0, cells) (a
// multiple of kLanes), four lights per step.
FF_CLONES_AVX512_AVX2 void ScoreCells(const float* cols, const float* bias, int cells,
                                      const float* y, int m, float* out) {
  for (int p = 0; p < cells; p += kLanes) {
    VF acc = LoadVF(bias + p);
    const float* c = cols + p;
    const size_t n = static_cast<size_t>(cells);
    int i = 0;
    for (; i + 4 <= m; i += 4) {
      acc += y[i] * LoadVF(c + i * n) + y[i + 1] * LoadVF(c + (i + 1) * n) +
             y[i + 2] * LoadVF(c + (i + 2) * n) + y[i + 3] * LoadVF(c + (i + 3) * n);
    }
    for (; i < m; ++i) acc += y[i] * LoadVF(c + i * n);
    StoreVF(out + p, acc);
  }
}

// The same over the lights with keep[i] only, as a monotone stand-in for the
// normalised correlation dot / sqrt(norm2) (dot = sum y_i c_i, norm2 = sum
// c_i^2 over the kept lights): dot |dot| / norm2 orders the cells as the
// correlation does, and needs no square root (the coarse scan only compares
// scores); -infinity where norm2 is 0 (no candidate, or every kept light dark).
FF_CLONES_AVX512_AVX2 void ScoreCellsMasked(const float* cols, int cells, const float* y,
                                            const bool* keep, int m, float* out) {
  const VF zero = {}, one = zero + 1.0f, minus_inf = zero - std::numeric_limits<float>::infinity();
  for (int p = 0; p < cells; p += kLanes) {
    VF dot = {}, norm2 = {};
    const float* c = cols + p;
    for (int i = 0; i < m; ++i) {
      if (!keep[i]) continue;
      const VF t = LoadVF(c + static_cast<size_t>(i) * cells);
      dot += y[i] * t;
      norm2 += t * t;
    }
    const auto ok = norm2 > zero;
    const VF mag = dot < zero ? zero - dot : dot;
    StoreVF(out + p, ok ? dot * mag / (ok ? norm2 : one) : minus_inf);
  }
}

// box[p] = the maximum of c over the 3 x 3 cells around p (rows of `stride`
// cells), for every p at least one row and one cell from the ends of [0,
// cells); `row` is scratch. Scalar at the ends, vectors in between.
FF_CLONES_AVX512_AVX2 void BoxMax3(const float* c, int cells, int stride, float* row, float* box) {
  auto row_at = [&](int p) { row[p] = std::max(std::max(c[p - 1], c[p]), c[p + 1]); };
  int p = 1;
  for (; p < kLanes; ++p) row_at(p);
  for (; p + kLanes + 1 <= cells; p += kLanes) {
    StoreVF(row + p, MaxVF(MaxVF(LoadVF(c + p - 1), LoadVF(c + p)), LoadVF(c + p + 1)));
  }
  for (; p < cells - 1; ++p) row_at(p);
  const int lo = stride, hi = cells - stride;
  p = lo;
  for (; p + kLanes <= hi; p += kLanes) {
    StoreVF(box + p,
            MaxVF(MaxVF(LoadVF(row + p - stride), LoadVF(row + p)), LoadVF(row + p + stride)));
  }
  for (; p < hi; ++p) box[p] = std::max(std::max(row[p - stride], row[p]), row[p + stride]);
}

// The cells p in [lo, hi) (lo and hi multiples of 4) holding a candidate
// (bias 0) with a finite score that no neighbour outscores (c[p] >= box[p]),
// in increasing order, into `out`; returns how many. Four cells are tested
// at once (SSE2, every x86-64 has it) and only the set lanes visited: local
// maxima are few.
int LocalMaxima(const float* c, const float* box, const float* bias, int lo, int hi, int* out) {
  int num = 0;
#if defined(__x86_64__)
  const __m128 zero = _mm_setzero_ps();
  const __m128 minus_inf = _mm_set1_ps(-std::numeric_limits<float>::infinity());
  for (int p = lo; p < hi; p += 4) {
    const __m128 v = _mm_loadu_ps(c + p);
    const __m128 flag = _mm_and_ps(_mm_and_ps(_mm_cmpge_ps(v, _mm_loadu_ps(box + p)),
                                              _mm_cmpeq_ps(_mm_loadu_ps(bias + p), zero)),
                                   _mm_cmpgt_ps(v, minus_inf));
    for (unsigned mask = static_cast<unsigned>(_mm_movemask_ps(flag)); mask != 0;
         mask &= mask - 1) {
      out[num++] = p + __builtin_ctz(mask);
    }
  }
#else
  for (int p = lo; p < hi; ++p) {
    if (bias[p] == 0.0f && c[p] >= box[p] && c[p] > -std::numeric_limits<float>::infinity()) {
      out[num++] = p;
    }
  }
#endif
  return num;
}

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

Grid MakeGrid(const Model& model, const Frame& view_frame, float step_deg, ThreadPool& pool) {
  Grid g;
  g.step = step_deg * kDegToRad;
  g.half = static_cast<int>(std::floor(kMaxThetaDeg / step_deg));
  g.side = 2 * g.half + 1;
  g.index.assign(static_cast<size_t>(g.side) * g.side, -1);
  const float max_theta = kMaxThetaDeg * kDegToRad;
  for (int r = 0; r < g.side; ++r) {
    for (int c = 0; c < g.side; ++c) {
      const float a = (c - g.half) * g.step, b = (r - g.half) * g.step;
      const float theta = std::sqrt(a * a + b * b);
      if (theta > max_theta + 1e-6f) continue;
      const float sinc = theta > 0.0f ? std::sin(theta) / theta : 1.0f;
      const Vec3f local(a * sinc, b * sinc, std::cos(theta));
      g.index[static_cast<size_t>(r) * g.side + c] = g.count();
      g.row.push_back(r);
      g.col.push_back(c);
      g.normals.push_back(view_frame.FromLocal(local).normalized());
    }
  }
  const int m = model.num_lights(), count = g.count();
  g.stride = g.side + 2;
  g.cells = (g.stride * g.stride + kLanes - 1) / kLanes * kLanes;  // whole vectors
  g.bias.assign(g.cells, -std::numeric_limits<float>::infinity());
  g.cell_to_k.assign(g.cells, -1);
  for (int k = 0; k < count; ++k) {
    g.cell.push_back((g.row[k] + 1) * g.stride + g.col[k] + 1);
    g.bias[g.cell[k]] = 0.0f;
    g.cell_to_k[g.cell[k]] = k;
  }
  const Vec3f v = view_frame.z;
  g.by_light.assign(static_cast<size_t>(m) * g.cells, 0.0f);
  g.by_candidate.assign(static_cast<size_t>(m) * count, 0.0f);
  constexpr int kChunk = 256;
  ParallelFor(pool, 0, (count + kChunk - 1) / kChunk, [&](int64_t chunk) {
    float lum[kMaxLights];
    const int end = std::min(count, static_cast<int>(chunk + 1) * kChunk);
    for (int k = static_cast<int>(chunk) * kChunk; k < end; ++k) {
      model.PredictSqrt(g.normals[k], v, lum);
      float norm2 = 0.0f;
      for (int i = 0; i < m; ++i) norm2 += lum[i] * lum[i];
      const float inv = norm2 > 0.0f ? 1.0f / std::sqrt(norm2) : 0.0f;
      for (int i = 0; i < m; ++i) {
        g.by_light[static_cast<size_t>(i) * g.cells + g.cell[k]] = lum[i] * inv;
        g.by_candidate[static_cast<size_t>(k) * m + i] = lum[i] * inv;
      }
    }
  });
  return g;
}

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
};

// Per-pixel state of the fit.
struct PixelFit {
  Vec3f normal = Vec3f::UnitZ();
  float scale = 0.0f;
  double cost = 0.0;
  bool ok = false;
};

// The same with a mask of kept observations: correlation over the kept
// entries, normalised by the candidate's norm over them.
float MaskedScore(const Grid& grid, int k, const float* y, const bool* keep, int m) {
  const float* t = &grid.by_candidate[static_cast<size_t>(k) * m];
  float dot = 0.0f, norm2 = 0.0f;
  for (int i = 0; i < m; ++i) {
    if (!keep[i]) continue;
    dot += y[i] * t[i];
    norm2 += t[i] * t[i];
  }
  return norm2 > 0.0f ? dot / std::sqrt(norm2) : -std::numeric_limits<float>::infinity();
}

// Normalised correlation of `y` with every candidate of `grid` into `corr`
// (grid.cells floats, by padded cell; -infinity off the candidates), over the
// kept observations (not all kept: ScoreCellsMasked's stand-in, same order).
void CoarseScores(const Grid& grid, const float* y, const bool* keep, bool all_kept, int m,
                  float* corr) {
  const int cells = grid.cells;
  if (!all_kept) {
    ScoreCellsMasked(grid.by_light.data(), cells, y, keep, m, corr);
    return;
  }
  ScoreCells(grid.by_light.data(), grid.bias.data(), cells, y, m, corr);
}

// The (up to) kPeaks best local maxima of `corr` over the grid's 8-neighbourhood,
// best first: a specular lobe makes the score steep near the true normal and
// flat far from it, so the coarse grid's single best can lie in a wrong basin.
// `corr` holds the scores by padded cell (CoarseScores); `scratch`, 2 * grid.cells floats.
// A candidate is a local maximum where no neighbour scores more, i.e. where
// it equals the maximum of its 3 x 3 cells (a separable maximum filter over
// the padded grid); the candidates are visited in order, so ties break as a
// scan of the grid does.
int CoarsePeaks(const Grid& grid, const float* corr, float* scratch, int* peaks) {
  // Padding cells (the first and last of each row, the first and last row) are never tested.
  float* box_max = scratch + grid.cells;
  BoxMax3(corr, grid.cells, grid.stride, scratch, box_max);
  // Candidates lie in rows 1 .. side of the padded grid: whole vectors covering them.
  const int lo = grid.stride / kLanes * kLanes;
  const int hi = std::min(grid.cells, (grid.cells - grid.stride + kLanes - 1) / kLanes * kLanes);
  thread_local std::vector<int> maxima;
  maxima.resize(static_cast<size_t>(grid.cells));
  const int num_maxima = LocalMaxima(corr, box_max, grid.bias.data(), lo, hi, maxima.data());
  int num = 0;
  float worst = -std::numeric_limits<float>::infinity();  // the kPeaks-th best so far
  for (int j = 0; j < num_maxima; ++j) {
    const int p = maxima[j];
    const int k = grid.cell_to_k[p];
    const float score = corr[p];
    if (num == kPeaks && !(score > worst)) continue;
    int at = std::min(num, kPeaks - 1);
    while (at > 0 && corr[grid.cell[peaks[at - 1]]] < score) {
      peaks[at] = peaks[at - 1];
      --at;
    }
    peaks[at] = k;
    num = std::min(num + 1, kPeaks);
    if (num == kPeaks) worst = corr[grid.cell[peaks[kPeaks - 1]]];
  }
  return num;
}

// The fine candidate with the best (masked) correlation within kFineRadius
// cells of the coarse candidate `kc`; its score in `score`.
int BestFineNear(const Context& ctx, int kc, const float* y, const bool* keep, bool all_kept,
                 float* score) {
  const Grid& c = ctx.coarse;
  const Grid& f = ctx.fine;
  const float ratio = c.step / f.step;
  const int r0 = static_cast<int>(std::lround((c.row[kc] - c.half) * ratio)) + f.half;
  const int c0 = static_cast<int>(std::lround((c.col[kc] - c.half) * ratio)) + f.half;
  int best = -1;
  float best_score = -std::numeric_limits<float>::infinity();
  const int m = ctx.num_lights;
  for (int r = std::max(0, r0 - kFineRadius); r <= std::min(f.side - 1, r0 + kFineRadius); ++r) {
    // The row's candidates, scored side by side (independent sums, each in light order).
    constexpr int kRow = 2 * kFineRadius + 1;
    int ks[kRow];
    const float* ts[kRow];
    int num = 0;
    for (int cc = std::max(0, c0 - kFineRadius); cc <= std::min(f.side - 1, c0 + kFineRadius);
         ++cc) {
      const int k = f.index[static_cast<size_t>(r) * f.side + cc];
      if (k < 0) continue;
      ks[num] = k;
      ts[num++] = &f.by_candidate[static_cast<size_t>(k) * m];
    }
    float s[kRow] = {};
    if (all_kept) {
      // The table's vectors are unit length over all lights.
      for (int i = 0; i < m; ++i) {
        for (int j = 0; j < num; ++j) s[j] += y[i] * ts[j][i];
      }
    } else {
      for (int j = 0; j < num; ++j) s[j] = MaskedScore(f, ks[j], y, keep, m);
    }
    for (int j = 0; j < num; ++j) {
      if (s[j] > best_score) best_score = s[j], best = ks[j];
    }
  }
  *score = best_score;
  return best;
}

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
}

// Lookup and refinement of one pixel over the kept observations, from the
// square roots `y` of its observations.
PixelFit FitPixel(const Context& ctx, const Vec3f& v, const float* y, const bool* keep,
                  bool all_kept, float* corr) {
  const int m = ctx.num_lights;
  CoarseScores(ctx.coarse, y, keep, all_kept, m, corr);
  int peaks[kPeaks];
  const int num_peaks = CoarsePeaks(ctx.coarse, corr, corr + ctx.coarse.cells, peaks);
  PixelFit fit;
  int best = -1;
  float best_score = -std::numeric_limits<float>::infinity();
  for (int p = 0; p < num_peaks; ++p) {
    float score = 0.0f;
    const int kf = BestFineNear(ctx, peaks[p], y, keep, all_kept, &score);
    if (kf >= 0 && score > best_score) best_score = score, best = kf;
  }
  if (best < 0) return fit;
  fit.normal = ctx.fine.normals[best];
  // The tables assume their own view; the refinement uses this pixel's.
  Refine(*ctx.model, v, y, keep, m, ctx.options->material_iterations, &fit);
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

// The kept observations `fit` predicts lit (at least kShadowMinPrediction of
// the brightest prediction) that are below `ratio` of their prediction: into
// `trial` the kept ones minus those; returns how many.
int ShadowedBy(const Model& model, const PixelFit& fit, const Vec3f& view, const float* y,
               const bool* keep, float ratio, int m, bool* trial) {
  float pred[kMaxLights];
  model.Predict(fit.normal, view, pred);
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
  for (int x = 0; x < w; ++x) {
    if (mask != nullptr && mask[x] == 0) continue;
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
    if (!(ymax > opt.min_intensity)) continue;
    Vec3f view = Vec3f::UnitZ();
    if (views != nullptr) {
      view = Vec3f(views[x][0], views[x][1], views[x][2]);
      const float len = view.norm();
      if (!(len > 0.0f)) continue;
      view /= len;
    }
    PixelFit fit = FitPixel(ctx, view, sqrt_y, keep, true, corr.data());
    int kept = m;
    if (fit.ok && opt.material_shadow_ratio > 0.0) {
      const float ratio = static_cast<float>(opt.material_shadow_ratio);
      double rel = RelativeResidual(fit, sqrt_y, keep, m);
      // Observations the fit predicts lit that are dark: cast shadows.
      for (int round = 0; round < kShadowRounds; ++round) {
        bool trial[kMaxLights];
        const int dropped = ShadowedBy(*ctx.model, fit, view, y, keep, ratio, m, trial);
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
          ctx.model->Predict(b.normal, view, pred);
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
    if (!fit.ok) continue;

    // Per-channel scale given the normal, and the residual over the kept observations.
    ctx.model->Predict(fit.normal, view, pred, rgb);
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
  }
}

}  // namespace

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

namespace {

// The constant material of `file`; an error at `where` if it has texture maps.
render::Material ConstantMaterial(const render::MaterialFile& file, const std::string& where) {
  const render::TextureOptions& t = file.textures;
  if (!t.base_color.empty() || !t.roughness.empty() || !t.metallic.empty() || !t.normal.empty()) {
    throw Error("the material solver models a constant material; texture maps are not used", where,
                "remove 'textures:' from the material given to the solver");
  }
  return file.material;
}

}  // namespace

render::Material ParsePsMaterial(const recipe::Dict& section) {
  if (section.Has("textures")) {
    section.Fail("textures",
                 "the material solver models a constant material; texture maps are not used",
                 "remove 'textures:' from the material given to the solver");
  }
  const render::MaterialFile file = render::ParseMaterialSection(section);
  section.ReportUnused();
  return ConstantMaterial(file, section.LocationOf("file"));
}

render::Material LoadPsMaterial(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw Error("the material file does not exist", path,
                "give a material file ('version: 1' and 'material: {type: principled, ...}', as "
                "fit-material writes), or a recipe or rig.yaml with 'material:'");
  }
  const recipe::Dict root = recipe::Dict::Load(path);
  if (!root.Has("material")) {
    throw Error("the file has no 'material:' section", path,
                "write the material's keys under 'material:' (e.g. 'version: 1' then "
                "'material: {type: principled, metallic: 1, roughness: 0.35}'), or give a "
                "recipe or rig.yaml that has one");
  }
  bool material_file = true;
  for (const std::string& key : root.Keys()) {
    material_file = material_file && (key == "version" || key == "material");
  }
  // A material file proper: render's reader (version, includes, unknown keys).
  if (material_file) return ConstantMaterial(render::LoadMaterialFile(path), path);
  // A recipe or rig: its `material:` section, the rest ignored.
  return ParsePsMaterial(root.Child("material"));
}

}  // namespace flawforge::ps
