#include "flawforge/render/light.h"

#include <gtest/gtest.h>

#include <cmath>

#include "flawforge/render/chi2_test_util.h"
#include "flawforge/util/error.h"

namespace flawforge::render {
namespace {

using Eigen::Vector2f;
using Eigen::Vector3f;

Camera TopCamera() {
  CameraOptions o;
  o.type = "orthographic";
  o.width_px = 64;
  o.height_px = 64;
  o.field_of_view_mm = 10;
  o.position_mm = {0, 0, 100};
  return Camera(o);
}

std::vector<Light> Make(const std::string& yaml) {
  const auto d = recipe::Dict::Parse(yaml, "scene.yaml");
  const auto lights = MakeLights(ParseLights(d.ChildList("lights")), TopCamera(), {0, 0, 0});
  d.ReportUnused();
  return lights;
}

TEST(LightTest, PointLightFallsOffAsInverseSquare) {
  const Light l = Make("lights: [{type: point, position_mm: [0, 0, 10], intensity: 400}]")[0];
  const Vector3f n = Vector3f::UnitZ();
  for (float z : {0.0f, 5.0f, -10.0f, -30.0f}) {
    const LightSample s = l.SampleLi(Vector3f(0, 0, z), n, Vector2f(0.3f, 0.7f));
    const float r = 10.0f - z;
    EXPECT_NEAR(s.distance, r, 1e-5f);
    EXPECT_NEAR(s.radiance[0], 400.0f / (r * r), 1e-6f * 400.0f / (r * r) * 10);
    EXPECT_NEAR((s.wi - Vector3f::UnitZ()).norm(), 0.0f, 1e-6f);
    EXPECT_EQ(s.pdf, 1.0f);
    EXPECT_TRUE(s.delta);
  }
  const float e1 = l.SampleLi(Vector3f(0, 0, 0), n, Vector2f(0, 0)).radiance[1];
  const float e2 = l.SampleLi(Vector3f(0, 0, -10), n, Vector2f(0, 0)).radiance[1];
  EXPECT_NEAR(e1 / e2, 4.0f, 1e-5f);
}

TEST(LightTest, SpotConeAndDirectionalAngles) {
  const Light spot = Make(
      "lights: [{type: spot, position_mm: [0, 0, 10], look_at_mm: [0, 0, 0], intensity: 100,\n"
      "          cone_deg: 30, falloff_deg: 10}]")[0];
  const Vector3f n = Vector3f::UnitZ();
  auto at_angle = [&](double deg) {
    const float x = static_cast<float>(10.0 * std::tan(deg * M_PI / 180.0));
    const Vector3f p(x, 0, 0);
    return spot.SampleLi(p, n, Vector2f(0, 0)).radiance[0] * (p - spot.position).squaredNorm();
  };
  EXPECT_NEAR(at_angle(0), 100.0f, 1e-3f);
  EXPECT_NEAR(at_angle(19), 100.0f, 1e-3f);
  EXPECT_GT(at_angle(25), 0.0f);
  EXPECT_LT(at_angle(25), 100.0f);
  EXPECT_EQ(at_angle(31), 0.0f);

  const auto dirs = Make(
      "lights:\n"
      "  - {type: directional, azimuth_deg: 0, elevation_deg: 90, irradiance: 2}\n"
      "  - {type: directional, azimuth_deg: 90, elevation_deg: 0}\n"
      "  - {type: directional, direction: [1, 0, 1], irradiance: [1, 2, 3]}\n");
  EXPECT_NEAR((dirs[0].direction - Vector3f::UnitZ()).norm(), 0.0f, 1e-6f);
  EXPECT_EQ(dirs[0].power[2], 2.0f);
  // Camera above the part with up = +y: the camera frame equals the world frame.
  EXPECT_NEAR((dirs[1].direction - Vector3f::UnitY()).norm(), 0.0f, 1e-6f);
  EXPECT_NEAR((dirs[2].direction - Vector3f(1, 0, 1).normalized()).norm(), 0.0f, 1e-6f);
  EXPECT_EQ(dirs[2].power[1], 2.0f);
}

TEST(LightTest, RingExpandsToAddressableLights) {
  const auto lights = Make(
      "lights:\n"
      "  - {type: ring, count: 8, radius_mm: 40, height_mm: 30, intensity: 5}\n"
      "  - {type: ring, count: 4, elevation_deg: 30, irradiance: 1}\n");
  ASSERT_EQ(lights.size(), 12u);
  for (int k = 0; k < 8; ++k) {
    const Light& l = lights[static_cast<size_t>(k)];
    EXPECT_EQ(l.kind, LightKind::kPoint);
    EXPECT_NEAR(l.position.norm(), 50.0f, 1e-4f);
    EXPECT_NEAR(l.position.z(), 30.0f, 1e-4f);
    EXPECT_NEAR(std::atan2(l.position.y(), l.position.x()),
                std::remainder(2 * M_PI * k / 8, 2 * M_PI), 1e-5);
    EXPECT_EQ(l.name, "lights[0].ring[" + std::to_string(k) + "]");
  }
  for (int k = 8; k < 12; ++k) {
    EXPECT_EQ(lights[static_cast<size_t>(k)].kind, LightKind::kDirectional);
    EXPECT_NEAR(lights[static_cast<size_t>(k)].direction.z(), 0.5f, 1e-6f);
  }
}

TEST(LightTest, BadLightsAreErrors) {
  EXPECT_THROW(Make("lights: [{type: point, intensity: 0}]"), Error);
  EXPECT_THROW(Make("lights: [{type: directional, irradiance: -1}]"), Error);
  EXPECT_THROW(Make("lights: [{type: rect, radiance: [0, 0, 0]}]"), Error);
  EXPECT_THROW(Make("lights: [{type: dome, radiance: .nan}]"), Error);
  EXPECT_THROW(Make("lights: [{type: ring, count: 0}]"), Error);
  EXPECT_THROW(Make("lights: [{type: spot, cone_deg: 95}]"), Error);
  EXPECT_THROW(Make("lights: [{type: point, cone_deg: 10}]"), Error);  // key of another type
  EXPECT_THROW(Make("lights: []"), Error);
  try {
    Make("lights:\n  - {type: point,\n     intensity: -5}\n");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(e.where().find("scene.yaml:3"), std::string::npos) << e.Format();
  }
}

// χ² tests: the directions a sampler draws follow the pdf it reports (and
// PdfLi, used by MIS, reports the same pdf).
constexpr int kNumChi2Tests = 4;

Chi2Result TestSampler(const Light& light, const Vector3f& p, const Vector3f& n) {
  Chi2Options opt;
  opt.num_tests = kNumChi2Tests;
  opt.num_samples = 100000;
  opt.theta_bins = 20;
  opt.phi_bins = 40;
  opt.subdivisions = 12;
  float worst_mismatch = 0.0f;
  auto sample = [&](const Vec2f& u, float, Vec3f* w) {
    const LightSample s = light.SampleLi(p, n, u);
    if (!(s.pdf > 0.0f)) return false;
    worst_mismatch = std::max(worst_mismatch, std::abs(light.PdfLi(p, n, s.wi) / s.pdf - 1.0f));
    *w = s.wi;
    return true;
  };
  auto pdf = [&](const Vec3f& w) { return light.PdfLi(p, n, w); };
  Chi2Result r = Chi2GoodnessOfFit(sample, pdf, opt);
  EXPECT_LT(worst_mismatch, 2e-3f);
  return r;
}

TEST(LightTest, RectSamplerChi2) {
  const auto lights = Make(
      "lights:\n"
      "  - {type: rect, center_mm: [3, -2, 4], look_at_mm: [0, 0, 0], width_mm: 8,\n"
      "     height_mm: 5, up: [0, 1, 0], radiance: 2}\n");
  const Chi2Result r = TestSampler(lights[0], Vector3f(0.5f, 0.2f, 0), Vector3f::UnitZ());
  EXPECT_TRUE(r.passed) << r.message;
  // The rectangle's solid angle as seen from the point is ∫ 1 over the sampled directions.
  EXPECT_GT(r.pdf_integral, 0.97);
  EXPECT_LE(r.pdf_integral, 1.01);
  // A point behind a one-sided light gets nothing.
  const LightSample s = lights[0].SampleLi(Vector3f(6, -4, 8), Vector3f::UnitZ(), {0.5f, 0.5f});
  EXPECT_EQ(s.pdf, 0.0f);
  float distance = 0;
  EXPECT_EQ(lights[0].Le(Vector3f(0.5f, 0.2f, 0), Vector3f(3, -2, 4).normalized(), &distance)[0],
            2.0f);
  EXPECT_GT(distance, 0.0f);
}

TEST(LightTest, DomeSamplersChi2) {
  const Vector3f n = Vector3f(0.3f, -0.2f, 0.9f).normalized();
  for (const char* sampling : {"cosine", "uniform"}) {
    const auto lights =
        Make(std::string("lights: [{type: dome, radiance: 0.5, sampling: ") + sampling + "}]");
    const Chi2Result r = TestSampler(lights[0], Vector3f::Zero(), n);
    EXPECT_TRUE(r.passed) << sampling << ": " << r.message;
    EXPECT_NEAR(r.pdf_integral, 1.0, 0.01) << sampling;
  }
  // Negative control: uniform samples checked against the cosine pdf must fail,
  // or the tests above would prove nothing.
  const Light cosine = Make("lights: [{type: dome, sampling: cosine}]")[0];
  const Light uniform = Make("lights: [{type: dome, sampling: uniform}]")[0];
  Chi2Options opt;
  opt.num_samples = 20000;
  auto sample = [&](const Vec2f& u, float, Vec3f* w) {
    *w = uniform.SampleLi(Vector3f::Zero(), n, u).wi;
    return true;
  };
  auto pdf = [&](const Vec3f& w) { return cosine.PdfLi(Vector3f::Zero(), n, w); };
  EXPECT_FALSE(Chi2GoodnessOfFit(sample, pdf, opt).passed);
}

}  // namespace
}  // namespace flawforge::render
