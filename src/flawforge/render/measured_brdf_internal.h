// What the measured-BRDF files share (internal to render/): measured_brdf.cc
// holds the table (coordinates, cells, trilinear lookup), the MeasuredBsdf
// kind and the material keys; measured_brdf_sampler.cc the importance
// sampler; measured_brdf_io.cc the MERL and CSV readers and writers;
// measured_brdf_resample.cc the resampling of scattered measurements onto a
// table.
#pragma once

#include <cstdint>

#include "flawforge/render/math.h"

namespace flawforge::render::measured_internal {

inline constexpr float kHalfPi = 0.5f * kPi;
// Limits of a table's dimensions and cell count (MERL's own: 90 x 90 x 180).
inline constexpr int kMaxDim = 1024;
inline constexpr int64_t kMaxCells = int64_t{1} << 26;

}  // namespace flawforge::render::measured_internal
