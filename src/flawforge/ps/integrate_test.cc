#include "flawforge/ps/integrate.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <opencv2/imgproc.hpp>

#include "flawforge/ps/ps_testing.h"
#include "flawforge/util/error.h"

namespace flawforge::ps {
namespace {

using testing::NormalsFromGradients;

// An analytic height field (pixels) with its gradients in the y-up frame.
struct Surface {
  cv::Mat z, zx, zy;
};

// A spherical cap of sphere radius `big_r` and rim radius `rim` (pixels) on a
// plane, centred in a w x h image: continuous, with a slope kink at the rim.
Surface SphereCap(int w, int h, double big_r, double rim) {
  Surface s{cv::Mat::zeros(h, w, CV_64F), cv::Mat::zeros(h, w, CV_64F),
            cv::Mat::zeros(h, w, CV_64F)};
  const double base = std::sqrt(big_r * big_r - rim * rim);
  for (int r = 0; r < h; ++r) {
    for (int c = 0; c < w; ++c) {
      const double x = c - w / 2.0, y = -(r - h / 2.0);
      const double rr = x * x + y * y;
      if (rr >= rim * rim) continue;
      const double root = std::sqrt(big_r * big_r - rr);
      s.z.at<double>(r, c) = root - base;
      s.zx.at<double>(r, c) = -x / root;
      s.zy.at<double>(r, c) = -y / root;
    }
  }
  return s;
}

// z = a sin(2 pi x / lx) cos(2 pi y / ly): not periodic over the image.
Surface Sinusoid(int w, int h, double a, double lx, double ly) {
  Surface s{cv::Mat(h, w, CV_64F), cv::Mat(h, w, CV_64F), cv::Mat(h, w, CV_64F)};
  const double kx = 2 * std::numbers::pi / lx, ky = 2 * std::numbers::pi / ly;
  for (int r = 0; r < h; ++r) {
    for (int c = 0; c < w; ++c) {
      const double x = c, y = -r;
      s.z.at<double>(r, c) = a * std::sin(kx * x) * std::cos(ky * y);
      s.zx.at<double>(r, c) = a * kx * std::cos(kx * x) * std::cos(ky * y);
      s.zy.at<double>(r, c) = -a * ky * std::sin(kx * x) * std::sin(ky * y);
    }
  }
  return s;
}

// RMS of (estimate - truth) after removing both means.
double RmsError(const cv::Mat& estimate, const cv::Mat& truth) {
  cv::Mat e;
  estimate.convertTo(e, CV_64F);
  cv::Mat d = e - truth;
  d -= cv::mean(d)[0];
  return std::sqrt(cv::mean(d.mul(d))[0]);
}

struct Case {
  const char* method;
  int w, h;
};

class IntegrateTest : public ::testing::TestWithParam<Case> {};

// Bounds stated as fractions of the surface's height range (measured errors
// are printed; the bounds leave about 2x headroom).
TEST_P(IntegrateTest, SphereCapAndSinusoid) {
  const Case k = GetParam();
  IntegrateOptions opt;
  opt.method = k.method;
  {
    const Surface s = SphereCap(k.w, k.h, 60.0, 40.0);  // 16.2 px high
    const cv::Mat z = HeightFromNormals(NormalsFromGradients(s.zx, s.zy), {}, opt);
    const double rms = RmsError(z, s.z);
    std::printf("%s %dx%d sphere cap (16.2 px high): RMS %.4f px\n", k.method, k.w, k.h, rms);
    EXPECT_LT(rms, 0.07);
  }
  {
    const Surface s = Sinusoid(k.w, k.h, 3.0, 37.0, 53.0);  // 6 px peak to peak
    const cv::Mat z = HeightFromNormals(NormalsFromGradients(s.zx, s.zy), {}, opt);
    const double rms = RmsError(z, s.z);
    std::printf("%s %dx%d sinusoid (6 px p-p): RMS %.4f px\n", k.method, k.w, k.h, rms);
    EXPECT_LT(rms, 0.015);
  }
}

INSTANTIATE_TEST_SUITE_P(Methods, IntegrateTest,
                         // 128 x 96 and 135 x 75 (odd): flawforge's own DCTs (ps/fft.h);
                         // 127 x 97 (primes): the OpenCV DFT fallback.
                         ::testing::Values(Case{"poisson", 128, 96}, Case{"poisson", 127, 97},
                                           Case{"poisson", 135, 75},
                                           Case{"frankot_chellappa", 128, 96},
                                           Case{"frankot_chellappa", 127, 97},
                                           Case{"frankot_chellappa", 135, 75}),
                         [](const auto& param_info) {
                           return std::string(param_info.param.method) + "_" +
                                  std::to_string(param_info.param.w) + "x" +
                                  std::to_string(param_info.param.h);
                         });

TEST(Integrate, PixelSizeScalesHeightsToMicrometres) {
  const Surface s = SphereCap(64, 64, 30.0, 20.0);
  const cv::Mat n = NormalsFromGradients(s.zx, s.zy);
  IntegrateOptions px, um;
  um.pixel_size_um = 5.0;
  const cv::Mat zp = HeightFromNormals(n, {}, px), zu = HeightFromNormals(n, {}, um);
  EXPECT_LT(cv::norm(zu - 5.0 * zp, cv::NORM_INF), 1e-3);
}

TEST(Integrate, PoissonIsTransposeSymmetricOnOddSizes) {
  // The odd-size path (mirrored DFT) must treat rows and columns alike:
  // integrating the transposed field gives the transposed height.
  const Surface s = Sinusoid(65, 47, 2.0, 29.0, 31.0);
  const cv::Mat g = GradientsFromNormals(NormalsFromGradients(s.zx, s.zy), {}, IntegrateOptions{});
  cv::Mat ch[2], t0, t1, gt;
  cv::split(g, ch);
  cv::transpose(ch[1], t0);
  cv::transpose(ch[0], t1);
  cv::merge(std::vector<cv::Mat>{t0, t1}, gt);
  cv::Mat back;
  cv::transpose(IntegratePoisson(gt), back);
  EXPECT_LT(cv::norm(IntegratePoisson(g), back, cv::NORM_INF), 1e-4);
}

TEST(Integrate, MaskZeroesOutsideAndCentresInside) {
  const Surface s = SphereCap(64, 64, 30.0, 20.0);
  cv::Mat mask = cv::Mat::zeros(64, 64, CV_8UC1);
  cv::circle(mask, {32, 32}, 25, cv::Scalar(255), -1);
  for (const char* method : {"poisson", "frankot_chellappa"}) {
    IntegrateOptions opt;
    opt.method = method;
    const cv::Mat z = HeightFromNormals(NormalsFromGradients(s.zx, s.zy), mask, opt);
    cv::Mat outside;
    cv::bitwise_not(mask, outside);
    EXPECT_EQ(cv::countNonZero((z != 0.0f) & outside), 0) << method;
    EXPECT_NEAR(cv::mean(z, mask)[0], 0.0, 1e-4) << method;
    // The cap lies inside the mask, whose border is flat: heights stay right.
    cv::Mat truth = s.z.clone();
    truth -= cv::mean(truth, mask)[0];
    cv::Mat zd;
    z.convertTo(zd, CV_64F);
    cv::Mat diff = zd - truth;
    diff.setTo(0.0, outside);
    EXPECT_LT(cv::norm(diff, cv::NORM_INF), 0.3) << method;
  }
}

TEST(Integrate, RejectsBadOptions) {
  IntegrateOptions opt;
  opt.method = "fft";
  EXPECT_THROW(opt.Check(), Error);
  opt = {};
  opt.pixel_size_um = -1;
  EXPECT_THROW(opt.Check(), Error);
}

}  // namespace
}  // namespace flawforge::ps
