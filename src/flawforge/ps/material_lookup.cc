// The lookup of the material solver: every candidate normal's predicted
// intensities scored against a pixel's on a coarse grid (SIMD, one clone per
// target), then the best near the coarse peaks on a fine one.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "flawforge/ps/material_internal.h"

namespace flawforge::ps::material_internal {

namespace {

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

}  // namespace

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

}  // namespace flawforge::ps::material_internal
