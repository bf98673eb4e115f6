// A camera sensor model applied to the integrator's linear images: exposure,
// vignetting, shot noise, read noise, gain and quantisation.
//
// Per pixel and channel, with v the linear value and V(r) the vignetting:
//   mean electrons   e = exposure · V(r) · v · full_well_electrons
//   shot noise       n ~ Poisson(e) (exact below 30 electrons, normal above)
//   read noise       n += Normal(0, read_noise_electrons)
//   digital value    d = clamp(gain · n / full_well_electrons, 0, 1),
//                        rounded to one of 2^bit_depth levels.
// So with the defaults (exposure 1, gain 1) a linear value of 1 fills the well
// and reads full scale. Noise is drawn from flawforge::Rng keyed by
// (seed, image index, pixel): deterministic on any thread count.
// `enabled: false` returns the linear image unchanged (ideal sensor).
//
// Recipe:
//   sensor: {enabled: true, exposure: 1.0, gain: 1.0, full_well_electrons: 10000,
//            read_noise_electrons: 2, shot_noise: true, bit_depth: 12,
//            vignetting: cos4, vignetting_corner_deg: 15}
//   vignetting: none | cos4 (cos⁴θ, θ the field angle, vignetting_corner_deg at
//   the image corner) | polynomial (1 + k1 r² + k2 r⁴ + ..., coefficients in
//   vignetting_coeffs, r = distance from the centre / half diagonal).
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "flawforge/recipe/dict.h"

namespace flawforge::render {

// The `sensor:` section.
struct SensorOptions {
  // false: ideal linear output (no noise, vignetting or quantisation).
  bool enabled = true;
  // Scale from linear value to fraction of the full well.
  double exposure = 1.0;
  // Scale from fraction of the full well to digital full scale.
  double gain = 1.0;
  // Electrons at full well (sets the shot-noise level).
  double full_well_electrons = 10000.0;
  // Draw photon shot noise.
  bool shot_noise = true;
  // Standard deviation of the read noise, electrons.
  double read_noise_electrons = 2.0;
  // none, cos4 or polynomial.
  std::string vignetting = "none";
  // cos4: field angle at the image corner, degrees.
  double vignetting_corner_deg = 15.0;
  // polynomial: k1, k2, ... of 1 + k1 r² + k2 r⁴ + ...
  std::vector<double> vignetting_coeffs;
  // Bits per sample: 8, 12 (stored MSB-aligned in 16-bit PNG) or 16.
  int bit_depth = 16;
  // Noise seed (the scene's seed when read from a scene recipe).
  uint64_t seed = 0;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// Reads a `sensor:` mapping (every key read, checked with locations).
SensorOptions ParseSensor(const recipe::Dict& dict);

// The vignetting factor V at pixel (x, y) of a width × height image.
double VignettingFactor(const SensorOptions& options, int x, int y, int width, int height);

// Applies the sensor to a linear CV_32FC1/C3 image; returns CV_32F of the same
// channels holding digital values in [0, 1] on the 2^bit_depth - 1 grid (the
// input itself, cloned, when disabled). `image_index` keys the noise (e.g. the
// light's index).
cv::Mat ApplySensor(const cv::Mat& linear, const SensorOptions& options, uint64_t image_index);

// Encodes ApplySensor's output for a PNG: CV_8U for bit_depth 8, else CV_16U
// (12-bit codes shifted left by 4 so that full scale is 65520). Values are
// clamped to [0, 1] first (an ideal sensor's linear output included).
cv::Mat SensorToFixed(const cv::Mat& digital, int bit_depth);

}  // namespace flawforge::render
