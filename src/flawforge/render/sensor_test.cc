#include "flawforge/render/sensor.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <set>

#include "flawforge/util/error.h"

namespace flawforge::render {
namespace {

SensorOptions Noiseless(int bits) {
  SensorOptions o;
  o.shot_noise = false;
  o.read_noise_electrons = 0.0;
  o.bit_depth = bits;
  return o;
}

cv::Mat Ramp(int n) {
  cv::Mat m(1, n, CV_32FC3);
  for (int i = 0; i < n; ++i) {
    const float v = static_cast<float>(i) / (n - 1);
    m.at<cv::Vec3f>(0, i) = cv::Vec3f(v, 0.5f * v, 1.2f * v);
  }
  return m;
}

void MeanVariance(const cv::Mat& m, double* mean, double* var) {
  cv::Scalar mu, sd;
  cv::meanStdDev(m, mu, sd);
  *mean = mu[0];
  *var = sd[0] * sd[0];
}

TEST(SensorTest, DisabledIsIdentity) {
  SensorOptions o;
  o.enabled = false;
  o.vignetting = "cos4";
  const cv::Mat in = Ramp(1000);
  const cv::Mat out = ApplySensor(in, o, 3);
  ASSERT_EQ(out.type(), in.type());
  EXPECT_EQ(std::memcmp(in.data, out.data, in.total() * in.elemSize()), 0);
}

TEST(SensorTest, QuantisesTo8And12And16Bits) {
  for (int bits : {8, 12, 16}) {
    const cv::Mat out = ApplySensor(Ramp(5000), Noiseless(bits), 0);
    const double levels = std::pow(2.0, bits) - 1.0;
    std::set<int> codes;
    for (int i = 0; i < out.cols * 3; ++i) {
      const double code = out.ptr<float>(0)[i] * levels;
      ASSERT_NEAR(code, std::round(code), 1e-3 * (bits == 16 ? 10 : 1)) << bits;
      codes.insert(static_cast<int>(std::lround(code)));
    }
    EXPECT_EQ(*codes.begin(), 0);
    EXPECT_EQ(*codes.rbegin(), static_cast<int>(levels));  // 1.2 clips at full scale
    if (bits == 8) {
      EXPECT_EQ(codes.size(), 256u);
    }
    const cv::Mat fixed = SensorToFixed(out, bits);
    EXPECT_EQ(fixed.depth(), bits == 8 ? CV_8U : CV_16U);
    double lo, hi;
    cv::minMaxLoc(fixed.reshape(1), &lo, &hi);
    EXPECT_EQ(hi, bits == 8 ? 255 : bits == 12 ? 65520 : 65535);
    if (bits == 12) {
      for (int i = 0; i < fixed.cols * 3; ++i) EXPECT_EQ(fixed.ptr<uint16_t>(0)[i] % 16, 0);
    }
  }
}

TEST(SensorTest, ShotAndReadNoiseHaveTheExpectedVariance) {
  SensorOptions o;
  o.full_well_electrons = 10000;
  o.read_noise_electrons = 10;
  o.bit_depth = 16;
  cv::Mat flat(256, 256, CV_32F, cv::Scalar(0.25));
  double mean, var;
  MeanVariance(ApplySensor(flat, o, 0), &mean, &var);
  // 2500 e shot + 100 e² read, in units of the full well.
  EXPECT_NEAR(mean, 0.25, 1e-4);
  EXPECT_NEAR(var / (2600.0 / 1e8), 1.0, 0.05);
  // Few electrons: exact Poisson, variance = mean = 10 e.
  o.read_noise_electrons = 0;
  flat.setTo(cv::Scalar(0.001));
  MeanVariance(ApplySensor(flat, o, 1), &mean, &var);
  EXPECT_NEAR(mean * 1e4, 10.0, 0.1);
  EXPECT_NEAR(var * 1e8, 10.0, 0.5);
}

TEST(SensorTest, NoiseIsDeterministicAndKeyedByImage) {
  SensorOptions o;
  o.seed = 5;
  const cv::Mat flat(32, 32, CV_32FC3, cv::Scalar::all(0.5));
  const cv::Mat a = ApplySensor(flat, o, 2), b = ApplySensor(flat, o, 2),
                c = ApplySensor(flat, o, 3);
  EXPECT_EQ(std::memcmp(a.data, b.data, a.total() * a.elemSize()), 0);
  EXPECT_NE(std::memcmp(a.data, c.data, a.total() * a.elemSize()), 0);
}

TEST(SensorTest, Vignetting) {
  SensorOptions o = Noiseless(16);
  o.vignetting = "cos4";
  o.vignetting_corner_deg = 20;
  EXPECT_NEAR(VignettingFactor(o, 50, 50, 101, 101), 1.0, 1e-12);
  EXPECT_NEAR(VignettingFactor(o, 0, 0, 101, 101), std::pow(std::cos(20 * M_PI / 180), 4), 1e-9);
  o.vignetting = "polynomial";
  o.vignetting_coeffs = {-0.3};
  EXPECT_NEAR(VignettingFactor(o, 100, 100, 101, 101), 0.7, 1e-9);
  const cv::Mat out = ApplySensor(cv::Mat(101, 101, CV_32F, cv::Scalar(0.5)), o, 0);
  EXPECT_NEAR(out.at<float>(50, 50), 0.5, 1e-4);
  EXPECT_NEAR(out.at<float>(0, 0), 0.35, 1e-4);
}

TEST(SensorTest, RejectsBadOptions) {
  SensorOptions o;
  o.bit_depth = 10;
  EXPECT_THROW(o.Check(), Error);
  o = SensorOptions{};
  o.gain = 0;
  EXPECT_THROW(o.Check(), Error);
  o = SensorOptions{};
  o.vignetting = "polynomial";
  EXPECT_THROW(o.Check(), Error);
}

}  // namespace
}  // namespace flawforge::render
