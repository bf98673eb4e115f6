// What the photometric-stereo solvers of solver.cc share (internal to ps/):
// the light table, the output rows, and the row solvers of the Lambertian
// least squares (solver_lambertian.cc: SIMD, one pass over the images) and of
// the rank-trimmed robust fit (solver_robust.cc), instantiated for float and
// 16-bit images.
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

#include "flawforge/ps/solver.h"

namespace flawforge::ps::solver_internal {

// Per-light constants shared by both solvers, in float for the inner loops.
struct LightTable {
  int num_lights = 0;
  int channels = 1;
  // SignalFloor(): brightest normalised observations at or below it are no signal.
  float signal_floor = 0.0f;
  // Light direction components.
  std::vector<float> lx, ly, lz;
  // Rows of the pseudo-inverse (3 x m), so b = sum_i p_i * Y_i.
  std::vector<float> px, py, pz;
  // Per light and channel: 1 / intensity (channel order of the images).
  std::vector<float> inv_intensity;  // [i * channels + c]
  // Per light and channel: luminance weight / intensity.
  std::vector<float> luma_coeff;  // [i * channels + c]
  // The light matrix's Gram matrix L^T L: {g00, g01, g02, g11, g12, g22}.
  double gram[6] = {0, 0, 0, 0, 0, 0};
};

// The per-light constants of `capture`.
LightTable MakeLightTable(const Capture& capture);

// Output rows of one image row.
struct RowOut {
  float* normal;
  float* albedo;
  float* residual;
  float* confidence;
  uint8_t* valid;
  const uint8_t* mask;  // null: every pixel
  int albedo_channels;
  // Write the grey least-squares outputs with non-temporal stores (large outputs).
  bool stream = false;
};

inline RowOut OutRow(SolverResult& res, const cv::Mat& mask, int r) {
  return {res.normal.ptr<float>(r),   res.albedo.ptr<float>(r),
          res.residual.ptr<float>(r), res.confidence.ptr<float>(r),
          res.valid.ptr<uint8_t>(r),  mask.empty() ? nullptr : mask.ptr<uint8_t>(r),
          res.albedo.channels()};
}

// Writes one solved pixel. `rho_channels` holds the per-channel (or luminance) albedo.
inline void WritePixel(const RowOut& out, int x, const float n[3], const float* rho,
                       float residual) {
  for (int k = 0; k < 3; ++k) out.normal[3 * x + k] = n[k];
  for (int c = 0; c < out.albedo_channels; ++c) out.albedo[out.albedo_channels * x + c] = rho[c];
  out.residual[x] = residual;
  out.confidence[x] = std::max(0.0f, 1.0f - residual);
  out.valid[x] = 255;
}

// Least squares on all lights, one row, in one pass over the images: tiles of
// columns whose sums stay in the L1 cache while every light's row is added.
template <typename T>
void SolveRowLambertian(const Capture& capture, const LightTable& t, const SolverOptions& opt,
                        int r, const RowOut& out);

// Rank-trimmed least squares, one row.
template <typename T>
void SolveRowRobust(const Capture& capture, const LightTable& t, const SolverOptions& opt,
                    int drop_dark, int drop_bright, int r, const RowOut& out);

}  // namespace flawforge::ps::solver_internal
