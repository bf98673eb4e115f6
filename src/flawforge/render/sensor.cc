#include "flawforge/render/sensor.h"

#include <algorithm>
#include <cmath>

#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::render {
namespace {

// Poisson(mean) drawn exactly (Knuth's product of uniforms) for small means,
// by the normal approximation above 30.
double DrawPoisson(double mean, Rng& rng) {
  if (mean <= 0.0) return 0.0;
  if (mean > 30.0) return std::max(0.0, mean + std::sqrt(mean) * rng.Normal());
  const double limit = std::exp(-mean);
  double product = rng.Uniform();
  int k = 0;
  while (product > limit) {
    ++k;
    product *= rng.Uniform();
  }
  return k;
}

}  // namespace

void SensorOptions::Check() const {
  FF_CHECK_OPTION(std::isfinite(exposure) && exposure >= 0.0, "exposure", "use a scale >= 0");
  FF_CHECK_OPTION(std::isfinite(gain) && gain > 0.0, "gain", "use a gain > 0");
  FF_CHECK_OPTION(std::isfinite(full_well_electrons) && full_well_electrons >= 1.0,
                  "full_well_electrons", "use at least 1 electron");
  FF_CHECK_OPTION(std::isfinite(read_noise_electrons) && read_noise_electrons >= 0.0,
                  "read_noise_electrons", "use a standard deviation >= 0");
  FF_CHECK_OPTION(vignetting == "none" || vignetting == "cos4" || vignetting == "polynomial",
                  "vignetting", "use none, cos4 or polynomial");
  FF_CHECK_OPTION(std::isfinite(vignetting_corner_deg) && vignetting_corner_deg >= 0.0 &&
                      vignetting_corner_deg < 89.0,
                  "vignetting_corner_deg", "use an angle in [0, 89) degrees");
  for (double k : vignetting_coeffs) {
    FF_CHECK_OPTION(std::isfinite(k), "vignetting_coeffs", "use finite coefficients");
  }
  FF_CHECK_OPTION(vignetting != "polynomial" || !vignetting_coeffs.empty(), "vignetting_coeffs",
                  "give at least k1 for polynomial vignetting");
  FF_CHECK_OPTION(bit_depth == 8 || bit_depth == 12 || bit_depth == 16, "bit_depth",
                  "use 8, 12 or 16");
}

SensorOptions ParseSensor(const recipe::Dict& d) {
  SensorOptions o;
  o.enabled = d.GetBool("enabled", o.enabled);
  o.exposure = d.GetDouble("exposure", o.exposure);
  o.gain = d.GetDouble("gain", o.gain);
  o.full_well_electrons = d.GetDouble("full_well_electrons", o.full_well_electrons);
  o.shot_noise = d.GetBool("shot_noise", o.shot_noise);
  o.read_noise_electrons = d.GetDouble("read_noise_electrons", o.read_noise_electrons);
  o.vignetting = d.GetEnum("vignetting", o.vignetting, {"none", "cos4", "polynomial"});
  o.vignetting_corner_deg = d.GetDouble("vignetting_corner_deg", o.vignetting_corner_deg);
  o.vignetting_coeffs = d.GetDoubles("vignetting_coeffs", o.vignetting_coeffs);
  o.bit_depth = static_cast<int>(d.GetInt("bit_depth", o.bit_depth));
  d.Checked([&] { o.Check(); });
  return o;
}

double VignettingFactor(const SensorOptions& o, int x, int y, int width, int height) {
  if (o.vignetting == "none") return 1.0;
  const double cx = 0.5 * (width - 1), cy = 0.5 * (height - 1);
  const double half_diag = std::max(1e-9, std::hypot(cx, cy));
  const double r = std::hypot(x - cx, y - cy) / half_diag;
  if (o.vignetting == "cos4") {
    const double tan_theta = r * std::tan(o.vignetting_corner_deg * M_PI / 180.0);
    const double cos2 = 1.0 / (1.0 + tan_theta * tan_theta);
    return cos2 * cos2;
  }
  double v = 1.0, r2k = 1.0;
  for (double k : o.vignetting_coeffs) {
    r2k *= r * r;
    v += k * r2k;
  }
  return std::max(0.0, v);
}

cv::Mat ApplySensor(const cv::Mat& linear, const SensorOptions& o, uint64_t image_index) {
  o.Check();
  FF_CHECK_MSG(linear.depth() == CV_32F, "ApplySensor needs a float image");
  if (!o.enabled) return linear.clone();
  const int channels = linear.channels();
  const double levels = std::pow(2.0, o.bit_depth) - 1.0;
  cv::Mat out(linear.size(), linear.type());
  const uint64_t key = MixSeed(o.seed, image_index);
  for (int y = 0; y < linear.rows; ++y) {
    const float* in = linear.ptr<float>(y);
    float* dst = out.ptr<float>(y);
    for (int x = 0; x < linear.cols; ++x) {
      Rng rng(key, static_cast<uint64_t>(y) * linear.cols + x, Stream::kNoise);
      const double vig = VignettingFactor(o, x, y, linear.cols, linear.rows);
      for (int c = 0; c < channels; ++c) {
        const double v = std::max(0.0, static_cast<double>(in[x * channels + c]));
        const double mean_e = o.exposure * vig * v * o.full_well_electrons;
        double e = o.shot_noise ? DrawPoisson(mean_e, rng) : mean_e;
        if (o.read_noise_electrons > 0.0) e += o.read_noise_electrons * rng.Normal();
        const double d = std::clamp(o.gain * e / o.full_well_electrons, 0.0, 1.0);
        dst[x * channels + c] = static_cast<float>(std::round(d * levels) / levels);
      }
    }
  }
  return out;
}

cv::Mat SensorToFixed(const cv::Mat& digital, int bit_depth) {
  FF_CHECK_MSG(digital.depth() == CV_32F, "SensorToFixed needs a float image");
  FF_CHECK(bit_depth == 8 || bit_depth == 12 || bit_depth == 16);
  const int channels = digital.channels();
  const double levels = std::pow(2.0, bit_depth) - 1.0;
  const int shift = bit_depth == 12 ? 16 : 1;
  cv::Mat out(digital.size(), CV_MAKETYPE(bit_depth == 8 ? CV_8U : CV_16U, channels));
  for (int y = 0; y < digital.rows; ++y) {
    const float* in = digital.ptr<float>(y);
    for (int i = 0; i < digital.cols * channels; ++i) {
      const double code = std::round(std::clamp(static_cast<double>(in[i]), 0.0, 1.0) * levels);
      if (bit_depth == 8) {
        out.ptr<uint8_t>(y)[i] = static_cast<uint8_t>(code);
      } else {
        out.ptr<uint16_t>(y)[i] = static_cast<uint16_t>(code * shift);
      }
    }
  }
  return out;
}

}  // namespace flawforge::render
