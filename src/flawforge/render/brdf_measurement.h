// Measured BRDF values as scattered samples: the common currency between the
// readers of measured data (MERL tables, CSV files; measured_brdf_io.cc) and the
// fitters of analytic models to them (fit/brdf_fit.h).
#pragma once

#include <string>
#include <vector>

#include "flawforge/render/math.h"

namespace flawforge::render {

// One measured value of an isotropic or anisotropic BRDF. Directions are unit
// vectors in the local frame (z = surface normal, x = tangent), both pointing
// away from the surface; `value` is f(wo, wi) per linear RGB channel, in 1/sr,
// WITHOUT the cosθi factor (the convention of bsdf.h).
struct BrdfMeasurement {
  Vec3f wi = Vec3f::UnitZ();
  Vec3f wo = Vec3f::UnitZ();
  Rgb value = Rgb::Zero();
};

// Reads measurements from `path`: a MERL binary table (`.binary`) or a CSV of
// samples (`.csv`: columns theta_i, phi_i, theta_o, phi_o in degrees, then one
// value or r, g, b). A MERL table, which holds ~1.5 M cells, is sampled at
// about `max_samples` cells spread over its domain (all cells when 0), skipping
// cells the table marks invalid. Throws flawforge::Error for an unreadable,
// truncated or malformed file, naming the path (and the line for CSV).
std::vector<BrdfMeasurement> ReadBrdfMeasurements(const std::string& path, int max_samples = 0);

}  // namespace flawforge::render
