#include "flawforge/ps/solver.h"

#include <gtest/gtest.h>

#include "flawforge/ps/normal_io.h"
#include "flawforge/ps/ps_testing.h"
#include "flawforge/util/error.h"

namespace flawforge::ps {
namespace {

using testing::RenderCapture;
using testing::RingLights;
using testing::SphereNormals;

// Pixels of `mask` lit by every light (no attached shadow).
cv::Mat UnshadowedMask(const cv::Mat& normal, const cv::Mat& mask,
                       const std::vector<cv::Vec3d>& lights) {
  cv::Mat out = mask.clone();
  for (int r = 0; r < normal.rows; ++r) {
    for (int c = 0; c < normal.cols; ++c) {
      const cv::Vec3d n(normal.at<cv::Vec3f>(r, c));
      for (const auto& l : lights) {
        if (n.dot(l) <= 1e-3) out.at<uint8_t>(r, c) = 0;
      }
    }
  }
  return out;
}

std::vector<cv::Vec3d> VaryingIntensities(int count) {
  std::vector<cv::Vec3d> e;
  for (int i = 0; i < count; ++i) e.emplace_back(0.6 + 0.05 * i, 0.9 - 0.03 * i, 0.7 + 0.02 * i);
  return e;
}

class SolverTest : public ::testing::TestWithParam<int> {};  // channels

TEST_P(SolverTest, LambertianSphereIsExactWhereUnshadowed) {
  const int channels = GetParam();
  cv::Mat mask;
  const cv::Mat truth = SphereNormals(96, 44.0, &mask);
  const auto lights = RingLights(12, 40.0, 65.0);
  const std::vector<float> albedo =
      channels == 3 ? std::vector<float>{0.3f, 0.6f, 0.9f} : std::vector<float>{0.7f};
  const Capture cap = RenderCapture(truth, mask, lights, VaryingIntensities(12), albedo);
  const SolverResult res = Solve(cap, SolverOptions{});
  const cv::Mat lit = UnshadowedMask(truth, mask, lights);
  ASSERT_GT(cv::countNonZero(lit), 1000);
  const AngularErrorStats err = AngularError(res.normal, truth, lit);
  std::printf("lambertian LS, %d channel(s): mean %.3g deg, median %.3g deg over %lld px\n",
              channels, err.mean_deg, err.median_deg, static_cast<long long>(err.pixels));
  EXPECT_LT(err.mean_deg, 0.5);
  EXPECT_LT(err.median_deg, 0.05);
  // Albedo recovered per channel once the intensities are divided out.
  const cv::Scalar mean_albedo = cv::mean(res.albedo, lit);
  for (int c = 0; c < channels; ++c) EXPECT_NEAR(mean_albedo[c], albedo[c], 1e-3) << c;
  EXPECT_LT(cv::mean(res.residual, lit)[0], 1e-3);
  EXPECT_GT(cv::mean(res.confidence, lit)[0], 0.999);
  // Nothing outside the mask.
  cv::Mat outside;
  cv::bitwise_not(mask, outside);
  EXPECT_EQ(cv::countNonZero(res.valid & outside), 0);
}

INSTANTIATE_TEST_SUITE_P(Channels, SolverTest, ::testing::Values(1, 3));

TEST(Solver, RobustEqualsLambertianWithoutOutliers) {
  cv::Mat mask;
  const cv::Mat truth = SphereNormals(64, 30.0, &mask);
  const auto lights = RingLights(12, 40.0, 65.0);
  const Capture cap =
      RenderCapture(truth, mask, lights, VaryingIntensities(12), {0.5f, 0.5f, 0.5f});
  SolverOptions robust;
  robust.solver = "robust";
  const cv::Mat lit = UnshadowedMask(truth, mask, lights);
  const AngularErrorStats err = AngularError(Solve(cap, robust).normal, truth, lit);
  EXPECT_LT(err.mean_deg, 0.05);
}

TEST(Solver, RobustBeatsLeastSquaresOnHighlightsAndShadows) {
  cv::Mat mask;
  const cv::Mat truth = SphereNormals(96, 44.0, &mask);
  const auto lights = RingLights(16, 30.0, 55.0);
  // Shiny: a Blinn-Phong lobe on top of the diffuse term; low lights cast
  // attached shadows over much of the rim.
  const Capture cap = RenderCapture(truth, mask, lights, VaryingIntensities(16), {0.4f, 0.5f, 0.6f},
                                    /*ks=*/0.8, /*shininess=*/40.0);
  SolverOptions robust;
  robust.solver = "robust";
  const AngularErrorStats ls = AngularError(Solve(cap, SolverOptions{}).normal, truth, mask);
  const AngularErrorStats rb = AngularError(Solve(cap, robust).normal, truth, mask);
  std::printf("highlights + shadows: LS mean %.3f median %.3f deg; robust mean %.3f median %.3f\n",
              ls.mean_deg, ls.median_deg, rb.mean_deg, rb.median_deg);
  EXPECT_LT(rb.mean_deg, 0.5 * ls.mean_deg);
  EXPECT_LT(rb.median_deg, ls.median_deg);
}

TEST(Solver, ThreadCountDoesNotChangeTheResult) {
  cv::Mat mask;
  const cv::Mat truth = SphereNormals(48, 20.0, &mask);
  const auto lights = RingLights(8, 45.0, 45.0);
  const Capture cap = RenderCapture(truth, mask, lights, VaryingIntensities(8), {0.5f});
  for (const char* solver : {"lambertian", "robust"}) {
    SolverOptions one, four;
    one.solver = four.solver = solver;
    one.threads = 1;
    four.threads = 4;
    const cv::Mat a = Solve(cap, one).normal, b = Solve(cap, four).normal;
    EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0) << solver;
  }
}

// 16-bit codes with a scale solve to what the same values as floats solve to,
// for every solver path (grey and colour, least squares and robust; a width
// that is not a multiple of the vector width, highlights for the robust trim).
TEST(Solver, SixteenBitCodesEqualTheFloatPath) {
  cv::Mat mask;
  const cv::Mat truth = SphereNormals(70, 30.0, &mask);
  const auto lights = RingLights(10, 35.0, 60.0);
  for (int channels : {1, 3}) {
    const std::vector<float> albedo =
        channels == 3 ? std::vector<float>{0.3f, 0.6f, 0.9f} : std::vector<float>{0.7f};
    const Capture cap = RenderCapture(truth, mask, lights, VaryingIntensities(10), albedo, 0.4);
    Capture codes, floats;
    testing::QuantiseCapture(cap, &codes, &floats);
    ASSERT_EQ(codes.images[0].depth(), CV_16U);
    for (const char* solver : {"lambertian", "robust"}) {
      SolverOptions o;
      o.solver = solver;
      const SolverResult a = Solve(codes, o), b = Solve(floats, o);
      const std::string what = std::string(solver) + " " + std::to_string(channels);
      EXPECT_GT(cv::countNonZero(a.valid), 2000) << what;
      EXPECT_EQ(cv::norm(a.valid, b.valid, cv::NORM_INF), 0.0) << what;
      EXPECT_LT(cv::norm(a.normal, b.normal, cv::NORM_INF), 2e-6) << what;
      EXPECT_LT(cv::norm(a.albedo, b.albedo, cv::NORM_INF), 1e-5) << what;
      // The least-squares residual is sqrt(sum Y^2 - |b|^2 n^T G n): a difference of
      // near-equal sums, so float rounding shows more there than in the normals.
      EXPECT_LT(cv::norm(a.residual, b.residual, cv::NORM_INF), 1e-4) << what;
      // Not trivially equal: the solve sees the scale (unscaled codes give 1/scale the albedo).
      Capture unscaled = codes;
      unscaled.image_scale = 1.0;
      EXPECT_NEAR(cv::mean(Solve(unscaled, o).albedo, a.valid)[0] * codes.image_scale,
                  cv::mean(a.albedo, a.valid)[0], 1e-4)
          << what;
    }
  }
}

// Outputs above 16 MiB go out with streaming stores: the same bytes as plain
// stores (a width whose rows are not 16-byte aligned in every output).
TEST(Solver, StreamedOutputsEqualPlainOnes) {
  cv::Mat mask;
  const cv::Mat truth = SphereNormals(842, 400.0, &mask);
  const auto lights = RingLights(4, 45.0, 60.0);
  const Capture cap = RenderCapture(truth, mask, lights, VaryingIntensities(4), {0.5f});
  SolverOptions streamed, plain;
  streamed.stream_outputs = true;
  plain.stream_outputs = false;
  const SolverResult a = Solve(cap, streamed), b = Solve(cap, plain);
  ASSERT_GT(cv::countNonZero(a.valid), 400000);
  EXPECT_EQ(cv::norm(a.valid, b.valid, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.normal, b.normal, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.albedo, b.albedo, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.residual, b.residual, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.confidence, b.confidence, cv::NORM_INF), 0.0);
  EXPECT_LT(AngularError(a.normal, truth, UnshadowedMask(truth, mask, lights)).mean_deg, 0.01);
}

TEST(Solver, RejectsBadCapturesAndOptions) {
  cv::Mat mask;
  const cv::Mat truth = SphereNormals(16, 7.0, &mask);
  auto lights = RingLights(4, 45.0, 45.0);
  Capture cap = RenderCapture(truth, mask, lights, VaryingIntensities(4), {0.5f});
  Capture fewer = cap;
  fewer.light_directions.pop_back();
  EXPECT_THROW(Solve(fewer, SolverOptions{}), Error);
  Capture coplanar = cap;
  for (auto& l : coplanar.light_directions)
    l = cv::Vec3d(l[0], l[1], 0.0) / cv::norm(cv::Vec2d(l[0], l[1]));
  EXPECT_THROW(Solve(coplanar, SolverOptions{}), Error);
  Capture sizes = cap;
  sizes.images[2] = cv::Mat::zeros(8, 8, CV_32FC1);
  try {
    Solve(sizes, SolverOptions{});
    FAIL() << "size mismatch accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("8x8"), std::string::npos) << e.what();
  }
  Capture mixed = cap;
  mixed.images[1].convertTo(mixed.images[1], CV_16U, 1000.0);
  try {
    Solve(mixed, SolverOptions{});
    FAIL() << "mixed float and 16-bit images accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("16-bit"), std::string::npos) << e.what();
  }
  Capture bad_scale = cap;
  bad_scale.image_scale = 0.0;
  EXPECT_THROW(Solve(bad_scale, SolverOptions{}), Error);
  SolverOptions bad;
  bad.solver = "material";
  EXPECT_THROW(Solve(cap, bad), Error);
  bad = {};
  bad.dark_fraction = 0.6;
  bad.bright_fraction = 0.5;
  EXPECT_THROW(bad.Check(), Error);
}

}  // namespace
}  // namespace flawforge::ps
